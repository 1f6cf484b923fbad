"""Energy-consistent finite-difference discretization of one flexible manipulator.

The beam (1a)-(1d) of docs/model.md section 1 is discretized on the grid
``s_j = j h``, ``h = l / n``, ``j = 0..n``. The clamp node ``y_0 = 0`` is
eliminated, so the generalized coordinates of one agent are

    q = [theta, y_1, ..., y_n]            (n + 1 entries)

and the first-order state is ``z = [q, qdot]`` (``2 n + 2`` entries).

The semi-discrete equations are the Euler-Lagrange equations of discrete
versions of the energies (no special cases at the hub or the tip):

* kinetic: ``1/2 sum_j w_j rho xd_j^2 + 1/2 m xd_n^2 + 1/2 Ih thetad^2`` with
  ``x_j = s_j theta + y_j`` and trapezoid weights ``w_j = h`` (interior),
  ``w_n = h/2`` (node 0 carries no motion);
* tension: ``1/2 T sum_{j=0}^{n-1} h ((y_{j+1} - y_j)/h)^2`` (midpoint slopes);
* bending: ``1/2 EI sum_{j=0}^{n} w_j kappa_j^2`` with the central curvature
  ``kappa_j = (y_{j+1} - 2 y_j + y_{j-1})/h^2``, the ghost node ``y_{-1} = y_1``
  of ``y'(0) = 0`` at the clamp (``kappa_0 = 2 y_1 / h^2``, weight ``h/2``) and
  ``kappa_n = 0`` from ``y''(l) = 0`` (1b), i.e. the ghost ``y_{n+1} = 2 y_n - y_{n-1}``;
* Rayleigh dissipation ``1/2 sum_j w_j c xd_j^2``;
* the tip force ``F1`` does work on ``x(l) = l theta + y_n`` and the hub torque
  ``F2`` on ``theta``.

This gives ``M qdd + C qd + K q = B F`` with symmetric ``M > 0``, ``K >= 0``
(free rotation is its zero mode) and ``C >= 0``; ``theta``-double-dot appears in
every beam node's equation through ``M``. Working the hub row through the beam
rows recovers (1d) including ``T y(l)``, and with ``c = 0`` and ``F = 0`` the
discrete energy ``1/2 qd' M qd + 1/2 q' K q`` is an exact invariant.

Boundary signals (second-order stencils, stated once here and used everywhere):

* ``y'(l)   = (3 y_n - 4 y_{n-1} + y_{n-2}) / (2 h)``
* ``y''(0)  = kappa_0 = 2 y_1 / h^2``: the scheme's own root curvature. It is
  what makes the discrete hub row exactly (1d): working the hub equation
  through the beam rows gives ``Ih thetadd = s' K y + F2`` and
  ``s' K y = T y_n + EI kappa_0`` identically. Formally first order as a
  stencil, it is second order on the discrete solution (exact for ``T = 0`` in
  statics, since ``s' K y = F l`` there); a generic one-sided stencil such as
  ``(8 y_1 - y_2)/(2 h^2)`` is only first order on it.
* ``y'''(l) = (-4 y_n + 9 y_{n-1} - 6 y_{n-2} + y_{n-3}) / (2 h^3)``  (the one-sided
  derivative ``(3 kappa_n - 4 kappa_{n-1} + kappa_{n-2}) / (2 h)`` with ``kappa_n = 0``)

Their convergence under refinement is tested against the closed-form static
solution (``tests/physics/test_beam.py``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from flexmas_env.physics.parameters import ManipulatorParams, check_int

__all__ = [
    "SIGNAL_NAMES",
    "SIGNAL_UNITS",
    "MIN_SEGMENTS",
    "BeamModel",
    "BeamGeometry",
    "beam_geometry",
    "assemble",
    "discretize",
    "grid",
    "clamped_frequencies",
    "static_tip_deflection",
    "static_tip_solution",
    "cantilever_beta_l",
]

#: Boundary signals every controller needs, in the order of the signal map.
SIGNAL_NAMES: tuple[str, ...] = (
    "theta",  # hub angle [rad]
    "thetad",  # hub angular velocity [rad/s]
    "y_tip",  # y(l): tip deflection [m]
    "yd_tip",  # y-dot(l) [m/s]
    "x_tip",  # x(l) = l theta + y(l) [m]
    "xd_tip",  # x-dot(l) [m/s]
    "dy_tip",  # y'(l): tip slope [-]
    "ddy_root",  # y''(0): root curvature [1/m]
    "dddy_tip",  # y'''(l): tip shear / EI [1/m^2]
)
SIGNAL_UNITS: tuple[str, ...] = ("rad", "rad/s", "m", "m/s", "m", "m/s", "-", "1/m", "1/m^2")

#: The y'''(l) stencil needs four beam nodes.
MIN_SEGMENTS = 4


def grid(l: float, n: int) -> np.ndarray:
    """Grid ``s_j = j l / n``, ``j = 0..n`` [m], shape ``(n + 1,)`` (clamp node included)."""
    return np.linspace(0.0, l, n + 1)


@dataclass(frozen=True)
class BeamModel:
    """Semi-discrete matrices of one manipulator, ``M qdd + C qd + K q = B F``.

    Attributes
    ----------
    n : int
        Number of segments.
    s : ndarray, shape (n + 1,)
        Grid [m], clamp node included.
    M, C, K : ndarray, shape (n + 1, n + 1)
        Mass [kg, kg m, kg m^2], damping and stiffness matrices on ``q``.
    B : ndarray, shape (n + 1, 2)
        Input map of ``F = [F1 (tip force, N), F2 (hub torque, N m)]``.
    signals : ndarray, shape (len(SIGNAL_NAMES), 2 n + 2)
        Linear map from the state ``z = [q, qd]`` to the boundary signals.
    kinetic_vib : ndarray, shape (n + 1, n + 1)
        ``1/2 qd' kinetic_vib qd`` is the vibrational kinetic energy ``1/2 int rho yd^2``.
    """

    n: int
    s: np.ndarray
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    B: np.ndarray
    signals: np.ndarray
    kinetic_vib: np.ndarray

    @property
    def n_dof(self) -> int:
        """Generalized coordinates per agent, ``n + 1``."""
        return self.n + 1

    @property
    def n_state(self) -> int:
        """First-order state size per agent, ``2 n + 2``."""
        return 2 * (self.n + 1)


def _weights(n: int, h: float) -> np.ndarray:
    """Trapezoid weights of nodes 1..n (node 0 carries no motion), shape (n,)."""
    w = np.full(n, h)
    w[-1] = 0.5 * h
    return w


def _signal_map(n: int, h: float, l: float) -> np.ndarray:
    """Boundary-signal map on ``z = [theta, y_1..y_n, thetad, yd_1..yd_n]``."""
    nq = n + 1
    S = np.zeros((len(SIGNAL_NAMES), 2 * nq))
    row = {name: k for k, name in enumerate(SIGNAL_NAMES)}

    def y(j: int) -> int:  # column of y_j in q (j >= 1)
        return j

    S[row["theta"], 0] = 1.0
    S[row["thetad"], nq] = 1.0
    S[row["y_tip"], y(n)] = 1.0
    S[row["yd_tip"], nq + y(n)] = 1.0
    S[row["x_tip"], [0, y(n)]] = [l, 1.0]
    S[row["xd_tip"], [nq, nq + y(n)]] = [l, 1.0]
    S[row["dy_tip"], [y(n), y(n - 1), y(n - 2)]] = np.array([3.0, -4.0, 1.0]) / (2 * h)
    S[row["ddy_root"], y(1)] = 2.0 / h**2  # kappa_0, see the module docstring
    S[row["dddy_tip"], [y(n), y(n - 1), y(n - 2), y(n - 3)]] = np.array([-4.0, 9.0, -6.0, 1.0]) / (
        2 * h**3
    )
    return S


@dataclass(frozen=True)
class BeamGeometry:
    """The parts of one manipulator's semi-discrete model that depend on ``l`` and ``n`` only.

    The matrices are linear in the other parameters (:func:`assemble`). The arrays are
    read-only: one instance is shared through :func:`beam_geometry`'s cache.

    Attributes
    ----------
    l : float
        Link length [m].
    n : int
        Number of segments.
    h : float
        Segment length ``l / n`` [m].
    s : ndarray, shape (n + 1,)
        Grid [m], clamp node included.
    w : ndarray, shape (n,)
        Trapezoid weights of nodes 1..n [m].
    P : ndarray, shape (n, n + 1)
        ``x_j = s_j theta + y_j`` on nodes 1..n as a map of ``q``.
    tip_outer, hub_outer : ndarray, shape (n + 1, n + 1)
        ``tip tip'`` and ``hub hub'`` (``x(l) = tip' q``, ``theta = hub' q``).
    tension : ndarray, shape (n, n)
        ``D1' D1`` of the midpoint slopes ``D1`` [1/m^2] (``K_yy`` has ``T h D1' D1``).
    bending_left, bending_right : ndarray, shape (n, n)
        ``D2'`` and ``diag(wk) D2`` of the curvatures ``D2`` [1/m^2] (``K_yy`` has
        ``(EI D2') (diag(wk) D2)``).
    B : ndarray, shape (n + 1, 2)
        Input map of ``F = [F1, F2]``.
    signals : ndarray, shape (len(SIGNAL_NAMES), 2 n + 2)
        Boundary-signal map.
    """

    l: float
    n: int
    h: float
    s: np.ndarray
    w: np.ndarray
    P: np.ndarray
    tip_outer: np.ndarray
    hub_outer: np.ndarray
    tension: np.ndarray
    bending_left: np.ndarray
    bending_right: np.ndarray
    B: np.ndarray
    signals: np.ndarray


@functools.lru_cache(maxsize=64)
def beam_geometry(l: float, n: int) -> BeamGeometry:
    """The :class:`BeamGeometry` of a link of length ``l`` [m] on ``n`` segments (cached)."""
    l, n = float(l), int(n)
    h = l / n
    s = grid(l, n)
    nq = n + 1
    P = np.hstack([s[1:, None], np.eye(n)])
    tip = np.zeros(nq)
    tip[0], tip[n] = l, 1.0  # x(l) = l theta + y_n
    hub = np.zeros(nq)
    hub[0] = 1.0
    # slopes (y_{j+1} - y_j)/h, j = 0..n-1, as a map of y_1..y_n (y_0 = 0)
    D1 = (np.eye(n) - np.eye(n, k=-1)) / h
    # curvatures kappa_0..kappa_{n-1} (kappa_n = 0 by (1b)) as a map of y_1..y_n
    D2 = np.zeros((n, n))
    D2[0, 0] = 2.0 / h**2  # kappa_0 = (y_1 - 2 y_0 + y_{-1})/h^2 with y_{-1} = y_1
    rows = np.arange(1, n)
    D2[rows, rows - 1] += -2.0 / h**2  # y_j
    D2[rows, rows] += 1.0 / h**2  # y_{j+1}
    D2[rows[1:], rows[1:] - 2] += 1.0 / h**2  # y_{j-1}, j >= 2 (y_0 = 0 otherwise)
    wk = np.full(n, h)
    wk[0] = 0.5 * h
    geo = BeamGeometry(
        l=l,
        n=n,
        h=h,
        s=s,
        w=_weights(n, h),
        P=P,
        tip_outer=np.outer(tip, tip),
        hub_outer=np.outer(hub, hub),
        tension=D1.T @ D1,
        bending_left=D2.T,
        bending_right=wk[:, None] * D2,
        B=np.stack([tip, hub], axis=1),
        signals=_signal_map(n, h, l),
    )
    for value in vars(geo).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return geo


def assemble(
    geo: BeamGeometry,
    rho: ArrayLike,
    m: ArrayLike,
    Ih: ArrayLike,
    EI: ArrayLike,
    T: ArrayLike,
    c: ArrayLike,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass, damping and stiffness matrices of ``K`` parameter sets on one geometry.

    The one implementation of the discrete energies' matrices (:func:`discretize`
    calls it with ``K = 1``): stacked products, no Python loop over the sets.

    Parameters
    ----------
    geo : BeamGeometry
    rho, m, Ih, EI, T, c : array_like, shape (K,)
        Linear density [kg/m], tip mass [kg], hub inertia [kg m^2], bending stiffness
        [N m^2], tension [N] and damping [N s/m^2] of each set.

    Returns
    -------
    M, C, K : ndarray, shape (K, n + 1, n + 1)
        Mass [kg, kg m, kg m^2], damping and stiffness matrices on ``q``.
    """
    rho, m, Ih, EI, T, c = (np.asarray(v, float) for v in (rho, m, Ih, EI, T, c))
    n, w, P = geo.n, geo.w, geo.P
    M = (
        P.T @ ((rho[:, None] * w)[:, :, None] * P)
        + m[:, None, None] * geo.tip_outer
        + Ih[:, None, None] * geo.hub_outer
    )
    C = P.T @ ((c[:, None] * w)[:, :, None] * P)
    K = np.zeros((rho.size, n + 1, n + 1))
    K[:, 1:, 1:] = (T * geo.h)[:, None, None] * geo.tension + (
        EI[:, None, None] * geo.bending_left
    ) @ geo.bending_right
    return M, C, K


def discretize(p: ManipulatorParams, n: int) -> BeamModel:
    """Build the semi-discrete matrices of one manipulator on ``n`` segments.

    Parameters
    ----------
    p : ManipulatorParams
        Physical parameters.
    n : int
        Number of segments, ``>= MIN_SEGMENTS``.

    Returns
    -------
    BeamModel
    """
    n = check_int(p.name, "n_segments", n, MIN_SEGMENTS)
    geo = beam_geometry(p.l, n)
    M, C, K = (a[0] for a in assemble(geo, *([v] for v in (p.rho, p.m, p.Ih, p.EI, p.T, p.c))))
    nq = n + 1
    kin_vib = np.zeros((nq, nq))
    kin_vib[1:, 1:] = np.diag(p.rho * geo.w)
    return BeamModel(
        n=n,
        s=geo.s.copy(),
        M=M,
        C=C,
        K=K,
        B=geo.B.copy(),
        signals=geo.signals.copy(),
        kinetic_vib=kin_vib,
    )


def clamped_frequencies(p: ManipulatorParams, n: int, k: int = 3) -> np.ndarray:
    """First ``k`` natural frequencies [rad/s] with the hub locked (theta = 0), undamped.

    Solves the generalized eigenproblem of the beam block of ``(K, M)``.
    """
    from scipy.linalg import eigh

    model = discretize(p, n)
    lam = eigh(model.K[1:, 1:], model.M[1:, 1:], eigvals_only=True, subset_by_index=[0, k - 1])
    return np.sqrt(lam)


def static_tip_solution(p: ManipulatorParams, n: int, force: float) -> np.ndarray:
    """Discrete static deflection ``y_0..y_n`` [m] under a tip force [N], hub locked."""
    model = discretize(p, n)
    y = np.linalg.solve(model.K[1:, 1:], force * model.B[1:, 0])
    return np.concatenate([[0.0], y])


def static_tip_deflection(p: ManipulatorParams, force: float) -> dict[str, float]:
    """Closed-form static response of the clamped beam to a tip force ``F`` (hub locked).

    Solves ``EI y'''' - T y'' = 0``, ``y(0) = y'(0) = 0``, ``y''(l) = 0``,
    ``EI y'''(l) - T y'(l) + F = 0``. With ``k = sqrt(T/EI)``:
    ``y'' = Q sinh(k (l - s))``, ``Q = F / (EI k cosh(k l))``, hence

    * ``y(l)    = F (l - tanh(k l)/k) / T``   (-> ``F l^3 / (3 EI)`` as ``T -> 0``)
    * ``y'(l)   = F (1 - sech(k l)) / T``     (-> ``F l^2 / (2 EI)``)
    * ``y''(0)  = F tanh(k l) / (EI k)``      (-> ``F l / EI``)
    * ``y'''(l) = -F / (EI cosh(k l))``       (-> ``-F / EI``)

    Returns
    -------
    dict
        Keys ``y_tip``, ``dy_tip``, ``ddy_root``, ``dddy_tip``.
    """
    F, l, EI, T = float(force), p.l, p.EI, p.T
    if T == 0.0:
        return {
            "y_tip": F * l**3 / (3 * EI),
            "dy_tip": F * l**2 / (2 * EI),
            "ddy_root": F * l / EI,
            "dddy_tip": -F / EI,
        }
    k = np.sqrt(T / EI)
    kl = k * l
    return {
        "y_tip": F * (l - np.tanh(kl) / k) / T,
        "dy_tip": F * (1.0 - 1.0 / np.cosh(kl)) / T,
        "ddy_root": F * np.tanh(kl) / (EI * k),
        "dddy_tip": -F / (EI * np.cosh(kl)),
    }


def cantilever_beta_l(k: int = 3, mass_ratio: float = 0.0) -> np.ndarray:
    """Roots ``beta l`` of the clamped-free beam with a tip mass.

    ``1 + cos(bl) cosh(bl) + r bl (cos(bl) sinh(bl) - sin(bl) cosh(bl)) = 0`` with
    ``r = m / (rho l)``; ``r = 0`` gives 1.8751, 4.6941, 7.8548. The frequency is
    ``omega = (beta l)^2 sqrt(EI / (rho l^4))``.
    """
    from scipy.optimize import brentq

    def f(b: float) -> float:
        # divided by cosh(b) to keep it of order one
        return 1.0 / np.cosh(b) + np.cos(b) + mass_ratio * b * (np.cos(b) * np.tanh(b) - np.sin(b))

    roots: list[float] = []
    grid_b = np.linspace(1e-6, 4.0 * k + 4.0, 4000 * k)
    vals = np.array([f(b) for b in grid_b])
    for a, b, fa, fb in zip(grid_b[:-1], grid_b[1:], vals[:-1], vals[1:], strict=True):
        if fa * fb < 0:
            roots.append(brentq(f, a, b, xtol=1e-14))
            if len(roots) == k:
                break
    return np.array(roots)
