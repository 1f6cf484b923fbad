"""Compiled kernels of the reference controller: the command law, the adaptive laws, the hold.

The controller's arithmetic per sample, over ``M = B * N`` rows (row ``r = b * N + i``),
each input ``m`` in ``0, 1``: one loop over the rows instead of some forty small NumPy
calls. Every kernel is elementwise over the rows: a batch equals ``B`` single controllers
bit for bit.

The three transcendental functions (``cos`` of the barrier, ``exp`` of the RBF
features, ``expm1`` of the leakage) stay NumPy ufunc calls between the kernels
(:class:`flexmas_env.reference.law.CommandLaw` makes them), because NumPy's
vectorized ``exp``/``cos``/``expm1`` and the C library's differ in the last bit
for a few percent of the arguments, and the published closed-loop runs
(``results/paper``: Table 1's faithful counts move by several percent for a
one-ulp change) were computed with NumPy's. For the same reason every sum here
is evaluated in the order NumPy evaluated it before the kernels existed:

* the per-agent linear map of the observation (:func:`linear_map`): eight
  accumulators over the observation columns ``k mod 8`` with fused
  multiply-adds, combined pairwise (lane ``j`` with ``j + 4``, then ``j + 2``,
  then ``j + 1``), the columns from ``8 * (D // 8)`` on added one by one with
  fused multiply-adds: the order of the BLAS matrix-vector product
  (OpenBLAS's ``dgemv`` kernel) that ``np.matmul`` ran, on the reference
  machine;
* the squared distance of a network input to an RBF centre: two accumulators
  over the five coordinates (``((d0^2 + d2^2) + d4^2) + (d1^2 + d3^2)``), the
  order of ``np.einsum`` on NumPy's baseline (two-lane) vectors;
* the sum ``What . Phi + Dhat s / (|s| + phi)`` over the ``P + 1`` entries:
  NumPy's pairwise summation (:func:`pairwise_sum`).

Times: a copy's clock is its agent 1's ``time`` entry; ``phi(t)`` and ``varrho(t)`` are
``max(exp(-rate t), floor)`` with the C library's ``exp`` (Python's ``math.exp``), equal to
:meth:`flexmas_env.reference.gains.ControllerGains.phi` / ``varrho`` bit for bit. Compiled
once per machine (``cache=True``, in ``__pycache__``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple, cast

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = [
    "LawConstants",
    "FrontBuffers",
    "LawBuffers",
    "HoldArrays",
    "TriggerInputs",
    "fma",
    "pairwise_sum",
    "pairwise_dot",
    "linear_plan",
    "linear_map",
    "law_front",
    "law_finish",
    "law_advance",
    "hold_and_act",
    "paper_trigger_step",
    "paper_controller_tail",
]

# Every kernel is compiled with cache=True (once per machine), nogil and error_model="numpy"
# (a float division by 0 gives inf/nan as in NumPy, not Python's ZeroDivisionError).

#: Accumulators of the linear map (:func:`linear_map`).
_LANES = 8

#: A record as the plain tuple of its fields, the form the kernels take and name again on
#: entry (``c = LawConstants(*law)``): numba types a named tuple at every call by encoding
#: its names (about 0.3 us + 0.04 us per field), a plain tuple by a cached fingerprint.
Packed = tuple[Any, ...]


class LawConstants(NamedTuple):
    """The command law's constants (built once by :class:`~flexmas_env.reference.law.CommandLaw`).

    Attributes
    ----------
    obs_scale : ndarray, shape (D,)
        ``raw = obs * obs_scale``.
    n_agents : int
        Agents per copy ``N`` (row ``r = b N + i``).
    Mlin, plan : ndarray, shapes (N, 16, D) and int64 (16, 1 + C)
        Per-agent linear maps and their :func:`linear_plan`; or per row ``(M, 16, D)``
        (per-copy gains, :meth:`CommandLaw.set_copy_knobs`; the same plan).
    i_beta, i_time : int
        Columns of ``beta1`` (``beta2`` follows) and of ``time``.
    c_hi, c_lo : ndarray, shape (N, 2)
        ``pi / (2 h^2)`` of the barrier's upper / lower branch.
    arg_max : float
        Cap of the barrier's argument.
    vfac : ndarray, shape (2,)
        ``1 / S`` of the command coordinate (0: no command input).
    CsT, neg_inv_b2 : ndarray, shapes (2, 5, P) and (2, P)
        Scaled RBF centres (coordinate before node) and ``-1 / b^2``.
    neg_rate_dt : ndarray, shape (N, 2, 2)
        ``-[sigma, varpi] T``.
    decay_rate, phi_floor, varrho_floor : float
        ``phi(t) = max(exp(-decay_rate t), phi_floor)``, ``varrho`` likewise.

    The RBF node mask (the features' padding) and ``neg_rate_dt`` are what the later
    steps read (:func:`law_finish`, :func:`law_advance`); they take them on their own.
    """

    obs_scale: np.ndarray
    n_agents: int
    Mlin: np.ndarray
    plan: np.ndarray
    i_beta: int
    i_time: int
    c_hi: np.ndarray
    c_lo: np.ndarray
    arg_max: float
    vfac: np.ndarray
    CsT: np.ndarray
    neg_inv_b2: np.ndarray
    neg_rate_dt: np.ndarray
    decay_rate: float
    phi_floor: float
    varrho_floor: float


class FrontBuffers(NamedTuple):
    """What :func:`law_front` reads (``v_prev``) and writes, ``M = B N`` rows (built per
    allocation; the arrays of :class:`LawBuffers` of the same names): ``v_prev`` (M, 2)
    ``v_{k-1}``; ``lin`` (M, 16) the linear map (rows 4-13, ``Xbar / S``, get
    ``v_{k-1} / S`` in their command slots 8 and 13); ``arg`` (M, 2) the barrier's argument
    ``min(c beta^2, arg_max)`` (cos it next); ``d2`` (M, 2, P) ``-|Xbar / S - C|^2 / b^2``
    (exp it next); ``z`` (M, 2, 2) ``-[sigma, varpi] T varrho(t)`` (expm1 it next);
    ``t_copy`` (B,) each copy's time [s]; ``phi_row`` (M,) ``phi(t)`` of each row's copy."""

    v_prev: np.ndarray
    lin: np.ndarray
    arg: np.ndarray
    d2: np.ndarray
    z: np.ndarray
    t_copy: np.ndarray
    phi_row: np.ndarray


class LawBuffers(NamedTuple):
    """The command law's state and what the rest of a sample reads and writes after the front
    (:func:`law_finish`, :func:`law_advance`), ``M = B N`` rows (built per allocation):
    ``E`` (M, 2, P + 1) ``[What, Dhat]``; ``v_prev`` (M, 2) ``v_{k-1}``; ``F`` (M, 2, P + 1)
    the features ``[Phi, s / (|s| + phi)]`` (``[:, :, :P]`` first holds their exponentials,
    the padded nodes not yet masked); ``v``, ``s`` (M, 2) the raw command ``v_k`` [N, N m]
    and the sliding variable ``s_k``; ``lin``, ``z``, ``phi_row`` the front's
    (:class:`FrontBuffers`); ``arg`` the cosine of the barrier's argument; ``em1``
    (M, 2, 2) ``expm1(z)``."""

    E: np.ndarray
    v_prev: np.ndarray
    F: np.ndarray
    v: np.ndarray
    s: np.ndarray
    lin: np.ndarray
    arg: np.ndarray
    z: np.ndarray
    em1: np.ndarray
    phi_row: np.ndarray


class HoldArrays(NamedTuple):
    """The controller's hold (built per reset of the controller): ``held`` (B, N, 2) the raw
    held command ``vartheta`` [N, N m] (in/out), ``e`` (B, N, 2) the trigger's error
    ``vartheta_{k-1} - v_k`` (out), ``counts`` int64 (M, 2) the events (in/out) and
    ``inv_scale`` (N, 2) ``1 / action_scale``."""

    held: np.ndarray
    e: np.ndarray
    counts: np.ndarray
    inv_scale: np.ndarray


class TriggerInputs(NamedTuple):
    """The operands of :func:`paper_trigger_step` after ``e`` and ``s``, in its order
    (what :class:`~flexmas_env.reference.triggers.PaperDynamicETC` hands out per sample)."""

    g: np.ndarray
    gamma: np.ndarray
    t: np.ndarray
    amplitude: float
    decay: float
    phibar: np.ndarray
    dt_deltabar: np.ndarray
    g_max: float
    force: np.ndarray


@intrinsic
def _fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


#: ``fma(a, b, c)``: ``a * b + c`` rounded once (LLVM's ``llvm.fma.f64``), float64, for
#: kernels only (typed as its call in a kernel; numba's stub types it as the definition,
#: the typing context included).
fma = cast(Callable[[float, float, float], float], _fma)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def pairwise_sum(a: np.ndarray) -> float:
    """NumPy's pairwise summation of a 1-D float64 array (``np.add.reduce``'s order).

    Fewer than 8 entries: one by one from ``-0.0``; up to 128: eight running sums
    of the entries ``j mod 8``, combined as ``((r0 + r1) + (r2 + r3)) + ((r4 + r5)
    + (r6 + r7))``, then the remainder one by one; more: the two halves (the first
    a multiple of 8 long) summed so, then added.
    """
    n = a.shape[0]
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
        r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
        i = 8
        stop = n - n % 8
        while i < stop:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return pairwise_sum(a[:n2]) + pairwise_sum(a[n2:])


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def pairwise_dot(a: np.ndarray, b: np.ndarray, r: int, m: int) -> float:
    """:func:`pairwise_sum` of the products ``a[r, m] * b[r, m]`` (3-D float64 arrays of
    the same shape), without storing them; eight entries (the paper's 7 RBF nodes and
    ``Dhat``) in one expression."""
    n = a.shape[2]
    if n == 8:
        return (
            (a[r, m, 0] * b[r, m, 0] + a[r, m, 1] * b[r, m, 1])
            + (a[r, m, 2] * b[r, m, 2] + a[r, m, 3] * b[r, m, 3])
        ) + (
            (a[r, m, 4] * b[r, m, 4] + a[r, m, 5] * b[r, m, 5])
            + (a[r, m, 6] * b[r, m, 6] + a[r, m, 7] * b[r, m, 7])
        )
    return pairwise_sum(a[r, m] * b[r, m])


def linear_plan(Mlin: np.ndarray) -> np.ndarray:
    """How each output row of the linear map is evaluated: int64 (Q, 1 + C).

    Parameters
    ----------
    Mlin : ndarray, shape (N, Q, D)
        Per-agent linear maps; a column is read by row ``q`` if any agent's
        coefficient there is non-zero (a zero coefficient adds an exact zero, so
        the others are skipped).

    Returns
    -------
    ndarray of int64, shape (Q, 1 + C)
        Column 0: the row's kind: 4 no column (0), 3 one column (its product),
        0 all its columns in one accumulator (one chain of fused multiply-adds),
        1 two columns in two accumulators (their sum), 2 otherwise (the eight
        accumulators); then the row's columns in increasing order, padded with -1.

    Notes
    -----
    Kinds other than 2 are the eight-accumulator sum with its additions of zero
    left out, and then ``+ 0.0`` (which turns a ``-0.0`` into ``+0.0``, as the
    additions of zero do): the same number, for the short rows the controller has.
    """
    Q, D = Mlin.shape[1], Mlin.shape[2]
    main = D - D % _LANES
    nz = np.any(Mlin != 0.0, axis=0)  # (Q, D)
    width = max(1, int(nz.sum(axis=1).max()))
    plan = np.full((Q, 1 + width), -1, dtype=np.int64)
    for q in range(Q):
        cols = np.flatnonzero(nz[q])
        plan[q, 1 : 1 + cols.size] = cols
        lanes = {int(k) % _LANES for k in cols if k < main}
        if cols.size == 0:
            plan[q, 0] = 4
        elif cols.max() >= main:
            plan[q, 0] = 2
        elif cols.size == 1:
            plan[q, 0] = 3
        elif len(lanes) <= 1:
            plan[q, 0] = 0
        elif cols.size == 2:
            plan[q, 0] = 1
        else:
            plan[q, 0] = 2
    return plan


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def linear_map(
    Mlin: np.ndarray,
    i: int,
    plan: np.ndarray,
    x: np.ndarray,
    out: np.ndarray,
    r: int,
    lanes: np.ndarray,
) -> None:
    """``out[r, q] = Mlin[i, q] . x`` for one agent in the BLAS product's order (module docstring).

    ``Mlin`` (N, Q, D) the per-agent maps, ``i`` the agent, ``plan`` (Q, 1 + C) from
    :func:`linear_plan`, ``x`` (D,) its raw observation, ``out`` (M, Q), ``r`` the row,
    ``lanes`` (8,) scratch (column ``k`` goes to accumulator ``k mod 8``).
    """
    D = x.shape[0]
    main = D - D % _LANES
    C = plan.shape[1]
    for q in range(plan.shape[0]):
        kind = plan[q, 0]
        if kind == 3:
            k = plan[q, 1]
            out[r, q] = Mlin[i, q, k] * x[k] + 0.0
        elif kind == 4:
            out[r, q] = 0.0
        elif kind == 1:
            k1, k2 = plan[q, 1], plan[q, 2]
            out[r, q] = (Mlin[i, q, k1] * x[k1] + Mlin[i, q, k2] * x[k2]) + 0.0
        elif kind == 0:
            acc = 0.0
            for c in range(1, C):
                k = plan[q, c]
                if k < 0:
                    break
                acc = fma(Mlin[i, q, k], x[k], acc)
            out[r, q] = acc + 0.0
        else:
            for j in range(_LANES):
                lanes[j] = 0.0
            for c in range(1, C):
                k = plan[q, c]
                if k < 0:
                    break
                if k < main:
                    j = k % _LANES
                    lanes[j] = fma(Mlin[i, q, k], x[k], lanes[j])
            acc = ((lanes[0] + lanes[4]) + (lanes[2] + lanes[6])) + (
                (lanes[1] + lanes[5]) + (lanes[3] + lanes[7])
            )
            for c in range(1, C):
                k = plan[q, c]
                if k < 0:
                    break
                if k >= main:
                    acc = fma(Mlin[i, q, k], x[k], acc)
            out[r, q] = acc


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _decaying(rate: float, floor: float, t: float) -> float:
    """``max(exp(-rate t), floor)`` as :meth:`ControllerGains.phi` computes it."""
    v = math.exp(-rate * t)
    if floor > v:
        v = floor
    return v


@numba.njit(cache=True, nogil=True, error_model="numpy")
def copy_phi(rate: float, t: np.ndarray, floor: np.ndarray, out: np.ndarray) -> None:
    """``out[r] = max(exp(-rate t[r // N]), floor[r])`` over the rows ``r = b N + i``: the
    boundary layer of rows with their own floor, as :func:`law_front` computes ``phi``."""
    n = floor.shape[0] // t.shape[0]
    for r in range(floor.shape[0]):
        out[r] = _decaying(rate, floor[r], t[r // n])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def law_front(obs: np.ndarray, scaled: bool, law: Packed, bufs: Packed) -> None:
    """Steps 1-2 up to the transcendental functions, for every row.

    One pass over the rows computes everything NumPy's ``cos``, ``exp`` and ``expm1``
    then take, so each observation row is read once.

    Parameters
    ----------
    obs : ndarray, shape (M, D), float32 or float64
        Observation rows (scaled, or raw SI values when ``scaled`` is False).
    scaled : bool
    law : LawConstants
    bufs : FrontBuffers
        Reads ``v_prev``; out: the others.
    """
    c = LawConstants(*law)
    w = FrontBuffers(*bufs)
    # the fields as locals, once (a record's field read in a loop costs reference counting)
    N, Mlin, plan, i_beta, i_time = c.n_agents, c.Mlin, c.plan, c.i_beta, c.i_time
    obs_scale, vfac, arg_max = c.obs_scale, c.vfac, c.arg_max
    c_hi, c_lo, CsT, neg_inv_b2, neg_rate_dt = c.c_hi, c.c_lo, c.CsT, c.neg_inv_b2, c.neg_rate_dt
    decay_rate, phi_floor, varrho_floor = c.decay_rate, c.phi_floor, c.varrho_floor
    v_prev, lin, arg, d2, z, phi_row = w.v_prev, w.lin, w.arg, w.d2, w.z, w.phi_row
    t_copy = w.t_copy
    D = obs.shape[1]
    P = CsT.shape[2]
    x = np.empty(D)
    lanes = np.empty(_LANES)
    for b in range(obs.shape[0] // N):
        t = obs[b * N, i_time] * obs_scale[i_time] if scaled else obs[b * N, i_time]
        t_copy[b] = t
        ph = _decaying(decay_rate, phi_floor, t)
        rho = _decaying(decay_rate, varrho_floor, t)
        for i in range(N):
            r = b * N + i
            if scaled:
                for k in range(D):
                    x[k] = obs[r, k] * obs_scale[k]
            else:
                for k in range(D):
                    x[k] = obs[r, k]
            phi_row[r] = ph
            linear_map(Mlin, r if Mlin.shape[0] > N else i, plan, x, lin, r, lanes)
            for m in range(2):
                lin[r, 8 + 5 * m] = v_prev[r, m] * vfac[m]
                beta = x[i_beta + m]
                cb = c_hi[i, m] if beta > 0.0 else c_lo[i, m]
                a = cb * beta
                a *= beta
                if a > arg_max:
                    a = arg_max
                arg[r, m] = a
                x0, x1, x2 = lin[r, 4 + 5 * m], lin[r, 5 + 5 * m], lin[r, 6 + 5 * m]
                x3, x4 = lin[r, 7 + 5 * m], lin[r, 8 + 5 * m]
                for p in range(P):  # CsT[m, j] is contiguous in p: one vector loop
                    d0 = x0 - CsT[m, 0, p]
                    d1 = x1 - CsT[m, 1, p]
                    d2_ = x2 - CsT[m, 2, p]
                    d3 = x3 - CsT[m, 3, p]
                    d4 = x4 - CsT[m, 4, p]
                    acc = ((d0 * d0 + d2_ * d2_) + d4 * d4) + (d1 * d1 + d3 * d3)
                    d2[r, m, p] = acc * neg_inv_b2[m, p]
                z[r, m, 0] = neg_rate_dt[i, m, 0] * rho
                z[r, m, 1] = neg_rate_dt[i, m, 1] * rho


@numba.njit(cache=True, nogil=True, error_model="numpy")
def law_finish(
    lin: np.ndarray,
    cos_arg: np.ndarray,
    phi_row: np.ndarray,
    node_mask: np.ndarray,
    use_mask: bool,
    E: np.ndarray,
    F: np.ndarray,
    v: np.ndarray,
    s: np.ndarray,
) -> None:
    """The rest of steps 1-2: ``v_k`` and ``s_k`` from the front's outputs.

    The arguments are the :class:`LawBuffers` and :class:`LawConstants` fields of their
    names (``cos_arg``: ``arg`` after its cosine); ``F`` holds the exponentials of the
    features in ``[:, :, :P]`` and gets the features ``[Phi, s / (|s| + phi)]`` (the padded
    nodes masked); out: ``v``, ``s``.
    """
    M = lin.shape[0]
    P = F.shape[2] - 1
    for r in range(M):
        for m in range(2):
            sm = lin[r, m]
            c = cos_arg[r, m]
            c *= c
            vm = lin[r, 2 + m] + lin[r, 14 + m] / c
            if use_mask:
                for p in range(P):
                    F[r, m, p] *= node_mask[m, p]
            sat = abs(sm) + phi_row[r]
            F[r, m, P] = sm / sat
            v[r, m] = vm - pairwise_dot(E, F, r, m)
            s[r, m] = sm


@numba.njit(cache=True, nogil=True, error_model="numpy")
def law_advance(
    E: np.ndarray,
    F: np.ndarray,
    s: np.ndarray,
    z: np.ndarray,
    em1: np.ndarray,
    neg_rate_dt: np.ndarray,
    N: int,
    v: np.ndarray,
    v_prev: np.ndarray,
) -> None:
    """Step 4: the exact leaky update of ``E = [What, Dhat]``; then ``v_{k-1} = v_k``.

    ``E+ = e^{-zeta} E + g s F`` with ``zeta = rate T varrho(t)`` (``-z``) and
    ``g = (expm1(-zeta) / -zeta) rate T``, or ``g = rate T`` in a copy whose first
    row's ``sigma`` leakage vanishes (forward Euler is then exact); ``F`` the
    features ``[Phi, s / (|s| + phi)]``, so that ``g s F`` is ``T E(zeta)`` times
    the forcing of (27)-(28).

    The arguments are the :class:`LawBuffers` and :class:`LawConstants` fields of their
    names (``N`` the agents per copy): ``E`` in/out, ``F`` overwritten by ``g s F``, out
    ``v_prev = v``.
    """
    P = E.shape[2] - 1
    for b in range(E.shape[0] // N):
        still = z[b * N, 0, 0] == 0.0
        for i in range(N):
            r = b * N + i
            for m in range(2):
                sm = s[r, m]
                for kind in range(2):
                    rate_dt = -neg_rate_dt[i, m, kind]
                    d = em1[r, m, kind]
                    if still:
                        gain = rate_dt
                    else:
                        gain = d / z[r, m, kind]
                        gain *= rate_dt
                    decay = d + 1.0
                    lo = 0 if kind == 0 else P
                    hi = P if kind == 0 else P + 1
                    for p in range(lo, hi):
                        f = F[r, m, p] * sm
                        f *= gain
                        F[r, m, p] = f
                        E[r, m, p] = E[r, m, p] * decay + f
                v_prev[r, m] = v[r, m]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def hold_and_act(
    held: np.ndarray,
    v: np.ndarray,
    trig: np.ndarray,
    counts: np.ndarray,
    inv_scale: np.ndarray,
    N: int,
    act: np.ndarray,
) -> None:
    """Step 3's hold and step 5: ``vartheta = v`` where transmitted, counts, the actions.

    ``held``, ``counts``, ``inv_scale`` are the :class:`HoldArrays` fields (``held`` as
    rows (M, 2)), ``v`` ``v_k`` (M, 2), ``trig`` the transmit decisions (M, 2) bool, ``N``
    the agents per copy; out ``act`` float32 (M, 4): ``[clip(vartheta / scale, -1, 1),
    +-1 flags]``.
    """
    for r in range(held.shape[0]):
        i = r - (r // N) * N if N > 1 else 0
        for m in range(2):
            if trig[r, m]:
                held[r, m] = v[r, m]
                counts[r, m] += 1
                act[r, 2 + m] = 1.0
            else:
                act[r, 2 + m] = -1.0
            c = np.float32(held[r, m] * inv_scale[i, m])
            if c > 1.0:
                c = np.float32(1.0)
            if c < -1.0:
                c = np.float32(-1.0)
            act[r, m] = c


@numba.njit(cache=True, nogil=True, error_model="numpy")
def paper_trigger_step(
    e: np.ndarray,
    s: np.ndarray,
    g: np.ndarray,
    gamma: np.ndarray,
    t: np.ndarray,
    amplitude: float,
    decay: float,
    phibar: np.ndarray,
    dt_deltabar: np.ndarray,
    g_max: float,
    force: np.ndarray,
    trig: np.ndarray,
) -> None:
    """The paper's trigger (31)-(32) at one sample: decide, then advance ``g``.

    ``q = gamma s^2 + phibar``, ``w = q - e^2``; transmit where ``w + g <= 0`` or
    forced, and there ``w = q`` (the post-decision error is 0);
    ``g+ = min(g + dt deltabar w, g_max)``.

    Parameters
    ----------
    e, s : ndarray, shape (B, N, 2)
        Pre-decision error and sliding variables.
    g : ndarray, shape (B, N, 2)
        In/out: the internal variable.
    gamma, dt_deltabar : ndarray, shape (N, 2)
    t : ndarray, shape (B,) or (1,)
        The copies' times [s] (one for all when of length 1).
    amplitude, decay : float
        ``phibar(t) = amplitude exp(-decay t)`` (``math.exp``'s function) when the
        parameters are the same for every agent and input; NaN: use ``phibar``.
    phibar : ndarray, shape (1 or B, 1 or N, 1 or 2)
        ``phibar(t_k)`` of parameters per agent (read when ``amplitude`` is NaN),
        broadcast over the axes of length 1.
    g_max : float
        Upper bound of ``g`` (``inf``: none).
    force : ndarray of bool, shape (1 or B, 1 or N, 1 or 2)
        Inputs that transmit whatever the rule says (a first sample).
    trig : ndarray of bool, shape (B, N, 2)
        Out: the decisions.
    """
    B, N = e.shape[0], e.shape[1]
    pb0, pb1, pb2 = phibar.shape
    f0, f1, f2 = force.shape
    nt = t.shape[0]
    uniform = not math.isnan(amplitude)
    pb = 0.0
    for b in range(B):
        if uniform:
            pb = amplitude * math.exp(-decay * t[b % nt])
        for i in range(N):
            for m in range(2):
                q = s[b, i, m] * s[b, i, m]
                q *= gamma[i, m]
                q += pb if uniform else phibar[b % pb0, i % pb1, m % pb2]
                w = q - e[b, i, m] * e[b, i, m]
                fire = (w + g[b, i, m]) <= 0.0 or force[b % f0, i % f1, m % f2]
                if fire:
                    w = q
                trig[b, i, m] = fire
                w *= dt_deltabar[i, m]
                gn = g[b, i, m] + w
                if gn > g_max:
                    gn = g_max
                g[b, i, m] = gn


@numba.njit(cache=True, nogil=True, error_model="numpy")
def paper_controller_tail(
    bufs: Packed,
    node_mask: np.ndarray,
    use_mask: bool,
    neg_rate_dt: np.ndarray,
    hold: Packed,
    trigger: Packed,
    trig: np.ndarray,
    act: np.ndarray,
) -> None:
    """Steps 2 (end) to 5 of the controller with the paper's trigger, in one call.

    :func:`law_finish`, ``e = vartheta - v``, :func:`paper_trigger_step`,
    :func:`law_advance` and :func:`hold_and_act` in the controller's order, the
    same functions (compiled into this one), on the records ``bufs``
    (:class:`LawBuffers`), ``hold`` (:class:`HoldArrays`) and ``trigger``
    (:class:`TriggerInputs`) and the law's node mask (2, P) (read when ``use_mask``) and
    ``-[sigma, varpi] T`` (N, 2, 2); out ``trig`` (B, N, 2) and ``act`` (M, 4).
    """
    w = LawBuffers(*bufs)
    h = HoldArrays(*hold)
    tr = TriggerInputs(*trigger)
    # the fields as locals, once (a record's field read costs reference counting)
    E, F, v, s, v_prev = w.E, w.F, w.v, w.s, w.v_prev
    held, e = h.held, h.e
    law_finish(w.lin, w.arg, w.phi_row, node_mask, use_mask, E, F, v, s)
    B, N = held.shape[0], held.shape[1]
    v3 = v.reshape((B, N, 2))
    for b in range(B):
        for i in range(N):
            for m in range(2):
                e[b, i, m] = held[b, i, m] - v3[b, i, m]
    paper_trigger_step(
        e,
        s.reshape((B, N, 2)),
        tr.g,
        tr.gamma,
        tr.t,
        tr.amplitude,
        tr.decay,
        tr.phibar,
        tr.dt_deltabar,
        tr.g_max,
        tr.force,
        trig,
    )
    law_advance(E, F, s, w.z, w.em1, neg_rate_dt, N, v, v_prev)
    M = B * N
    hold_and_act(held.reshape((M, 2)), v, trig.reshape((M, 2)), h.counts, h.inv_scale, N, act)
