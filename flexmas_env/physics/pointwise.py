"""The scalar pieces of the step's compiled passes, and the passes of one concept each.

Each is the one implementation of its formula, inlined (``inline="always"``) into the
passes of :mod:`flexmas_env.core.passes` and called by the modules of its concept:

* :func:`backlash` (docs/model.md section 2) and :func:`actuate`, the actuator's pass
  (:class:`flexmas_env.physics.actuator.Actuator`);
* :func:`paper_nonlinear` and :func:`paper_nonlinear_rows`, the paper's nonlinear
  uncertainty (:class:`flexmas_env.physics.disturbances.PaperUncertainty`);
* :func:`band_quad`, :func:`to_band` and :func:`vibration_energy`, the vibration energy's
  quadratic forms in the banded stiffness matrices (:mod:`flexmas_env.physics.energies`).

Plain IEEE double precision in the order written (no ``fastmath``); compiled on first
use and cached on disk (``cache=True``). The readable NumPy formulas the tests check these
pieces against (the backlash and saturation, the nonlinear uncertainty, the vibration
energy) are in :mod:`flexmas_env.physics.formulas`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "backlash",
    "paper_nonlinear",
    "paper_nonlinear_rows",
    "actuate",
    "band_quad",
    "to_band",
    "vibration_energy",
]


@njit(cache=True, inline="always")
def _max(a: float, b: float) -> float:
    """``np.maximum``: NaN if either is NaN."""
    return a if (a >= b or a != a) else b


@njit(cache=True, inline="always")
def _min(a: float, b: float) -> float:
    """``np.minimum``: NaN if either is NaN."""
    return a if (a <= b or a != a) else b


@njit(cache=True, inline="always")
def backlash(
    tau: float, v: float, p: float, br: float, bl: float, ul: float, ur: float
) -> tuple[float, float]:
    """One backlash-and-saturation step (docs/model.md section 2).

    Returns the new backlash output ``tau = min(max(tau, p (v - Br)), p (v - Bl))``
    and the saturated output ``u = min(max(tau, uL), uR)``.
    """
    t = _min(_max(tau, p * (v - br)), p * (v - bl))
    return t, _min(_max(t, ul), ur)


@njit(cache=True, inline="always")
def paper_nonlinear(
    x_tip: float, xd_tip: float, theta: float, thetad: float, c1: float, c2: float
) -> tuple[float, float]:
    """The paper's nonlinear uncertainty: ``(c1 sin(x(l)) xd(l), c2 sin(theta thetad))``."""
    return np.sin(x_tip) * xd_tip * c1, np.sin(theta * thetad) * c2


@njit(cache=True)
def paper_nonlinear_rows(
    signals: np.ndarray, coef: np.ndarray, idx: np.ndarray, out: np.ndarray
) -> None:
    """:func:`paper_nonlinear` of every row: ``signals`` ``(M, N, n_signals)``, ``coef``
    ``(N, 2)``, ``idx`` the indices of ``x(l), xd(l), theta, thetad``; ``out`` ``(M, N, 2)``."""
    for r in range(signals.shape[0]):
        for i in range(signals.shape[1]):
            out[r, i, 0], out[r, i, 1] = paper_nonlinear(
                signals[r, i, idx[0]],
                signals[r, i, idx[1]],
                signals[r, i, idx[2]],
                signals[r, i, idx[3]],
                coef[i, 0],
                coef[i, 1],
            )


@njit(cache=True)
def actuate(
    v: np.ndarray, tau: np.ndarray, act: np.ndarray, nonlinear: bool, u: np.ndarray
) -> None:
    """:func:`backlash` of every copy, agent and input: ``v``, ``tau`` (updated), ``u``
    (out) ``(B, N, 2)``; ``act`` ``(5, N, 2)`` = ``p, Br, Bl, uL, uR``; ``u = tau = v``
    without ``nonlinear``."""
    for b in range(v.shape[0]):
        for i in range(v.shape[1]):
            for m in range(2):
                if nonlinear:
                    tau[b, i, m], u[b, i, m] = backlash(
                        tau[b, i, m], v[b, i, m], act[0, i, m], act[1, i, m], act[2, i, m],
                        act[3, i, m], act[4, i, m],
                    )
                else:
                    tau[b, i, m] = u[b, i, m] = v[b, i, m]


