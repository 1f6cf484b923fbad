"""Observations and rewards as readable formulas: the oracles of the engine's compiled passes.

These are the readable oracles the tests check the compiled passes against; nothing in
the runtime path calls them. The runtime path is the engine's compiled passes
(:mod:`flexmas_env.core.passes` and the passes it calls, :mod:`.observation_pass` and
:mod:`.score_pass`: the one implementation of each, run by
:class:`flexmas_env.core.engine.NetworkEngine`);
the layout, the constants and the weights both sides use are
:mod:`flexmas_env.core.observations` and :mod:`flexmas_env.core.reward`.

Observations (docs/model.md sections 4-5; the entries are listed in
:mod:`flexmas_env.core.observations`), shapes ``(N, .)`` per agent:

* :func:`tracking_errors`: ``alpha2 = theta - a theta_d``, ``alpha1 = l alpha2 + y(l)`` (6)
  and their rates;
* :func:`protocol_terms`: ``beta = Hbar alpha`` (7), ``betad = Hbar alphad``,
  ``Hbar beta``;
* :func:`raw_observations`: every entry, unscaled (SI units), the compiled
  :func:`flexmas_env.core.observation_pass.observe` before its scaling.

Rewards (the terms of :mod:`flexmas_env.core.reward`), per agent and env step:

* :func:`tracking_cost_rate`: the tracking integrands ``alpha**2``;
* :func:`trapezoid`: one physics step's trapezoid-rule integral of a rate;
* :func:`weighted_reward`: ``-(costs . weights)``;
* :func:`team_reward`: the shared reward, every agent the agents' mean.
"""

from __future__ import annotations

import numpy as np

from flexmas_env.core.observations import (
    I_TIME,
    N_BOUNDARY,
    SL_ALPHA,
    SL_ALPHAD,
    SL_BETA,
    SL_BETAD,
    SL_CMD,
    SL_HBETA,
    SL_REF,
    SL_SIGNALS,
    SL_SINCE,
    ProtocolConstants,
)
from flexmas_env.core.reward import RewardWeights
from flexmas_env.physics.beam import SIGNAL_NAMES

__all__ = [
    "tracking_errors",
    "protocol_terms",
    "raw_observations",
    "tracking_cost_rate",
    "trapezoid",
    "weighted_reward",
    "team_reward",
]

# signal columns used by the tracking errors
_THETA, _THETAD = SIGNAL_NAMES.index("theta"), SIGNAL_NAMES.index("thetad")
_YTIP, _YDTIP = SIGNAL_NAMES.index("y_tip"), SIGNAL_NAMES.index("yd_tip")


# ====================================================================== observations
def tracking_errors(
    signals: np.ndarray, consts: ProtocolConstants
) -> tuple[np.ndarray, np.ndarray]:
    """Tracking errors (6) and their rates from the boundary signals.

    Parameters
    ----------
    signals : ndarray, shape (N, n_signals)
        In the order of :data:`flexmas_env.physics.beam.SIGNAL_NAMES`.
    consts : ProtocolConstants

    Returns
    -------
    alpha, alphad : ndarray, shape (N, 2)
        ``alpha2 = theta - a theta_d``, ``alpha1 = l alpha2 + y(l)``;
        ``alphad1 = l thetad + yd(l)``, ``alphad2 = thetad``.
    """
    alpha = np.empty((signals.shape[0], 2))
    alphad = np.empty((signals.shape[0], 2))
    _fill_errors(signals, consts, alpha, alphad)
    return alpha, alphad


def _fill_errors(
    signals: np.ndarray, consts: ProtocolConstants, alpha: np.ndarray, alphad: np.ndarray
) -> None:
    """Write :func:`tracking_errors` into ``alpha`` and ``alphad`` ``(N, 2)``."""
    a2 = alpha[:, 1]
    np.subtract(signals[:, _THETA], consts.gauge * consts.theta_d, out=a2)
    np.multiply(consts.l, a2, out=alpha[:, 0])
    alpha[:, 0] += signals[:, _YTIP]
    np.multiply(consts.l, signals[:, _THETAD], out=alphad[:, 0])
    alphad[:, 0] += signals[:, _YDTIP]
    alphad[:, 1] = signals[:, _THETAD]


