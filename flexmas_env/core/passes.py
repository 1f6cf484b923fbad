"""The compiled passes of one engine step (numba): the only implementation of them.

A step of ``B`` copies of ``N`` agents is, apart from the physics' batched matrix
product (NumPy, :meth:`flexmas_env.core.simulator.NetworkSimulator.step`), a handful of
element-wise passes over small ``(B, N, .)`` arrays. Written as NumPy calls they were
about fifty small passes, each paying a call and a trip through memory; here each
phase of the step is one compiled loop over copies and agents:

=======================  ============================================================
:func:`take_actions`     clip the actions, triggers, hold the commands (engine)
:func:`drive`            actuators (backlash, saturation) and the boundary force
                         ``F = u + d + f`` (simulator, before the product)
:func:`cost_rates`       the cost rates ``[alpha1^2, alpha2^2, E_vib]`` and their
                         trapezoid sums (engine, after each product)
:func:`observe`          the observations ``(B, N, D)`` float32, ``alpha``, ``beta``
:func:`finish`           the env step's end: the last physics step's cost rates, the
                         observations, the bounded costs, rewards, margins (8) and
                         bound checks (:func:`_score_copy`), copy by copy
=======================  ============================================================

The scalar pieces (:func:`~flexmas_env.physics.pointwise.backlash`,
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

from flexmas_env.physics.pointwise import _min, _vibration_parts, backlash, paper_nonlinear

__all__ = [
    "take_actions",
    "drive",
    "cost_rates",
    "observe",
    "finish",
    "margins",
    "states_inside",
]


# ---------------------------------------------------------------- the step's passes
@njit(cache=True)
def take_actions(
    actions: np.ndarray,
    action_scale: np.ndarray,
    steps: np.ndarray,
    dt: float,
    held: np.ndarray,
    last_trigger: np.ndarray,
    counts: np.ndarray,
    trig: np.ndarray,
    ntrig: np.ndarray,
) -> int:
    """Clip the actions to [-1, 1], trigger (flag > 0) and hold the commands, in place.

    Parameters
    ----------
    actions : ndarray, shape (B, N, 4)
        ``[command 1, command 2, flag 1, flag 2]`` (any real dtype).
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

    Returns
    -------
    int
        ``-1``, or the flat index ``b N + i`` of the first copy-agent with a non-finite
        action (nothing is written then).
    """
    B, N = actions.shape[0], actions.shape[1]
    for b in range(B):
        for i in range(N):
            for c in range(4):
                a = actions[b, i, c]
                if not (a - a) == 0:  # NaN or inf (integers always pass)
                    return b * N + i
    for b in range(B):
        for i in range(N):
            n = 0
            for m in range(2):
                fire = actions[b, i, 2 + m] > 0.0
                trig[b, i, m] = fire
                if fire:
                    a = min(max(np.float64(actions[b, i, m]), -1.0), 1.0)
                    held[b, i, m] = a * action_scale[i, m]
                    last_trigger[b, i, m] = steps[b] * dt
                    counts[b, i, m] += 1
                    n += 1
            ntrig[b, i] = n
    return -1


@njit(cache=True)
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
) -> None:
    """Actuators and the total boundary force of one physics step, in place; the step
    counts ``steps`` ``(B,)`` (the copies' clocks) advance by one.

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
    """
    B, N = v.shape[0], v.shape[1]
    nd = d.shape[1]
    use_f = f_coef.shape[0] > 0
    use_x = f_extra.shape[1] > 0
    so = s_force + 2
    for i in range(N):
        for b in range(B):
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
    for b in range(B):
        steps[b] += 1


@njit(cache=True)
def cost_rates(
    buf: np.ndarray,
    n_q: int,
    s_sig: int,
    i_xtip: int,
    i_theta: int,
    ref_tip: np.ndarray,
    ref_theta: np.ndarray,
    k_band: np.ndarray,
    k_coef: np.ndarray,
    kv: np.ndarray,
    kv_coef: np.ndarray,
    acc: np.ndarray,
    twice: bool,
    rate: np.ndarray,
    pot: np.ndarray,
    kin: np.ndarray,
) -> None:
    """Cost rates of the current state, added to their trapezoid sums.

    ``rate = [alpha1^2, alpha2^2, E_vib]`` with ``alpha1 = x(l) - a l theta_d``,
    ``alpha2 = theta - a theta_d`` (6) and the vibration energy
    ``E_vib = 1/2 q' K q + 1/2 sum_j kv_j qd_j^2`` (its two parts go to ``pot`` and
    ``kin``), with ``K = sum_f k_coef[f] K_f`` and ``kv = kv_coef kv``.

    Parameters
    ----------
    buf : ndarray, shape (N, B, W)
        The simulator's rows ``[q (n_q), qd (n_q), F (2), signals]``.
    n_q, s_sig, i_xtip, i_theta : int
        Entries per half state, where the signals start, signal indices.
    ref_tip, ref_theta : ndarray, shape (N,)
        ``a l theta_d`` and ``a theta_d``.
    k_band : ndarray, shape (N, n_f, n_q, w + 1)
        Stiffness matrices in band storage (:func:`to_band`).
    k_coef : ndarray, shape (N, B or 1, n_f)
        Their coefficients per copy (or shared).
    kv : ndarray, shape (N, n_q)
        The diagonal of the vibrational kinetic matrix (per unit coefficient).
    kv_coef : ndarray, shape (N, B or 1)
    acc : ndarray, shape (N, B, 3)
        Trapezoid sums: ``rate`` is added once, or twice if ``twice``.
    rate : ndarray, shape (N, B, 3)
        Out.
    pot, kin : ndarray, shape (N, B)
        Out [J].
    """
    for i in range(buf.shape[0]):  # agent by agent: the rows (N, B, W) in memory order
        for b in range(buf.shape[1]):
            _rates_of_row(
                i, b, buf, n_q, s_sig, i_xtip, i_theta, ref_tip, ref_theta, k_band, k_coef,
                kv, kv_coef, acc, twice, rate, pot, kin,
            )


@njit(cache=True, inline="always")
def _rates_of_row(
    i: int,
    b: int,
    buf: np.ndarray,
    n_q: int,
    s_sig: int,
    i_xtip: int,
    i_theta: int,
    ref_tip: np.ndarray,
    ref_theta: np.ndarray,
    k_band: np.ndarray,
    k_coef: np.ndarray,
    kv: np.ndarray,
    kv_coef: np.ndarray,
    acc: np.ndarray,
    twice: bool,
    rate: np.ndarray,
    pot: np.ndarray,
    kin: np.ndarray,
) -> None:
    """:func:`cost_rates` of agent ``i`` in copy ``b``."""
    r0 = buf[i, b, s_sig + i_xtip] - ref_tip[i]
    r1 = buf[i, b, s_sig + i_theta] - ref_theta[i]
    p, k = _vibration_parts(buf, i, b, n_q, k_band, k_coef, kv, kv_coef)
    pot[i, b] = p
    kin[i, b] = k
    rate[i, b, 0] = r0 * r0
    rate[i, b, 1] = r1 * r1
    rate[i, b, 2] = p + k
    for c in range(3):
        acc[i, b, c] += rate[i, b, c]
        if twice:
            acc[i, b, c] += rate[i, b, c]


@njit(cache=True)
def observe(
    buf: np.ndarray,
    n_q: int,
    s_sig: int,
    sig: np.ndarray,
    length: np.ndarray,
    ref: np.ndarray,
    Hbar: np.ndarray,
    held: np.ndarray,
    last_trigger: np.ndarray,
    steps: np.ndarray,
    dt: float,
    n_profile: int,
    inv_scale: np.ndarray,
    limit: float,
    obs: np.ndarray,
    raw: np.ndarray,
    alpha: np.ndarray,
    beta: np.ndarray,
    inside: np.ndarray,
) -> None:
    """The observations of every copy (docs/model.md section 5; the order of
    :data:`flexmas_env.core.observations.BOUNDARY_NAMES`, then ``y_1..y_n``).

    ``[signals, alpha, alphad, beta, betad, Hbar beta, references, held commands,
    time since each input's last trigger, time, (profile)]`` with
    ``alpha2 = theta - a theta_d``, ``alpha1 = l alpha2 + y(l)``, ``alphad1 = l thetad +
    yd(l)``, ``alphad2 = thetad`` (6), ``beta = Hbar alpha`` (7), ``betad = Hbar alphad``.

    Parameters
    ----------
    buf : ndarray, shape (N, B, W)
        The simulator's rows.
    n_q, s_sig : int
        Entries per half state; where the signals start in a row.
    sig : ndarray, shape (5,) int
        Signal indices of ``theta, thetad, y(l), yd(l)`` and the number of signals.
    length : ndarray, shape (N,)
        Link lengths [m].
    ref : ndarray, shape (N, 2)
        ``[a theta_d, a l theta_d]``.
    Hbar : ndarray, shape (N, N)
    held, last_trigger : ndarray, shape (B, N, 2)
    steps : ndarray int64, shape (B,)
        Step counts: the time of copy ``b`` is ``steps[b] * dt`` [s].
    dt : float
    n_profile : int
        Deflections ``y_1..y_n`` appended (profile mode) or 0.
    inv_scale : ndarray, shape (D,)
        ``obs = raw * inv_scale``, ``inv_scale = 1 / scale`` (a product costs a third
        of a division; the float32 result is ``raw / scale`` rounded, but for a
        float64 rounding tie once in about 2^29 entries).
    limit : float
        An observation inside its bounds has ``|obs| <= limit``.
    obs : ndarray float32, shape (B, N, D)
        Out: the scaled observations.
    raw : ndarray float64, shape (B, N, D) or (0, N, D)
        Out, unless it has no rows: the raw observations [SI units].
    alpha, beta : ndarray, shape (B, N, 2)
        Out: the tracking errors and what the protocol delivers.
    inside : ndarray bool, shape (B,)
        Out: every observation of the copy finite and ``|obs| <= limit``.
    """
    N, B = buf.shape[0], buf.shape[1]
    gathered = np.empty((B, N, 4 + sig[4] + n_profile))
    for i in range(N):
        for b in range(B):
            _gather_row(i, b, buf, s_sig, sig, length, ref, n_profile, gathered)
    scratch = np.empty((N, 8 + obs.shape[2]))
    for b in range(B):
        _observe_copy(
            b, gathered, sig[4], ref, Hbar, held, last_trigger, steps, dt, inv_scale, limit,
            obs, raw, alpha, beta, inside, scratch,
        )


@njit(cache=True, inline="always")
def _gather_row(
    i: int,
    b: int,
    buf: np.ndarray,
    s_sig: int,
    sig: np.ndarray,
    length: np.ndarray,
    ref: np.ndarray,
    n_profile: int,
    gathered: np.ndarray,
) -> None:
    """What the observations need of agent ``i``'s row in copy ``b``, in the (copy, agent)
    order of the observations: ``gathered[b, i] = [alpha (2), alphad (2), signals,
    y_1..y_n (profile)]`` (6)."""
    a2 = buf[i, b, s_sig + sig[0]] - ref[i, 0]
    gathered[b, i, 0] = length[i] * a2 + buf[i, b, s_sig + sig[2]]
    gathered[b, i, 1] = a2
    gathered[b, i, 2] = length[i] * buf[i, b, s_sig + sig[1]] + buf[i, b, s_sig + sig[3]]
    gathered[b, i, 3] = buf[i, b, s_sig + sig[1]]
    for j in range(sig[4]):
        gathered[b, i, 4 + j] = buf[i, b, s_sig + j]
    k = 4 + sig[4]
    for j in range(n_profile):
        gathered[b, i, k + j] = buf[i, b, 1 + j]


@njit(cache=True, inline="always")
def _observe_copy(
    b: int,
    gathered: np.ndarray,
    n_sig: int,
    ref: np.ndarray,
    Hbar: np.ndarray,
    held: np.ndarray,
    last_trigger: np.ndarray,
    steps: np.ndarray,
    dt: float,
    inv_scale: np.ndarray,
    limit: float,
    obs: np.ndarray,
    raw: np.ndarray,
    alpha: np.ndarray,
    beta: np.ndarray,
    inside: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """:func:`observe` of copy ``b`` from its :func:`_gather_row` values (``scratch``:
    ``(N, 8 + D)``, the protocol terms and one row)."""
    N = gathered.shape[1]
    want_raw = raw.shape[0] > 0
    t = steps[b] * dt
    for i in range(N):  # beta, betad = Hbar alpha, Hbar alphad (7); four sums at once
        a0 = a1 = a2 = a3 = 0.0
        for j in range(N):
            h = Hbar[i, j]
            a0 += h * gathered[b, j, 0]
            a1 += h * gathered[b, j, 1]
            a2 += h * gathered[b, j, 2]
            a3 += h * gathered[b, j, 3]
        scratch[i, 0] = a0
        scratch[i, 1] = a1
        scratch[i, 2] = a2
        scratch[i, 3] = a3
    ok = True
    D = obs.shape[2]
    n_profile = gathered.shape[2] - 4 - n_sig
    for i in range(N):
        row = scratch[i, 8:]
        for j in range(n_sig):
            row[j] = gathered[b, i, 4 + j]
        k = n_sig
        for c in range(4):
            row[k + c] = gathered[b, i, c]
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
            row[k + j] = gathered[b, i, 4 + n_sig + j]
        for k in range(D):
            x = np.float32(row[k] * inv_scale[k])
            obs[b, i, k] = x
            if not abs(x) <= limit:
                ok = False
            if want_raw:
                raw[b, i, k] = row[k]
        for c in range(2):
            alpha[b, i, c] = gathered[b, i, c]
            beta[b, i, c] = scratch[i, c]
    inside[b] = ok


@njit(cache=True, inline="always")
def _score_copy(
    b: int,
    acc: np.ndarray,
    half_dt: float,
    bounds: np.ndarray,
    ntrig: np.ndarray,
    weights: np.ndarray,
    beta: np.ndarray,
    h_hi: np.ndarray,
    h_lo: np.ndarray,
    pot: np.ndarray,
    kin: np.ndarray,
    pot_limit: np.ndarray,
    kin_limit: np.ndarray,
    buf: np.ndarray,
    n_state: int,
    inv_zlim: np.ndarray,
    costs: np.ndarray,
    rewards: np.ndarray,
    margin: np.ndarray,
    violation: np.ndarray,
    ok: np.ndarray,
) -> None:
    """Copy ``b``'s bounded costs, rewards, constraint margins (8) and state bound check.

    Parameters
    ----------
    acc : ndarray, shape (N, B, 3)
        Trapezoid sums of the cost rates; the step's integrals are ``half_dt acc``.
    half_dt : float
        ``dt / 2`` [s].
    bounds : ndarray, shape (N, 3)
        Per-step bounds of the physical costs (``min(cost, bound)``; NaN is the bound).
    ntrig : ndarray int64, shape (B, N)
        Triggers per agent (the fourth cost).
    weights : ndarray, shape (4,)
        Reward weights: ``reward = -(costs . weights)``.
    beta : ndarray, shape (B, N, 2)
    h_hi, h_lo : ndarray, shape (N, 2)
        Constraint magnitudes: ``margin = min(h_hi - beta, beta + h_lo)``, violated at
        ``margin <= 0``.
    pot, kin : ndarray, shape (N, B)
        The vibration energy's parts [J]: where both are below their limits
        (``pot_limit``, ``kin_limit``, (N,)) no node can be out of bounds; otherwise
        every state entry of the copy is checked against ``1 / inv_zlim``.
    buf : ndarray, shape (N, B, W)
    n_state : int
    inv_zlim : ndarray, shape (n_state,)
    costs : ndarray, shape (B, N, 4)
        Out: ``[alpha1, alpha2, vibration, triggers]`` costs of the step.
    rewards : ndarray, shape (B, N)
        Out.
    margin : ndarray, shape (B, N, 2)
        Out.
    violation : ndarray bool, shape (B, N, 2)
        Out.
    ok : ndarray bool, shape (B,)
        In: the observations inside their bounds; out: and the state too.
    """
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
        ok[b] = _state_inside(buf, b, n_state, inv_zlim, pot, kin, pot_limit, kin_limit)


@njit(cache=True, inline="always")
def _margin(beta: float, h_hi: float, h_lo: float) -> float:
    """The constraint margin (8): ``min(h_hi - beta, beta + h_lo)`` (violated at <= 0)."""
    return _min(h_hi - beta, beta + h_lo)


@njit(cache=True)
def margins(
    beta: np.ndarray, h_hi: np.ndarray, h_lo: np.ndarray, margin: np.ndarray, violation: np.ndarray
) -> None:
    """:func:`_margin` of every copy, agent and input: ``beta`` ``(B, N, 2)``, ``h_hi``,
    ``h_lo`` ``(N, 2)``; out ``margin`` and ``violation`` (``margin <= 0``) ``(B, N, 2)``."""
    for b in range(beta.shape[0]):
        for i in range(beta.shape[1]):
            for m in range(2):
                g = _margin(beta[b, i, m], h_hi[i, m], h_lo[i, m])
                margin[b, i, m] = g
                violation[b, i, m] = g <= 0.0


@njit(cache=True, inline="always")
def _state_inside(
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
    where both energy parts are at most their limits (``(N,)``, set from those bounds)
    no node can be out of bounds (theta and thetad are observed and checked there); only
    the other agents' states are checked entry by entry (NaN fails).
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
    buf: np.ndarray,
    n_state: int,
    inv_zlim: np.ndarray,
    pot: np.ndarray,
    kin: np.ndarray,
    pot_limit: np.ndarray,
    kin_limit: np.ndarray,
    ok: np.ndarray,
) -> None:
    """:func:`_state_inside` of every copy: ``ok`` ``(B,)`` is and-ed with it."""
    for b in range(buf.shape[1]):
        if ok[b]:
            ok[b] = _state_inside(buf, b, n_state, inv_zlim, pot, kin, pot_limit, kin_limit)


@njit(cache=True)
def finish(
    buf: np.ndarray,
    n_q: int,
    s_sig: int,
    i_xtip: int,
    i_theta: int,
    ref_tip: np.ndarray,
    ref_theta: np.ndarray,
    k_band: np.ndarray,
    k_coef: np.ndarray,
    kv: np.ndarray,
    kv_coef: np.ndarray,
    acc: np.ndarray,
    rate: np.ndarray,
    pot: np.ndarray,
    kin: np.ndarray,
    sig: np.ndarray,
    length: np.ndarray,
    ref: np.ndarray,
    Hbar: np.ndarray,
    held: np.ndarray,
    last_trigger: np.ndarray,
    steps: np.ndarray,
    dt: float,
    n_profile: int,
    inv_scale: np.ndarray,
    limit: float,
    obs: np.ndarray,
    alpha: np.ndarray,
    beta: np.ndarray,
    half_dt: float,
    bounds: np.ndarray,
    ntrig: np.ndarray,
    weights: np.ndarray,
    h_hi: np.ndarray,
    h_lo: np.ndarray,
    pot_limit: np.ndarray,
    kin_limit: np.ndarray,
    inv_zlim: np.ndarray,
    costs: np.ndarray,
    rewards: np.ndarray,
    margin: np.ndarray,
    violation: np.ndarray,
    ok: np.ndarray,
    cycles: np.ndarray,
) -> int:
    """The end of an env step: :func:`cost_rates` of the last physics step (added once),
    :func:`observe` (no raw observations) and :func:`_score_copy`, whose arguments these are;
    ``cycles`` ``(B,)`` (the env steps of each copy's episode) is incremented.

    The rows are read agent by agent (their order in memory), then the observations and
    scores are written copy by copy (the protocol terms need all agents of a copy).

    Returns
    -------
    int
        Bit 0: some copy is not ``ok``; bit 1: some constraint is violated.

    Long for its argument list (the operands of its three parts, one per line: numba takes arrays,
    not objects); the code is about 30 lines.
    """
    N, B = buf.shape[0], buf.shape[1]
    n_sig = sig[4]
    gathered = np.empty((B, N, 4 + n_sig + n_profile))
    for i in range(N):  # agent by agent: the rows (N, B, W) in memory order
        for b in range(B):
            _rates_of_row(
                i, b, buf, n_q, s_sig, i_xtip, i_theta, ref_tip, ref_theta, k_band, k_coef,
                kv, kv_coef, acc, False, rate, pot, kin,
            )
            _gather_row(i, b, buf, s_sig, sig, length, ref, n_profile, gathered)
    raw = np.empty((0, N, obs.shape[2]))
    scratch = np.empty((N, 8 + obs.shape[2]))
    n_state = 2 * n_q
    for b in range(B):  # copy by copy: the protocol terms need all its agents
        _observe_copy(
            b, gathered, n_sig, ref, Hbar, held, last_trigger, steps, dt, inv_scale, limit,
            obs, raw, alpha, beta, ok, scratch,
        )
        _score_copy(
            b, acc, half_dt, bounds, ntrig, weights, beta, h_hi, h_lo, pot, kin, pot_limit,
            kin_limit, buf, n_state, inv_zlim, costs, rewards, margin, violation, ok,
        )
    flags = 0
    for b in range(B):
        cycles[b] += 1
        if not ok[b]:
            flags |= 1
        for i in range(N):
            if violation[b, i, 0] or violation[b, i, 1]:
                flags |= 2
    return flags
