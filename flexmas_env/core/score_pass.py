"""The compiled scoring of a step (numba): bounded costs, rewards, margins, bound checks.

:func:`score_copies` is the scoring part of the end of a step
(:func:`flexmas_env.core.passes.finish`): the bounded costs, the rewards, the constraint
margins (8) and the state's bound check (:func:`state_inside`) of every copy;
:func:`margins` and :func:`states_inside` are the margins and the bound check on their own
(the engine's reset and its margins of any ``beta``).

The operands come as records (:mod:`flexmas_env.core.operands`, passed as plain tuples).
Arithmetic is plain IEEE double precision in the order written (no ``fastmath``), cached on
disk (``cache=True``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexmas_env.core.operands import Packed, RateBuffers, ScoreConstants, ScoreOutputs
from flexmas_env.physics.pointwise import _min

__all__ = ["score_copies", "margins", "state_inside", "states_inside"]


@njit(cache=True, inline="always")
def score_copies(
    buf: np.ndarray,
    ntrig: np.ndarray,
    w: RateBuffers,
    s: ScoreConstants,
    beta: np.ndarray,
    out: ScoreOutputs,
    ok: np.ndarray,
    b0: int,
    b1: int,
) -> None:
    """The bounded costs, rewards, constraint margins (8) and state bound check of the
    copies ``b0 <= b < b1``.

    Parameters
    ----------
    buf : ndarray, shape (N, B, W)
        The simulator's rows.
    ntrig : ndarray int64, shape (B, N)
        Triggers per agent (the fourth cost).
    w : RateBuffers
        The trapezoid sums ``acc`` (the step's integrals are ``half_dt acc``) and the
        vibration energy's parts ``pot``, ``kin`` of the current state.
    s : ScoreConstants
    beta : ndarray, shape (B, N, 2)
    out : ScoreOutputs
        Out: the costs ``min(cost, bound)``, the rewards ``-(costs . weights)``, the
        margins ``min(h_hi - beta, beta + h_lo)`` and the violations ``margin <= 0``.
    ok : ndarray bool, shape (B,)
        In: the observations inside their bounds; out: and the state too
        (:func:`state_inside`).
    b0, b1 : int
        The span of copies.

    The records' fields are taken once, outside the loop over the copies (the compiled
    code then holds plain arrays: no reference counting per copy).
    """
    acc, pot, kin = w.acc, w.pot, w.kin
    half_dt, bounds, weights, h_hi, h_lo = s.half_dt, s.bounds, s.weights, s.h_hi, s.h_lo
    n_state, inv_zlim, pot_limit, kin_limit = s.n_state, s.inv_zlim, s.pot_limit, s.kin_limit
    costs, rewards, margin, violation = out.costs, out.rewards, out.margin, out.violation
    for b in range(b0, b1):
        for i in range(acc.shape[0]):
            for c in range(3):
                x = acc[i, b, c] * half_dt
                costs[b, i, c] = x if x <= bounds[i, c] else bounds[i, c]  # np.fmin
            costs[b, i, 3] = np.float64(ntrig[b, i])
            r = 0.0
            for c in range(4):
                r += costs[b, i, c] * weights[c]
            rewards[b, i] = -r
            for m in range(2):
                g = _margin(beta[b, i, m], h_hi[i, m], h_lo[i, m])
                margin[b, i, m] = g
                violation[b, i, m] = g <= 0.0
        if ok[b]:
            ok[b] = state_inside(buf, b, n_state, inv_zlim, pot, kin, pot_limit, kin_limit)


@njit(cache=True, inline="always")
def _margin(beta: float, h_hi: float, h_lo: float) -> float:
    """The constraint margin (8): ``min(h_hi - beta, beta + h_lo)`` (violated at <= 0)."""
    return _min(h_hi - beta, beta + h_lo)


@njit(cache=True)
def margins(beta: np.ndarray, score: Packed, margin: np.ndarray, violation: np.ndarray) -> None:
    """:func:`_margin` of every copy, agent and input: ``beta`` ``(B, N, 2)``, the
    magnitudes ``h_hi``, ``h_lo`` of ``score`` (:class:`ScoreConstants`); out ``margin``
    and ``violation`` (``margin <= 0``) ``(B, N, 2)``."""
    s = ScoreConstants(*score)
    h_hi, h_lo = s.h_hi, s.h_lo
    for b in range(beta.shape[0]):
        for i in range(beta.shape[1]):
            for m in range(2):
                g = _margin(beta[b, i, m], h_hi[i, m], h_lo[i, m])
                margin[b, i, m] = g
                violation[b, i, m] = g <= 0.0


@njit(cache=True, inline="always")
def state_inside(
    buf: np.ndarray,
    b: int,
    n_state: int,
    inv_zlim: np.ndarray,
    pot: np.ndarray,
    kin: np.ndarray,
    pot_limit: np.ndarray,
    kin_limit: np.ndarray,
) -> bool:
    """Whether copy ``b``'s state is finite with ``|z_j| <= 1 / inv_zlim_j`` for every agent.

    ``1/2 q' K q >= 1/2 lambda_min(K) |y|^2`` and ``1/2 sum kv yd^2 >= 1/2 min(kv) |yd|^2``:
    where both energy parts (``pot``, ``kin`` ``(N, B)``) are at most their limits
    (``pot_limit``, ``kin_limit`` ``(N,)``, set from those bounds) no node can be out of
    bounds (theta and thetad are observed and checked there); only the other agents' states
    are checked entry by entry, their ``n_state`` entries (NaN fails). The arguments are
    the :class:`ScoreConstants` fields of their names.
    """
    for i in range(buf.shape[0]):
        if pot[i, b] <= pot_limit[i] and kin[i, b] <= kin_limit[i]:
            continue
        for j in range(n_state):
            if not abs(buf[i, b, j]) * inv_zlim[j] <= 1.0:
                return False
    return True


@njit(cache=True)
def states_inside(
    buf: np.ndarray, score: Packed, pot: np.ndarray, kin: np.ndarray, ok: np.ndarray
) -> None:
    """:func:`state_inside` of every copy: ``ok`` ``(B,)`` is and-ed with it (``score`` a
    :class:`ScoreConstants`, ``pot``, ``kin`` ``(N, B)`` the energy's parts [J])."""
    s = ScoreConstants(*score)
    n_state, inv_zlim, pot_limit, kin_limit = s.n_state, s.inv_zlim, s.pot_limit, s.kin_limit
    for b in range(buf.shape[1]):
        if ok[b]:
            ok[b] = state_inside(buf, b, n_state, inv_zlim, pot, kin, pot_limit, kin_limit)
