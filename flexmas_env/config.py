"""The validated options of ``flexmas_v0``: one frozen :class:`EnvConfig` per environment.

Every front (the PettingZoo env, the vector env, the SB3 ``VecEnv``) builds its
:class:`~flexmas_env.engine.NetworkEngine` from an :class:`EnvConfig`, so the
options are checked in one place. A bad value raises a ``ValueError`` that
names the option and the allowed range; nothing is converted leniently (a
string is not a number, a number is not a bool). What the options imply
together is checked when the engine is built
(``NetworkEngine._check_initial_observations``): the episode's initial
observation must lie inside the observation bounds for every seed (so that a
reset can never fail on some seeds only), naming the scenario field or the
randomization option at fault.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields

import numpy as np

from flexmas_env.disturbances import SinusoidalDisturbance
from flexmas_env.observations import MAX_HORIZON, OBSERVATION_MODES
from flexmas_env.reward import RewardWeights
from flexmas_env.scenario import NetworkScenario
from flexmas_env.simulator import DEFAULT_SEGMENTS, MAX_SEGMENTS

__all__ = [
    "EnvConfig",
    "make_config",
    "check_seed",
    "DEFAULT_HORIZON",
    "MAX_FRAME_SKIP",
    "MAX_SEGMENTS",
    "RENDER_MODES",
    "RANDOMIZED",
]

#: Default episode length [s] (the paper's 20000 samples at 1 ms).
DEFAULT_HORIZON = 20.0
#: Largest ``frame_skip``: one env step then costs about 0.2 s of physics at N = 6.
MAX_FRAME_SKIP = 10_000
#: Render modes of every front.
RENDER_MODES = ("rgb_array", "human")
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

@dataclass(frozen=True)
class EnvConfig:
    """The validated options of one environment (the fields are the keyword arguments).

    Build it with :func:`make_config` (or ``EnvConfig.from_kwargs``), which
    checks every field; ``max_cycles`` is resolved from ``horizon`` there.
    :meth:`kwargs` gives keyword arguments that rebuild an equal config.
    """

    scenario: NetworkScenario
    n_segments: int
    dt: float
    frame_skip: int
    max_cycles: int
    actuator_nonlinearity: bool
    disturbances: bool
    uncertainties: bool
    reward_weights: RewardWeights
    shared_reward: bool
    terminate_on_violation: bool
    init_angle: float
    init_deflection: float
    param_spread: float
    randomize_disturbance_phase: bool
    observation_mode: str
    render_mode: str | None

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

    from_kwargs = staticmethod(lambda **kwargs: make_config(**kwargs))


def make_config(
    scenario: NetworkScenario | None = None,
    n_segments: int = DEFAULT_SEGMENTS,
    dt: float = 1e-3,
    frame_skip: int = 1,
    horizon: float | None = None,
    max_cycles: int | None = None,
    actuator_nonlinearity: bool = True,
    disturbances: bool = True,
    uncertainties: bool = True,
    reward_weights: RewardWeights | Mapping[str, float] | None = None,
    shared_reward: bool = False,
    terminate_on_violation: bool = True,
    init_angle: float = 0.0,
    init_deflection: float = 0.0,
    param_spread: float = 0.0,
    randomize_disturbance_phase: bool = False,
    observation_mode: str = "boundary",
    render_mode: str | None = None,
) -> EnvConfig:
    """Check every option of ``parallel_env`` and return the :class:`EnvConfig`.

    The arguments are documented in :mod:`flexmas_env.flexmas_v0` (section Arguments).

    Raises
    ------
    ValueError
        Naming the option and the allowed range.
    """
    from flexmas_env.plain import scenario_from_data  # plain data: "paper", a dict, ...

    scenario = scenario_from_data(scenario, "flexmas_v0: scenario")
    if not isinstance(scenario, NetworkScenario):
        raise _fail(
            "scenario must be a flexmas_env.NetworkScenario (e.g. flexmas_env.paper_scenario()), "
            f"got {type(scenario).__name__}"
        )
    from flexmas_env.beam import MIN_SEGMENTS

    n_segments = _check_int("n_segments", n_segments, MIN_SEGMENTS, MAX_SEGMENTS)
    dt = _check_float("dt", dt, ">0", "s")
    frame_skip = _check_int("frame_skip", frame_skip, 1, MAX_FRAME_SKIP)
    sample_time = dt * frame_skip
    if horizon is not None and max_cycles is not None:
        raise _fail(
            "give horizon (seconds) or max_cycles (env steps), not both; "
            f"got horizon={horizon!r}, max_cycles={max_cycles!r}"
        )
    if max_cycles is not None:
        max_cycles = _check_int("max_cycles", max_cycles, 1)
    else:
        h = DEFAULT_HORIZON if horizon is None else _check_float("horizon", horizon, ">0", "s")
        n = h / sample_time
        max_cycles = max(1, round(n) if abs(n - round(n)) <= 1e-9 * n else math.ceil(n))
    if max_cycles * sample_time > MAX_HORIZON * (1 + 1e-12):
        raise _fail(
            f"horizon must be <= {MAX_HORIZON:g} s (the observed times are bounded), got "
            f"{max_cycles * sample_time:g} s"
        )
    spread = _check_float("param_spread", param_spread, ">=0", "%")
    if spread >= 100.0:
        raise _fail(f"param_spread must be in [0, 100) [%], got {spread}")
    randomize_phase = _check_bool("randomize_disturbance_phase", randomize_disturbance_phase)
    if randomize_phase and not isinstance(scenario.disturbance, SinusoidalDisturbance):
        raise _fail(
            "randomize_disturbance_phase needs a SinusoidalDisturbance in the scenario, "
            f"got {type(scenario.disturbance).__name__}"
        )
    if observation_mode not in OBSERVATION_MODES:
        raise _fail(
            f"observation_mode must be one of {OBSERVATION_MODES}, got {observation_mode!r}"
        )
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise _fail(f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}")
    try:
        weights = RewardWeights.coerce(reward_weights)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    return EnvConfig(
        scenario=scenario,
        n_segments=n_segments,
        dt=dt,
        frame_skip=frame_skip,
        max_cycles=max_cycles,
        actuator_nonlinearity=_check_bool("actuator_nonlinearity", actuator_nonlinearity),
        disturbances=_check_bool("disturbances", disturbances),
        uncertainties=_check_bool("uncertainties", uncertainties),
        reward_weights=weights,
        shared_reward=_check_bool("shared_reward", shared_reward),
        terminate_on_violation=_check_bool("terminate_on_violation", terminate_on_violation),
        init_angle=_check_float("init_angle", init_angle, ">=0", "rad"),
        init_deflection=_check_float("init_deflection", init_deflection, ">=0", "m"),
        param_spread=spread,
        randomize_disturbance_phase=randomize_phase,
        observation_mode=observation_mode,
        render_mode=render_mode,
    )


def check_max_cycles(value: object) -> int:
    """A ``max_cycles`` set after construction: an integer >= 1."""
    return _check_int("max_cycles", value, 1)
