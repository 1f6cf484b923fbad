"""The run configuration of ``flexmas-train``: defaults, TOML files, command-line overrides, checks.

A configuration is a plain dict (JSON- and TOML-ready) with these keys;
:data:`DEFAULTS` holds the default of every one of them:

=====================  ====================================================================
key                    meaning
=====================  ====================================================================
``algo``               ``"ppo"`` or ``"sac"``
``mode``               one of :data:`flexmas_env.learning.modes.MODES`
``seed``               training seed: torch, NumPy, the action space and the envs (copy
                       ``k`` of the batch starts from ``seed + k``); >= 0
``total_timesteps``    the budget in agent-steps (SB3's count: one per slot per step)
``num_envs``           ``B``, network copies in the batched engine (``B * N`` SB3 slots)
``env_kwargs``         keyword arguments of :func:`flexmas_env.parallel_env` (``horizon``,
                       ``frame_skip``, ``init_angle``, ...)
``mode_options``       :data:`flexmas_env.learning.modes.MODE_OPTIONS` (``command_law``,
                       ``residual_fraction``, ``e_max``, ``safe_c``, ``safe_r``,
                       ``decision_interval``, ``start_time_max``: staggered starts in
                       training; evaluations always start at ``t = 0``)
``algo_kwargs``        keyword arguments of SB3's ``PPO`` / ``SAC`` over the defaults
                       (PPO: :data:`PPO_DEFAULTS`), each checked against
                       :data:`ALGO_OPTIONS` (its type and range, e.g. ``gamma`` in
                       (0, 1], ``n_epochs`` an integer >= 1); ``learning_rate`` and
                       PPO's ``clip_range`` may be a schedule (:func:`make_schedule`)
``policy_kwargs``      SB3's ``policy_kwargs`` (``net_arch``, ``activation_fn`` by name:
                       ``"tanh"``, ``"relu"``, ...); empty: SB3's default network
``policy_init``        ``flag_bias``: the initial bias of the flag outputs' means in the
                       flag modes (``full``, ``trigger``, ``safe-trigger``), in [-10, 10],
                       default -2 ("rarely transmit"); not for ``threshold``/``residual``/
                       ``schedule``, whose action 0 is the tuned (co-designed) rule
``normalize``          ``VecNormalize`` options: ``norm_obs``, ``norm_reward``,
                       ``clip_obs``, ``clip_reward`` (``gamma`` is the algorithm's)
``checkpoint``         ``every`` (agent-steps between checkpoints, 0: only at the end and on
                       a signal), ``keep`` (checkpoints kept, 0: all)
``eval``               the evaluation callback during training: ``every`` (agent-steps, 0:
                       off), ``seeds`` (held-out), ``horizon`` (seconds, default the
                       training horizon)
``final_eval``         the evaluation after training (``evaluation.json``): ``seeds``
                       (empty: none), ``env_kwargs`` over the training ones (default
                       ``flexmas-eval``'s :data:`baselines.settings.EVAL_DEFAULTS`),
                       ``batch`` (copies per batched rollout)
``output``             ``tensorboard``, ``progress_bar`` (bool), ``verbose`` (0, 1, 2)
=====================  ====================================================================

Seeds are lists of integers or a string range ``"1000-1009"`` (both ends included),
each in ``[0, 2**32)``, at most :data:`MAX_SEEDS` (10000) of them (a range's bounds and
length are checked before it is listed).
:func:`resolve` checks every key and value (:class:`ConfigError`: one line naming
it); :func:`load_toml` reads a file with :mod:`tomllib` (``tomli`` on Python 3.10).
"""

from __future__ import annotations

import copy
import inspect
import math
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines.cli import ascii_int
from baselines.settings import EVAL_DEFAULTS, MAX_EPISODES
from flexmas_env.core.env_config import make_config
from flexmas_env.learning.decisions import MODES, RULE_MODES
from flexmas_env.learning.modes import make_mode_env
from training.algo_options import (
    _check_algo_kwargs,
    _check_policy_kwargs,
)
from training.errors import ConfigError

