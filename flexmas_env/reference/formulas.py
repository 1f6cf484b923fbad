"""The control law (26)-(28) as pure functions on raw arrays: the readable reference.

:func:`sliding_variable`, :func:`barrier_gain`, :func:`robust_term`,
:func:`control_law`, :func:`leaky_step` and :func:`network_inputs` state the
law term by term in SI units, shapes ``(N, 2)`` unless stated. The unit tests
check them by hand and check the controller (:class:`.law.CommandLaw`, which
runs the compiled kernels of :mod:`.compiled`) against them sample by sample.

The control law (docs/model.md section 5), per agent ``i`` and input ``m``
--------------------------------------------------------------------------
::

    s_m     = mu beta_m + nu vel_m              vel_1 = xd(l), vel_2 = thetad
    blf_m   = sec^2(pi beta_m^2 / (2 h_hi_m^2))  if beta_m > 0
              sec^2(pi beta_m^2 / (2 h_lo_m^2))  if beta_m <= 0        (q(beta) of (26))
    v_m     = - k_m betad_m - kappa_m s_m - kappabar_m beta_m
              - blf_m / nu * (Hbar beta_m)_i
              - What_m . Phi_m(Xbar_m)
              - s_m Dhat_m / (|s_m| + phi(t))                           (26)
    What_m' = sigma_m s_m Phi_m - sigma_m varrho(t) What_m              (27)
    Dhat_m' = varpi_m s_m^2 / (|s_m| + phi(t)) - varpi_m varrho(t) Dhat_m   (28)

with ``varrho(t) = phi(t) = e^{-t}`` (paper section 4; ``ControllerGains.varrho``
/ ``.phi``). The law's knobs (:data:`flexmas_env.reference.interface.LAW_KNOBS`) act on
the gains before (26): ``k_m -> k_scale_m k_m``, ``kappa_m -> kappa_scale_m kappa_m``,
``phi(t) = max(e^{-t}, phi_floor)``; the functions here take the gains in force
(``CommandLaw.gains``). Network inputs ``Xbar_1 = [xd(l), x(l), y'(l), y''(l), v1]``,
``Xbar_2 = [thetad, theta, y(l), y''(0), v2]``; Gaussian features of
:func:`flexmas_env.reference.gains.rbf_features` with the centres, widths and
scales of :func:`flexmas_env.reference.gains.default_rbf` (7 nodes on the
diagonal of the scaled box, width 1).

Decisions (the paper leaves them open)
--------------------------------------
* ``y''(l)`` in ``Xbar_1``: **kept, as the constant 0** (it is identically 0 by
  (1b) and no observation carries it). Every default centre has 0 in that
  coordinate, so it contributes exactly nothing to any feature: numerically
  the same as dropping it, while a custom centre with a non-zero coordinate
  there still sees the input the paper specifies.
* ``v`` inside its own network input: **the previous sample's raw ``v``**
  (``v_{k-1}``, 0 before the first sample).
* Integration of (27)-(28) over one sample ``T`` (= ``env.sample_time``):
  **exact exponential with the forcing held** (zero-order hold of ``s_k``,
  ``Phi_k``, ``varrho(t_k)``, ``phi(t_k)``)::

      x_{k+1} = exp(-r T) x_k + T E(r T) f_k,   E(z) = (1 - e^{-z}) / z,
      r = sigma varrho(t_k) (or varpi varrho(t_k)),  f = sigma s Phi (or varpi s^2/(|s|+phi))

  It is the exact solution of the linear leakage over the sample, stable for
  every ``T`` (``0 < exp(-rT) <= 1``) and keeps ``Dhat >= 0`` (its forcing is
  ``>= 0``); ``E`` is evaluated with ``expm1`` (and ``E(0) = 1``) so a vanishing
  ``varrho`` makes it forward Euler without cancellation. At ``T = 1 ms`` the
  leakage is tiny (``r T <= 5e-3``): forward Euler would be stable too, the
  exact form just removes the question for larger ``T``.
* Raw ``v`` everywhere inside: the trigger error ``e = vartheta - v``, the
  network input and the adaptive laws use the unclipped ``v``; the held
  command ``vartheta`` is raw too. Only the *transmitted* command is clipped
  to the action space (``|action| <= 1``, i.e. ``|command| <= action_scale``).
  The action scale is 1.25 times the end of the actuator's unsaturated
  command range, beyond which every command gives the same saturated output
  whatever the backlash state
  (:meth:`~flexmas_env.physics.actuator.Actuator.unsaturated_command_range`),
  so the clipping does not change ``u`` (the paper run's test checks it
  sample by sample).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .gains import ControllerGains

__all__ = [
    "sliding_variable",
    "barrier_gain",
    "robust_term",
    "control_law",
    "leaky_step",
    "network_inputs",
]

# network inputs per input m (first four; the fifth is v_{k-1}); None = identically 0 (y''(l))
_NETWORK_OBS: tuple[tuple[str | None, ...], tuple[str | None, ...]] = (
    ("xd_tip", "x_tip", "dy_tip", None),
    ("thetad", "theta", "y_tip", "ddy_root"),
)

#: The largest argument of sec^2 in the barrier term: beyond the bound (8) the barrier is
#: undefined; we cap it at pi/2 (1 - 1e-6), sec^2 ~ 4e11, an effectively infinite push back.
_BLF_ARG_MAX = 0.5 * math.pi * (1.0 - 1e-6)

# --------------------------------------------------------------------------------------
# pure functions of the control law (raw arrays, SI units; shapes (N, 2) unless stated)
# --------------------------------------------------------------------------------------


def sliding_variable(
    beta: np.ndarray, velocity: np.ndarray, mu: np.ndarray, nu: np.ndarray
) -> np.ndarray:
    """``s_m = mu beta_m + nu vel_m`` (after (28)).

    Parameters
    ----------
    beta : ndarray, shape (N, 2)
        ``[beta1, beta2]`` [m, rad].
    velocity : ndarray, shape (N, 2)
        ``[xd(l), thetad]`` [m/s, rad/s].
    mu, nu : ndarray, shape (N,)
        Per-agent weights.

    Returns
    -------
    ndarray, shape (N, 2)
    """
    return mu[:, None] * beta + nu[:, None] * velocity


def barrier_gain(beta: np.ndarray, h_lo: np.ndarray, h_hi: np.ndarray) -> np.ndarray:
    """The tangent-barrier factor of (26) with its asymmetric branch.

    ``sec^2(pi beta^2 / (2 h_hi^2))`` where ``beta > 0`` (``q(beta) = 1``), else
    ``sec^2(pi beta^2 / (2 h_lo^2))`` (``q(beta) = 0``, ``beta <= 0``).

    Parameters
    ----------
    beta : ndarray, shape (..., 2)
        ``[beta1, beta2]``.
    h_lo, h_hi : ndarray, shape (2,) or broadcastable to ``beta``
        Constraint magnitudes of (8): ``-h_lo < beta < h_hi`` (> 0).

    Returns
    -------
    ndarray, shape of ``beta``
        ``>= 1``; it grows without bound as ``beta`` approaches the bound. Outside
        the bound (where the barrier is undefined) the argument is capped just
        below ``pi/2`` (about ``4e11``).
    """
    h = np.where(beta > 0.0, h_hi, h_lo)
    arg = np.minimum((0.5 * math.pi) * (beta / h) ** 2, _BLF_ARG_MAX)
    c = np.cos(arg)
    return 1.0 / (c * c)


def robust_term(s: np.ndarray, dhat: np.ndarray, phi: float | np.ndarray) -> np.ndarray:
    """``s Dhat / (|s| + phi)``, the disturbance-compensation term of (26)."""
    return s * dhat / (np.abs(s) + phi)


def control_law(
    beta: np.ndarray,
    betad: np.ndarray,
    hbeta: np.ndarray,
    s: np.ndarray,
    blf: np.ndarray,
    nn: np.ndarray,
    robust: np.ndarray,
    gains: ControllerGains,
) -> np.ndarray:
    """The command ``v`` of (26).

    ``v = -k betad - kappa s - kappabar beta - blf / nu * (Hbar beta) - nn - robust``.

    Parameters
    ----------
    beta, betad, hbeta : ndarray, shape (N, 2)
        ``beta_m``, ``betad_m`` and ``(Hbar beta_m)_i`` of agent ``i`` (protocol (7)).
    s : ndarray, shape (N, 2)
        Sliding variables.
    blf : ndarray, shape (N, 2)
        :func:`barrier_gain`.
    nn : ndarray, shape (N, 2)
        ``What_m . Phi_m(Xbar_m)``.
    robust : ndarray, shape (N, 2)
        :func:`robust_term`.
    gains : ControllerGains

    Returns
    -------
    ndarray, shape (N, 2)
        Raw command [N, N m] (unclipped).
    """
    return -(
        gains.k * betad
        + gains.kappa * s
        + gains.kappabar * beta
        + blf * hbeta / gains.nu[:, None]
        + nn
        + robust
    )


def leaky_step(x: np.ndarray, rate: np.ndarray, forcing: np.ndarray, dt: float) -> np.ndarray:
    """Exact step of ``x' = -rate x + forcing`` over ``dt`` with ``rate`` and ``forcing`` held.

    ``x + = exp(-rate dt) x + dt E(rate dt) forcing``, ``E(z) = (1 - e^{-z}) / z``,
    ``E(0) = 1``. Stable for every ``dt`` (``rate >= 0``).

    Parameters
    ----------
    x : ndarray
        State at the start of the sample.
    rate : ndarray, broadcastable to ``x``
        ``>= 0`` [1/s] (``sigma varrho`` or ``varpi varrho``).
    forcing : ndarray, broadcastable to ``x``
        Units of ``x`` per second.
    dt : float
        Sample period [s], > 0.

    Returns
    -------
    ndarray
        State at the end of the sample.
    """
    z = np.asarray(rate, dtype=float) * dt
    em1 = np.expm1(-z)  # e^{-z} - 1
    with np.errstate(divide="ignore", invalid="ignore"):
        E = np.where(z > 0.0, -em1 / np.where(z > 0.0, z, 1.0), 1.0)
    return (1.0 + em1) * x + (dt * E) * forcing


def network_inputs(
    observed: Mapping[str, np.ndarray], v_prev: np.ndarray, command_input: bool = True
) -> np.ndarray:
    """The network inputs ``Xbar_m`` of both inputs, shape (N, 2, 5), physical units.

    Parameters
    ----------
    observed : mapping name -> ndarray (N,)
        Raw observation entries by name (``xd_tip, x_tip, dy_tip, thetad, theta,
        y_tip, ddy_root``).
    v_prev : ndarray, shape (N, 2)
        The previous sample's raw command ``v_{k-1}``.
    command_input : bool
        False replaces the command coordinate by 0 (the practical option
        ``network_command_input=False``).

    Returns
    -------
    ndarray, shape (N, 2, 5)
        ``[:, 0] = [xd(l), x(l), y'(l), y''(l) = 0, v1_{k-1}]``,
        ``[:, 1] = [thetad, theta, y(l), y''(0), v2_{k-1}]``.
    """
    n = v_prev.shape[0]
    X = np.zeros((n, 2, 5))
    for m, names in enumerate(_NETWORK_OBS):
        for j, name in enumerate(names):
            if name is not None:
                X[:, m, j] = observed[name]
    if command_input:
        X[:, :, 4] = v_prev
    return X