def protocol_terms(
    alpha: np.ndarray, alphad: np.ndarray, Hbar: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the interaction protocol delivers: ``beta``, ``betad`` and ``Hbar beta``.

    ``beta_m = Hbar alpha_m`` (7), ``betad_m = Hbar alphad_m``; each of shape
    ``(N, 2)`` (column m = input m).
    """
    beta = Hbar @ alpha
    return beta, Hbar @ alphad, Hbar @ beta


def raw_observations(
    signals: np.ndarray,
    held: np.ndarray,
    since: np.ndarray,
    time: float,
    consts: ProtocolConstants,
    profile: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Unscaled observations of all agents, shape ``(N, n_obs)``, float64, SI units.

    Parameters
    ----------
    signals : ndarray, shape (N, n_signals)
        Boundary signals (:data:`flexmas_env.physics.beam.SIGNAL_NAMES` order).
    held : ndarray, shape (N, 2)
        Last transmitted commands [N, N m].
    since : ndarray, shape (N, 2)
        Time since each input's last trigger [s].
    time : float
        Elapsed time [s].
    consts : ProtocolConstants
    profile : ndarray, shape (N, n), optional
        Deflection at grid nodes 1..n [m] (profile mode).
    out : ndarray, shape (N, n_obs), optional
        Where to write (every entry is overwritten).

    Returns
    -------
    ndarray, shape (N, n_obs)
        Columns in the order of :data:`flexmas_env.core.observations.BOUNDARY_NAMES`
        (then ``y_1..y_n``).
    """
    N = signals.shape[0]
    n_obs = N_BOUNDARY + (0 if profile is None else profile.shape[1])
    if out is None:
        out = np.empty((N, n_obs))
    out[:, SL_SIGNALS] = signals
    alpha = out[:, SL_ALPHA]
    alphad = out[:, SL_ALPHAD]
    _fill_errors(signals, consts, alpha, alphad)
    # beta, betad and Hbar beta in two small products
    np.matmul(
        consts.Hbar,
        out[:, SL_ALPHA.start : SL_ALPHAD.stop],
        out=out[:, SL_BETA.start : SL_BETAD.stop],
    )
    np.matmul(consts.Hbar, out[:, SL_BETA], out=out[:, SL_HBETA])
    out[:, SL_REF] = consts.references
    out[:, SL_CMD] = held
    out[:, SL_SINCE] = since
    out[:, I_TIME] = time
    if profile is not None:
        out[:, N_BOUNDARY:] = profile
    return out


# =========================================================================== rewards
def tracking_cost_rate(alpha: np.ndarray) -> np.ndarray:
    """Integrands of the tracking terms: ``alpha**2``, same shape as ``alpha`` (N, 2)."""
    return np.square(alpha)


def trapezoid(prev: np.ndarray, cur: np.ndarray, dt: float) -> np.ndarray:
    """Trapezoid-rule integral ``dt (prev + cur) / 2`` of one physics step of ``dt`` [s]."""
    return 0.5 * dt * (prev + cur)


def weighted_reward(costs: np.ndarray, weights: RewardWeights | np.ndarray) -> np.ndarray:
    """Reward per agent from its unweighted terms.

    Parameters
    ----------
    costs : ndarray, shape (N, 4)
        Columns in the order of :data:`flexmas_env.core.reward.REWARD_TERMS`.
    weights : RewardWeights or ndarray (4,)

    Returns
    -------
    ndarray, shape (N,)
        ``-(costs @ weights)``.
    """
    w = weights.as_array() if isinstance(weights, RewardWeights) else weights
    return -(costs @ w)


def team_reward(rewards: np.ndarray) -> np.ndarray:
    """The shared team reward: every agent gets the mean of the agents' rewards ``(N,)``."""
    return np.full_like(rewards, rewards.mean())
