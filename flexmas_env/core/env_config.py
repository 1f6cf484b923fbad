"""The validated options of ``flexmas_v0``: one frozen :class:`EnvConfig` per environment.

Every front (the PettingZoo env, the vector env, the SB3 ``VecEnv``) builds its
:class:`~flexmas_env.core.engine.NetworkEngine` from an :class:`EnvConfig`, so the
options are checked in one place. A bad value raises a ``ValueError`` that
names the option and the allowed range; nothing is converted leniently (a
string is not a number, a number is not a bool). What the options imply
together is checked when the engine is built
(:func:`flexmas_env.core.initial_states.check_initial_states`): the episode's initial
observation must lie inside the observation bounds for every seed (so that a
reset can never fail on some seeds only), naming the scenario field or the
randomization option at fault.
"""

from __future__ import annotations

import inspect
import math
import numbers
from dataclasses import asdict, fields, make_dataclass
from typing import Any

import numpy as np

from flexmas_env.core.observations import MAX_HORIZON
from flexmas_env.core.options import (
    DEFAULT_HORIZON,
    OPTION,
    OPTIONS,
    EnvOptions,
    Option,
)
from flexmas_env.core.reward import RewardWeights
from flexmas_env.network.scenario import NetworkScenario
from flexmas_env.network.scenario_data import scenario_from_data
from flexmas_env.physics.disturbances import SinusoidalDisturbance

__all__ = [
    "EnvConfig",
    "make_config",
    "check_seed",
    "check_max_cycles",
    "RANDOMIZED",
]

#: Parameters scaled by ``param_spread``.
SPREAD_FIELDS = ("EI", "T", "Ih", "m", "rho", "c")

_PREFIX = "flexmas_v0"


def _fail(text: str) -> ValueError:
    return ValueError(f"{_PREFIX}: {text}")