__all__ = [
    "ALGOS",
    "DEFAULT_N_ENVS",
    "PPO_DEFAULTS",
    "default_algo_kwargs",
    "DEFAULTS",
    "load_toml",
    "parse_override",
    "apply_override",
    "merge",
    "resolve",
    "parse_seeds",
]

ALGOS: tuple[str, ...] = ("ppo", "sac")
#: Network copies of the vector env by default (``DEFAULT_N_ENVS * N`` slots).
DEFAULT_N_ENVS = 64
#: PPO's training defaults (SB3's default network); ``batch_size`` is capped at the rollout.
PPO_DEFAULTS: dict[str, Any] = {"n_steps": 64, "batch_size": 4096, "n_epochs": 4}
#: Modes whose policy outputs transmit flags (``policy_init.flag_bias`` applies): those
#: whose transmissions are not the tuned rule's (:data:`flexmas_env.learning.modes.RULE_MODES`).
FLAG_MODES: tuple[str, ...] = tuple(m for m in MODES if m not in RULE_MODES)
#: The initial bias of the flag outputs' means: ``-2``, "rarely transmit".
DEFAULT_FLAG_BIAS = -2.0

DEFAULTS: dict[str, Any] = {
    "algo": "ppo",
    "mode": "full",
    "seed": 0,
    "total_timesteps": 100_000,
    "num_envs": DEFAULT_N_ENVS,
    "env_kwargs": {},
    "mode_options": {},
    "algo_kwargs": {},
    "policy_kwargs": {},
    "policy_init": {"flag_bias": None},
    "normalize": {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0, "clip_reward": 10.0},
    "checkpoint": {"every": 1_000_000, "keep": 0},
    "eval": {"every": 0, "seeds": [2000, 2001, 2002, 2003], "horizon": None},
    "final_eval": {
        "seeds": list(range(1000, 1010)),
        "env_kwargs": dict(EVAL_DEFAULTS),
        "batch": 5,
    },
    "output": {"tensorboard": True, "progress_bar": False, "verbose": 1},
}

#: Tables whose keys are free (checked by the env, the mode or the algorithm).
_FREE_TABLES = ("env_kwargs", "mode_options", "algo_kwargs", "policy_kwargs")


def _tomllib() -> Any:
    if sys.version_info >= (3, 11):
        import tomllib

        return tomllib
    try:  # pragma: no cover - Python 3.10
        import tomli
    except ImportError as exc:  # pragma: no cover
        raise ConfigError(
            "reading a TOML config on Python 3.10 needs tomli (pip install -e '.[train]')"
        ) from exc
    return tomli  # pragma: no cover


