"""The compiled passes of one engine step (numba): the only implementation of them.

A step of ``B`` copies of ``N`` agents is, apart from the physics' batched matrix
product (NumPy, :meth:`flexmas_env.core.simulator.NetworkSimulator.step`), a handful of
element-wise passes over small ``(B, N, .)`` arrays. Written as NumPy calls they were
about fifty small passes, each paying a call and a trip through memory; here each
phase of the step is one compiled loop over copies and agents:

=======================  ============================================================
:func:`check_actions`    refuse NaN and inf before anything changes (engine)
:func:`hold_actions`     clip the actions, triggers, hold the commands (engine)
:func:`drive`            actuators (backlash, saturation) and the boundary force
                         ``F = u + d + f`` (simulator, before the product)
:func:`cost_rates`       the cost rates ``[alpha1^2, alpha2^2, E_vib]`` and their
                         trapezoid sums (engine, after each product)
:func:`finish`           the env step's end: the last physics step's cost rates, the
                         observations (:mod:`.observation_pass`), the bounded costs,
                         rewards, margins (8) and bound checks (:mod:`.score_pass`),
                         copy by copy
=======================  ============================================================

The engine's passes take their operands as records (:mod:`flexmas_env.core.operands`:
the plant's constants, the episode's state, the score's constants, the outputs; passed
as plain tuples, see there). The scalar pieces
(:func:`~flexmas_env.physics.pointwise.backlash`,
:func:`~flexmas_env.physics.pointwise.paper_nonlinear`,
:func:`~flexmas_env.physics.pointwise.band_quad`)
live in :mod:`flexmas_env.physics.pointwise`, which the modules of their concepts call too
(:mod:`flexmas_env.physics.actuator`, :mod:`flexmas_env.physics.disturbances`,
:mod:`flexmas_env.physics.energies`): one implementation.

Arithmetic is plain IEEE double precision in the order written (no ``fastmath``): a
copy's values do not depend on ``B`` or on the other copies, so batched and single
runs agree bit for bit. Compiled code is cached on disk (``cache=True``): the first
import on a machine compiles it (measured by ``benchmarks/bench.py``), later
processes load it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexmas_env.core.observation_pass import gather_rows, observe_copies
from flexmas_env.core.operands import (
    EpisodeState,
    ObservationConstants,
    ObservationOutputs,
    Packed,
    RateBuffers,
    RateConstants,
    ScoreConstants,
    ScoreOutputs,
)
from flexmas_env.core.score_pass import score_copies
from flexmas_env.physics.energies import VibrationOperands
from flexmas_env.physics.pointwise import _vibration_parts, backlash, paper_nonlinear

__all__ = [
    "check_actions",
    "hold_actions",
    "drive",
    "cost_rates",
    "finish",
]


# ---------------------------------------------------------------- the step's passes
@njit(cache=True, nogil=True)
def check_actions(actions: np.ndarray) -> int:
    """The first copy-agent with a non-finite action, or ``-1``.

    Parameters
    ----------
    actions : ndarray, shape (B, N, 4)
        ``[command 1, command 2, flag 1, flag 2]`` (any real dtype).

    Returns
    -------
    int
        ``-1``, or the flat index ``b N + i`` of the first copy-agent with NaN or inf.
    """
    B, N = actions.shape[0], actions.shape[1]
    for b in range(B):
        bad = False
        for i in range(N):
            for c in range(4):
                a = actions[b, i, c]
                bad |= not (a - a) == 0  # NaN or inf (integers always pass)
        if bad:
            for i in range(N):
                for c in range(4):
                    a = actions[b, i, c]
                    if not (a - a) == 0:
                        return b * N + i
    return -1


@njit(cache=True, nogil=True)
def hold_actions(
    actions: np.ndarray,
    action_scale: np.ndarray,
    steps: np.ndarray,
    dt: float,
    held: np.ndarray,
    last_trigger: np.ndarray,
    counts: np.ndarray,
    trig: np.ndarray,
    ntrig: np.ndarray,
    b0: int,
    b1: int,
) -> None:
    """Clip the actions of the copies ``b0 <= b < b1`` to [-1, 1], trigger (flag > 0) and
    hold the commands, in place (the actions were checked: :func:`check_actions`).

    Parameters
    ----------
    actions : ndarray, shape (B, N, 4)
        ``[command 1, command 2, flag 1, flag 2]`` (any real dtype), finite.
    action_scale : ndarray, shape (N, 2)
        Command per unit action [N, N m].
    steps : ndarray int64, shape (B,)
        Each copy's step count: its time is ``steps * dt`` [s] (the trigger times).
    dt : float
        The physics step [s].
    held, last_trigger : ndarray float64, shape (B, N, 2)
        Updated where triggered.
    counts : ndarray int64, shape (B, N, 2)
        Trigger counts, incremented.
    trig : ndarray bool, shape (B, N, 2)
        Out: the triggers.
    ntrig : ndarray int64, shape (B, N)
        Out: triggers per agent (the trigger cost).
    b0, b1 : int
        The span of copies (:mod:`flexmas_env.core.threads`).
    """
    N = actions.shape[1]
    # Without branches: the flags are not predictable. ``x if fire else y`` with a load
    # as ``y`` compiles to a branch (LLVM turns such a select into a jump), which
    # mispredicts on random flags (docs/performance.md, "Where a step goes"); the value is
    # picked from a pair by the flag instead.
    held_pick = np.empty(2)  # [kept, new]
    time_pick = np.empty(2)
    for b in range(b0, b1):
        time_pick[1] = steps[b] * dt
        for i in range(N):
            n = np.int64(0)
            for m in range(2):
                fire = actions[b, i, 2 + m] > 0.0
                f = np.int64(fire)
                held_pick[0] = held[b, i, m]
                held_pick[1] = (
                    min(max(np.float64(actions[b, i, m]), -1.0), 1.0) * action_scale[i, m]
                )
                time_pick[0] = last_trigger[b, i, m]
                trig[b, i, m] = fire
                held[b, i, m] = held_pick[f]
                last_trigger[b, i, m] = time_pick[f]
                counts[b, i, m] += f
                n += f
            ntrig[b, i] = n


@njit(cache=True, nogil=True)
def drive(
    v: np.ndarray,
    tau: np.ndarray,
    act: np.ndarray,
    nonlinear: bool,
    d: np.ndarray,
    f_coef: np.ndarray,
    f_extra: np.ndarray,
    buf: np.ndarray,
    s_force: int,
    sig: np.ndarray,
    u: np.ndarray,
    steps: np.ndarray,
    b0: int,
    b1: int,
) -> None:
    """Actuators and the total boundary force of one physics step of the copies
    ``b0 <= b < b1``, in place; their step counts ``steps`` ``(B,)`` (the copies' clocks)
    advance by one.

    Parameters
    ----------
    v : ndarray, shape (B, N, 2)
        Held commands.
    tau : ndarray, shape (B, N, 2)
        Backlash outputs (updated; ``tau = v`` without ``nonlinear``).
    act : ndarray, shape (5, N, 2)
        ``p, Br, Bl, uL, uR`` per agent and input.
    nonlinear : bool
        Backlash and saturation on; otherwise ``u = v``.
    d : ndarray, shape (N, B or 1 or 0, 2)
        The disturbance over the step (one row shared by all copies, or none: 0).
    f_coef : ndarray, shape (N, 2) or (0, 2)
        Coefficients of :func:`paper_nonlinear` (none: 0 rows).
    f_extra : ndarray, shape (N, B, 2) or (N, 0, 2)
        Any other nonlinear force, already evaluated (none: 0 copies).
    buf : ndarray, shape (N, B, W)
        The simulator's rows; ``F`` goes to ``buf[..., s_force:s_force + 2]``.
    sig : ndarray, shape (4,) int
        Signal indices of ``x(l), xd(l), theta, thetad``.
    u : ndarray, shape (B, N, 2)
        Out: actuator outputs.
    steps : ndarray int64, shape (B,)
        Incremented.
    b0, b1 : int
        The span of copies (:mod:`flexmas_env.core.threads`).
    """
    N = v.shape[1]
    nd = d.shape[1]
    use_f = f_coef.shape[0] > 0
    use_x = f_extra.shape[1] > 0
    so = s_force + 2
    for i in range(N):
        for b in range(b0, b1):
            if use_f:
                f1, f2 = paper_nonlinear(
                    buf[i, b, so + sig[0]],
                    buf[i, b, so + sig[1]],
                    buf[i, b, so + sig[2]],
                    buf[i, b, so + sig[3]],
                    f_coef[i, 0],
                    f_coef[i, 1],
                )
            for m in range(2):
                if nonlinear:
                    t, out = backlash(
                        tau[b, i, m], v[b, i, m], act[0, i, m], act[1, i, m], act[2, i, m],
                        act[3, i, m], act[4, i, m],
                    )
                else:
                    t = out = v[b, i, m]
                tau[b, i, m] = t
                u[b, i, m] = out
                F = out
                if nd > 0:
                    F += d[i, b if nd > 1 else 0, m]
                if use_f:
                    F += f1 if m == 0 else f2
                elif use_x:
                    F += f_extra[i, b, m]
                buf[i, b, s_force + m] = F
    for b in range(b0, b1):
        steps[b] += 1


@njit(cache=True, nogil=True)
def cost_rates(
    buf: np.ndarray,
    rates: Packed,
    vib: Packed,
    work: Packed,
    start: np.ndarray,
    twice: bool,
    b0: int,
    b1: int,
) -> None:
    """Cost rates of the copies ``b0 <= b < b1``, added to their trapezoid sums.

    ``rate = [alpha1^2, alpha2^2, E_vib]`` with ``alpha1 = x(l) - a l theta_d``,
    ``alpha2 = theta - a theta_d`` (6) and the vibration energy
    ``E_vib = 1/2 q' K q + 1/2 sum_j kv_j qd_j^2`` (its two parts go to ``pot`` and
    ``kin``), with ``K = sum_f k_coef[f] K_f`` and ``kv = kv_coef kv``.

    Parameters
    ----------
    buf : ndarray, shape (N, B, W)
        The simulator's rows ``[q (n_q), qd (n_q), F (2), signals]``.
    rates : RateConstants
        The layout and the references.
    vib : VibrationOperands
        The stiffness matrices (banded) and the kinetic diagonal, and their coefficients.
    work : RateBuffers
        Out ``rate``, ``pot``, ``kin``, and the trapezoid sums ``acc = start + rate``, or
        ``(start + rate) + rate`` if ``twice``.
    start : ndarray, shape (N, B, 3)
        What the sums start from: ``acc`` itself, or the previous sample's rates at the
        first physics step of an env step (it may be ``work.rate``: each entry is read
        before it is written).
    b0, b1 : int
        The span of copies (:mod:`flexmas_env.core.threads`).
    """
    r, v, w = RateConstants(*rates), VibrationOperands(*vib), RateBuffers(*work)
    _rates_of_rows(buf, r, v, w, start, twice, b0, b1)


@njit(cache=True, inline="always")
def _rates_of_rows(
    buf: np.ndarray,
    r: RateConstants,
    v: VibrationOperands,
    w: RateBuffers,
    start: np.ndarray,
    twice: bool,
    b0: int,
    b1: int,
) -> None:
    """:func:`cost_rates` on the records, agent by agent (the rows (N, B, W) in memory order).

    The records' fields are taken once, outside the loops (a field read in a loop costs
    reference counting in the compiled code).
    """
    n_q, c_xtip, c_theta, ref = r.n_q, r.s_sig + r.i_xtip, r.s_sig + r.i_theta, r.ref
    k_band, k_coef, kv, kv_coef = v.k_band, v.k_coef, v.kv, v.kv_coef
    acc, rate, pot, kin = w.acc, w.rate, w.pot, w.kin
    for i in range(buf.shape[0]):
        for b in range(b0, b1):
            r0 = buf[i, b, c_xtip] - ref[i, 1]
            r1 = buf[i, b, c_theta] - ref[i, 0]
            e_pot, e_kin = _vibration_parts(buf, i, b, n_q, k_band, k_coef, kv, kv_coef)
            s0, s1, s2 = start[i, b, 0], start[i, b, 1], start[i, b, 2]  # before `rate`
            pot[i, b] = e_pot
            kin[i, b] = e_kin
            rate[i, b, 0] = r0 * r0
            rate[i, b, 1] = r1 * r1
            rate[i, b, 2] = e_pot + e_kin
            a0, a1, a2 = s0 + rate[i, b, 0], s1 + rate[i, b, 1], s2 + rate[i, b, 2]
            if twice:
                a0 += rate[i, b, 0]
                a1 += rate[i, b, 1]
                a2 += rate[i, b, 2]
            acc[i, b, 0] = a0
            acc[i, b, 1] = a1
            acc[i, b, 2] = a2


@njit(cache=True, nogil=True)
def finish(
    buf: np.ndarray,
    ntrig: np.ndarray,
    rates: Packed,
    observation: Packed,
    vib: Packed,
    work: Packed,
    start: np.ndarray,
    episode: Packed,
    score: Packed,
    observed: Packed,
    scores: Packed,
    cycles: np.ndarray,
    b0: int,
    b1: int,
) -> int:
    """The end of an env step of the copies ``b0 <= b < b1``: :func:`cost_rates` of the
    last physics step (added once), the observations
    (:func:`~flexmas_env.core.observation_pass.observe`, no raw observations) and the
    scores (:func:`~flexmas_env.core.score_pass.score_copies`); ``cycles`` ``(B,)`` (the
    env steps of each copy's episode) is incremented.

    The rows are read agent by agent (their order in memory: the cost rates, then what the
    observations need), then the observations and scores are written copy by copy (the
    protocol terms need all agents of a copy).

    Parameters
    ----------
    buf : ndarray, shape (N, B, W)
        The simulator's rows.
    ntrig : ndarray int64, shape (B, N)
        Triggers per agent (the fourth cost).
    rates : RateConstants
    observation : ObservationConstants
    vib : VibrationOperands
    work : RateBuffers
        The trapezoid sums, the rates of the last sample (out) and the energy's parts.
    start : ndarray, shape (N, B, 3)
        What the trapezoid sums start from (:func:`cost_rates`).
    episode : EpisodeState
    score : ScoreConstants
    observed : ObservationOutputs
        Out (``raw`` without rows; ``inside`` and-ed with the state's bound check).
    scores : ScoreOutputs
        Out.
    cycles : ndarray int64, shape (B,)
    b0, b1 : int
        The span of copies (:mod:`flexmas_env.core.threads`); only its rows of the outputs
        are written.

    Returns
    -------
    int
        Bit 0: some copy of the span is not ``ok``; bit 1: some constraint is violated.
    """
    r = RateConstants(*rates)
    p = ObservationConstants(*observation)
    v = VibrationOperands(*vib)
    w = RateBuffers(*work)
    e = EpisodeState(*episode)
    s = ScoreConstants(*score)
    o = ObservationOutputs(*observed)
    out = ScoreOutputs(*scores)
    N = buf.shape[0]
    _rates_of_rows(buf, r, v, w, start, False, b0, b1)  # agent by agent: rows in memory order
    gathered = np.empty((b1 - b0, N, 4 + p.n_sig + p.n_profile))
    gather_rows(buf, p, gathered, b0, b1)
    observe_copies(gathered, p, e, o, b0)  # copy by copy: the protocol terms need all agents
    ok = o.inside
    score_copies(buf, ntrig, w, s, o.beta, out, ok, b0, b1)
    flags = 0
    violation = out.violation
    for b in range(b0, b1):
        cycles[b] += 1
        if not ok[b]:
            flags |= 1
        for i in range(N):
            if violation[b, i, 0] or violation[b, i, 1]:
                flags |= 2
    return flags
