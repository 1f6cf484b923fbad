"""The randomized start of an episode: what a copy draws, its initial state, and the
construction-time check that no start can leave the observation bounds.

:func:`draw_episode` draws one episode's start from a copy's own generator, in a fixed
order (parameters, disturbance phases, angles and deflections); :func:`initial_states`
turns angles and tip deflections into states at rest; :func:`start_episodes` does both
for the copies an engine resets and sets their parameters; :func:`check_initial_states`
refuses, when an engine is built, options whose starts could leave the bounds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from flexmas_env.core.env_config import SPREAD_FIELDS, EnvConfig
from flexmas_env.core.observations import OBS_LIMIT
from flexmas_env.physics.disturbances import SinusoidalDisturbance
from flexmas_env.physics.parameters import ManipulatorParams
from flexmas_env.physics.step_blocks import PARAMETER_FIELDS

if TYPE_CHECKING:  # the engine calls these; only the types are named here
    from flexmas_env.core.engine import NetworkEngine
    from flexmas_env.core.simulator import NetworkSimulator

__all__ = [
    "EpisodeDraw",
    "draw_episode",
    "initial_states",
    "start_episodes",
    "check_initial_states",
]


@dataclass(frozen=True)
class EpisodeDraw:
    """The randomized start of one episode (None where that randomization is off).

    Attributes
    ----------
    parameters : ndarray (N, 6) or None
        Spread parameters per agent, the values of
        :data:`flexmas_env.core.simulator.PARAMETER_FIELDS` (what
        :meth:`~flexmas_env.core.simulator.NetworkSimulator.set_parameters` takes).
    phase : ndarray (N, 2, K) or None
        Disturbance phases [rad].
    theta : ndarray (N,) or None
        Initial hub angles [rad].
    amplitude : ndarray (N,) or None
        Initial tip deflections [m] (times the static tip-load shape).
    base : tuple of ManipulatorParams or None
        The scenario's parameters the spread multiplies (names and link lengths).
    """

    parameters: np.ndarray | None
    phase: np.ndarray | None
    theta: np.ndarray | None
    amplitude: np.ndarray | None
    base: tuple[ManipulatorParams, ...] | None = None

    @property
    def manipulators(self) -> tuple[ManipulatorParams, ...] | None:
        """The spread parameters as ManipulatorParams per agent (None without a spread)."""
        if self.parameters is None or self.base is None:
            return None
        out = []
        for p, row in zip(self.base, self.parameters, strict=True):
            changes: dict[str, Any] = dict(zip(PARAMETER_FIELDS, map(float, row), strict=True))
            out.append(replace(p, **changes))
        return tuple(out)


#: Column of each of PARAMETER_FIELDS among the drawn factors (drawn in SPREAD_FIELDS order).
_SPREAD_ORDER = [SPREAD_FIELDS.index(f) for f in PARAMETER_FIELDS]


def _spread_base(manipulators: Sequence[ManipulatorParams]) -> np.ndarray:
    """The scenario's PARAMETER_FIELDS values ``(N, 6)`` that the spread factors multiply."""
    return np.array([[getattr(p, f) for f in PARAMETER_FIELDS] for p in manipulators])


def draw_episode(rng: np.random.Generator, config: EnvConfig) -> EpisodeDraw:
    """Draw one episode's randomized start from ``rng``, in a fixed order.

    Parameters, then phases, then angles and deflections (each only if its
    option is on), so the draws are a pure function of the generator's state.
    """
    sc = config.scenario
    N = sc.n_agents
    params: np.ndarray | None = None
    phase: np.ndarray | None = None
    theta: np.ndarray | None = None
    amp: np.ndarray | None = None
    if config.param_spread > 0.0:
        s = config.param_spread / 100.0
        f = rng.uniform(1.0 - s, 1.0 + s, size=(N, len(SPREAD_FIELDS)))
        params = _spread_base(sc.manipulators) * f[:, _SPREAD_ORDER]
    if config.randomize_disturbance_phase:
        d = sc.disturbance
        assert isinstance(d, SinusoidalDisturbance)  # make_config refuses any other
        phase = rng.uniform(0.0, 2.0 * np.pi, size=d.amplitude.shape)
    if config.init_angle > 0.0 or config.init_deflection > 0.0:
        theta = rng.uniform(-config.init_angle, config.init_angle, size=N)
        amp = rng.uniform(-config.init_deflection, config.init_deflection, size=N)
    return EpisodeDraw(params, phase, theta, amp, tuple(sc.manipulators))


def initial_states(
    grid: np.ndarray, theta: np.ndarray, amplitude: np.ndarray, n_state: int
) -> np.ndarray:
    """States ``(M, N, S)`` at rest: angles ``theta (M, N)``, tip deflections ``amplitude (M, N)``
    times the static tip-load shape ``(3 (s/l)^2 - (s/l)^3) / 2`` (it satisfies (1b))."""
    xi = grid / grid[:, -1:]
    shape = 0.5 * (3.0 * xi**2 - xi**3)  # (N, n + 1)
    M, N = theta.shape
    n = grid.shape[1] - 1
    z = np.zeros((M, N, n_state))
    z[..., 0] = theta
    z[..., 1 : n + 1] = amplitude[..., None] * shape[None, :, 1:]
    return z


