"""The validated options of ``flexmas_v0``: one frozen :class:`EnvConfig` per environment.

Every front (the PettingZoo env, the vector env, the SB3 ``VecEnv``) builds its
:class:`~flexmas_env.core.engine.NetworkEngine` from an :class:`EnvConfig`, so the
options are checked in one place. A bad value raises a ``ValueError`` that
names the option and the allowed range; nothing is converted leniently (a
string is not a number, a number is not a bool, ``5.0`` is not an integer: each kind's rule
is :mod:`flexmas_env.validation`'s). What the options imply
together is checked when the engine is built
(:func:`flexmas_env.core.initial_states.check_initial_states`): the episode's initial
observation must lie inside the observation bounds for every seed (so that a
reset can never fail on some seeds only), naming the scenario field or the
randomization option at fault.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import asdict, dataclass, fields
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
from flexmas_env.core.simulator import DEFAULT_SEGMENTS
from flexmas_env.network.scenario import NetworkScenario
from flexmas_env.network.scenario_data import scenario_from_data
from flexmas_env.physics.disturbances import SinusoidalDisturbance
from flexmas_env.validation import check_bool, check_choice, check_int, check_real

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


def _where(name: str) -> str:
    """The subject of a message about the option ``name``: ``"flexmas_v0: dt"``."""
    return f"{_PREFIX}: {name}"


def _bound(x: float | None) -> int | None:
    return None if x is None else int(x)


def _check_scenario(opt: Option, value: object) -> NetworkScenario:
    scenario = scenario_from_data(value, _where(opt.name))
    if not isinstance(scenario, NetworkScenario):
        raise _fail(
            "scenario must be a flexmas_env.NetworkScenario (e.g. flexmas_env.paper_scenario()), "
            f"got {type(scenario).__name__}"
        )
    return scenario


def _check_weights(opt: Option, value: Any) -> RewardWeights:
    try:
        return RewardWeights.coerce(value)
    except ValueError as exc:
        raise _fail(str(exc)) from None


def _check_option(opt: Option, value: Any) -> Any:
    """One option checked by its declaration (:mod:`flexmas_env.core.options`): the stored
    value. The rule of each kind is :mod:`flexmas_env.validation`'s."""
    where = _where(opt.name)
    if opt.kind == "int":
        return check_int(
            value,
            where,
            low=_bound(opt.low),
            high=_bound(opt.high),
            high_open=opt.high_open,
            optional=opt.optional,
        )
    if opt.kind == "float":
        return check_real(
            value,
            where,
            low=opt.low,
            high=opt.high,
            low_open=opt.low_open,
            high_open=opt.high_open,
            unit=opt.unit,
            optional=opt.optional,
        )
    if opt.kind == "bool":
        return check_bool(value, where)
    if opt.kind == "choice":
        return check_choice(value, where, opt.choices, optional=opt.optional)
    if opt.kind == "weights":
        return _check_weights(opt, value)
    return _check_scenario(opt, value)


def check_seed(seed: object) -> int | None:
    """``None`` or an integer ``>= 0`` (:func:`flexmas_env.validation.check_int`: not a bool,
    not a float); a 0-d numpy integer array counts as its scalar (``np.array(3)`` is 3)."""
    if isinstance(seed, np.ndarray) and seed.ndim == 0 and seed.dtype.kind in "iu":
        seed = seed[()]
    return check_int(seed, _where("seed"), low=0, optional=True)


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


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """The validated options of one environment (build it with :func:`make_config`).

    One field per stored option of :class:`~flexmas_env.core.options.EnvOptions` (every
    option but ``horizon``, which is resolved into ``max_cycles``), with the option's name,
    in its order, with its stored type and, where the option's default is a stored value,
    its default; ``tests/core/test_env_config.py`` checks them against
    :data:`~flexmas_env.core.options.OPTIONS`. The options are documented in
    :mod:`flexmas_env.flexmas_v0` (section Arguments). :func:`make_config` (or
    :meth:`from_kwargs`) checks every field; :meth:`kwargs` gives keyword arguments that
    rebuild an equal config.
    """

    scenario: NetworkScenario
    max_cycles: int
    dt: float = 1e-3
    frame_skip: int = 1
    n_segments: int = DEFAULT_SEGMENTS
    actuator_nonlinearity: bool = True
    disturbances: bool = True
    uncertainties: bool = True
    reward_weights: RewardWeights
    shared_reward: bool = False
    terminate_on_violation: bool = True
    init_angle: float = 0.0
    init_deflection: float = 0.0
    param_spread: float = 0.0
    randomize_disturbance_phase: bool = False
    observation_mode: str = "boundary"
    render_mode: str | None = None
    num_threads: int | None = None

    @property
    def sample_time(self) -> float:
        """Env step [s], ``dt * frame_skip``."""
        return self.dt * self.frame_skip

    @property
    def horizon(self) -> float:
        """Episode length [s], ``max_cycles * sample_time``."""
        return self.max_cycles * self.sample_time

    @property
    def randomized(self) -> bool:
        """Whether a reset draws anything from the seed."""
        return (
            self.init_angle > 0.0
            or self.init_deflection > 0.0
            or self.param_spread > 0.0
            or self.randomize_disturbance_phase
        )

    def kwargs(self) -> dict:
        """Keyword arguments of ``parallel_env`` that rebuild this config."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["reward_weights"] = asdict(self.reward_weights)
        return out

    @staticmethod
    def from_kwargs(**kwargs: Any) -> EnvConfig:
        """:func:`make_config` of the keyword arguments."""
        return make_config(**kwargs)


def _max_cycles(horizon: float | None, max_cycles: int | None, sample_time: float) -> int:
    """``max_cycles``, or the horizon in whole env steps (rounded up; default 20 s)."""
    if horizon is not None and max_cycles is not None:
        raise _fail(
            "give horizon (seconds) or max_cycles (env steps), not both; "
            f"got horizon={horizon!r}, max_cycles={max_cycles!r}"
        )
    if max_cycles is not None:
        out = int(max_cycles)
    else:
        h = DEFAULT_HORIZON if horizon is None else float(horizon)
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


# make_config's signature is EnvOptions' (the options and their defaults, for help() and
# for tests/core/test_options.py); set through the function's namespace.
make_config.__dict__["__signature__"] = inspect.signature(EnvOptions).replace(
    return_annotation="EnvConfig"
)


def check_max_cycles(value: object) -> int:
    """A ``max_cycles`` set after construction: an integer >= 1."""
    opt = OPTION["max_cycles"]
    return check_int(value, _where(opt.name), low=_bound(opt.low))
