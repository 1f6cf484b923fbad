"""A scenario as plain data (dicts, lists, numbers, strings) and back.

The keyword ``scenario`` of :func:`flexmas_env.parallel_env` (and every place that takes a
scenario: ``env_config`` of :mod:`flexmas_env.core.plain_data`,
:func:`flexmas_env.core.env_config.make_config`)
accepts these forms; :func:`scenario_from_data` turns them into a
:class:`~flexmas_env.network.scenario.NetworkScenario` and :func:`scenario_to_data` goes back.
:mod:`flexmas_env.core.plain_data` uses both for the scenario of an ``env_config``.

The scenario as data (:func:`scenario_from_data`)
-------------------------------------------------
* ``None`` or ``"paper"``: :func:`flexmas_env.paper_scenario`.
* Another registered name, e.g. ``"random"`` with all defaults is not possible (it
  needs ``n_agents`` and ``seed``); a generated scenario is a dict with the key
  ``"generator"``: ``{"generator": "random", "n_agents": 12, "seed": 3, ...}`` calls
  :func:`flexmas_env.network.generator.make_scenario` with the other keys. A generator may
  also be a user function, ``{"generator": "my_pkg.scenarios:make", ...}``.
* A dict of the :class:`~flexmas_env.network.scenario.NetworkScenario` fields:

  ``manipulators``
      a list (one per agent) of dicts of :class:`~flexmas_env.physics.parameters.ManipulatorParams`
      fields (``name`` defaults to ``manipulator_<i>``), or one dict for every agent;
  ``actuators``
      the same for :class:`~flexmas_env.physics.parameters.ActuatorParams` (pairs as lists);
  ``graph``
      ``"paper"``, ``{"n_agents": N, "edges": [[j, i, sign], ...], "pinned": [k, ...]}``
      (1-based, as :meth:`SignedDigraph.from_edges`) or ``{"W": [[...]], "pinned": [b_i, ...]}``
      (the signed adjacency and the 0/1 pinning);
  ``disturbance``
      ``None``, ``"paper"`` (``paper_disturbance(N)``), ``{"type": "sinusoidal", "offset": ...,
      "amplitude": ..., "omega": ..., "phase": ...}`` (nested lists), or a user callable;
  ``uncertainty``
      ``None``, ``"paper"`` (``paper_uncertainty(N)``), ``{"type": "paper", "n_agents": N,
      "coef_tip": ...}``, ``{"type": "cycled", "base": <uncertainty>, "n_agents": N}``,
      ``{"type": "function", "fn": "module:callable", "n_agents": N, "linear": ...}``, or a
      user callable;
  ``theta_d``, ``h_lo``, ``h_hi``, ``name``
      as in :class:`NetworkScenario` (pairs as lists).

* A user callable is a ``"module:callable"`` string (``"pkg.mod:obj"`` or
  ``"pkg.mod:Class.attr"``), imported when the env is built: for a disturbance, the
  object is ``d(t)`` itself; for an uncertainty, an ``Uncertainty`` object, or a function
  ``f(signals, t)`` that is wrapped in
  :class:`~flexmas_env.physics.disturbances.FunctionUncertainty`.
  ``{"factory": "module:callable", "kwargs": {...}}`` calls a factory with the keyword
  arguments and uses its result (for a disturbance or an uncertainty, and as the whole
  scenario). A ``"module:callable"`` string as the whole scenario is called without
  arguments when it is not a scenario itself.

Objects are accepted everywhere too (a :class:`NetworkScenario`, a ``SignedDigraph``, a
callable), so the functions are no-ops on keyword arguments that already hold objects.

:func:`scenario_to_data` gives the plain form back where one exists: ``"paper"`` for the
paper scenario, the generator dict for a scenario of
:func:`~flexmas_env.network.generator.random_scenario`
with its default options (recognized by its label and rebuilt to check), else the dict
of fields. A callable without an importable name raises a ``ValueError`` naming the field.
``scenario_from_data(scenario_to_data(s)) == s`` for every scenario it accepts.

Every error is a ``ValueError`` whose message starts with the path of the field
(``scenario.graph.edges[2]: ...``). Nothing is converted leniently: a number field
takes a finite int or float (``5`` and ``5.0``), an integer field an int (``5.0`` is
refused); a string (``"5"``) or a bool (``true``) is refused in either: the rules of
:mod:`flexmas_env.validation`, the same as the keyword arguments'. A user factory or
callable that raises is reported the same way (its exception type and message, one line).

This module imports nothing of Ray and nothing of the env:
:mod:`flexmas_env.core.env_config` imports it.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from flexmas_env.network.generator import (
    SCENARIO_GENERATORS,
    CycledUncertainty,
    make_scenario,
    random_scenario,
)
from flexmas_env.network.graph import SignedDigraph, agent_name, paper_graph
from flexmas_env.network.scenario import NetworkScenario, paper_scenario
from flexmas_env.physics.disturbances import (
    FunctionUncertainty,
    PaperUncertainty,
    SinusoidalDisturbance,
    Uncertainty,
    paper_disturbance,
    paper_uncertainty,
)
from flexmas_env.physics.parameters import ActuatorParams, ManipulatorParams
from flexmas_env.validation import check_int, check_real, check_real_array

__all__ = [
    "scenario_from_data",
    "scenario_to_data",
    "resolve_callable",
    "callable_name",
]

_SCENARIO_FIELDS = tuple(f.name for f in dataclasses.fields(NetworkScenario))
_MANIP_FIELDS = tuple(f.name for f in dataclasses.fields(ManipulatorParams))
_ACT_FIELDS = tuple(f.name for f in dataclasses.fields(ActuatorParams))
_SIN_FIELDS = ("offset", "amplitude", "omega", "phase")
_PAPER_UNC_FIELDS = tuple(
    f.name for f in dataclasses.fields(PaperUncertainty) if f.init and not f.name.startswith("_")
)
_RANDOM_LABEL = re.compile(r"random\(n_agents=(\d+), seed=(\d+)\)")


def _fail(where: str, text: str) -> ValueError:
    return ValueError(f"{where}: {text}")


def _is(data: Any, word: str) -> bool:
    return isinstance(data, str) and data == word


def _wrap(where: str, exc: Exception) -> ValueError:
    """A ValueError from a constructor, prefixed with the field path."""
    return ValueError(f"{where}: {exc}")


# ============================================================== callables
def resolve_callable(spec: str, where: str = "callable") -> Any:
    """The object named by ``"module:attr"`` (``attr`` may be dotted: ``"mod:Class.method"``).

    Raises
    ------
    ValueError
        Naming ``where``, for a malformed string, a module that does not import or a
        missing attribute.
    """
    if not isinstance(spec, str) or spec.count(":") != 1:
        raise _fail(where, f"a user callable must be a 'module:callable' string, got {spec!r}")
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise _fail(where, f"a user callable must be a 'module:callable' string, got {spec!r}")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise _fail(where, f"cannot import module {module_name!r} of {spec!r}: {exc}") from None
    except Exception as exc:  # the module's own code failed while importing
        raise _fail(
            where, f"importing module {module_name!r} of {spec!r} failed: {_one_line(exc)}"
        ) from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise _fail(where, f"module {module_name!r} has no attribute {attr!r}") from None
    return obj


def callable_name(obj: Any) -> str | None:
    """``"module:qualname"`` when that string resolves back to ``obj`` itself, else None."""
    module = getattr(obj, "__module__", None)
    qualname = getattr(obj, "__qualname__", None)
    if not isinstance(module, str) or not isinstance(qualname, str) or "<" in qualname:
        return None
    spec = f"{module}:{qualname}"
    try:
        back = resolve_callable(spec)
    except ValueError:
        return None
    return spec if back is obj else None


def _factory(data: Mapping[str, Any], where: str) -> Any:
    unknown = sorted(set(data) - {"factory", "kwargs"})
    if unknown:
        raise _fail(where, f"a factory takes the keys 'factory' and 'kwargs', got also {unknown}")
    kwargs = data.get("kwargs", {})
    if not isinstance(kwargs, Mapping):
        raise _fail(f"{where}.kwargs", f"must be a dict, got {type(kwargs).__name__}")
    fn = resolve_callable(data["factory"], f"{where}.factory")
    if not callable(fn):
        raise _fail(f"{where}.factory", f"{data['factory']!r} is not callable")
    return _call(fn, f"{data['factory']}(**kwargs)", where, **kwargs)


def _one_line(exc: BaseException) -> str:
    """``exc`` as one line: the message of a ValueError or TypeError, else ``Type: message``."""
    text = " ".join(str(exc).split()) or "(no message)"
    return text if type(exc) in (ValueError, TypeError) else f"{type(exc).__name__}: {text}"


def _call(fn: Any, what: str, where: str, **kwargs: Any) -> Any:
    """``fn(**kwargs)`` of a user callable; whatever it raises becomes one line naming it."""
    try:
        return fn(**kwargs)
    except Exception as exc:  # a user's code: any failure is its input's fault, named
        raise _fail(where, f"{what} failed: {_one_line(exc)}") from exc


# ============================================================== numbers
def _number(value: Any, where: str) -> Any:
    """``value`` unchanged if it is a finite real number (:func:`check_real`), the message
    naming the path ``where``."""
    check_real(value, f"{where}:")
    return value


def _integer(value: Any, where: str, low: int | None = None) -> int:
    """``value`` as an int if it is an integer ``>= low`` (:func:`check_int`: not a float, a
    string or a bool), the message naming the path ``where``."""
    return check_int(value, f"{where}:", low=low)


def _numbers(value: Any, where: str) -> None:
    """Every leaf of a (nested) list, or an array, is a finite real number (no str, no
    bool), each leaf named by its path."""
    if isinstance(value, np.ndarray):
        check_real_array(value, f"{where}:")
        return
    if isinstance(value, (list, tuple)):
        for k, v in enumerate(value):
            _numbers(v, f"{where}[{k}]")
        return
    _number(value, where)


def _array(value: Any, where: str) -> np.ndarray:
    _numbers(value, where)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise _fail(where, f"must be a (nested) list of numbers, got {value!r}") from None
    return arr


def _to_list(arr: Any) -> Any:
    return np.asarray(arr, dtype=float).tolist()


def _check_keys(data: Mapping[str, Any], allowed: Sequence[str], where: str) -> None:
    bad = [k for k in data if not isinstance(k, str)]
    if bad:
        raise _fail(where, f"keys must be strings, got {bad[0]!r}")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise _fail(where, f"unknown field(s) {unknown}; allowed: {list(allowed)}")


# ============================================================== parameters
def _params(cls: type, data: Any, index: int, where: str, allowed: Sequence[str]) -> Any:
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise _fail(where, f"must be a dict of {cls.__name__} fields, got {type(data).__name__}")
    _check_keys(data, allowed, where)
    kw = dict(data)
    kw.setdefault("name", agent_name(index))
    for key, value in kw.items():
        if key == "name":
            if not isinstance(value, str):
                raise _fail(f"{where}.name", f"must be a string, got {value!r}")
            continue
        if isinstance(value, list):
            for k, v in enumerate(value):
                _number(v, f"{where}.{key}[{k}]")
            kw[key] = tuple(value)
        else:
            _number(value, f"{where}.{key}")
    try:
        return cls(**kw)
    except TypeError as exc:  # a missing field
        raise _wrap(where, exc) from None
    except ValueError as exc:
        raise _wrap(where, exc) from None


def _param_list(
    cls: type[ManipulatorParams] | type[ActuatorParams], data: Any, where: str, n: int | None
) -> tuple:
    allowed = _MANIP_FIELDS if cls is ManipulatorParams else _ACT_FIELDS
    if isinstance(data, (cls, Mapping)):  # one entry for every agent
        if n is None:
            raise _fail(where, "a single entry for every agent needs the graph's size")
        if isinstance(data, Mapping) and "name" in data:
            raise _fail(f"{where}.name", "a single entry for all agents takes no 'name'")
        return tuple(
            _params(cls, data, i, where, allowed)
            if isinstance(data, Mapping)
            else dataclasses.replace(data, name=agent_name(i))
            for i in range(n)
        )
    if isinstance(data, (str, bytes)) or not isinstance(data, Sequence):
        raise _fail(
            where,
            f"must be a list of dicts of {cls.__name__} fields (one per agent), "
            f"got {type(data).__name__}",
        )
    return tuple(_params(cls, d, i, f"{where}[{i}]", allowed) for i, d in enumerate(data))


def _param_data(p: Any, index: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        if f.name == "name":
            if v != agent_name(index):
                out["name"] = v
            continue
        out[f.name] = [float(x) for x in v] if isinstance(v, tuple) else float(v)
    return out


# ================================================================== graph
def _graph_from_data(data: Any, where: str) -> SignedDigraph:
    if isinstance(data, SignedDigraph):
        return data
    if _is(data, "paper"):
        return paper_graph()
    if not isinstance(data, Mapping):
        raise _fail(
            where,
            "must be 'paper', {'n_agents': N, 'edges': [[j, i, sign], ...], 'pinned': [k, ...]} "
            f"or {{'W': [[...]], 'pinned': [b_1, ...]}}, got {type(data).__name__}",
        )
    try:
        if "W" in data:
            _check_keys(data, ("W", "pinned"), where)
            if "pinned" not in data:
                raise _fail(where, "'W' needs 'pinned' (a 0/1 per agent)")
            return SignedDigraph(
                W=_array(data["W"], f"{where}.W"), pinned=_array(data["pinned"], f"{where}.pinned")
            )
        _check_keys(data, ("n_agents", "edges", "pinned"), where)
        missing = [k for k in ("n_agents", "edges", "pinned") if k not in data]
        if missing:
            raise _fail(where, f"missing field(s) {missing} (or give 'W' and 'pinned')")
        _integer(data["n_agents"], f"{where}.n_agents")
        edges = data["edges"]
        if isinstance(edges, (str, bytes, Mapping)) or not isinstance(edges, Sequence):
            raise _fail(f"{where}.edges", f"must be a list of [j, i, sign], got {edges!r}")
        for k, e in enumerate(edges):
            if isinstance(e, (list, tuple)):
                for m, v in enumerate(e):
                    _integer(v, f"{where}.edges[{k}][{m}]")
        pinned = data["pinned"]
        for k, v in enumerate(pinned if isinstance(pinned, (list, tuple)) else [pinned]):
            _integer(v, f"{where}.pinned" + (f"[{k}]" if isinstance(pinned, (list, tuple)) else ""))
        return SignedDigraph.from_edges(
            data["n_agents"],
            [tuple(e) if isinstance(e, list) else e for e in edges],
            tuple(pinned) if isinstance(pinned, list) else pinned,
        )
    except ValueError as exc:
        if str(exc).startswith(f"{where}"):
            raise
        raise _wrap(where, exc) from None


def _graph_to_data(g: SignedDigraph) -> Any:
    if g == paper_graph():
        return "paper"
    return {
        "n_agents": int(g.n_agents),
        "edges": [list(e) for e in g.edges],
        "pinned": list(g.pinned_agents),
    }


# ======================================================= disturbance etc.
def _disturbance_from_data(data: Any, where: str, n: int) -> Any:
    if data is None:
        return None
    if _is(data, "paper"):
        return paper_disturbance(n)
    if isinstance(data, str):
        obj = resolve_callable(data, where)
        if not callable(obj):
            raise _fail(where, f"{data!r} is not callable")
        return obj
    if isinstance(data, Mapping):
        if "factory" in data:
            return _factory(data, where)
        kind = data.get("type")
        if kind != "sinusoidal":
            raise _fail(
                where,
                "a dict needs 'type': 'sinusoidal' (with offset, amplitude, omega, phase) "
                f"or 'factory': 'module:callable', got type {kind!r}",
            )
        _check_keys(data, ("type", *_SIN_FIELDS), where)
        missing = [k for k in _SIN_FIELDS if k not in data]
        if missing:
            raise _fail(where, f"missing field(s) {missing}")
        arrays = {k: _array(data[k], f"{where}.{k}") for k in _SIN_FIELDS}
        try:
            return SinusoidalDisturbance(**arrays)
        except ValueError as exc:
            raise _wrap(where, exc) from None
    if callable(data):
        return data
    raise _fail(
        where,
        "must be None, 'paper', a 'module:callable' string, {'type': 'sinusoidal', ...} or "
        f"{{'factory': ..., 'kwargs': ...}}, got {type(data).__name__}",
    )


def _user_uncertainty(obj: Any, where: str, n: int) -> Any:
    if isinstance(obj, Uncertainty):
        return obj
    if callable(obj):
        return FunctionUncertainty(obj, n)
    raise _fail(where, f"must be an Uncertainty or a function f(signals, t), got {obj!r}")


def _uncertainty_from_data(data: Any, where: str, n: int) -> Any:
    if data is None:
        return None
    if _is(data, "paper"):
        return paper_uncertainty(n)
    if isinstance(data, str):
        return _user_uncertainty(resolve_callable(data, where), where, n)
    if isinstance(data, Mapping):
        if "factory" in data:
            return _user_uncertainty(_factory(data, where), where, n)
        kind = data.get("type")
        try:
            if kind == "paper":
                _check_keys(data, ("type", *_PAPER_UNC_FIELDS), where)
                kw = {k: v for k, v in data.items() if k != "type"}
                kw.setdefault("n_agents", n)
                for k, v in kw.items():
                    if k == "n_agents":
                        _integer(v, f"{where}.{k}", low=1)
                    else:
                        _number(v, f"{where}.{k}")
                return PaperUncertainty(**kw)
            if kind == "cycled":
                _check_keys(data, ("type", "base", "n_agents"), where)
                if "base" not in data:
                    raise _fail(where, "missing field 'base'")
                m = _integer(data.get("n_agents", n), f"{where}.n_agents")
                base_n = data["base"].get("n_agents") if isinstance(data["base"], Mapping) else None
                base_n = base_n or paper_scenario().n_agents  # "paper": the paper's agents
                base = _uncertainty_from_data(data["base"], f"{where}.base", base_n)
                return CycledUncertainty(base, m)
            if kind == "function":
                _check_keys(data, ("type", "fn", "n_agents", "linear"), where)
                if "fn" not in data:
                    raise _fail(where, "missing field 'fn' ('module:callable')")
                fn = resolve_callable(data["fn"], f"{where}.fn")
                if not callable(fn):
                    raise _fail(f"{where}.fn", f"{data['fn']!r} is not callable")
                linear = data.get("linear")
                if linear is not None:
                    linear = _array(linear, f"{where}.linear")
                m = _integer(data.get("n_agents", n), f"{where}.n_agents")
                return FunctionUncertainty(fn, m, linear)
        except TypeError as exc:
            raise _wrap(where, exc) from None
        except ValueError as exc:
            if str(exc).startswith(where):
                raise
            raise _wrap(where, exc) from None
        raise _fail(
            where,
            "a dict needs 'type' in ('paper', 'cycled', 'function') or 'factory': "
            f"'module:callable', got type {kind!r}",
        )
    if isinstance(data, Uncertainty):
        return data
    raise _fail(
        where,
        "must be None, 'paper', a 'module:callable' string, a dict with 'type' or 'factory', "
        f"or an Uncertainty, got {type(data).__name__}",
    )


def _disturbance_to_data(d: Any, n: int, where: str) -> Any:
    if d is None:
        return None
    if isinstance(d, SinusoidalDisturbance):
        if d == paper_disturbance(n):
            return "paper"
        return {"type": "sinusoidal", **{k: _to_list(getattr(d, k)) for k in _SIN_FIELDS}}
    spec = callable_name(d)
    if spec is None:
        raise _fail(
            where,
            f"a {type(d).__name__} has no plain form: use a SinusoidalDisturbance or a function "
            "defined at module level (named 'module:callable')",
        )
    return spec


def _uncertainty_to_data(u: Any, n: int, where: str) -> Any:
    if u is None:
        return None
    if isinstance(u, PaperUncertainty):
        if u == paper_uncertainty(n):
            return "paper"
        return {"type": "paper", **{k: getattr(u, k) for k in _PAPER_UNC_FIELDS}}
    if isinstance(u, CycledUncertainty):
        return {
            "type": "cycled",
            "base": _uncertainty_to_data(u.base, u.period, f"{where}.base"),
            "n_agents": int(u.n_agents),
        }
    if isinstance(u, FunctionUncertainty):
        spec = callable_name(u.fn)
        if spec is None:
            raise _fail(
                f"{where}.fn",
                "the function has no importable name: define it at module level",
            )
        out: dict[str, Any] = {"type": "function", "fn": spec, "n_agents": int(u.n_agents)}
        if u.linear is not None:
            out["linear"] = _to_list(u.linear)
        return out
    spec = callable_name(u)
    if spec is None:
        raise _fail(
            where,
            f"a {type(u).__name__} has no plain form: use PaperUncertainty, CycledUncertainty, "
            "FunctionUncertainty of a module-level function, or a module-level object",
        )
    return spec


# =============================================================== scenario
def scenario_from_data(data: Any, where: str = "scenario") -> NetworkScenario:
    """A :class:`NetworkScenario` from plain data (the module docstring lists the forms).

    Parameters
    ----------
    data : None, str, dict or NetworkScenario
        ``None``/``"paper"``, a registered scenario name that takes no arguments, a
        ``"module:callable"`` string, ``{"generator": name, **kwargs}``,
        ``{"factory": "module:callable", "kwargs": {...}}``, or a dict of fields.
    where : str
        The path that error messages start with.

    Raises
    ------
    ValueError
        Naming the field at fault.

    Long for its field checks: one per scenario field, each naming the field in its error.
    """
    if isinstance(data, NetworkScenario):
        return data
    if data is None or _is(data, "paper"):
        return paper_scenario()
    if isinstance(data, str):
        if ":" in data:
            obj = resolve_callable(data, where)
            if not isinstance(obj, NetworkScenario) and callable(obj):
                obj = _call(obj, f"{data}()", where)
            if not isinstance(obj, NetworkScenario):
                raise _fail(where, f"{data!r} gave a {type(obj).__name__}, not a NetworkScenario")
            return obj
        try:
            return make_scenario(data)
        except ValueError as exc:
            raise _wrap(where, exc) from None
    if not isinstance(data, Mapping):
        raise _fail(
            where,
            "must be a NetworkScenario, None, 'paper', a scenario name, a 'module:callable' "
            "string, {'generator': name, ...} or a dict of NetworkScenario fields, got "
            f"{type(data).__name__}",
        )
    if "generator" in data:
        kwargs = {k: v for k, v in data.items() if k != "generator"}
        gen = data["generator"]
        if isinstance(gen, str) and ":" in gen:
            obj = _factory({"factory": gen, "kwargs": kwargs}, where)
            if not isinstance(obj, NetworkScenario):
                raise _fail(f"{where}.generator", f"{gen!r} gave a {type(obj).__name__}")
            return obj
        known = ["paper", *sorted(SCENARIO_GENERATORS)]
        if not isinstance(gen, str) or gen not in known:
            raise _fail(f"{where}.generator", f"unknown generator {gen!r}; known: {known}")
        try:
            return make_scenario(gen, **kwargs)
        except ValueError as exc:
            raise _wrap(where, exc) from None
    if "factory" in data:
        obj = _factory(data, where)
        if not isinstance(obj, NetworkScenario):
            raise _fail(f"{where}.factory", f"gave a {type(obj).__name__}, not a NetworkScenario")
        return obj
    _check_keys(data, _SCENARIO_FIELDS, where)
    missing = [k for k in ("manipulators", "actuators", "graph") if k not in data]
    if missing:
        raise _fail(
            where,
            f"missing field(s) {missing} (a dict of fields needs manipulators, actuators and "
            "graph; or give {'generator': ...} or 'paper')",
        )
    graph = _graph_from_data(data["graph"], f"{where}.graph")
    n = graph.n_agents
    kw: dict[str, Any] = {
        "graph": graph,
        "manipulators": _param_list(
            ManipulatorParams, data["manipulators"], f"{where}.manipulators", n
        ),
        "actuators": _param_list(ActuatorParams, data["actuators"], f"{where}.actuators", n),
    }
    for key in ("theta_d", "name"):  # NetworkScenario refuses a string for a number itself
        if key in data:
            kw[key] = data[key]
    for key in ("h_lo", "h_hi"):
        if key in data:
            v = data[key]
            kw[key] = tuple(v) if isinstance(v, list) else v
    if "disturbance" in data:
        kw["disturbance"] = _disturbance_from_data(data["disturbance"], f"{where}.disturbance", n)
    if "uncertainty" in data:
        kw["uncertainty"] = _uncertainty_from_data(data["uncertainty"], f"{where}.uncertainty", n)
    try:
        return NetworkScenario(**kw)
    except ValueError as exc:
        raise _wrap(where, exc) from None


def _generated_data(scenario: NetworkScenario) -> dict[str, Any] | None:
    """The generator dict of a ``random_scenario`` with default options, if it is one."""
    m = _RANDOM_LABEL.fullmatch(scenario.name)
    if m is None:
        return None
    n, seed = int(m.group(1)), int(m.group(2))
    if n != scenario.n_agents:
        return None
    extras: tuple[dict[str, Any], ...] = ({}, {"disturbance_indices": "cycle"})
    for extra in extras:
        try:
            candidate = random_scenario(n, seed, **extra)
        except ValueError:
            return None
        if candidate == scenario:
            return {"generator": "random", "n_agents": n, "seed": seed, **extra}
    return None


def scenario_to_data(scenario: NetworkScenario, where: str = "scenario") -> Any:
    """Plain data that :func:`scenario_from_data` turns back into an equal scenario.

    ``"paper"``, a generator dict, or the dict of fields (module docstring).

    Raises
    ------
    ValueError
        Naming the field that has no plain form (a disturbance or uncertainty
        object without an importable name).
    """
    if not isinstance(scenario, NetworkScenario):
        raise _fail(where, f"must be a NetworkScenario, got {type(scenario).__name__}")
    if scenario == paper_scenario():
        return "paper"
    generated = _generated_data(scenario)
    if generated is not None:
        return generated
    n = scenario.n_agents
    out: dict[str, Any] = {
        "manipulators": [_param_data(p, i) for i, p in enumerate(scenario.manipulators)],
        "actuators": [_param_data(p, i) for i, p in enumerate(scenario.actuators)],
        "graph": _graph_to_data(scenario.graph),
        "theta_d": float(scenario.theta_d),
        "h_lo": [float(x) for x in scenario.h_lo],
        "h_hi": [float(x) for x in scenario.h_hi],
        "disturbance": _disturbance_to_data(scenario.disturbance, n, f"{where}.disturbance"),
        "uncertainty": _uncertainty_to_data(scenario.uncertainty, n, f"{where}.uncertainty"),
        "name": scenario.name,
    }
    return out
