"""The physics as readable formulas: the oracles the tests check the compiled pieces against.

These are the readable oracles the tests check the compiled passes against; nothing in
the runtime path calls them. The runtime path is :mod:`flexmas_env.physics.pointwise`
(the scalar compiled pieces, inlined into :mod:`flexmas_env.core.passes`) and
:mod:`flexmas_env.physics.step_blocks` (the batched construction of the step blocks).

* :func:`backlash`, :func:`saturate`: the actuator of docs/model.md section 2, element-wise
  NumPy on arrays of any shape (the compiled piece is
  :func:`flexmas_env.physics.pointwise.backlash`, run by
  :class:`flexmas_env.physics.actuator.Actuator` and by the simulator's pass);
* :func:`paper_nonlinear`: the paper's nonlinear uncertainty (the compiled piece is
  :func:`flexmas_env.physics.pointwise.paper_nonlinear`);
* :func:`vibration_energy`: the vibration energy of a state as the quadratic forms of the
  semi-discrete matrices (the compiled pass is
  :func:`flexmas_env.physics.pointwise.vibration_energy`, on banded stiffness matrices);
* :func:`continuous_system`: one agent's first-order system ``zd = A z + Bz F`` from its
  semi-discrete matrices, written out (the step blocks of
  :func:`flexmas_env.physics.step_blocks.step_blocks` are its exact ZOH step);
* :func:`zoh_step_matrices`: that step as ``(Phi, Gamma)``, ``z+ = Phi z + Gamma F``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from flexmas_env.physics.beam import SIGNAL_NAMES, BeamModel
from flexmas_env.physics.parameters import ManipulatorParams
from flexmas_env.physics.step_blocks import augmented_matrices

__all__ = [
    "backlash",
    "saturate",
    "paper_nonlinear",
    "vibration_energy",
    "continuous_system",
    "zoh_step_matrices",
]

_SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


def backlash(
    tau_prev: np.ndarray | float,
    v: np.ndarray | float,
    p: np.ndarray | float,
    Br: np.ndarray | float,
    Bl: np.ndarray | float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """One step of the backlash (play operator), ``docs/model.md`` section 2.

    ``tau = clip(tau_prev, p*(v - Br), p*(v - Bl))``; with ``p > 0`` and
    ``Br > 0 > Bl`` the lower bound never exceeds the upper one.

    Parameters
    ----------
    tau_prev : array_like
        Backlash output at the previous step [N or N m].
    v : array_like
        Command at this step [N/p or N m/p, i.e. units of ``tau / p``].
    p : array_like
        Slope, > 0 [-].
    Br, Bl : array_like
        Right (> 0) and left (< 0) offsets [units of ``v``].
    out : ndarray, optional
        Where to write the result (may be ``tau_prev`` itself for an in-place update).

    Returns
    -------
    ndarray
        New backlash output, shape ``broadcast(tau_prev, v, p, Br, Bl)``.
    """
    lo = np.multiply(p, np.subtract(v, Br))
    hi = np.multiply(p, np.subtract(v, Bl))
    return np.minimum(np.maximum(tau_prev, lo, out=out), hi, out=out)


def saturate(
    tau: np.ndarray | float,
    uL: np.ndarray | float,
    uR: np.ndarray | float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Saturation ``u = min(max(tau, uL), uR)``, ``docs/model.md`` section 2.

    Parameters
    ----------
    tau : array_like
        Backlash output [N or N m].
    uL, uR : array_like
        Lower (< 0) and upper (> 0) bounds [N or N m].
    out : ndarray, optional
        Where to write the result (may be ``tau``).

    Returns
    -------
    ndarray
        Saturated input, shape ``broadcast(tau, uL, uR)``.
    """
    return np.minimum(np.maximum(tau, uL, out=out), uR, out=out)


