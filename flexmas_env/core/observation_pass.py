"""The compiled observation pass of the step (numba): the only implementation of it.

:func:`observe` computes the observations ``(B, N, D)`` float32 (docs/model.md section 5;
the order of :data:`flexmas_env.core.observations.BOUNDARY_NAMES`, then ``y_1..y_n``),
``alpha`` and ``beta`` of every copy, with a bound check per copy. Its two halves,
:func:`gather_rows` (what the observations need of the agents' rows) and
:func:`observe_copies` (each copy's protocol terms and entries), are also the observation
part of the end of a step (:func:`flexmas_env.core.passes.finish`).

The operands come as records (:mod:`flexmas_env.core.operands`, passed as plain tuples).
Arithmetic is plain IEEE double precision in the order written (no ``fastmath``), cached on
disk (``cache=True``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexmas_env.core.operands import (
    EpisodeState,
    ObservationConstants,
    ObservationOutputs,
    Packed,
)

__all__ = ["observe", "gather_rows", "observe_copies"]


@njit(cache=True)
def observe(buf: np.ndarray, observation: Packed, episode: Packed, observed: Packed) -> None:
    """The observations of every copy.

    ``[signals, alpha, alphad, beta, betad, Hbar beta, references, held commands,
    time since each input's last trigger, time, (profile)]`` with
    ``alpha2 = theta - a theta_d``, ``alpha1 = l alpha2 + y(l)``, ``alphad1 = l thetad +
    yd(l)``, ``alphad2 = thetad`` (6), ``beta = Hbar alpha`` (7), ``betad = Hbar alphad``.

    Parameters
    ----------
    buf : ndarray, shape (N, B, W)
        The simulator's rows.
    observation : ObservationConstants
        The layout, the references, ``Hbar``, ``dt``, the scales and the bound.
    episode : EpisodeState
        The held commands, their trigger times and the clocks (read).
    observed : ObservationOutputs
        Out. ``obs = raw * inv_scale`` (a product costs a third of a division; the
        float32 result is ``raw / scale`` rounded, but for a float64 rounding tie once
        in about 2^29 entries); ``raw`` is written unless it has no rows.
    """
    p = ObservationConstants(*observation)
    e = EpisodeState(*episode)
    o = ObservationOutputs(*observed)
    N, B = buf.shape[0], buf.shape[1]
    gathered = np.empty((B, N, 4 + p.n_sig + p.n_profile))
    gather_rows(buf, p, gathered, 0, B)
    observe_copies(gathered, p, e, o, 0)


@njit(cache=True, inline="always")
def gather_rows(
    buf: np.ndarray, p: ObservationConstants, gathered: np.ndarray, b0: int, b1: int
) -> None:
    """What the observations need of the copies ``b0 <= b < b1`` of every agent's row, agent
    by agent (the rows (N, B, W) in memory order), in the (copy, agent) order of the
    observations: ``gathered[b - b0, i] = [alpha (2), alphad (2), signals, y_1..y_n
    (profile)]`` (6).

    The record's fields are taken once, outside the loops (a field read in a loop costs
    reference counting in the compiled code).
    """
    s, length, ref, n_sig, n_profile = p.s_sig, p.length, p.ref, p.n_sig, p.n_profile
    c_theta, c_thetad, c_ytip, c_ydtip = s + p.i_theta, s + p.i_thetad, s + p.i_ytip, s + p.i_ydtip
    k = 4 + n_sig
    for i in range(buf.shape[0]):
        for b in range(b0, b1):
            q = b - b0
            a2 = buf[i, b, c_theta] - ref[i, 0]
            gathered[q, i, 0] = length[i] * a2 + buf[i, b, c_ytip]
            gathered[q, i, 1] = a2
            gathered[q, i, 2] = length[i] * buf[i, b, c_thetad] + buf[i, b, c_ydtip]
            gathered[q, i, 3] = buf[i, b, c_thetad]
            for j in range(n_sig):
                gathered[q, i, 4 + j] = buf[i, b, s + j]
            for j in range(n_profile):
                gathered[q, i, k + j] = buf[i, b, 1 + j]


@njit(cache=True, inline="always")
def observe_copies(
    gathered: np.ndarray,
    p: ObservationConstants,
    e: EpisodeState,
    o: ObservationOutputs,
    b0: int,
) -> None:
    """:func:`observe` of the copies ``b0 + q`` from their :func:`gather_rows` values
    ``gathered[q]``, copy by copy (the protocol terms need all agents of a copy).

    The records' fields are taken once, outside the loop over the copies (the compiled
    code then holds plain arrays: no reference counting per copy). A copy's ``N x D``
    entries are built in one scratch row and then scaled, rounded to float32 and checked in
    one loop over all of them, then stored: a loop of ``N D`` entries vectorizes where
    ``N`` loops of ``D`` did not (the same operations on each entry, so the same bits).
    No ``reshape`` (numba's takes seconds to compile on a cold cache).
    """
    n_copies, N = gathered.shape[0], gathered.shape[1]
    Hbar, ref, inv_scale, limit = p.Hbar, p.ref, p.inv_scale, p.limit
    held, last_trigger, steps = e.held, e.last_trigger, e.steps
    obs, raw, alpha, beta, inside = o.obs, o.raw, o.alpha, o.beta, o.inside
    n_sig, dt = p.n_sig, p.dt
    want_raw = raw.shape[0] > 0
    D = obs.shape[2]
    n_profile = gathered.shape[2] - 4 - n_sig
    scratch = np.empty((N, 4))  # the protocol terms: beta, betad
    flat = np.empty(N * D)  # the copy's rows, unscaled, one after the other
    rounded = np.empty(N * D, dtype=np.float32)
    scale = np.empty(N * D)  # inv_scale, once per agent
    for i in range(N):
        for k in range(D):
            scale[i * D + k] = inv_scale[k]
    for q in range(n_copies):
        b = b0 + q
        t = steps[b] * dt
        for i in range(N):  # beta, betad = Hbar alpha, Hbar alphad (7); four sums at once
            a0 = a1 = a2 = a3 = 0.0
            for j in range(N):
                h = Hbar[i, j]
                a0 += h * gathered[q, j, 0]
                a1 += h * gathered[q, j, 1]
                a2 += h * gathered[q, j, 2]
                a3 += h * gathered[q, j, 3]
            scratch[i, 0] = a0
            scratch[i, 1] = a1
            scratch[i, 2] = a2
            scratch[i, 3] = a3
        for i in range(N):
            row = flat[i * D : (i + 1) * D]
            for j in range(n_sig):
                row[j] = gathered[q, i, 4 + j]
            k = n_sig
            for c in range(4):
                row[k + c] = gathered[q, i, c]
                row[k + 4 + c] = scratch[i, c]
            k += 8
            h0 = h1 = 0.0  # Hbar beta
            for j in range(N):
                h0 += Hbar[i, j] * scratch[j, 0]
                h1 += Hbar[i, j] * scratch[j, 1]
            row[k] = h0
            row[k + 1] = h1
            k += 2
            row[k] = ref[i, 0]
            row[k + 1] = ref[i, 1]
            row[k + 2] = held[b, i, 0]
            row[k + 3] = held[b, i, 1]
            row[k + 4] = t - last_trigger[b, i, 0]
            row[k + 5] = t - last_trigger[b, i, 1]
            row[k + 6] = t
            k += 7
            for j in range(n_profile):
                row[k + j] = gathered[q, i, 4 + n_sig + j]
            for c in range(2):
                alpha[b, i, c] = gathered[q, i, c]
                beta[b, i, c] = scratch[i, c]
        bad = False  # no branch in the loop: it vectorizes
        for k in range(N * D):
            x = np.float32(flat[k] * scale[k])
            rounded[k] = x
            bad |= not abs(x) <= limit
        inside[b] = not bad
        for i in range(N):
            for k in range(D):
                obs[b, i, k] = rounded[i * D + k]
        if want_raw:
            for i in range(N):
                for k in range(D):
                    raw[b, i, k] = flat[i * D + k]