def load_toml(path: str | Path) -> dict[str, Any]:
    """The TOML file as a dict (:class:`ConfigError` if unreadable or not TOML)."""
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"config {path}: cannot read it: {exc.strerror or exc}") from None
    lib = _tomllib()
    try:
        return lib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"config {path}: not UTF-8 text") from None
    except lib.TOMLDecodeError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else "invalid TOML"
        raise ConfigError(f"config {path}: {msg}") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=VALUE"`` -> (``["a", "b"]``, value): VALUE is read as TOML, else a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE (e.g. algo_kwargs.n_steps=32)")
    path = key.split(".")
    if any(not p for p in path):
        raise ConfigError(f"--set {text!r}: empty part in the key {key!r}")
    lib = _tomllib()
    try:
        value = lib.loads(f"v = {raw.strip()}")["v"]
    except lib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_override(cfg: dict[str, Any], path: Sequence[str], value: Any) -> None:
    """Set ``cfg[path[0]][path[1]]... = value`` (creating tables as needed)."""
    node = cfg
    for i, part in enumerate(path[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(
                f"{'.'.join(path[: i + 1])} is not a table; cannot set {'.'.join(path)}"
            )
        node = nxt
    node[path[-1]] = value


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``over``, table by table (one level: the tables of :data:`DEFAULTS`)."""
    out = copy.deepcopy(dict(base))
    for key, val in over.items():
        if isinstance(val, Mapping) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **copy.deepcopy(dict(val))}
        else:
            out[key] = copy.deepcopy(val)
    return out


#: The most seeds a seed list or range may hold (``flexmas-eval --max-episodes``'s
#: default): a range is counted and its bounds checked before it is listed.
MAX_SEEDS = MAX_EPISODES


def parse_seeds(value: Any, where: str) -> list[int]:
    """A list of ints, or ``"a-b"`` (inclusive), or one int -> the list of seeds.

    Every seed is in ``[0, 2**32)`` and at most :data:`MAX_SEEDS` are given; a range's
    bounds and length are checked before the range is built.
    """
    bad_seed = f"{where}: every seed must be an integer in [0, 2**32)"
    if isinstance(value, str):
        lo, sep, hi = value.strip().partition("-")
        try:
            a, b = ascii_int(lo.strip()), ascii_int((hi if sep else lo).strip())
        except ValueError:
            raise ConfigError(
                f"{where} must be a list of integers or a range 'A-B', got {value!r}"
            ) from None
        for s in (a, b):
            if s < 0 or s >= 2**32:
                raise ConfigError(f"{bad_seed}, got {s} in {value!r}")
        if b < a:
            raise ConfigError(f"{where}: empty range {value!r}")
        if b - a + 1 > MAX_SEEDS:
            raise ConfigError(
                f"{where}: {value!r} holds {b - a + 1} seeds, more than the {MAX_SEEDS} allowed"
            )
        value = list(range(a, b + 1))
    elif isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{where} must be a list of integers or a range 'A-B', got {value!r}")
    if len(value) > MAX_SEEDS:
        raise ConfigError(f"{where}: {len(value)} seeds, more than the {MAX_SEEDS} allowed")
    out = []
    for s in value:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0 or s >= 2**32:
            raise ConfigError(f"{bad_seed}, got {s!r}")
        out.append(int(s))
    if len(set(out)) != len(out):
        seen: set[int] = set()
        dup = next(s for s in out if s in seen or seen.add(s))
        raise ConfigError(f"{where}: seed {dup} repeats (each seed is one episode)")
    return out


def _check_keys(cfg: Mapping[str, Any], allowed: Mapping[str, Any], where: str) -> None:
    unknown = sorted(set(cfg) - set(allowed))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(
            f"unknown config key {prefix}{unknown[0]}; allowed"
            f"{' in ' + where if where else ''}: {', '.join(sorted(allowed))}"
        )


def _int(cfg: Mapping[str, Any], key: str, lo: int, where: str = "") -> int:
    v = cfg[key]
    name = f"{where}.{key}" if where else key
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def _bool(cfg: Mapping[str, Any], key: str, where: str) -> bool:
    v = cfg[key]
    if not isinstance(v, bool):
        raise ConfigError(f"{where}.{key} must be true or false, got {v!r}")
    return v


def _pos_float(cfg: Mapping[str, Any], key: str, where: str) -> float:
    v = cfg[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{where}.{key} must be a number > 0, got {v!r}")
    return float(v)


def _check_json_value(value: Any, where: str) -> None:
    if value is None or isinstance(value, (bool, int, str)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{where} must be finite, got {value!r}")
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_json_value(v, f"{where}[{i}]")
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_json_value(v, f"{where}.{k}")
        return
    raise ConfigError(
        f"{where}: {type(value).__name__} values cannot be saved in the run's config "
        "(numbers, strings, booleans, lists and tables only)"
    )


#: The name a callee puts before its message ("flexmas_v0: frame_skip must be ..."): the
#: config's own key ("env_kwargs: ...") names the place, so it is left out, not repeated.
_CALLEE_PREFIX = re.compile(r"^(?:(?:flexmas_v0|modes|make_mode_env|make_config\(\)):\s*)+")


def _callee_message(exc: BaseException) -> str:
    """The first line of a callee's error, without the callee's name before it."""
    text = str(exc).strip()
    line = text.splitlines()[0] if text else type(exc).__name__
    return _CALLEE_PREFIX.sub("", line)


def _check_env(env_kwargs: dict[str, Any], where: str) -> None:
    if "render_mode" in env_kwargs and env_kwargs["render_mode"] is not None:
        raise ConfigError(f"{where}.render_mode: training renders nothing; leave it out")
    if "scenario" in env_kwargs:
        raise ConfigError(
            f"{where}.scenario: a scenario object cannot be saved in the run's config; use the "
            "env's options (init_angle, param_spread, ...)"
        )
    try:
        make_config(**env_kwargs)
    except TypeError as exc:
        unknown = re.search(r"unexpected keyword argument '([^']+)'", str(exc))
        if unknown:
            params = inspect.signature(make_config).parameters.values()
            allowed = sorted(
                p.name for p in params if p.kind is p.KEYWORD_ONLY or p.default is not p.empty
            )
            raise ConfigError(
                f"unknown config key {where}.{unknown.group(1)}; allowed: {', '.join(allowed)}"
            ) from None
        raise ConfigError(f"{where}: {_callee_message(exc)}") from None
    except ValueError as exc:
        raise ConfigError(f"{where}: {_callee_message(exc)}") from None


def _check_mode(mode: str, mode_options: dict[str, Any], env_kwargs: dict[str, Any]) -> None:
    try:
        env = make_mode_env(mode, 1, "same_step", mode_options, **env_kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"mode_options: {_callee_message(exc)}") from None
    env.close()


def resolve(cfg: Mapping[str, Any], check_env: bool = True) -> dict[str, Any]:
    """Defaults, then ``cfg``; every key and value checked. The result is what is saved.

    PPO's ``algo_kwargs`` receive :data:`PPO_DEFAULTS` (``batch_size``
    capped at the rollout ``n_steps * num_envs * N``), so the saved config names
    every hyperparameter that differs from SB3's defaults.

    Raises
    ------
    ConfigError
        One line naming the key.
    """
    if not isinstance(cfg, Mapping):
        raise ConfigError(f"the config must be a table, got {type(cfg).__name__}")
    _check_keys(cfg, DEFAULTS, "")
    for key, default in DEFAULTS.items():
        if isinstance(default, dict) and key in cfg and not isinstance(cfg[key], Mapping):
            raise ConfigError(f"{key} must be a table, got {cfg[key]!r}")
    out = merge(DEFAULTS, cfg)
    _check_json_value(out, "config")

    if out["algo"] not in ALGOS:
        raise ConfigError(f"algo must be one of {', '.join(ALGOS)}, got {out['algo']!r}")
    if out["mode"] not in MODES:
        raise ConfigError(f"mode must be one of {', '.join(MODES)}, got {out['mode']!r}")
    out["seed"] = _int(out, "seed", 0)
    if out["seed"] >= 2**31:
        raise ConfigError(f"seed must be < 2**31, got {out['seed']}")
    out["total_timesteps"] = _int(out, "total_timesteps", 1)
    out["num_envs"] = _int(out, "num_envs", 1)

    _resolve_tables(out)
    ev, fe = out["eval"], out["final_eval"]

    first, last = out["seed"], out["seed"] + out["num_envs"] - 1
    for where, seeds in (("eval.seeds", ev["seeds"]), ("final_eval.seeds", fe["seeds"])):
        clash = [s for s in seeds if first <= s <= last]
        if clash:
            raise ConfigError(
                f"{where} {clash[:3]} overlap the training seeds {first}-{last} (seed + copy); "
                "choose a seed outside the evaluation seeds"
            )

    for table in _FREE_TABLES:
        out[table] = dict(out[table])
    out["algo_kwargs"] = _check_algo_kwargs(out["algo"], out["algo_kwargs"])
    _check_policy_kwargs(out["policy_kwargs"])
    if check_env:
        _check_env(out["env_kwargs"], "env_kwargs")
        _check_env({**out["env_kwargs"], **fe["env_kwargs"]}, "final_eval.env_kwargs")
        if ev["horizon"] is not None:
            _check_env({**out["env_kwargs"], "horizon": ev["horizon"]}, "eval.horizon")
        _check_mode(out["mode"], out["mode_options"], out["env_kwargs"])
        n_agents = _n_agents(out["env_kwargs"])
    else:
        n_agents = 6
    if out["algo"] == "ppo":
        out["algo_kwargs"] = default_algo_kwargs(
            "ppo", out["num_envs"] * n_agents, out["algo_kwargs"]
        )
    return out


def _resolve_tables(out: dict[str, Any]) -> None:
    """The tables ``policy_init``, ``normalize``, ``checkpoint``, ``eval``, ``final_eval``
    and ``output`` of a merged config checked, their values as saved (in place)."""
    for table in ("policy_init", "normalize", "checkpoint", "eval", "final_eval", "output"):
        _check_keys(out[table], DEFAULTS[table], table)
    out["policy_init"] = _policy_init(out["mode"], dict(out["policy_init"]))
    nz = out["normalize"]
    nz["norm_obs"] = _bool(nz, "norm_obs", "normalize")
    nz["norm_reward"] = _bool(nz, "norm_reward", "normalize")
    nz["clip_obs"] = _pos_float(nz, "clip_obs", "normalize")
    nz["clip_reward"] = _pos_float(nz, "clip_reward", "normalize")
    ck = out["checkpoint"]
    ck["every"] = _int(ck, "every", 0, "checkpoint")
    ck["keep"] = _int(ck, "keep", 0, "checkpoint")
    ev = out["eval"]
    ev["every"] = _int(ev, "every", 0, "eval")
    ev["seeds"] = parse_seeds(ev["seeds"], "eval.seeds")
    if ev["every"] and not ev["seeds"]:
        raise ConfigError("eval.seeds must not be empty when eval.every > 0")
    if ev["horizon"] is not None:
        ev["horizon"] = _pos_float(ev, "horizon", "eval")
    fe = out["final_eval"]
    fe["seeds"] = parse_seeds(fe["seeds"], "final_eval.seeds")
    fe["batch"] = _int(fe, "batch", 1, "final_eval")
    if not isinstance(fe["env_kwargs"], Mapping):
        raise ConfigError(f"final_eval.env_kwargs must be a table, got {fe['env_kwargs']!r}")
    fe["env_kwargs"] = dict(fe["env_kwargs"])
    op = out["output"]
    op["tensorboard"] = _bool(op, "tensorboard", "output")
    op["progress_bar"] = _bool(op, "progress_bar", "output")
    op["verbose"] = _int(op, "verbose", 0, "output")
    if op["verbose"] > 2:
        raise ConfigError(f"output.verbose must be 0, 1 or 2, got {op['verbose']}")


def _policy_init(mode: str, table: dict[str, Any]) -> dict[str, Any]:
    """``policy_init.flag_bias``: a number in [-10, 10] for the flag modes (default
    :data:`DEFAULT_FLAG_BIAS`), None otherwise."""
    bias = table.get("flag_bias")
    if mode not in FLAG_MODES:
        if bias is not None:
            raise ConfigError(
                f"policy_init.flag_bias applies to the flag modes {', '.join(FLAG_MODES)}, not "
                f"{mode!r} (its action 0 is the tuned rule)"
            )
        return {"flag_bias": None}
    if bias is None:
        return {"flag_bias": DEFAULT_FLAG_BIAS}
    if (
        isinstance(bias, bool)
        or not isinstance(bias, (int, float))
        or not (math.isfinite(bias) and -10.0 <= bias <= 10.0)
    ):
        raise ConfigError(f"policy_init.flag_bias must be a number in [-10, 10], got {bias!r}")
    return {"flag_bias": float(bias)}


def _n_agents(env_kwargs: Mapping[str, Any]) -> int:
    return int(make_config(**env_kwargs).scenario.graph.n_agents)


def default_algo_kwargs(algo: str, num_slots: int, algo_kwargs: dict[str, Any] | None = None):
    """The keyword arguments of the SB3 algorithm: the defaults, then ``algo_kwargs``.

    For PPO, :data:`PPO_DEFAULTS` with ``batch_size`` capped at the rollout size
    ``n_steps * num_slots`` (when ``batch_size`` is not given).
    """
    given = dict(algo_kwargs or {})
    if algo != "ppo":
        return given
    kw = {**PPO_DEFAULTS, **given}
    if "batch_size" not in given:
        kw["batch_size"] = min(PPO_DEFAULTS["batch_size"], int(kw["n_steps"]) * num_slots)
    return kw