@njit(cache=True, inline="always")
def band_quad(buf: np.ndarray, i: int, b: int, m: int, band: np.ndarray, f: int) -> float:
    """``x' A x`` for ``x = buf[i, b, :m]`` and the symmetric banded ``A = band[i, f]``,
    stored as ``band[i, f, j, k] = A[j, j + k]`` with the off-diagonals doubled
    (:func:`to_band`): ``sum_j x_j sum_k band[j, k] x_{j+k}``.

    The pentadiagonal case (width 3: every beam stiffness here) is written out; a
    wider band takes the general loop.
    """
    total = 0.0
    if band.shape[3] == 3 and m >= 2:
        for j in range(m - 2):
            x = buf[i, b, j]
            total += x * (
                band[i, f, j, 0] * x
                + band[i, f, j, 1] * buf[i, b, j + 1]
                + band[i, f, j, 2] * buf[i, b, j + 2]
            )
        x = buf[i, b, m - 2]
        total += x * (band[i, f, m - 2, 0] * x + band[i, f, m - 2, 1] * buf[i, b, m - 1])
        x = buf[i, b, m - 1]
        total += x * (band[i, f, m - 1, 0] * x)
        return total
    w = band.shape[3]
    for j in range(m):
        x = buf[i, b, j]
        row = band[i, f, j, 0] * x
        for k in range(1, min(w, m - j)):
            row += band[i, f, j, k] * buf[i, b, j + k]
        total += x * row
    return total


def to_band(A: np.ndarray) -> np.ndarray:
    """Band storage of symmetric matrices for :func:`band_quad`, ``(..., m, max(w + 1, 3))``.

    ``w`` is the largest bandwidth among the matrices; entries beyond it are exactly
    zero (checked), so ``band_quad`` is ``x' A x`` to rounding.
    """
    A = np.asarray(A, dtype=np.float64)
    m = A.shape[-1]
    if not np.array_equal(A, np.swapaxes(A, -1, -2)):
        raise ValueError("to_band: the matrices must be symmetric")
    nz = np.argwhere((A != 0).any(axis=tuple(range(A.ndim - 2))))
    w = int(np.abs(nz[:, 0] - nz[:, 1]).max()) if nz.size else 0
    band = np.zeros(A.shape[:-2] + (m, max(w + 1, 3)))  # at least the written-out width
    for k in range(w + 1):
        diag = np.diagonal(A, offset=k, axis1=-2, axis2=-1)
        band[..., : m - k, k] = diag if k == 0 else 2.0 * diag
    return band


@njit(cache=True, inline="always")
def _vibration_parts(
    buf: np.ndarray,
    i: int,
    b: int,
    n_q: int,
    k_band: np.ndarray,
    k_coef: np.ndarray,
    kv: np.ndarray,
    kv_coef: np.ndarray,
) -> tuple[float, float]:
    """Agent ``i``'s, copy ``b``'s ``1/2 q' K q`` and ``1/2 sum_j kv_j qd_j^2`` [J]."""
    kb = b if k_coef.shape[1] > 1 else 0
    p = 0.0
    for f in range(k_band.shape[1]):
        p += k_coef[i, kb, f] * band_quad(buf, i, b, n_q, k_band, f)
    s = 0.0
    for j in range(n_q):
        x = buf[i, b, n_q + j]
        s += kv[i, j] * (x * x)
    k = kv_coef[i, b if kv_coef.shape[1] > 1 else 0] * s
    return 0.5 * p, 0.5 * k


@njit(cache=True)
def vibration_energy(
    buf: np.ndarray,
    n_q: int,
    k_band: np.ndarray,
    k_coef: np.ndarray,
    kv: np.ndarray,
    kv_coef: np.ndarray,
    pot: np.ndarray,
    kin: np.ndarray,
) -> None:
    """The elastic and the vibrational kinetic energy of every agent and copy [J].

    ``pot = 1/2 q' K q`` with ``K = sum_f k_coef[f] K_f`` (``k_band``: ``(N, n_f, n_q,
    w + 1)`` band storage, ``k_coef``: ``(N, B or 1, n_f)``) and ``kin = 1/2 kv_coef
    sum_j kv_j qd_j^2`` (``kv``: ``(N, n_q)``, ``kv_coef``: ``(N, B or 1)``), from the rows
    ``buf`` ``(N, B, W)``; ``pot`` and ``kin`` are ``(N, B)``.
    """
    for i in range(buf.shape[0]):
        for b in range(buf.shape[1]):
            pot[i, b], kin[i, b] = _vibration_parts(buf, i, b, n_q, k_band, k_coef, kv, kv_coef)
