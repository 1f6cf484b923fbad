"""The operands of the step's compiled passes as named records, and their construction.

The passes (:mod:`.passes`, :mod:`.observation_pass`, :mod:`.score_pass`) take their
operands grouped by what they are, one record each, instead of long positional lists:

* :class:`RateConstants`: the rows' layout and the references the cost rates read;
* :class:`ObservationConstants`: the rows' layout, the link lengths, the references,
  ``Hbar``, ``dt``, the observation's scales and bound;
* :class:`ScoreConstants`: the cost bounds and reward weights, the constraint magnitudes,
  the state's bounds;
* :class:`EpisodeState`: the held commands, their trigger times, the clocks;
* :class:`RateBuffers`: the trapezoid sums, the cost rates of the current state and the
  energy's two parts;
* :class:`ObservationOutputs`, :class:`ScoreOutputs`: what the observation and the
  scoring write;
* and the simulator's :class:`~flexmas_env.physics.energies.VibrationOperands`.

The engine builds the constants once, the records of its arrays (the episode's state,
the work arrays: two, one writing the rates of the last sample) once and again on
unpickling (the arrays are fresh then), the outputs per call (fresh arrays it returns);
the simulator rebuilds its vibration operands when per-copy parameters replace its
coefficients.

Passing
-------
A pass takes each record as the plain tuple of its fields (``tuple(record)``: what the
engine stores, one attribute per record) and names it again on entry
(``c = ObservationConstants(*observation)``, free in compiled code); a record itself is
accepted too. The reason is the call's cost: numba's dispatcher types a named tuple at
every call by encoding its class and field names (measured about 0.3 us plus 0.04 us per
field, +4 us per step at ``B = 1``, a fifth of it), a plain tuple by a cached fingerprint
of its items. Each record holds what its passes read: an item costs about 0.03 us a call,
read or not.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from flexmas_env.core.observations import (
    N_SIG,
    OBS_LIMIT,
    ObservationLayout,
    ProtocolConstants,
)
from flexmas_env.core.reward import (
    VIBRATION_RATE_BOUND,
    RewardWeights,
    alpha_bounds,
    cost_bounds,
    step_penalty,
)
from flexmas_env.network.scenario import NetworkScenario
from flexmas_env.physics.beam import SIGNAL_NAMES

if TYPE_CHECKING:  # the simulator imports the passes, which import this module
    from flexmas_env.core.simulator import NetworkSimulator

__all__ = [
    "Packed",
    "RateConstants",
    "ObservationConstants",
    "ScoreConstants",
    "EpisodeState",
    "RateBuffers",
    "ObservationOutputs",
    "ScoreOutputs",
    "StepBounds",
    "own",
    "rate_constants",
    "observation_constants",
    "step_bounds",
    "score_constants",
]

#: A record as the plain tuple of its fields, the form the passes take (module docstring).
Packed = tuple[Any, ...]

_SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


class RateConstants(NamedTuple):
    """What the cost rates read besides the state (:func:`~flexmas_env.core.passes.cost_rates`).

    Attributes
    ----------
    n_q : int
        Entries per half state (``n + 1``): a row is ``[q (n_q), qd (n_q), F (2), signals]``.
    s_sig : int
        Where the signals start in a row (``2 n_q + 2``).
    i_xtip, i_theta : int
        Indices of ``x(l)`` and ``theta`` among the signals.
    ref : ndarray, shape (N, 2)
        ``[a theta_d, a l theta_d]`` [rad, m].
    """

    n_q: int
    s_sig: int
    i_xtip: int
    i_theta: int
    ref: np.ndarray


class ObservationConstants(NamedTuple):
    """What the observations read besides the state and the episode
    (:func:`~flexmas_env.core.observation_pass.observe`).

    Attributes
    ----------
    s_sig : int
        Where the signals start in a row.
    i_theta, i_thetad, i_ytip, i_ydtip : int
        Indices of ``theta, thetad, y(l), yd(l)`` among the signals.
    n_sig : int
        Number of signals.
    length : ndarray, shape (N,)
        Link lengths [m].
    ref : ndarray, shape (N, 2)
        ``[a theta_d, a l theta_d]`` [rad, m].
    Hbar : ndarray, shape (N, N)
    dt : float
        The physics step [s]: copy ``b``'s time is ``steps[b] * dt``.
    n_profile : int
        Deflections ``y_1..y_n`` appended to the observation (profile mode) or 0.
    inv_scale : ndarray, shape (D,)
        ``obs = raw * inv_scale``, ``inv_scale = 1 / scale``.
    limit : float
        An observation inside its bounds has ``|obs| <= limit``.
    """

    s_sig: int
    i_theta: int
    i_thetad: int
    i_ytip: int
    i_ydtip: int
    n_sig: int
    length: np.ndarray
    ref: np.ndarray
    Hbar: np.ndarray
    dt: float
    n_profile: int
    inv_scale: np.ndarray
    limit: float


class ScoreConstants(NamedTuple):
    """What scoring a step reads: the cost bounds and weights, the constraint, the state bounds.

    Attributes
    ----------
    half_dt : float
        ``dt / 2`` [s]: the step's integrals are ``half_dt`` times the trapezoid sums.
    bounds : ndarray, shape (N, 3)
        Per-step bounds of the physical costs (``min(cost, bound)``; NaN is the bound).
    weights : ndarray, shape (4,)
        Reward weights: ``reward = -(costs . weights)``.
    h_hi, h_lo : ndarray, shape (N, 2)
        Constraint magnitudes: ``margin = min(h_hi - beta, beta + h_lo)`` (8), violated at
        ``margin <= 0``.
    n_state : int
        Entries of an agent's state (``2 n_q``).
    inv_zlim : ndarray, shape (n_state,)
        ``1 / zlim``, the state entries' bounds.
    pot_limit, kin_limit : ndarray, shape (N,)
        Energy levels [J] below which no state entry can be out of bounds.
    """

    half_dt: float
    bounds: np.ndarray
    weights: np.ndarray
    h_hi: np.ndarray
    h_lo: np.ndarray
    n_state: int
    inv_zlim: np.ndarray
    pot_limit: np.ndarray
    kin_limit: np.ndarray


class EpisodeState(NamedTuple):
    """The episode's state the observations read (the engine's arrays themselves).

    Attributes
    ----------
    held, last_trigger : ndarray, shape (B, N, 2)
        Held commands [N, N m] and the time of each input's last trigger [s].
    steps : ndarray int64, shape (B,)
        The copies' clocks (physics steps): the simulator's ``clocks``.
    """

    held: np.ndarray
    last_trigger: np.ndarray
    steps: np.ndarray


class RateBuffers(NamedTuple):
    """The cost rates' work arrays.

    Attributes
    ----------
    acc : ndarray, shape (N, B, 3)
        Trapezoid sums of the cost rates ``[alpha1^2, alpha2^2, E_vib]``.
    rate : ndarray, shape (N, B, 3)
        Out: the cost rates of the current state (at the end of a step: the engine's rates
        of the last sample, the next step's first trapezoid term).
    pot, kin : ndarray, shape (N, B)
        Out: the vibration energy's elastic and kinetic parts [J].
    """

    acc: np.ndarray
    rate: np.ndarray
    pot: np.ndarray
    kin: np.ndarray


class ObservationOutputs(NamedTuple):
    """What the observation pass writes.

    Attributes
    ----------
    obs : ndarray float32, shape (B, N, D)
        The scaled observations.
    raw : ndarray float64, shape (B, N, D) or (0, N, D)
        The raw observations [SI units], unless it has no rows.
    alpha, beta : ndarray, shape (B, N, 2)
        The tracking errors and what the protocol delivers.
    inside : ndarray bool, shape (B,)
        Every observation of the copy finite and inside its bound (the end of a step
        and-s the state's bound check into it).
    """

    obs: np.ndarray
    raw: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    inside: np.ndarray


class ScoreOutputs(NamedTuple):
    """What scoring a step writes.

    Attributes
    ----------
    costs : ndarray, shape (B, N, 4)
        ``[alpha1, alpha2, vibration, triggers]`` costs of the step.
    rewards : ndarray, shape (B, N)
    margin : ndarray, shape (B, N, 2)
        The constraint margins (8).
    violation : ndarray bool, shape (B, N, 2)
    """

    costs: np.ndarray
    rewards: np.ndarray
    margin: np.ndarray
    violation: np.ndarray


class StepBounds(NamedTuple):
    """An engine's bounds (:func:`step_bounds`).

    Attributes
    ----------
    zlim : ndarray, shape (S,)
        Bounds of the state entries (``OBS_LIMIT`` times the scales of their observations).
    cost_bounds : ndarray, shape (N, 3)
        Per-step bounds of the physical costs.
    step_penalty : ndarray, shape (N,)
        The largest step cost.
    pot_limit, kin_limit : ndarray, shape (N, 1)
        Energy levels [J] below which no node's ``y`` or ``yd`` can leave its bound.
    """

    zlim: np.ndarray
    cost_bounds: np.ndarray
    step_penalty: np.ndarray
    pot_limit: np.ndarray
    kin_limit: np.ndarray


def own(x: np.ndarray) -> np.ndarray:
    """A private, writeable, C-order float64 copy (numba types a read-only array apart, and
    checks it more slowly per call)."""
    return np.array(x, dtype=np.float64, order="C", copy=True)


def rate_constants(consts: ProtocolConstants, n_state: int) -> RateConstants:
    """The :class:`RateConstants` of an engine whose agents have ``n_state`` state entries."""
    return RateConstants(
        n_q=n_state // 2,
        s_sig=n_state + 2,
        i_xtip=_SIG["x_tip"],
        i_theta=_SIG["theta"],
        ref=own(consts.references),
    )


def observation_constants(
    consts: ProtocolConstants, layout: ObservationLayout, n_state: int, dt: float
) -> ObservationConstants:
    """The :class:`ObservationConstants` of an engine (``n_state`` entries per state)."""
    return ObservationConstants(
        s_sig=n_state + 2,
        i_theta=_SIG["theta"],
        i_thetad=_SIG["thetad"],
        i_ytip=_SIG["y_tip"],
        i_ydtip=_SIG["yd_tip"],
        n_sig=N_SIG,
        length=own(consts.l),
        ref=own(consts.references),
        Hbar=own(consts.Hbar),
        dt=float(dt),
        n_profile=layout.n_profile,
        inv_scale=1.0 / layout.scale,
        limit=OBS_LIMIT,
    )


def step_bounds(
    sim: NetworkSimulator,
    layout: ObservationLayout,
    scenario: NetworkScenario,
    sample_time: float,
    weights: RewardWeights,
    param_spread: float,
) -> StepBounds:
    """The state bounds ``zlim``, the cost bounds and step penalties, and the energy levels
    below which no state entry can be out of bounds (:class:`StepBounds`).

    ``sim`` is the engine's :class:`~flexmas_env.core.simulator.NetworkSimulator`; with a
    parameter spread of ``param_spread`` percent the smallest stiffness and density factors
    are ``1 - spread``.
    """
    S = sim.n_state
    nq = S // 2
    idx = layout.index
    scale = layout.scale
    zlim = np.empty(S)
    zlim[0] = OBS_LIMIT * scale[idx["theta"]]
    zlim[1:nq] = OBS_LIMIT * scale[idx["y_tip"]]
    zlim[nq] = OBS_LIMIT * scale[idx["thetad"]]
    zlim[nq + 1 :] = OBS_LIMIT * scale[idx["yd_tip"]]
    h_lo = np.array(scenario.h_lo, dtype=np.float64)
    h_hi = np.array(scenario.h_hi, dtype=np.float64)
    bounds = cost_bounds(
        alpha_bounds(scenario.graph.Hbar, np.maximum(h_lo, h_hi)),
        VIBRATION_RATE_BOUND,
        sample_time,
    )
    # energy levels below which no node's y or yd can leave its bound (see
    # score_pass.state_inside)
    shrink = 1.0 - param_spread / 100.0
    lam = np.array([np.linalg.eigvalsh(m.K[1:, 1:])[0] for m in sim.models])
    kv_min = sim.kinetic_diagonal[:, 1:].min(axis=1)
    return StepBounds(
        zlim=zlim,
        cost_bounds=bounds,
        step_penalty=step_penalty(bounds, weights),
        pot_limit=(0.5 * shrink * lam * zlim[1] ** 2)[:, None],
        kin_limit=(0.5 * shrink * kv_min * zlim[nq + 1] ** 2)[:, None],
    )


def score_constants(
    bounds: StepBounds,
    weights: RewardWeights,
    h_hi: np.ndarray,
    h_lo: np.ndarray,
    n_agents: int,
    dt: float,
) -> ScoreConstants:
    """The :class:`ScoreConstants` of an engine (``h_hi``, ``h_lo`` the scenario's (2,))."""
    return ScoreConstants(
        half_dt=0.5 * dt,
        bounds=own(bounds.cost_bounds),
        weights=own(weights.as_array()),
        h_hi=own(np.broadcast_to(h_hi, (n_agents, 2))),
        h_lo=own(np.broadcast_to(h_lo, (n_agents, 2))),
        n_state=bounds.zlim.shape[0],
        inv_zlim=1.0 / bounds.zlim,
        pot_limit=own(bounds.pot_limit[:, 0]),
        kin_limit=own(bounds.kin_limit[:, 0]),
    )
