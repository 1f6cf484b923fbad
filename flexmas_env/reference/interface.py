"""What the reference controller knows of the env, as plain data, and its options.

* :class:`InterfaceSpec`: the env's static interface (agents, observation names
  and scales, action scale, sample time, output bounds) as frozen, picklable plain
  data with a JSON-ready dict round trip, built from an env
  (:meth:`InterfaceSpec.from_env`, a single or a vector env) or a dict, so a
  worker process or a learner can build a controller without an env;
  :data:`OBSERVATION_INPUTS` the observation entries the controller reads.
* :class:`ControllerOptions`: the switches between the paper's controller
  (:data:`FAITHFUL_OPTIONS`) and the practical changes (:data:`PRACTICAL_OPTIONS`),
  by variant name in :data:`VARIANTS` (``docs/reference_controller.md`` has the
  measured effect of each), and the command law's tunable knobs (``k_scale``,
  ``kappa_scale``, ``phi_floor``), declared once with their bounds in :data:`LAW_KNOBS`;
  :data:`CODESIGN_OPTIONS` the knobs of the co-tuned policy ``send-on-delta-codesign``.
  A JSON-ready dict round trip (:meth:`ControllerOptions.to_dict` /
  :meth:`ControllerOptions.from_dict`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from flexmas_env.network.graph import agent_name
from flexmas_env.validation import check_bool, check_real, check_real_array, range_text

from .gains import CODESIGN

__all__ = [
    "InterfaceSpec",
    "as_interface_spec",
    "ControllerOptions",
    "LawKnob",
    "LAW_KNOBS",
    "KScale",
    "FAITHFUL_OPTIONS",
    "PRACTICAL_OPTIONS",
    "CODESIGN_OPTIONS",
    "VARIANTS",
    "OBSERVATION_INPUTS",
]

#: Observation entries the controller reads (looked up by name in ``env.observation_names``).
OBSERVATION_INPUTS: tuple[str, ...] = (
    "theta",
    "thetad",
    "y_tip",
    "x_tip",
    "xd_tip",
    "dy_tip",
    "ddy_root",
    "beta1",
    "beta2",
    "betad1",
    "betad2",
    "hbeta1",
    "hbeta2",
    "time",
)

# --------------------------------------------------------------------------------------
# options and variants
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LawKnob:
    """A tunable number of the command law (26)-(28): its bounds and where its value comes from.

    Parameters
    ----------
    low, high : float
        The closed range every entry must lie in (``low`` excluded with ``low_open``).
    low_open : bool
        Whether ``low`` itself is refused.
    meaning : str
        What the knob does, in one line.
    source : str
        Where its values come from (the paper, or the benchmark that tuned it).
    """

    low: float
    high: float
    low_open: bool
    meaning: str
    source: str

    @property
    def allowed(self) -> str:
        """The range in words (``"in [0.1, 4]"``), as the refusals write it."""
        return range_text(self.low, self.high, low_open=self.low_open)

    def inside(self, a: np.ndarray) -> bool:
        """Whether every entry of ``a`` is finite and in the range."""
        low_ok = a > self.low if self.low_open else a >= self.low
        return bool(np.all(np.isfinite(a) & low_ok & (a <= self.high)))


#: The command law's tunable knobs, declared once: name -> :class:`LawKnob` (the bounds
#: :class:`ControllerOptions` enforces; ``benchmarks/tune_codesign.py`` sweeps inside them).
#: The bounds are our choice, around the paper's values: a gain scale below 0.1 leaves its
#: term of (26) almost off, above 4 it multiplies the paper's gains (``k1`` up to 100,
#: ``kappa1`` up to 30) beyond anything run; ``phi_floor`` 10 is a boundary layer a hundred
#: times the steady-state ``|s|`` (the robust term is then off). Of the other gains of
#: (26)-(28), ``kappabar``, ``sigma`` and ``varpi`` are not knobs: scaled by 0.5 or 2 they
#: move the tuned rule's events by 2.2 % at most on the training seeds (``varpi`` x2 on the
#: practical law: 7.6 %), docs/reference_controller.md.
_TUNED_BY = "tuned by benchmarks/tune_codesign.py (results/tuning/codesign.json)"
LAW_KNOBS: Mapping[str, LawKnob] = MappingProxyType(
    {
        "k_scale": LawKnob(
            low=0.1,
            high=4.0,
            low_open=False,
            meaning="factor on the derivative gains k1, k2 of (26): k_m -> k_scale_m k_m",
            source=f"not from the paper (the paper: 1): {_TUNED_BY}",
        ),
        "kappa_scale": LawKnob(
            low=0.1,
            high=4.0,
            low_open=False,
            meaning="factor on the sliding gains kappa1, kappa2 of (26): kappa_m -> "
            "kappa_scale_m kappa_m",
            source=f"not from the paper (the paper: 1): {_TUNED_BY}",
        ),
        "phi_floor": LawKnob(
            low=0.0,
            high=10.0,
            low_open=False,
            meaning="phi(t) = max(e^-t, phi_floor) in the robust term of (26) and in (28)",
            source="not from the paper (the paper: 0): 0.01 the practical variant "
            f"(docs/reference_controller.md); co-{_TUNED_BY}",
        ),
    }
)

#: A gain scale as :class:`ControllerOptions` stores it: a pair, or ``N`` pairs (per agent).
KScale = tuple[float, float] | tuple[tuple[float, float], ...]


def _gain_scale(value: Any, name: str) -> KScale:
    """A gain scale (``k_scale``, ``kappa_scale``) checked against :data:`LAW_KNOBS`, as a
    pair of floats, or per agent as ``N`` pairs (an ``(N, 2)`` value whose rows are all
    equal becomes their pair)."""
    knob = LAW_KNOBS[name]
    a = check_real_array(value, name, shapes=[(2,), ("N", 2)], broadcast=(2,), finite=False)
    if not knob.inside(a):
        raise ValueError(f"{name} must be {knob.allowed} everywhere, got {a.tolist()}")
    if a.ndim == 2 and np.all(a == a[0]):
        a = a[0]
    if a.ndim == 1:
        return (float(a[0]), float(a[1]))
    return tuple((float(x), float(y)) for x, y in a.tolist())


@dataclass(frozen=True)
class ControllerOptions:
    """Switches between the paper's controller and the practical changes, one field each.

    Parameters
    ----------
    phi_floor : float
        (a) ``phi(t) = max(e^{-t}, phi_floor)`` in the robust term of (26) and in
        (28): a boundary layer that does not vanish (0 = the paper). A knob of
        :data:`LAW_KNOBS`: in ``[0, 10]``.
    network_command_input : bool
        (b) False removes ``v`` from the network inputs (its coordinate is 0);
        True (the paper) feeds the previous sample's ``v``.
    g_max : float or None
        (c) Upper bound on the paper trigger's internal variable ``g`` (units of
        ``v^2``); None = unbounded (the paper). Only for ``paper`` / ``paper-alt``.
    varrho_floor : float
        (d) ``varrho(t) = max(e^{-t}, varrho_floor)`` in the leakage of (27)-(28)
        (0 = the paper).
    k_scale : float, pair or (N, 2) array
        (e) The derivative gains of (26) become ``k_m -> k_scale_m k_m`` (input 1: ``k1``,
        input 2: ``k2``): a scalar (both inputs), a pair or per agent ``(N, 2)``. Stored
        as a tuple of floats (or of ``N`` pairs; equal rows become their pair).
        ``(1.0, 1.0)`` (default) is the paper's ``k``, bit for bit (``k * 1.0`` is
        exact). A knob of :data:`LAW_KNOBS`: in ``[0.1, 4]``.
    kappa_scale : float, pair or (N, 2) array
        (f) The same for the gains on ``s_m`` of (26): ``kappa_m -> kappa_scale_m kappa_m``.
        A knob of :data:`LAW_KNOBS`: in ``[0.1, 4]``.
    """

    phi_floor: float = 0.0
    network_command_input: bool = True
    g_max: float | None = None
    varrho_floor: float = 0.0
    k_scale: KScale = (1.0, 1.0)
    kappa_scale: KScale = (1.0, 1.0)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        knob = LAW_KNOBS["phi_floor"]
        phi = check_real(self.phi_floor, "phi_floor", low=knob.low, high=knob.high)
        set_(self, "phi_floor", phi)
        set_(self, "varrho_floor", check_real(self.varrho_floor, "varrho_floor", low=0.0))
        flag = check_bool(self.network_command_input, "network_command_input")
        set_(self, "network_command_input", flag)
        g_max = check_real(self.g_max, "g_max", low=0.0, low_open=True, optional=True)
        set_(self, "g_max", g_max)
        for name in ("k_scale", "kappa_scale"):
            set_(self, name, _gain_scale(getattr(self, name), name))

    def changes(self) -> dict[str, Any]:
        """The fields that differ from the paper (:data:`FAITHFUL_OPTIONS`)."""
        base = ControllerOptions()
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if getattr(self, f.name) != getattr(base, f.name)
        }

    def to_dict(self) -> dict[str, Any]:
        """Every field as JSON-ready data (a gain scale a list, or a list of ``N`` lists);
        :meth:`from_dict` inverts it exactly."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in ("k_scale", "kappa_scale"):
            out[name] = np.array(getattr(self, name)).tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ControllerOptions:
        """Build from plain data: the fields of :meth:`to_dict`, a missing one at its default
        (the paper's); an unknown key is refused in one line."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"ControllerOptions: unknown key(s) {unknown}; allowed: {sorted(known)}"
            )
        return cls(**dict(data))


#: The paper as specified.
FAITHFUL_OPTIONS = ControllerOptions()

#: The practical variant: the smallest set of changes that brings the event rate down
#: while keeping tracking, vibration and the constraints (docs/reference_controller.md).
PRACTICAL_OPTIONS = ControllerOptions(phi_floor=0.01)

#: The command law of the co-tuned policy ``send-on-delta-codesign``: the knobs of
#: :data:`flexmas_env.reference.gains.CODESIGN` (its trigger thresholds are
#: :func:`flexmas_env.reference.gains.codesign_send_on_delta_params`).
CODESIGN_OPTIONS = ControllerOptions(
    phi_floor=CODESIGN.phi_floor, k_scale=CODESIGN.k_scale, kappa_scale=CODESIGN.kappa_scale
)

#: ``variant`` name -> options.
VARIANTS: Mapping[str, ControllerOptions] = MappingProxyType(
    {"faithful": FAITHFUL_OPTIONS, "practical": PRACTICAL_OPTIONS}
)

# --------------------------------------------------------------------------------------
# the interface: what a policy may know about the env, as plain data
# --------------------------------------------------------------------------------------


def _float_tuple(name: str, value: Any, shape: tuple[int, ...]) -> Any:
    """``value`` as (nested) tuples of Python floats of ``shape``, finite and > 0."""
    a = check_real_array(value, name, shapes=[shape], low=0.0, low_open=True)
    return tuple(tuple(row) for row in a.tolist()) if a.ndim == 2 else tuple(a.tolist())


def _names(name: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        raise TypeError(f"{name} must be a sequence of names, not a string")
    out = tuple(value)
    if not out or not all(isinstance(x, str) for x in out):
        raise ValueError(f"{name} must be a non-empty sequence of str, got {value!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name} has duplicates: {out}")
    return out


@dataclass(frozen=True)
class InterfaceSpec:
    """Everything the controller knows about the env, as plain data.

    Picklable, hashable, and a round trip through :meth:`to_dict` /
    :meth:`from_dict` (lists, floats and strings only: JSON-ready), so a worker
    process or an RLlib learner can build a controller without an env.
    Numbers are stored as Python floats (exactly the env's float64 values).

    Parameters
    ----------
    agents : tuple of str
        The ``N`` agent names, in the order of the observation's agent axis.
    observation_names : tuple of str
        The ``D`` entries of one agent's observation (``env.observation_names``);
        every name of :data:`OBSERVATION_INPUTS` must be among them.
    observation_scale : tuple of float, length D
        ``raw = scaled * observation_scale`` (``env.observation_scale``).
    action_scale : tuple of (float, float), length N
        ``command = action[:2] * action_scale[i]`` (``env.action_scale``).
    sample_time : float
        The controller's sample period [s] (``env.sample_time``), > 0.
    h_lo, h_hi : tuple of (float, float)
        Output bounds of (8): ``-h_lo < beta_m < h_hi`` (``env.scenario.h_lo`` / ``h_hi``).
    """

    agents: tuple[str, ...]
    observation_names: tuple[str, ...]
    observation_scale: tuple[float, ...]
    action_scale: tuple[tuple[float, float], ...]
    sample_time: float
    h_lo: tuple[float, float]
    h_hi: tuple[float, float]

    def __post_init__(self) -> None:
        agents = _names("agents", self.agents)
        names = _names("observation_names", self.observation_names)
        n, k = len(agents), len(names)
        st = check_real(self.sample_time, "sample_time", low=0.0, low_open=True, unit="s")
        for fld, value in (
            ("agents", agents),
            ("observation_names", names),
            ("observation_scale", _float_tuple("observation_scale", self.observation_scale, (k,))),
            ("action_scale", _float_tuple("action_scale", self.action_scale, (n, 2))),
            ("sample_time", st),
            ("h_lo", _float_tuple("h_lo", self.h_lo, (2,))),
            ("h_hi", _float_tuple("h_hi", self.h_hi, (2,))),
        ):
            object.__setattr__(self, fld, value)

    @property
    def n_agents(self) -> int:
        """``N``."""
        return len(self.agents)

    @property
    def n_obs(self) -> int:
        """``D``, the length of one agent's observation."""
        return len(self.observation_names)

    @classmethod
    def from_env(cls, env: Any) -> InterfaceSpec:
        """Read the static attributes of an env (single or vector).

        Uses ``possible_agents`` (else ``agents``; else the names
        ``manipulator_1 ..`` for the ``N`` rows of ``action_scale``),
        ``observation_names``, ``observation_scale``, ``action_scale``,
        ``sample_time`` and ``scenario.h_lo`` / ``scenario.h_hi``. Never the simulator.
        """
        agents = getattr(env, "possible_agents", None)
        if agents is None:
            agents = getattr(env, "agents", None)
        if agents is None:
            agents = [agent_name(i) for i in range(np.shape(env.action_scale)[0])]
        sc = env.scenario
        return cls(
            agents=tuple(agents),
            observation_names=tuple(env.observation_names),
            observation_scale=env.observation_scale,
            action_scale=env.action_scale,
            sample_time=env.sample_time,
            h_lo=sc.h_lo,
            h_hi=sc.h_hi,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain lists, floats and strings (JSON-ready); :meth:`from_dict` inverts it exactly."""
        return {
            "agents": list(self.agents),
            "observation_names": list(self.observation_names),
            "observation_scale": list(self.observation_scale),
            "action_scale": [list(row) for row in self.action_scale],
            "sample_time": self.sample_time,
            "h_lo": list(self.h_lo),
            "h_hi": list(self.h_hi),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InterfaceSpec:
        """Build from the mapping :meth:`to_dict` gives (every field, nothing else)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        missing = sorted(known - set(data))
        if unknown or missing:
            raise ValueError(f"InterfaceSpec.from_dict: unknown keys {unknown}, missing {missing}")
        return cls(**{name: data[name] for name in known})


def as_interface_spec(source: Any) -> InterfaceSpec:
    """An :class:`InterfaceSpec` from a spec (itself), a mapping (:meth:`~InterfaceSpec.from_dict`)
    or an env (:meth:`~InterfaceSpec.from_env`)."""
    if isinstance(source, InterfaceSpec):
        return source
    if isinstance(source, Mapping):
        return InterfaceSpec.from_dict(source)
    return InterfaceSpec.from_env(source)


def _resolve_options(
    variant: str, options: ControllerOptions | None, overrides: Mapping[str, Any]
) -> ControllerOptions:
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {tuple(VARIANTS)}, got {variant!r}")
    known = {f.name for f in fields(ControllerOptions)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown}; allowed: {sorted(known)}")
    if options is None:
        options = VARIANTS[variant]
    elif not isinstance(options, ControllerOptions):
        raise TypeError(f"options must be a ControllerOptions, got {type(options).__name__}")
    return replace(options, **overrides) if overrides else options


def _copy_mask(mask: Any, batch_size: int) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != (batch_size,) or m.dtype != bool:
        raise ValueError(
            f"mask must be a bool array of shape ({batch_size},), got {m.dtype} {m.shape}"
        )
    return m