def start_episodes(
    sim: NetworkSimulator,
    config: EnvConfig,
    rngs: Sequence[np.random.Generator],
    mask: np.ndarray | None,
) -> np.ndarray | None:
    """Draw the randomized starts of the copies being reset and set their parameters.

    Each reset copy (those of ``mask``, all for None, in copy order) draws its episode from
    its own generator ``rngs[j]`` (:func:`draw_episode`); their parameters and disturbance
    phases go to ``sim``. Returns their initial states ``(M, N, S)`` for
    :meth:`~flexmas_env.core.simulator.NetworkSimulator.reset`, or None (at rest at 0).
    """
    if not (config.randomized and len(rngs)):
        return None
    draws = [draw_episode(rng, config) for rng in rngs]  # per reset copy: its own rng
    if config.param_spread > 0.0:
        sim.set_parameters(mask, _stack([d.parameters for d in draws]))
    if config.randomize_disturbance_phase:
        sim.set_disturbance_phase(mask, _stack([d.phase for d in draws]))
    if draws[0].theta is None:
        return None
    theta = _stack([d.theta for d in draws])
    amp = _stack([d.amplitude for d in draws])
    return initial_states(sim.grid, theta, amp, sim.n_state)


def _stack(values: Sequence[np.ndarray | None]) -> np.ndarray:
    """The copies' draws of one randomization stacked (its option is on: none is None)."""
    arrays = [v for v in values if v is not None]
    assert len(arrays) == len(values)
    return np.stack(arrays)


def check_initial_states(engine: NetworkEngine) -> None:
    """Refuse, at construction, options whose initial observation can leave its bounds.

    The initial state (at rest, angles in ``+-init_angle``, tip deflections in
    ``+-init_deflection``) enters the observation affinely, so the largest
    ``|obs|`` over all seeds is ``|obs(0)| + sum_j |d obs / d x_j| r_j``. The
    check uses the scenario's parameters (the spread does not change the
    observation of a state at rest).
    """
    c = engine.config
    sim = engine.sim
    N, S = engine.n_agents, sim.n_state
    r = np.concatenate([np.full(N, c.init_angle), np.full(N, c.init_deflection)])
    M = 2 * N + 1
    theta = np.zeros((M, N))
    amp = np.zeros((M, N))
    theta[np.arange(1, N + 1), np.arange(N)] = 1.0
    amp[np.arange(N + 1, M), np.arange(N)] = 1.0
    z = initial_states(sim.grid, theta, amp, S)
    raw = engine.observe_states(z)  # the step's own observation pass
    scaled = raw * engine._inv_scale
    base = scaled[0]
    worst = np.abs(base) + np.einsum("mnd,m->nd", np.abs(scaled[1:] - base), r)
    zworst = np.abs(z[0]) + np.einsum("mns,m->ns", np.abs(z[1:] - z[0]), r)
    names = engine.layout.names
    sc = c.scenario
    if not (np.abs(base) <= OBS_LIMIT).all():
        i, k = (int(v) for v in np.argwhere(~(np.abs(base) <= OBS_LIMIT))[0])
        entry = names[k]
        cause = f"the scenario's theta_d ({sc.theta_d:g} rad)"
        if entry.startswith(("beta", "hbeta")):
            cause += (
                f" with its output bounds h_lo = {sc.h_lo}, h_hi = {sc.h_hi} "
                "(beta is scaled by h)"
            )
        raise ValueError(
            f"flexmas_v0: {engine.agents[i]}: the initial observation entry {entry!r} = "
            f"{raw[0, i, k]:.6g} is outside its bounds (+-{OBS_LIMIT:g} x scale "
            f"{engine._scale[k]:.4g}); it is set by {cause}"
        )
    if not ((worst <= OBS_LIMIT).all() and (zworst <= engine.zlim).all()):
        bad = np.argwhere(~(worst <= OBS_LIMIT))
        if bad.size:
            i, k = (int(v) for v in bad[0])
            what = f"observation entry {names[k]!r} at {worst[i, k] * engine._scale[k]:.6g}"
            bound = f"bound +-{OBS_LIMIT * engine._scale[k]:.6g}"
        else:
            i, k = (int(v) for v in np.argwhere(~(zworst <= engine.zlim))[0])
            what = f"state entry {k} at {zworst[i, k]:.6g}"
            bound = f"bound +-{engine.zlim[k]:.6g}"
        raise ValueError(
            f"flexmas_v0: init_angle ({c.init_angle:g} rad) and init_deflection "
            f"({c.init_deflection:g} m) can put {engine.agents[i]}'s {what} ({bound}) at "
            "reset; reduce them"
        )
