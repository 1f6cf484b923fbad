"""The paper's adaptive event-triggered boundary controller (26)-(32) as a policy of ``flexmas_v0``.

:class:`PaperETCController` reads only the agents' observations (unscaled with
the env's documented scales) and static knowledge: the gains
(:mod:`.gains`), the output bounds of the scenario (``env.scenario.h_lo`` /
``h_hi``, the one place they live), the sample time and the action scale. It
returns actions in the env's action space. The control law is also written as
pure functions on raw arrays (:func:`sliding_variable`, :func:`barrier_gain`,
:func:`robust_term`, :func:`control_law`, :func:`leaky_step`,
:func:`network_inputs`): the readable reference that the unit tests check by
hand and against which they check the controller's fused, buffered
implementation sample by sample (the controller computes every linear
quantity in one per-agent matrix product and keeps ``[What, Dhat]`` in one
array, for speed).

The control law (MODEL.md section 5), per agent ``i`` and input ``m``
---------------------------------------------------------------------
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
/ ``.phi``). Network inputs ``Xbar_1 = [xd(l), x(l), y'(l), y''(l), v1]``,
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
  whatever the backlash state (:meth:`flexmas_env.actuator.Actuator.unsaturated_command_range`),
  so the clipping does not change ``u`` (the paper run's test checks it
  sample by sample).

Order of operations at sample ``k`` (MODEL.md section 6)
--------------------------------------------------------
1. Read the observation: boundary signals, ``beta``, ``betad``, ``Hbar beta``, ``t_k``.
2. ``s_k``, ``blf_k``, ``Phi_k = Phi(Xbar_k)`` with ``v_{k-1}``, and ``v_k`` from
   ``What_k``, ``Dhat_k``, ``phi(t_k)``.
3. ``e_k = vartheta_{k-1} - v_k``; the trigger decides with ``e_k``, ``s_k``,
   ``vartheta_{k-1}``, ``t_k`` (the first sample always transmits);
   ``vartheta_k = v_k`` where it fires, else ``vartheta_{k-1}``; the trigger's
   internal variable advances with the post-decision error.
4. ``What_{k+1}``, ``Dhat_{k+1}`` from ``s_k``, ``Phi_k`` (exact exponential above).
5. Action: ``clip(vartheta_k / action_scale, -1, 1)`` and the transmit flags (+1 / -1).

Variants
--------
``variant="faithful"`` (default) is the paper as specified. ``variant="practical"``
switches on :data:`PRACTICAL_OPTIONS`: a floor ``phi >= 0.01`` on the boundary
layer of the robust term, which stops it from becoming a relay that chatters
(the cause of most of the faithful variant's events). Every candidate change
is a keyword option that can be given on its own (:class:`ControllerOptions`);
``docs/reference_controller.md`` has the measured effect of each.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from .gains import ControllerGains, paper_gains
from .triggers import TRIGGER_NAMES, Trigger, make_trigger

__all__ = [
    "PaperETCController",
    "ControllerOptions",
    "FAITHFUL_OPTIONS",
    "PRACTICAL_OPTIONS",
    "VARIANTS",
    "OBSERVATION_INPUTS",
    "sliding_variable",
    "barrier_gain",
    "robust_term",
    "control_law",
    "leaky_step",
    "network_inputs",
]

#: Observation entries the controller reads (looked up by name in ``env.observation_names``).
OBSERVATION_INPUTS: tuple[str, ...] = (
    "theta",
    "thetad",
    "y_tip",
    "x_tip",
    "xd_tip",
    "dy_tip",
    "ddy_root",
    "beta1",
    "beta2",
    "betad1",
    "betad2",
    "hbeta1",
    "hbeta2",
    "time",
)

# network inputs per input m (first four; the fifth is v_{k-1}); None = identically 0 (y''(l))
_NETWORK_OBS: tuple[tuple[str | None, ...], tuple[str | None, ...]] = (
    ("xd_tip", "x_tip", "dy_tip", None),
    ("thetad", "theta", "y_tip", "ddy_root"),
)

#: The largest argument of sec^2 in the barrier term: beyond the bound (8) the barrier is
#: undefined; we cap it at pi/2 (1 - 1e-6), sec^2 ~ 4e11, an effectively infinite push back.
_BLF_ARG_MAX = 0.5 * math.pi * (1.0 - 1e-6)


#: Transmit flag values of the action, indexed by the boolean decision (False -> -1, True -> +1).
_FLAGS = np.array([-1.0, 1.0], dtype=np.float32)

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


# --------------------------------------------------------------------------------------
# options and variants
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerOptions:
    """Switches between the paper's controller and the practical changes, one field each.

    Parameters
    ----------
    phi_floor : float
        (a) ``phi(t) = max(e^{-t}, phi_floor)`` in the robust term of (26) and in
        (28): a boundary layer that does not vanish (0 = the paper).
    network_command_input : bool
        (b) False removes ``v`` from the network inputs (its coordinate is 0);
        True (the paper) feeds the previous sample's ``v``.
    g_max : float or None
        (c) Upper bound on the paper trigger's internal variable ``g`` (units of
        ``v^2``); None = unbounded (the paper). Only for ``paper`` / ``paper-alt``.
    varrho_floor : float
        (d) ``varrho(t) = max(e^{-t}, varrho_floor)`` in the leakage of (27)-(28)
        (0 = the paper).
    """

    phi_floor: float = 0.0
    network_command_input: bool = True
    g_max: float | None = None
    varrho_floor: float = 0.0

    def __post_init__(self) -> None:
        for name in ("phi_floor", "varrho_floor"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, v)
        if not isinstance(self.network_command_input, (bool, np.bool_)):
            raise ValueError(
                f"network_command_input must be a bool, got {self.network_command_input!r}"
            )
        object.__setattr__(self, "network_command_input", bool(self.network_command_input))
        if self.g_max is not None:
            g = float(self.g_max)
            if not (math.isfinite(g) and g > 0.0):
                raise ValueError(f"g_max must be None or a finite number > 0, got {g!r}")
            object.__setattr__(self, "g_max", g)

    def changes(self) -> dict[str, Any]:
        """The fields that differ from the paper (:data:`FAITHFUL_OPTIONS`)."""
        base = ControllerOptions()
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if getattr(self, f.name) != getattr(base, f.name)
        }


#: The paper as specified.
FAITHFUL_OPTIONS = ControllerOptions()

#: The practical variant: the smallest set of changes that brings the event rate down
#: while keeping tracking, vibration and the constraints (docs/reference_controller.md).
PRACTICAL_OPTIONS = ControllerOptions(phi_floor=0.01)

#: ``variant`` name -> options.
VARIANTS: Mapping[str, ControllerOptions] = MappingProxyType(
    {"faithful": FAITHFUL_OPTIONS, "practical": PRACTICAL_OPTIONS}
)


# --------------------------------------------------------------------------------------
# the policy
# --------------------------------------------------------------------------------------


class PaperETCController:
    """The paper's event-triggered boundary controller as a ``flexmas_v0`` policy.

    Parameters
    ----------
    env : FlexMASParallelEnv
        Supplies the static knowledge: ``observation_names``, ``observation_scale``,
        ``action_scale`` (N, 2), ``sample_time``, ``possible_agents`` and
        ``scenario`` (``h_lo``, ``h_hi``). The controller never reads the
        simulator.
    trigger : str or Trigger
        One of :data:`flexmas_env.reference.triggers.TRIGGER_NAMES` (``"paper"``,
        ``"paper-alt"``, ``"etc-39"``, ``"etc-43"``, ``"time"``), or a trigger object.
    variant : str
        ``"faithful"`` (default, the paper) or ``"practical"`` (:data:`PRACTICAL_OPTIONS`).
    gains : ControllerGains, optional
        Default :func:`flexmas_env.reference.gains.paper_gains` for the env's
        number of agents (the generic rule for ``N != 6``).
    **options
        Fields of :class:`ControllerOptions`, overriding the variant's values
        one at a time (e.g. ``phi_floor=0.05``).

    Attributes
    ----------
    options : ControllerOptions
        What is in force.
    trigger : Trigger
        The trigger object (batch size 1); :attr:`trigger_internal` its variable.
    event_counts : ndarray of int, shape (N, 2)
        Events since the last reset (the first sample counts).

    Notes
    -----
    ``__call__`` expects the observation dict of every possible agent (the env
    ends all agents at once). It is vectorized over agents: no Python loop
    over agents except packing the result dict.
    """

    def __init__(
        self,
        env: Any,
        trigger: str | Trigger = "paper",
        variant: str = "faithful",
        gains: ControllerGains | None = None,
        **options: Any,
    ) -> None:
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {tuple(VARIANTS)}, got {variant!r}")
        known = {f.name for f in fields(ControllerOptions)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"unknown option(s) {unknown}; allowed: {sorted(known)}")
        self.variant = variant
        self.options: ControllerOptions = replace(VARIANTS[variant], **options)

        self.agents: tuple[str, ...] = tuple(env.possible_agents)
        N = len(self.agents)
        self.n_agents = N
        if gains is None:
            gains = paper_gains(N, generic=True)
        if not isinstance(gains, ControllerGains):
            raise TypeError(f"gains must be a ControllerGains, got {type(gains).__name__}")
        if gains.n_agents != N:
            raise ValueError(f"gains are for {gains.n_agents} agents, the env has {N}")
        opt = self.options
        gains = gains.replace(
            phi_floor=max(gains.phi_floor, opt.phi_floor),
            varrho_floor=max(gains.varrho_floor, opt.varrho_floor),
        )
        self.gains = gains
        self.sample_time = float(env.sample_time)
        if not self.sample_time > 0:
            raise ValueError(f"env.sample_time must be > 0, got {self.sample_time!r}")
        self.action_scale = np.array(env.action_scale, dtype=float)
        if self.action_scale.shape != (N, 2):
            raise ValueError(f"env.action_scale must have shape ({N}, 2)")
        sc = env.scenario
        self.h_lo = np.array(sc.h_lo, dtype=float)  # (2,): the scenario is the one source
        self.h_hi = np.array(sc.h_hi, dtype=float)

        # --------------------------------------------------------------- trigger
        if isinstance(trigger, Trigger):
            if opt.g_max is not None:
                raise ValueError("g_max applies to a trigger built by name, not to an object")
            self.trigger = trigger
            self.trigger_name = trigger.name
        else:
            if trigger not in TRIGGER_NAMES:
                raise ValueError(
                    f"unknown trigger {trigger!r}; allowed: {', '.join(map(repr, TRIGGER_NAMES))}"
                )
            kw = {}
            if opt.g_max is not None:
                if trigger not in ("paper", "paper-alt"):
                    raise ValueError(f"g_max applies to the paper trigger only, not {trigger!r}")
                kw["g_max"] = opt.g_max
            self.trigger = make_trigger(trigger, N, **kw)
            self.trigger_name = trigger

        # ------------------------------------------------------ observation map
        names = tuple(env.observation_names)
        missing = [nm for nm in OBSERVATION_INPUTS if nm not in names]
        if missing:
            raise ValueError(f"the env's observation lacks {missing} (the control law needs them)")
        self._n_obs = K = len(names)
        self._obs_scale = np.asarray(env.observation_scale, dtype=float).copy()
        if self._obs_scale.shape != (K,):
            raise ValueError(f"env.observation_scale must have shape ({K},)")
        p = {nm: names.index(nm) for nm in OBSERVATION_INPUTS}
        self._pos = p
        for a, b in (("beta1", "beta2"), ("hbeta1", "hbeta2")):
            if p[b] != p[a] + 1:
                raise ValueError(f"the observation must hold {a} and {b} side by side")
        self._sl_beta = slice(p["beta1"], p["beta2"] + 1)
        self._sl_hbeta = slice(p["hbeta1"], p["hbeta2"] + 1)
        self._i_time = p["time"]
        S = np.stack(gains.rbf_scales)  # (2, 5)
        self._vfac = (1.0 / S[:, 4]) if opt.network_command_input else np.zeros(2)
        # RBF centres (scaled) padded to a common node count; padded nodes have feature 0
        P = max(gains.n_nodes)
        self._P = P
        Cs = np.zeros((2, P, 5))
        inv_b2 = np.zeros((2, P))
        mask = np.zeros((2, P))
        for m in range(2):
            pm = gains.n_nodes[m]
            Cs[m, :pm] = gains.rbf_centres[m] / S[m]
            inv_b2[m, :pm] = 1.0 / gains.rbf_widths[m] ** 2
            mask[m, :pm] = 1.0
        self._Cs = Cs
        self._neg_inv_b2 = -inv_b2
        self._node_mask = None if np.all(mask == 1.0) else mask

        # -------------------------------------------------------- constants (N, 2)
        g = gains
        # One per-agent linear map of the raw observation (N, K) gives, in one matmul:
        #   rows 0-1   s_m = mu beta_m + nu vel_m
        #   rows 2-3   -(k_m betad_m + kappa_m s_m + kappabar_m beta_m)
        #   rows 4-8   Xbar_1 / S_1 (row 8, the command slot, is set to v1_{k-1} / S afterwards)
        #   rows 9-13  Xbar_2 / S_2 (row 13 likewise)
        #   rows 14-15 -(Hbar beta_m)_i / nu (the barrier term before its sec^2 factor)
        Mlin = np.zeros((N, 16, K))
        for m, (b, bd, vel) in enumerate(
            (("beta1", "betad1", "xd_tip"), ("beta2", "betad2", "thetad"))
        ):
            Mlin[:, m, p[b]] = g.mu
            Mlin[:, m, p[vel]] = g.nu
            Mlin[:, 2 + m, p[b]] = -(g.kappa[:, m] * g.mu + g.kappabar[:, m])
            Mlin[:, 2 + m, p[vel]] = -g.kappa[:, m] * g.nu
            Mlin[:, 2 + m, p[bd]] = -g.k[:, m]
            for j, nm in enumerate(_NETWORK_OBS[m]):
                if nm is not None:  # y''(l) stays 0
                    Mlin[:, 4 + 5 * m + j, p[nm]] = 1.0 / S[m, j]
            Mlin[:, 14 + m, p[("hbeta1", "hbeta2")[m]]] = -1.0 / g.nu
        self._Mlin = Mlin
        # The estimates live in one array E = [What (P nodes), Dhat] of shape (N, 2, P + 1),
        # multiplied by the "features" F = [Phi(Xbar), s / (|s| + phi)]: E . F is the
        # network term plus the robust term of (26). (27)-(28) are then one leaky update
        # E+ = exp(-rate T) E + T rate E(rate T) s F with rate = [sigma]*P + [varpi]
        # (times varrho(t)).
        rate = np.concatenate(
            [np.repeat(g.sigma[:, :, None], P, axis=2), g.varpi[:, :, None]], axis=2
        )
        self._rate_dt = rate * self.sample_time
        self._neg_rate_dt = -self._rate_dt
        c_hi = (0.5 * math.pi) / self.h_hi**2
        c_lo = (0.5 * math.pi) / self.h_lo**2
        self._c_hi = np.broadcast_to(c_hi, (N, 2)).copy()
        self._c_lo = np.broadcast_to(c_lo, (N, 2)).copy()
        self._symmetric_bounds = bool(np.array_equal(c_hi, c_lo))
        self._inv_action_scale = 1.0 / self.action_scale

        # ----------------------------------------------------------------- buffers
        self._raw = np.empty((N, K))
        self._diff = np.empty((N, 2, P, 5))
        self._d2 = np.empty((N, 2, P))
        self._F = np.zeros((N, 2, P + 1))  # [Phi, s / (|s| + phi)]
        self._phi_feat = self._F[:, :, :P]
        self._sat = self._F[:, :, P]
        self._EF = np.empty((N, 2, P + 1))
        self._c = np.empty((N, 2))
        self._z = np.empty((N, 2, P + 1))
        self._decay = np.empty((N, 2, P + 1))
        self._gain = np.empty((N, 2, P + 1))
        self._Xs = np.zeros((N, 2, 5))  # the last call's scaled network input (diagnostics)
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self, seed: int | None = None) -> None:
        """Initial adaptive estimates (0), held commands (0), trigger; ``seed`` is unused.

        The controller is deterministic; ``seed`` is accepted for the policy protocol.
        """
        N, P = self.n_agents, self._P
        self._E = np.zeros((N, 2, P + 1))  # [What_m,i (27), Dhat_m,i (28)]; both 0 at t = 0
        self._W = self._E[:, :, :P]  # views
        self._D = self._E[:, :, P]
        self._v = np.zeros((N, 2))  # raw v_k of the last call
        self._v_prev = np.zeros((N, 2))  # v_{k-1} for the network input
        self._held = np.zeros((N, 2))  # raw vartheta
        self._s = np.zeros((N, 2))
        self._trig = np.zeros((N, 2), dtype=bool)
        self.event_counts = np.zeros((N, 2), dtype=np.int64)
        self.n_calls = 0
        self.trigger.reset(1, N)

    @property
    def continuous_command(self) -> np.ndarray:
        """Raw ``v`` of the last call, shape (N, 2) [N, N m] (what time-triggering would send)."""
        return self._v.copy()

    @property
    def held_command(self) -> np.ndarray:
        """Raw held command ``vartheta`` after the last call, shape (N, 2) [N, N m] (unclipped)."""
        return self._held.copy()

    @property
    def last_s(self) -> np.ndarray:
        """Sliding variables ``s_m`` of the last call, shape (N, 2)."""
        return self._s.copy()

    @property
    def last_triggered(self) -> np.ndarray:
        """Transmit flags of the last call, shape (N, 2) bool."""
        return self._trig.copy()

    @property
    def weights(self) -> np.ndarray:
        """``What_m,i``, shape (N, 2, P) (padded nodes are 0), for the next sample."""
        return self._W.copy()

    @property
    def dhat(self) -> np.ndarray:
        """``Dhat_m,i``, shape (N, 2), for the next sample."""
        return self._D.copy()

    @property
    def trigger_internal(self) -> np.ndarray | None:
        """The trigger's internal variable (``g`` or ``n``), shape (N, 2), or None."""
        x = self.trigger.internal
        return None if x is None else x[0].copy()

    def network_command_gain(self) -> np.ndarray:
        """``|d(What . Phi) / d v_{k-1}|`` at the last sample's network input, shape (N, 2).

        The gain of the network term's feedback from the previous command into
        the next one (with the weights after the last update). A value >= 1 lets
        ``v`` flip sign from sample to sample through the network alone; 0 when
        the command is not a network input (option ``network_command_input=False``).
        """
        if not self.options.network_command_input or self.n_calls == 0:
            return np.zeros((self.n_agents, 2))
        dx_all = self._Xs[:, :, None, :] - self._Cs
        Phi = np.exp(np.einsum("nmpk,nmpk->nmp", dx_all, dx_all) * self._neg_inv_b2)
        if self._node_mask is not None:
            Phi = Phi * self._node_mask
        # dPhi_j/dv = Phi_j * (-2 (Xs_v - Cs_jv) / B_j^2) / S_v
        dx = self._Xs[:, :, None, 4] - self._Cs[None, :, :, 4]
        dphi = Phi * (2.0 * self._neg_inv_b2) * dx * self._vfac[None, :, None]
        return np.abs(np.add.reduce(self._W * dphi, axis=-1))

    # ------------------------------------------------------------------ call
    def raw_inputs(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        """The raw observations of every agent, shape (N, n_obs), float64, SI units.

        ``raw = scaled * observation_scale`` (the env's ``unscale_observation``).
        """
        try:
            obs = np.array([observations[a] for a in self.agents], dtype=np.float64)
        except KeyError as exc:
            raise ValueError(
                f"observations lack agent {exc.args[0]!r}; the controller needs every agent"
            ) from None
        if obs.shape != self._raw.shape:
            raise ValueError(
                f"observations must have shape ({self._n_obs},) per agent, got {obs.shape[1:]}"
            )
        return np.multiply(obs, self._obs_scale, out=obs)

    def features(self, Xs: np.ndarray) -> np.ndarray:
        """RBF features of scaled network inputs ``Xs`` (N, 2, 5) -> (N, 2, P)."""
        diff, d2, out = self._diff, self._d2, self._phi_feat
        np.subtract(Xs[:, :, None, :], self._Cs, out=diff)
        np.einsum("nmpk,nmpk->nmp", diff, diff, out=d2)
        d2 *= self._neg_inv_b2
        np.exp(d2, out=out)
        if self._node_mask is not None:
            out *= self._node_mask
        return out

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One sample of the controller: observations in, float32 actions (4,) per agent out.

        Parameters
        ----------
        observations : dict agent -> ndarray (n_obs,)
            The env's scaled observations of every agent.

        Returns
        -------
        dict agent -> ndarray float32 (4,)
            ``[clip(vartheta_1 / scale_1), clip(vartheta_2 / scale_2), +-1, +-1]``:
            the held commands (clipped to ``[-1, 1]``) and the transmit flags (+1 transmit).
        """
        raw = self.raw_inputs(observations)
        g = self.gains
        t = float(raw[0, self._i_time])
        N = self.n_agents

        # 1. linear maps of the observation: s, -(k betad + kappa s + kappabar beta), Xbar / S
        lin = np.matmul(self._Mlin, raw[:, :, None])[:, :, 0]  # a new (N, 14) array
        s = lin[:, 0:2]
        v = lin[:, 2:4]
        Xs = lin[:, 4:14].reshape(N, 2, 5)  # a view
        np.multiply(self._v_prev, self._vfac, out=Xs[:, :, 4])  # v_{k-1} (0 if option b)
        self._Xs = Xs

        # 2. barrier term blf / nu * (Hbar beta): sec^2(c beta^2), c = pi / (2 h^2) by branch
        beta = raw[:, self._sl_beta]
        c = self._c
        if self._symmetric_bounds:
            np.multiply(self._c_hi, beta, out=c)
        else:
            np.multiply(np.where(beta > 0.0, self._c_hi, self._c_lo), beta, out=c)
        c *= beta
        np.minimum(c, _BLF_ARG_MAX, out=c)
        np.cos(c, out=c)
        c *= c
        np.divide(lin[:, 14:16], c, out=c)  # -(Hbar beta) / (nu cos^2)
        v += c

        # 3.-4. network and robust terms: E . F, F = [Phi(Xbar), s / (|s| + phi)]
        self.features(Xs)  # into F[..., :P]
        sat = self._sat
        np.abs(s, out=sat)
        sat += g.phi(t)
        np.divide(s, sat, out=sat)
        F = self._F
        EF = np.multiply(self._E, F, out=self._EF)
        v -= np.add.reduce(EF, axis=-1)

        # 5. trigger: e = vartheta_{k-1} - v_k (raw values everywhere)
        held = self._held
        e = held - v
        trig = self.trigger.should_trigger(e[None], s[None], held[None], t, self.sample_time)[0]
        np.copyto(held, v, where=trig)
        self.event_counts += trig

        # 6. adaptive laws (27)-(28) over one sample: exact exponential, forcing held
        z = np.multiply(self._neg_rate_dt, g.varrho(t), out=self._z)  # -rate T
        decay = np.expm1(z, out=self._decay)  # e^{-rate T} - 1
        gain = self._gain
        if z[0, 0, 0] != 0.0:  # T rate E(rate T) = T rate (1 - e^{-rate T}) / (rate T)
            np.divide(decay, z, out=gain)
            gain *= self._rate_dt
        else:  # vanishing leakage: forward Euler is exact
            gain[...] = self._rate_dt
        decay += 1.0  # e^{-rate T}
        E = self._E
        E *= decay
        F *= s[:, :, None]  # forcing / rate: [s Phi, s^2 / (|s| + phi)]
        F *= gain
        E += F

        self._v_prev = v
        self._v = v
        self._s = s
        self._trig = trig
        self.n_calls += 1

        # 7. actions: held command clipped to the action space, transmit flags +-1
        act = np.empty((N, 4), dtype=np.float32)
        cmd = act[:, :2]
        np.multiply(held, self._inv_action_scale, out=cmd, casting="same_kind")
        np.minimum(cmd, 1.0, out=cmd)
        np.maximum(cmd, -1.0, out=cmd)
        act[:, 2:] = _FLAGS[trig.view(np.uint8)]
        return dict(zip(self.agents, act, strict=True))

    def __repr__(self) -> str:
        ch = self.options.changes()
        return (
            f"PaperETCController(trigger={self.trigger_name!r}, variant={self.variant!r}, "
            f"n_agents={self.n_agents}, changes={ch})"
        )
