"""The paper's adaptive event-triggered boundary controller (26)-(32) as a policy of ``flexmas_v0``.

:class:`PaperETCController` reads only the agents' observations (unscaled with
the env's documented scales) and static knowledge: the gains
(:mod:`.gains`), the output bounds of the scenario (``env.scenario.h_lo`` /
``h_hi``, the one place they live), the sample time and the action scale. It
returns actions in the env's action space.

Pieces
------
* :class:`InterfaceSpec`: that static knowledge as plain data (frozen,
  picklable, a JSON-ready dict round trip), built from an env
  (:meth:`InterfaceSpec.from_env`, a single or a vector env) or a dict, so a
  worker process or a learner can build a controller without an env.
* :class:`CommandLaw`: the command law (26) and the adaptive laws (27)-(28),
  batched over ``(B, N, 2)``: ``v, s = law(obs)`` (steps 1-2 below), then
  ``law.advance()`` (step 4). A policy that chooses the transmissions itself
  (a learned trigger) decides between the two, where the trigger does.
* :class:`PaperETCController`: ``CommandLaw`` + a trigger (:mod:`.triggers`)
  + the hold of the transmitted command. The dict API (one env) as a
  ``flexmas_v0`` policy; :meth:`PaperETCController.act` on ``(B, N, D)``
  arrays (a vector env: every copy has its own clock, the ``time`` entry of
  its observation, and :meth:`PaperETCController.reset_copies` restarts single
  copies on autoreset). Each copy's actions are bit-identical to a controller
  of its own fed that copy's observations.

The control law is also written as
pure functions on raw arrays (:func:`sliding_variable`, :func:`barrier_gain`,
:func:`robust_term`, :func:`control_law`, :func:`leaky_step`,
:func:`network_inputs`): the readable reference that the unit tests check by
hand and against which they check the controller sample by sample. The
controller itself runs compiled kernels (:mod:`.kernels`: one loop over the
``B * N`` agent-copies per step, with NumPy's ``cos``, ``exp`` and ``expm1``
between them, and every sum in the order NumPy's matrix product, ``einsum`` and
``add.reduce`` used before, so that the published runs are unchanged bit for bit);
with the paper's trigger the steps after the transcendental functions are one
kernel call (:func:`.kernels.paper_controller_tail`).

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

Order of operations at sample ``k`` (docs/model.md section 6.2)
---------------------------------------------------------------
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

from . import kernels as _k
from .gains import ControllerGains, paper_gains
from .triggers import TRIGGER_NAMES, PaperDynamicETC, Trigger, make_trigger

__all__ = [
    "PaperETCController",
    "CommandLaw",
    "InterfaceSpec",
    "as_interface_spec",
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
# the interface: what a policy may know about the env, as plain data
# --------------------------------------------------------------------------------------


def _float_tuple(name: str, value: Any, shape: tuple[int, ...], positive: bool = True) -> Any:
    """``value`` as (nested) tuples of Python floats of ``shape``, finite (and > 0)."""
    a = np.array(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)) or (positive and not np.all(a > 0.0)):
        raise ValueError(f"{name} must be finite{' and > 0' if positive else ''}, got {a}")
    return tuple(tuple(row) for row in a.tolist()) if a.ndim == 2 else tuple(a.tolist())


def _names(name: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        raise TypeError(f"{name} must be a sequence of names, not a string")
    out = tuple(value)
    if not out or not all(isinstance(x, str) for x in out):
        raise ValueError(f"{name} must be a non-empty sequence of str, got {value!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name} has duplicates: {out}")
    return out


@dataclass(frozen=True)
class InterfaceSpec:
    """Everything the controller knows about the env, as plain data.

    Picklable, hashable, and a round trip through :meth:`to_dict` /
    :meth:`from_dict` (lists, floats and strings only: JSON-ready), so a worker
    process or an RLlib learner can build a controller without an env.
    Numbers are stored as Python floats (exactly the env's float64 values).

    Parameters
    ----------
    agents : tuple of str
        The ``N`` agent names, in the order of the observation's agent axis.
    observation_names : tuple of str
        The ``D`` entries of one agent's observation (``env.observation_names``);
        every name of :data:`OBSERVATION_INPUTS` must be among them.
    observation_scale : tuple of float, length D
        ``raw = scaled * observation_scale`` (``env.observation_scale``).
    action_scale : tuple of (float, float), length N
        ``command = action[:2] * action_scale[i]`` (``env.action_scale``).
    sample_time : float
        The controller's sample period [s] (``env.sample_time``), > 0.
    h_lo, h_hi : tuple of (float, float)
        Output bounds of (8): ``-h_lo < beta_m < h_hi`` (``env.scenario.h_lo`` / ``h_hi``).
    """

    agents: tuple[str, ...]
    observation_names: tuple[str, ...]
    observation_scale: tuple[float, ...]
    action_scale: tuple[tuple[float, float], ...]
    sample_time: float
    h_lo: tuple[float, float]
    h_hi: tuple[float, float]

    def __post_init__(self) -> None:
        agents = _names("agents", self.agents)
        names = _names("observation_names", self.observation_names)
        n, k = len(agents), len(names)
        st = float(self.sample_time)
        if not (math.isfinite(st) and st > 0.0):
            raise ValueError(f"sample_time must be a finite number > 0, got {self.sample_time!r}")
        for fld, value in (
            ("agents", agents),
            ("observation_names", names),
            ("observation_scale", _float_tuple("observation_scale", self.observation_scale, (k,))),
            ("action_scale", _float_tuple("action_scale", self.action_scale, (n, 2))),
            ("sample_time", st),
            ("h_lo", _float_tuple("h_lo", self.h_lo, (2,))),
            ("h_hi", _float_tuple("h_hi", self.h_hi, (2,))),
        ):
            object.__setattr__(self, fld, value)

    @property
    def n_agents(self) -> int:
        """``N``."""
        return len(self.agents)

    @property
    def n_obs(self) -> int:
        """``D``, the length of one agent's observation."""
        return len(self.observation_names)

    @classmethod
    def from_env(cls, env: Any) -> InterfaceSpec:
        """Read the static attributes of an env (single or vector).

        Uses ``possible_agents`` (else ``agents``; else the names
        ``manipulator_1 ..`` for the ``N`` rows of ``action_scale``),
        ``observation_names``, ``observation_scale``, ``action_scale``,
        ``sample_time`` and ``scenario.h_lo`` / ``scenario.h_hi``. Never the simulator.
        """
        agents = getattr(env, "possible_agents", None)
        if agents is None:
            agents = getattr(env, "agents", None)
        if agents is None:
            from flexmas_env.graph import agent_name

            agents = [agent_name(i) for i in range(np.shape(env.action_scale)[0])]
        sc = env.scenario
        return cls(
            agents=tuple(agents),
            observation_names=tuple(env.observation_names),
            observation_scale=env.observation_scale,
            action_scale=env.action_scale,
            sample_time=env.sample_time,
            h_lo=sc.h_lo,
            h_hi=sc.h_hi,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain lists, floats and strings (JSON-ready); :meth:`from_dict` inverts it exactly."""
        return {
            "agents": list(self.agents),
            "observation_names": list(self.observation_names),
            "observation_scale": list(self.observation_scale),
            "action_scale": [list(row) for row in self.action_scale],
            "sample_time": self.sample_time,
            "h_lo": list(self.h_lo),
            "h_hi": list(self.h_hi),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InterfaceSpec:
        """Build from the mapping :meth:`to_dict` gives (every field, nothing else)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        missing = sorted(known - set(data))
        if unknown or missing:
            raise ValueError(f"InterfaceSpec.from_dict: unknown keys {unknown}, missing {missing}")
        return cls(**{name: data[name] for name in known})


def as_interface_spec(source: Any) -> InterfaceSpec:
    """An :class:`InterfaceSpec` from a spec (itself), a mapping (:meth:`~InterfaceSpec.from_dict`)
    or an env (:meth:`~InterfaceSpec.from_env`)."""
    if isinstance(source, InterfaceSpec):
        return source
    if isinstance(source, Mapping):
        return InterfaceSpec.from_dict(source)
    return InterfaceSpec.from_env(source)


def _resolve_options(
    variant: str, options: ControllerOptions | None, overrides: Mapping[str, Any]
) -> ControllerOptions:
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {tuple(VARIANTS)}, got {variant!r}")
    known = {f.name for f in fields(ControllerOptions)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown}; allowed: {sorted(known)}")
    if options is None:
        options = VARIANTS[variant]
    elif not isinstance(options, ControllerOptions):
        raise TypeError(f"options must be a ControllerOptions, got {type(options).__name__}")
    return replace(options, **overrides) if overrides else options


def _copy_mask(mask: Any, batch_size: int) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != (batch_size,) or m.dtype != bool:
        raise ValueError(
            f"mask must be a bool array of shape ({batch_size},), got {m.dtype} {m.shape}"
        )
    return m


# --------------------------------------------------------------------------------------
# the command law, batched
# --------------------------------------------------------------------------------------


class CommandLaw:
    """The command law (26) and the adaptive laws (27)-(28), batched over ``(B, N, 2)``.

    Steps 1-2 and 4 of the order of operations (module docstring): calling the
    law on an observation gives ``v_k`` and ``s_k`` (:meth:`__call__`);
    :meth:`advance` then moves ``What``, ``Dhat`` to the next sample with this
    sample's ``s_k`` and ``Phi_k`` and makes ``v_k`` the next network input.
    Whatever decides the transmissions (a trigger, a learned policy) goes in
    between, exactly where :class:`PaperETCController` calls its trigger;
    :meth:`step` does both at once.

    Every copy ``b`` has its own clock (the ``time`` entry of its observation;
    ``phi(t)``, ``varrho(t)`` per copy) and its own state; each copy's results
    are bit-identical to a law with ``B = 1`` fed that copy alone (elementwise
    NumPy, and a per-agent matrix product that NumPy evaluates copy by copy).

    Parameters
    ----------
    spec : InterfaceSpec, mapping or env
        The interface (:func:`as_interface_spec`).
    gains : ControllerGains, optional
        Default :func:`flexmas_env.reference.gains.paper_gains` for ``N`` agents
        (the generic rule for ``N != 6``).
    options : ControllerOptions, optional
        Default: those of ``variant``. ``g_max`` (a trigger option) is ignored here.
    variant : str
        ``"faithful"`` (default) or ``"practical"``, when ``options`` is not given.
    **overrides
        Fields of :class:`ControllerOptions` replacing single values.
    """

    def __init__(
        self,
        spec: Any,
        gains: ControllerGains | None = None,
        options: ControllerOptions | None = None,
        *,
        variant: str = "faithful",
        **overrides: Any,
    ) -> None:
        self.spec = spec = as_interface_spec(spec)
        self.options = opt = _resolve_options(variant, options, overrides)
        self.agents: tuple[str, ...] = spec.agents
        N = self.n_agents = spec.n_agents
        if gains is None:
            gains = paper_gains(N, generic=True)
        if not isinstance(gains, ControllerGains):
            raise TypeError(f"gains must be a ControllerGains, got {type(gains).__name__}")
        if gains.n_agents != N:
            raise ValueError(f"gains are for {gains.n_agents} agents, the env has {N}")
        gains = gains.replace(
            phi_floor=max(gains.phi_floor, opt.phi_floor),
            varrho_floor=max(gains.varrho_floor, opt.varrho_floor),
        )
        self.gains = g = gains
        self.sample_time = spec.sample_time
        self.action_scale = np.array(spec.action_scale)  # (N, 2): command = action * scale
        self.h_lo = np.array(spec.h_lo)  # (2,)
        self.h_hi = np.array(spec.h_hi)

        # ------------------------------------------------------ observation map
        names = spec.observation_names
        missing = [nm for nm in OBSERVATION_INPUTS if nm not in names]
        if missing:
            raise ValueError(f"the env's observation lacks {missing} (the control law needs them)")
        self._n_obs = K = len(names)
        self._obs_scale = np.array(spec.observation_scale)
        p = {nm: names.index(nm) for nm in OBSERVATION_INPUTS}
        for a, b in (("beta1", "beta2"), ("hbeta1", "hbeta2")):
            if p[b] != p[a] + 1:
                raise ValueError(f"the observation must hold {a} and {b} side by side")
        self._sl_beta = slice(p["beta1"], p["beta2"] + 1)
        self._i_time = p["time"]
        S = np.stack(g.rbf_scales)  # (2, 5)
        self._vfac = (1.0 / S[:, 4]) if opt.network_command_input else np.zeros(2)
        # RBF centres (scaled) padded to a common node count; padded nodes have feature 0
        P = self._P = max(g.n_nodes)
        Cs = np.zeros((2, P, 5))
        inv_b2 = np.zeros((2, P))
        node_mask = np.zeros((2, P))
        for m in range(2):
            pm = g.n_nodes[m]
            Cs[m, :pm] = g.rbf_centres[m] / S[m]
            inv_b2[m, :pm] = 1.0 / g.rbf_widths[m] ** 2
            node_mask[m, :pm] = 1.0
        self._Cs = Cs
        self._neg_inv_b2 = -inv_b2
        self._node_mask = None if np.all(node_mask == 1.0) else node_mask
        self._node_mask_arr = node_mask

        # ------------------------------------------------------------- constants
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
        self._plan = _k.linear_plan(Mlin)
        self._i_beta = p["beta1"]
        # The estimates live in one array E = [What (P nodes), Dhat] of shape (M, 2, P + 1),
        # multiplied by the "features" F = [Phi(Xbar), s / (|s| + phi)]: E . F is the
        # network term plus the robust term of (26). (27)-(28) are then one leaky update
        # E+ = exp(-rate T) E + T rate E(rate T) s F with rate = [sigma]*P + [varpi]
        # (times varrho(t)); the two distinct rates per agent and input, times -T:
        self._neg_rate_dt = -(np.stack([g.sigma, g.varpi], axis=2) * self.sample_time)
        c_hi = (0.5 * math.pi) / self.h_hi**2
        c_lo = (0.5 * math.pi) / self.h_lo**2
        self._c_hi = np.broadcast_to(c_hi, (N, 2)).copy()
        self._c_lo = np.broadcast_to(c_lo, (N, 2)).copy()
        self._B = 0
        self.reset(1)

    # ---------------------------------------------------------------- state
    # Internally the B copies of the N agents are M = B * N rows: every array is (M, 2, ...),
    # and (B, N, ...) views of them for the outside.
    #: The buffers (the rest of the state is Python scalars and constants).
    _BUFFERS = (
        *("_E", "_v_prev", "_F", "_v", "_s"),  # state and the last call's results
        *("_lin", "_arg", "_d2", "_z", "_em1", "_t_copy", "_phi_row"),  # the last call's work
    )

    def _alloc(self, batch_size: int) -> None:
        """The buffers of ``B`` copies, at their initial values (zeros), and their views."""
        B, N, P = batch_size, self.n_agents, self._P
        M = B * N
        self._B = B
        self._M = M
        self._E = np.zeros((M, 2, P + 1))  # [What_m,i (27), Dhat_m,i (28)]; both 0 at t = 0
        self._v_prev = np.zeros((M, 2))  # v_{k-1}, the network's command input
        self._F = np.zeros((M, 2, P + 1))  # [Phi, s / (|s| + phi)] of the last call
        self._v = np.zeros((M, 2))
        self._s = np.zeros((M, 2))
        self._lin = np.zeros((M, 16))  # the linear map: rows 4-13 are Xbar / S
        self._arg = np.zeros((M, 2))  # the barrier's argument, then its cosine
        self._d2 = np.zeros((M, 2, P))  # the RBF exponents
        self._z = np.zeros((M, 2, 2))  # -[sigma, varpi] T varrho(t)
        self._em1 = np.zeros((M, 2, 2))  # expm1 of it
        self._t_copy = np.zeros(B)  # each copy's time
        self._phi_row = np.zeros(M)
        self._views()

    def _views(self) -> None:
        P, M = self._P, self._M
        self._phi_feat = self._F[:, :, :P]
        self._W = self._E[:, :, :P]
        self._D = self._E[:, :, P]
        self._Xs_rows = self._lin[:, 4:14].reshape(M, 2, 5)  # a view
        shape3 = (self._B, self.n_agents, 2)
        self._v3 = self._v.reshape(shape3)
        self._s3 = self._s.reshape(shape3)

    def _rows(self, mask: Any) -> np.ndarray:
        """A copy mask (B,) as a row mask (M,)."""
        return np.repeat(_copy_mask(mask, self._B), self.n_agents)

    def reset(self, batch_size: int = 1, mask: np.ndarray | None = None) -> None:
        """Initial state: ``What = 0``, ``Dhat = 0``, ``v_{-1} = 0`` for ``B`` copies.

        Parameters
        ----------
        batch_size : int
            ``B`` >= 1 (ignored with ``mask``).
        mask : array of bool, shape (B,), optional
            Reset only these copies (a vector env's autoreset); the others keep
            their state. None (default) resets every copy.

        A reset discards a sample computed by :meth:`__call__` and not yet
        advanced (:meth:`advance` then needs a new call).
        """
        if mask is not None:
            rows = self._rows(mask)
            self._pending = False
            self._E[rows] = 0.0
            self._v_prev[rows] = 0.0
            return
        B = int(batch_size)
        if B != batch_size or B < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        self._pending = False
        self._called = False
        self._alloc(B)

    def get_rows(self, mask: np.ndarray) -> dict[str, np.ndarray]:
        """The adaptive estimates and ``v_{k-1}`` of the copies ``mask`` (B,), per copy."""
        rows = self._rows(mask)
        n = self.n_agents
        return {
            "E": self._E[rows].reshape(-1, n, *self._E.shape[1:]),
            "v_prev": self._v_prev[rows].reshape(-1, n, 2),
        }

    def set_rows(self, mask: np.ndarray, state: Mapping[str, np.ndarray]) -> None:
        """Put the copies ``mask`` (B,) into ``state`` (:meth:`get_rows` of a law of the
        same interface, any copies, in copy order); like a masked reset, it discards a
        computed sample not yet advanced."""
        rows = self._rows(mask)
        E = np.asarray(state["E"]).reshape(-1, *self._E.shape[1:])
        if E.shape[0] != rows.sum():
            raise ValueError("CommandLaw.set_rows: the state holds another number of copies")
        self._pending = False
        self._E[rows] = E
        self._v_prev[rows] = np.asarray(state["v_prev"]).reshape(-1, 2)

    @property
    def batch_size(self) -> int:
        """``B``."""
        return self._B

    def _bn(self, a: np.ndarray) -> np.ndarray:
        """Rows (M, ...) as (B, N, ...) (a view)."""
        return a.reshape((self._B, self.n_agents) + a.shape[1:])

    @property
    def weights(self) -> np.ndarray:
        """``What_m,i``, shape (B, N, 2, P) (padded nodes are 0), for the next sample."""
        return self._bn(self._W).copy()

    @property
    def dhat(self) -> np.ndarray:
        """``Dhat_m,i``, shape (B, N, 2), for the next sample."""
        return self._bn(self._D).copy()

    @property
    def previous_command(self) -> np.ndarray:
        """``v_{k-1}``, shape (B, N, 2): the command input of the next call's network."""
        return self._bn(self._v_prev).copy()

    @property
    def _Xs(self) -> np.ndarray | None:
        """The last call's scaled network inputs, rows (M, 2, 5) (a view), or None."""
        return self._Xs_rows if self._called else None

    @property
    def network_input(self) -> np.ndarray | None:
        """The last call's scaled network inputs ``Xbar / S``, shape (B, N, 2, 5), or None."""
        return None if not self._called else self._bn(self._Xs_rows).copy()

    # ------------------------------------------------------------------ call
    def raw_inputs(self, observations: Any) -> np.ndarray:
        """Raw observations (SI units), float64, shape (B, N, D).

        ``observations`` is an array (B, N, D) of scaled observations, or a dict
        agent -> (D,) (then ``B = 1``). ``raw = scaled * observation_scale``.
        """
        if isinstance(observations, Mapping):
            self._one_env()
            obs = self._stack(observations)
            return np.multiply(obs, self._obs_scale, dtype=np.float64)[None]
        return np.multiply(self._check_obs(observations), self._obs_scale, dtype=np.float64)

    def _rows_of(self, observations: Any) -> np.ndarray:
        """Observation rows (M, D), C-contiguous float32 or float64, as the kernels take them."""
        if isinstance(observations, Mapping):
            self._one_env()
            return self._stack(observations)
        obs = self._check_obs(observations).reshape(self._M, self._n_obs)
        if obs.dtype != np.float32 and obs.dtype != np.float64:
            obs = obs.astype(np.float64)
        return np.ascontiguousarray(obs)

    def _stack(self, observations: Mapping[str, Any]) -> np.ndarray:
        """The agents' observation vectors as a new array (N, D), float32 or float64."""
        try:
            obs = np.array([observations[a] for a in self.agents])
        except KeyError as exc:
            raise ValueError(
                f"observations lack agent {exc.args[0]!r}; the controller needs every agent"
            ) from None
        if obs.shape != (self.n_agents, self._n_obs):
            raise ValueError(
                f"observations must have shape ({self._n_obs},) per agent, got {obs.shape[1:]}"
            )
        if obs.dtype != np.float32 and obs.dtype != np.float64:
            obs = obs.astype(np.float64)
        return obs

    def _one_env(self) -> None:
        if self._B != 1:
            raise ValueError(f"a dict of observations is one env; the law has {self._B} copies")

    def _check_obs(self, obs: Any) -> np.ndarray:
        obs = np.asarray(obs)
        shape = (self._B, self.n_agents, self._n_obs)
        if obs.shape != shape:
            raise ValueError(f"observations must have shape {shape} (B, N, D), got {obs.shape}")
        return obs

    def sample_times(self, raw: np.ndarray) -> float | np.ndarray:
        """The copies' times ``t_k`` from raw observations (B, N, D) or rows (M, D).

        A float when every copy is at the same time, else a float64 array (B,).
        Agent 1's entry is each copy's clock.
        """
        t = raw[:, 0, self._i_time] if raw.ndim == 3 else raw[:: self.n_agents, self._i_time]
        return _one_clock(t)

    def clock(self) -> float | np.ndarray:
        """The last call's time: a float when every copy is at the same time, else (B,)."""
        return _one_clock(self._t_copy)

    def __call__(self, observations: Any, *, scaled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Steps 1-2 at sample ``k``: the raw command ``v_k`` and the sliding variable ``s_k``.

        Parameters
        ----------
        observations : ndarray (B, N, D) or dict agent -> ndarray (D,)
            Scaled observations (the env's), or raw ones (SI units) with ``scaled=False``.
        scaled : bool
            Whether ``observations`` are scaled (default) or raw.

        Returns
        -------
        v, s : ndarray, shape (B, N, 2)
            Raw (unclipped) commands [N, N m] and sliding variables (fresh arrays).
            The state does not change until :meth:`advance`.
        """
        self._compute(self._rows_of(observations), scaled)
        return self._v3.copy(), self._s3.copy()

    def step(self, observations: Any, *, scaled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`__call__` then :meth:`advance` (no decision in between)."""
        out = self(observations, scaled=scaled)
        self.advance()
        return out

    def _compute(self, obs: np.ndarray, scaled: bool) -> None:
        """Steps 1-2 on observation rows (M, D) into the buffers ``_v``, ``_s`` (and ``_F``).

        Two kernels (:mod:`.kernels`) with NumPy's ``cos``, ``exp`` and ``expm1``
        between them (why: the kernels' module docstring).
        """
        self._front(obs, scaled)
        _k.law_finish(*self._finish_args())
        self._pending = True
        self._called = True

    def _front(self, obs: np.ndarray, scaled: bool) -> None:
        """:func:`.kernels.law_front` and the transcendental functions after it."""
        g = self.gains
        _k.law_front(
            obs,
            self._obs_scale,
            scaled,
            self.n_agents,
            self._Mlin,
            self._plan,
            self._i_beta,
            self._i_time,
            self._c_hi,
            self._c_lo,
            _BLF_ARG_MAX,
            self._vfac,
            self._v_prev,
            self._Cs,
            self._neg_inv_b2,
            self._neg_rate_dt,
            g.decay_rate,
            g.phi_floor,
            g.varrho_floor,
            self._lin,
            self._arg,
            self._d2,
            self._z,
            self._t_copy,
            self._phi_row,
        )
        np.cos(self._arg, out=self._arg)
        np.exp(self._d2, out=self._phi_feat)
        np.expm1(self._z, out=self._em1)  # for advance(): it depends on the time only

    def _finish_args(self) -> tuple[Any, ...]:
        """The arguments of :func:`.kernels.law_finish`."""
        return (
            self._lin,
            self._arg,
            self._phi_row,
            self._node_mask_arr,
            self._node_mask is not None,
            self._E,
            self._F,
            self._v,
            self._s,
        )

    def features(self, Xs: np.ndarray) -> np.ndarray:
        """RBF features of scaled network inputs ``Xs`` (..., 2, 5) -> (..., 2, P) (a new array)."""
        Xs = np.asarray(Xs, dtype=float)
        dx = Xs[..., None, :] - self._Cs
        out = np.exp(np.einsum("...pk,...pk->...p", dx, dx) * self._neg_inv_b2)
        return out if self._node_mask is None else out * self._node_mask

    def advance(self) -> None:
        """Step 4: ``What``, ``Dhat`` to the next sample; ``v_k`` becomes the next ``v_{k-1}``.

        (27)-(28) over one sample with ``s_k``, ``Phi_k``, ``varrho(t_k)``, ``phi(t_k)``
        of the last :meth:`__call__` held: the exact exponential of the module docstring.
        """
        if not self._pending:
            raise RuntimeError("advance() needs a sample: call the law on an observation first")
        _k.law_advance(
            self._E,
            self._F,
            self._s,
            self._z,
            self._em1,
            self._neg_rate_dt,
            self.n_agents,
            self._v,
            self._v_prev,
        )
        self._pending = False

    def network_command_gain(self) -> np.ndarray:
        """``|d(What . Phi) / d v_{k-1}|`` at the last call's network input, shape (B, N, 2).

        The gain of the network term's feedback from the previous command into
        the next one (with the weights after the last update). A value >= 1 lets
        ``v`` flip sign from sample to sample through the network alone; 0 when
        the command is not a network input (option ``network_command_input=False``)
        or before the first call.
        """
        if not self.options.network_command_input or not self._called:
            return np.zeros((self._B, self.n_agents, 2))
        Xs = self._Xs_rows
        dx_all = Xs[:, :, None, :] - self._Cs
        Phi = np.exp(np.einsum("nmpk,nmpk->nmp", dx_all, dx_all) * self._neg_inv_b2)
        if self._node_mask is not None:
            Phi = Phi * self._node_mask
        # dPhi_j/dv = Phi_j * (-2 (Xs_v - Cs_jv) / B_j^2) / S_v
        dx = Xs[:, :, None, 4] - self._Cs[None, :, :, 4]
        dphi = Phi * (2.0 * self._neg_inv_b2) * dx * self._vfac[None, :, None]
        return self._bn(np.abs(np.add.reduce(self._W * dphi, axis=-1)))

    # --------------------------------------------------------------- pickling
    _VIEWS = ("_phi_feat", "_W", "_D", "_Xs_rows", "_v3", "_s3")

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in self._VIEWS:
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._views()

    def __repr__(self) -> str:
        return (
            f"CommandLaw(n_agents={self.n_agents}, batch_size={self._B}, "
            f"changes={self.options.changes()})"
        )


def _one_clock(t: np.ndarray) -> float | np.ndarray:
    """Copy times (B,): a float when they are all equal, else a copy of the array."""
    t0 = t[0]
    if t.shape[0] == 1 or np.all(t == t0):
        return float(t0)
    return t.copy()


# --------------------------------------------------------------------------------------
# the policy
# --------------------------------------------------------------------------------------


class PaperETCController:
    """The paper's event-triggered boundary controller as a ``flexmas_v0`` policy.

    :class:`CommandLaw` (the command and adaptive laws) + a :class:`Trigger` +
    the hold of the transmitted command, for one env (the dict API
    :meth:`__call__`) or ``B`` copies of it (:meth:`act` on ``(B, N, D)``
    arrays, e.g. a vector env's observations).

    Parameters
    ----------
    env : env, InterfaceSpec or mapping
        The static knowledge (:class:`InterfaceSpec`; from an env,
        :meth:`InterfaceSpec.from_env` reads ``possible_agents``,
        ``observation_names``, ``observation_scale``, ``action_scale`` (N, 2),
        ``sample_time`` and ``scenario.h_lo`` / ``h_hi``). The controller never
        reads the simulator and keeps no reference to the env.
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
    spec : InterfaceSpec
    law : CommandLaw
    options : ControllerOptions
        What is in force.
    trigger : Trigger
        The trigger object; :attr:`trigger_internal` its variable.
    event_counts : ndarray of int, shape (N, 2) (after :meth:`reset`) or (B, N, 2)
        Events since the copy's last reset (the first sample counts).

    Notes
    -----
    Two modes. After :meth:`reset` (and on construction): one env, ``B = 1``;
    the dict API and every diagnostic property have the shapes of a single
    env, ``(N, ...)``. After :meth:`reset_batch`: ``B`` copies, diagnostics
    ``(B, N, ...)``, :meth:`reset_copies` restarts single copies (a vector
    env's autoreset). :meth:`act` works in both. Every copy gives bit for bit
    the actions of a controller of its own fed that copy's observations
    (per-copy clocks included).

    ``__call__`` expects the observation dict of every possible agent (the env
    ends all agents at once). It is vectorized over agents: no Python loop
    over agents except packing the result dict.

    Pickles as plain data (arrays, tuples, dataclasses; no env).
    """

    def __init__(
        self,
        env: Any,
        trigger: str | Trigger = "paper",
        variant: str = "faithful",
        gains: ControllerGains | None = None,
        **options: Any,
    ) -> None:
        opt = _resolve_options(variant, None, options)
        self.variant = variant
        self.options: ControllerOptions = opt
        self.spec = spec = as_interface_spec(env)
        self.law = law = CommandLaw(spec, gains=gains, options=opt)
        self.agents: tuple[str, ...] = spec.agents
        N = self.n_agents = spec.n_agents
        self.gains = law.gains
        self.sample_time = spec.sample_time
        self.action_scale = np.array(spec.action_scale)  # (N, 2)
        self.h_lo = law.h_lo  # (2,): the scenario is the one source
        self.h_hi = law.h_hi
        self._inv_action_scale = 1.0 / self.action_scale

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
            kw: dict[str, Any] = {}
            if trigger == "send-on-delta":
                kw["scale"] = self.action_scale
            if opt.g_max is not None:
                if trigger not in ("paper", "paper-alt"):
                    raise ValueError(f"g_max applies to the paper trigger only, not {trigger!r}")
                kw["g_max"] = opt.g_max
            self.trigger = make_trigger(trigger, N, **kw)
            self.trigger_name = trigger
        # the paper's trigger runs inside the controller's fused kernel (exactly this class:
        # a subclass may change its rule)
        self._fused = type(self.trigger) is PaperDynamicETC
        self.reset()

    # ---------------------------------------------------------------- state
    def _reset(self, batch_size: int, batched: bool) -> None:
        law = self.law
        law.reset(batch_size)
        B, N = law.batch_size, self.n_agents
        self.trigger.reset(B, N)
        self._batched = batched
        self._held = np.zeros((B, N, 2))  # raw vartheta
        self._e = np.zeros((B, N, 2))  # vartheta_{k-1} - v_k
        self._trig = np.zeros((B, N, 2), dtype=bool)
        self._counts = np.zeros((B, N, 2), dtype=np.int64)
        self._shape_act = (B, N, 4)
        self._views()
        self.n_calls = 0

    def _views(self) -> None:
        """Row views (M, 2) of the held commands and the counts (the kernels' layout)."""
        self._held_rows = self._held.reshape(-1, 2)
        self._counts_rows = self._counts.reshape(-1, 2)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in ("_held_rows", "_counts_rows"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._views()

    def reset(self, seed: int | None = None) -> None:
        """One env (``B = 1``): initial adaptive estimates (0), held commands (0), trigger.

        The controller is deterministic; ``seed`` is accepted for the policy protocol.
        """
        self._reset(1, batched=False)

    def reset_batch(self, batch_size: int) -> None:
        """``B`` copies, all at their initial state; diagnostics get a leading ``B`` axis."""
        self._reset(batch_size, batched=True)

    def reset_copies(self, mask: np.ndarray) -> None:
        """Restart the copies ``mask`` (B,) bool; the others continue.

        A restarted copy's next :meth:`act` is a first sample (every input
        transmits) and it continues exactly as a fresh controller would: its
        estimates, held commands, ``v_{k-1}``, trigger variable and event counts
        are back at their initial values.
        """
        m = _copy_mask(mask, self.law.batch_size)
        self.law.reset(mask=m)
        self.trigger.reset_copies(m)
        self._held[m] = 0.0
        self._counts[m] = 0

    @property
    def batch_size(self) -> int:
        """``B`` (1 after :meth:`reset`)."""
        return self.law.batch_size

    def _out(self, a: np.ndarray) -> np.ndarray:
        return a.copy() if self._batched else a[0].copy()

    @property
    def event_counts(self) -> np.ndarray:
        """Events since the last reset, shape (N, 2) (or (B, N, 2) after :meth:`reset_batch`)."""
        return self._counts if self._batched else self._counts[0]

    @property
    def continuous_command(self) -> np.ndarray:
        """Raw ``v`` of the last call, shape (N, 2) [N, N m] (what time-triggering would send)."""
        return self._out(self.law._v3)

    @property
    def held_command(self) -> np.ndarray:
        """Raw held command ``vartheta`` after the last call, shape (N, 2) [N, N m] (unclipped)."""
        return self._out(self._held)

    @property
    def last_s(self) -> np.ndarray:
        """Sliding variables ``s_m`` of the last call, shape (N, 2)."""
        return self._out(self.law._s3)

    @property
    def last_triggered(self) -> np.ndarray:
        """Transmit flags of the last call, shape (N, 2) bool."""
        return self._out(self._trig)

    @property
    def weights(self) -> np.ndarray:
        """``What_m,i``, shape (N, 2, P) (padded nodes are 0), for the next sample."""
        return self._out(self.law._bn(self.law._W))

    @property
    def dhat(self) -> np.ndarray:
        """``Dhat_m,i``, shape (N, 2), for the next sample."""
        return self._out(self.law._bn(self.law._D))

    @property
    def trigger_internal(self) -> np.ndarray | None:
        """The trigger's internal variable (``g`` or ``n``), shape (N, 2), or None."""
        x = self.trigger.internal
        return None if x is None else self._out(x)

    @property
    def _Xs(self) -> np.ndarray:
        """The last call's scaled network input, shape (N, 2, 5) (diagnostics)."""
        law = self.law
        Xs = np.zeros((law._M, 2, 5)) if law._Xs is None else law._Xs
        return law._bn(Xs) if self._batched else Xs

    def network_command_gain(self) -> np.ndarray:
        """``|d(What . Phi) / d v_{k-1}|`` at the last sample's network input, shape (N, 2).

        See :meth:`CommandLaw.network_command_gain`; 0 before the first call.
        """
        gain = self.law.network_command_gain()
        return gain if self._batched else gain[0]

    # ------------------------------------------------------------------ call
    def raw_inputs(self, observations: Any) -> np.ndarray:
        """The raw observations, float64, SI units.

        ``raw = scaled * observation_scale`` (the env's ``unscale_observation``),
        shape (N, n_obs) for a dict, (B, N, n_obs) for an array.
        """
        raw = self.law.raw_inputs(observations)
        return raw[0] if isinstance(observations, Mapping) else raw

    def _decide(self, obs: np.ndarray, scaled: bool) -> np.ndarray:
        """Steps 1-5 on observation rows (M, D): actions (B, N, 4) float32 (a new array).

        With the paper's trigger (:class:`~.triggers.PaperDynamicETC`) steps 2-5 run
        in one kernel (:func:`.kernels.paper_controller_tail`); with any other
        trigger the law, the trigger object and the hold are called in turn. The
        two give the same numbers (the fused kernel is made of the same functions).
        """
        law = self.law
        self.n_calls += 1
        act = np.empty(self._shape_act, dtype=np.float32)
        if self._fused:
            law._front(obs, scaled)
            trig = self._trig = np.empty(self._e.shape, dtype=bool)
            _k.paper_controller_tail(
                *law._finish_args(),
                self._held,
                self._e,
                *self.trigger._fused_inputs(law._t_copy, self.sample_time),
                trig,
                law._z,
                law._em1,
                law._neg_rate_dt,
                law._v_prev,
                self._counts_rows,
                self._inv_action_scale,
                act.reshape(law._M, 4),
            )
            law._called = True
            return act
        law._compute(obs, scaled)  # 1.-2. into law._v, law._s

        # 3. trigger: e = vartheta_{k-1} - v_k (raw values everywhere)
        held = self._held
        e = np.subtract(held, law._v3, out=self._e)
        trig = self.trigger._decide(e, law._s3, held, law.clock(), self.sample_time)

        # 4. adaptive laws (27)-(28) over one sample: exact exponential, forcing held
        law.advance()

        # 3. (the hold) and 5.: vartheta_k, the events, the actions (clipped, flags +-1)
        self._trig = trig
        _k.hold_and_act(
            self._held_rows,
            law._v,
            trig.reshape(law._M, 2),
            self._counts_rows,
            self._inv_action_scale,
            self.n_agents,
            act.reshape(law._M, 4),
        )
        return act

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One sample of the controller: observations in, float32 actions (4,) per agent out.

        Parameters
        ----------
        observations : dict agent -> ndarray (n_obs,)
            The env's scaled observations of every agent (batch size 1).

        Returns
        -------
        dict agent -> ndarray float32 (4,)
            ``[clip(vartheta_1 / scale_1), clip(vartheta_2 / scale_2), +-1, +-1]``:
            the held commands (clipped to ``[-1, 1]``) and the transmit flags (+1 transmit).
        """
        law = self.law
        if law._B != 1:
            raise RuntimeError(
                f"the dict API drives one env; the controller has {law._B} "
                "copies (use act(), or reset() for one)"
            )
        act = self._decide(law._stack(observations), True)
        return dict(zip(self.agents, act[0], strict=True))

    def act(self, observations: np.ndarray, *, scaled: bool = True) -> np.ndarray:
        """One sample for ``B`` copies: observations (B, N, D) in, actions (B, N, 4) float32 out.

        Parameters
        ----------
        observations : ndarray, shape (B, N, D)
            Copy ``b``, agent ``i``: the agent's observation vector (scaled, the
            env's layout; raw SI values with ``scaled=False``). Each copy's time
            is its own ``time`` entry.
        scaled : bool
            Whether the observations are scaled (default) or raw.

        Returns
        -------
        ndarray float32, shape (B, N, 4)
            Per copy and agent the action of :meth:`__call__`: clipped held
            commands and transmit flags (+1 transmit, -1 hold).
        """
        return self._decide(self.law._rows_of(observations), scaled)

    def __repr__(self) -> str:
        ch = self.options.changes()
        return (
            f"PaperETCController(trigger={self.trigger_name!r}, variant={self.variant!r}, "
            f"n_agents={self.n_agents}, batch_size={self.batch_size}, changes={ch})"
        )