def paper_nonlinear(signals: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """The paper's nonlinear uncertainty ``[c1 sin(x(l)) xd(l), c2 sin(theta thetad)]``.

    Parameters
    ----------
    signals : ndarray, shape (..., N, n_signals)
        Boundary signals (:data:`flexmas_env.physics.beam.SIGNAL_NAMES` order).
    coef : ndarray, shape (N, 2)
        Per agent ``c1`` [N s/m] (the paper's 0.2) and ``c2`` [N m] (the paper's ``0.1 i``).

    Returns
    -------
    ndarray, shape (..., N, 2)
        The tip force [N] and the hub torque [N m] of the uncertainty's nonlinear part.
    """
    x, xd = signals[..., _SIG["x_tip"]], signals[..., _SIG["xd_tip"]]
    theta, thetad = signals[..., _SIG["theta"]], signals[..., _SIG["thetad"]]
    out = np.empty(signals.shape[:-1] + (2,))
    out[..., 0] = np.sin(x) * xd * coef[:, 0]
    out[..., 1] = np.sin(theta * thetad) * coef[:, 1]
    return out


def vibration_energy(model: BeamModel, z: np.ndarray) -> np.ndarray:
    """The vibration energy ``1/2 q' K q + 1/2 qd' Kv qd`` of one agent's states [J].

    The elastic energy ``1/2 int (T y'^2 + EI y''^2) ds`` and the vibrational kinetic
    energy ``1/2 int rho yd^2 ds`` of the discretization (``K`` has the rigid rotation as
    its zero mode; ``Kv`` is :attr:`~flexmas_env.physics.beam.BeamModel.kinetic_vib`).

    Parameters
    ----------
    model : BeamModel
    z : ndarray, shape (..., 2 n + 2)
        States ``[q, qd]``.

    Returns
    -------
    ndarray, shape (...)
    """
    nq = model.n_dof
    q, qd = z[..., :nq], z[..., nq:]
    elastic = np.einsum("...i,ij,...j->...", q, model.K, q)
    kinetic = np.einsum("...i,ij,...j->...", qd, model.kinetic_vib, qd)
    return 0.5 * elastic + 0.5 * kinetic


def continuous_system(
    model: BeamModel, linear_gain: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """First-order matrices ``(A, Bz)`` of one agent, ``zd = A z + Bz F``.

    ``M qdd + C qd + K q = B F`` with ``F += linear_gain @ (signals @ z)`` gives, on
    ``z = [q, qd]``::

        A  = [[0, I], [-M^-1 K, -M^-1 C] + M^-1 B linear_gain signals]
        Bz = [[0], [M^-1 B]]

    Parameters
    ----------
    model : BeamModel
        Semi-discrete matrices (``n + 1`` generalized coordinates).
    linear_gain : ndarray, shape (2, n_signals), optional
        Linear state feedback folded into ``A`` (the linear uncertainty).

    Returns
    -------
    A : ndarray, shape (2 n + 2, 2 n + 2)
    Bz : ndarray, shape (2 n + 2, 2)
    """
    nq = model.n_dof
    Minv_K = np.linalg.solve(model.M, model.K)
    Minv_C = np.linalg.solve(model.M, model.C)
    Minv_B = np.linalg.solve(model.M, model.B)
    A = np.zeros((2 * nq, 2 * nq))
    A[:nq, nq:] = np.eye(nq)
    A[nq:, :nq] = -Minv_K
    A[nq:, nq:] = -Minv_C
    if linear_gain is not None:
        A[nq:] += Minv_B @ (np.asarray(linear_gain, dtype=float) @ model.signals)
    Bz = np.zeros((2 * nq, 2))
    Bz[nq:] = Minv_B
    return A, Bz


def zoh_step_matrices(
    p: ManipulatorParams, n: int, dt: float, linear_gain: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH matrices ``(Phi, Gamma)`` of one agent: ``z(t + dt) = Phi z(t) + Gamma F``.

    ``[[Phi, Gamma], [0, I]] = expm([[A, Bz], [0, 0]] dt)`` for ``F`` held over the step,
    of the augmented matrix the step blocks exponentiate
    (:func:`flexmas_env.physics.step_blocks.augmented_matrices`): the step blocks' numbers,
    bit for bit.

    Parameters
    ----------
    p : ManipulatorParams
    n : int
        Segments.
    dt : float
        Step [s].
    linear_gain : ndarray, shape (2, n_signals), optional
        The linear uncertainty gain (default none).

    Returns
    -------
    Phi : ndarray, shape (2 n + 2, 2 n + 2)
    Gamma : ndarray, shape (2 n + 2, 2)
    """
    gain = (
        np.zeros((2, len(SIGNAL_NAMES)))
        if linear_gain is None
        else np.asarray(linear_gain, dtype=float)
    )
    aug = augmented_matrices([p], int(n), float(dt), gain)
    ns = aug.shape[-1] - 2
    E = expm(aug)[0]
    return E[:ns, :ns].copy(), E[:ns, ns:].copy()