def _check_bool(name: str, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise _fail(f"{name} must be a bool (True or False), got {value!r}")
    return bool(value)


def _is_integer(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _check_int(name: str, value: object, minimum: int, maximum: int | None = None) -> int:
    allowed = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
    if not _is_integer(value) or value < minimum or (maximum is not None and value > maximum):
        raise _fail(f"{name} must be an integer {allowed}, got {value!r}")
    return int(value)


def _check_float(name: str, value: object, allowed: str, unit: str = "") -> float:
    """A real number (int or float, not bool or str), finite, with ``allowed`` '>0' or '>=0'."""
    words = {">0": "> 0", ">=0": ">= 0"}[allowed]
    unit_txt = f" [{unit}]" if unit else ""
    msg = f"{name} must be a finite number {words}{unit_txt}, got {value!r}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise _fail(msg)
    v = float(value)
    if not (math.isfinite(v) and (v > 0 if allowed == ">0" else v >= 0)):
        raise _fail(msg)
    return v


def _check_number(opt: Option, value: object) -> float:
    """A float option: finite, above its lower bound, then below its upper bound."""
    v = _check_float(opt.name, value, ">0" if opt.low_open else ">=0", opt.unit)
    if not opt.in_bounds(v):
        unit_txt = f" [{opt.unit}]" if opt.unit else ""
        raise _fail(f"{opt.name} must be {opt.bounds_text()}{unit_txt}, got {v}")
    return v


def _check_choice(opt: Option, value: object) -> str | None:
    if value is None and opt.optional:
        return None
    if value not in opt.choices:
        if opt.optional:
            raise _fail(f"{opt.name} must be None or one of {list(opt.choices)}, got {value!r}")
        raise _fail(f"{opt.name} must be one of {opt.choices}, got {value!r}")
    return value  # type: ignore[return-value]


def _check_scenario(opt: Option, value: object) -> NetworkScenario:
    scenario = scenario_from_data(value, f"{_PREFIX}: {opt.name}")
    if not isinstance(scenario, NetworkScenario):
        raise _fail(
            "scenario must be a flexmas_env.NetworkScenario (e.g. flexmas_env.paper_scenario()), "
            f"got {type(scenario).__name__}"
        )
    return scenario


def _check_weights(opt: Option, value: object) -> RewardWeights:
    try:
        return RewardWeights.coerce(value)
    except ValueError as exc:
        raise _fail(str(exc)) from None


def _check_option(opt: Option, value: object) -> Any:
    """One option checked by its declaration (:mod:`flexmas_env.core.options`): the stored value."""
    if value is None and opt.optional and opt.kind in ("int", "float"):
        return None
    if opt.kind == "int":
        high = None if opt.high is None else int(opt.high)
        return _check_int(opt.name, value, int(opt.low), high)  # type: ignore[arg-type]
    if opt.kind == "float":
        return _check_number(opt, value)
    if opt.kind == "bool":
        return _check_bool(opt.name, value)
    if opt.kind == "choice":
        return _check_choice(opt, value)
    if opt.kind == "weights":
        return _check_weights(opt, value)
    return _check_scenario(opt, value)


def check_seed(seed: object) -> int | None:
    """``None`` or an integer ``>= 0`` (not a bool, not a float); the project's own message.

    A 0-d numpy array counts as its scalar (``np.array(3)`` is the seed 3).
    """
    if seed is None:
        return None
    if isinstance(seed, np.ndarray) and seed.ndim == 0:
        if _is_integer(seed[()]) and seed[()] >= 0:
            return int(seed[()])
        raise _fail(f"seed must be None or an integer >= 0, got {seed!r}")
    if not _is_integer(seed) or seed < 0:
        raise _fail(f"seed must be None or an integer >= 0, got {seed!r}")
    return int(seed)


#: The env options of the randomized scenario every learned-policy comparison uses (the
#: README's results table, the tuning grid, the benchmarks): random initial angles and
#: deflections, a 10 % parameter spread, random disturbance phases, every episode run to
#: its horizon.
RANDOMIZED: dict[str, object] = {
    "init_angle": 0.2,
    "init_deflection": 0.01,
    "param_spread": 10.0,
    "randomize_disturbance_phase": True,
    "terminate_on_violation": False,
}


class _EnvConfigMethods:
    """What every :class:`EnvConfig` has besides its fields."""

    __slots__ = ()

    @property
    def sample_time(self) -> float:
        """Env step [s], ``dt * frame_skip``."""
        return self.dt * self.frame_skip  # type: ignore[attr-defined]

    @property
    def horizon(self) -> float:
        """Episode length [s], ``max_cycles * sample_time``."""
        return self.max_cycles * self.sample_time  # type: ignore[attr-defined]

    @property
    def randomized(self) -> bool:
        """Whether a reset draws anything from the seed."""
        return (
            self.init_angle > 0.0  # type: ignore[attr-defined]
            or self.init_deflection > 0.0  # type: ignore[attr-defined]
            or self.param_spread > 0.0  # type: ignore[attr-defined]
            or self.randomize_disturbance_phase  # type: ignore[attr-defined]
        )

    def kwargs(self) -> dict:
        """Keyword arguments of ``parallel_env`` that rebuild this config."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]
        out["reward_weights"] = asdict(self.reward_weights)  # type: ignore[attr-defined]
        return out

    @staticmethod
    def from_kwargs(**kwargs: Any) -> EnvConfig:
        """:func:`make_config` of the keyword arguments."""
        return make_config(**kwargs)


#: The validated options of one environment: a frozen dataclass whose fields are the stored
#: options of :class:`~flexmas_env.core.options.EnvOptions` (every option but ``horizon``, which
#: is resolved into ``max_cycles``), in their order, with their stored types. Build it with
#: :func:`make_config` (or ``EnvConfig.from_kwargs``), which checks every field;
#: :meth:`kwargs` gives keyword arguments that rebuild an equal config.
EnvConfig = make_dataclass(
    "EnvConfig",
    [(o.name, o.stored_type or o.type_hint) for o in OPTIONS if o.stored],
    bases=(_EnvConfigMethods,),
    namespace={"__module__": __name__, "__doc__": "The validated options of one environment."},
    frozen=True,
)


def _max_cycles(horizon: object, max_cycles: object, sample_time: float) -> int:
    """``max_cycles``, or the horizon in whole env steps (rounded up; default 20 s)."""
    if horizon is not None and max_cycles is not None:
        raise _fail(
            "give horizon (seconds) or max_cycles (env steps), not both; "
            f"got horizon={horizon!r}, max_cycles={max_cycles!r}"
        )
    if max_cycles is not None:
        out = int(max_cycles)  # type: ignore[call-overload]
    else:
        h = DEFAULT_HORIZON if horizon is None else float(horizon)  # type: ignore[arg-type]
        n = h / sample_time
        out = max(1, round(n) if abs(n - round(n)) <= 1e-9 * n else math.ceil(n))
    if out * sample_time > MAX_HORIZON * (1 + 1e-12):
        raise _fail(
            f"horizon must be <= {MAX_HORIZON:g} s (the observed times are bounded), got "
            f"{out * sample_time:g} s"
        )
    return out


def make_config(*args: Any, **kwargs: Any) -> EnvConfig:
    """Check every option of ``parallel_env`` and return the :class:`EnvConfig`.

    The signature is :class:`~flexmas_env.core.options.EnvOptions`'s (the options, their
    defaults); each option is checked by its declaration there, then what options imply
    together: ``horizon`` or ``max_cycles`` (not both) within the observed times, and
    ``randomize_disturbance_phase`` only with a sinusoidal disturbance. The arguments are
    documented in :mod:`flexmas_env.flexmas_v0` (section Arguments).

    Raises
    ------
    TypeError
        For an unknown keyword argument.
    ValueError
        Naming the option and the allowed range.
    """
    given = EnvOptions(*args, **kwargs)
    if given.horizon is not None and given.max_cycles is not None:
        _max_cycles(given.horizon, given.max_cycles, 1.0)  # the "not both" message
    values = {o.name: _check_option(o, getattr(given, o.name)) for o in OPTIONS}
    sample_time = values["dt"] * values["frame_skip"]
    values["max_cycles"] = _max_cycles(values.pop("horizon"), values["max_cycles"], sample_time)
    scenario = values["scenario"]
    if values["randomize_disturbance_phase"] and not isinstance(
        scenario.disturbance, SinusoidalDisturbance
    ):
        raise _fail(
            "randomize_disturbance_phase needs a SinusoidalDisturbance in the scenario, "
            f"got {type(scenario.disturbance).__name__}"
        )
    return EnvConfig(**values)


make_config.__signature__ = inspect.signature(EnvOptions).replace(  # type: ignore[attr-defined]
    return_annotation="EnvConfig"
)


def check_max_cycles(value: object) -> int:
    """A ``max_cycles`` set after construction: an integer >= 1."""
    opt = OPTION["max_cycles"]
    return _check_int(opt.name, value, int(opt.low))
