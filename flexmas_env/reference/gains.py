"""Gains and trigger parameters of the paper's reference controller.

This module is the one place where the numbers the reference controller runs with
live (the numbers the paper prints for its results are
:mod:`flexmas_env.reference.paper_numbers`). Every number carries a comment with its
source: the paper's section 4 and equation (the paper is cited in ``docs/model.md``,
References), or the section of ``docs/model.md`` that fixes it.

Shapes
------
``N`` is the number of agents. Per-agent quantities are arrays of shape
``(N,)``; per-agent-per-input quantities are arrays of shape ``(N, 2)`` whose
column ``m - 1`` belongs to input ``m`` (input 1: tip force ``u1`` [N], input 2:
hub torque ``u2`` [N m]). Trigger parameter sets hold ``(2,)`` arrays (the same
value for every agent, as the paper's ``I6`` factors say) or ``(N, 2)`` arrays;
:meth:`PaperDynamicETCParams.broadcast` and friends give the ``(N, 2)`` form.

All arrays stored in the frozen dataclasses are read-only (private copies), and every
value is checked by the rules of :mod:`flexmas_env.validation` (an array of real numbers:
no strings, no bools; ``n_agents`` an integer).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any, ClassVar, TypeVar

import numpy as np

from flexmas_env.validation import check_int, check_real, check_real_array, readonly

__all__ = [
    "ControllerGains",
    "PaperDynamicETCParams",
    "Etc39Params",
    "Etc43Params",
    "SendOnDeltaParams",
    "paper_gains",
    "paper_trigger_params",
    "paper_alt_trigger_params",
    "paper_etc39_params",
    "paper_etc43_params",
    "tuned_send_on_delta_params",
    "codesign_send_on_delta_params",
    "CoDesign",
    "default_rbf",
    "rbf_features",
    "RBF_INPUT_NAMES",
]

PAPER_N_AGENTS = 6

# --------------------------------------------------------------------------------------
# the shapes of the stored arrays
# --------------------------------------------------------------------------------------


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only private float copy of ``a``."""
    return readonly(np.array(a, dtype=float))


def _per_agent(name: str, value: object, n: int, strict: bool = True) -> np.ndarray:
    """A scalar or an ``(N,)`` array, finite, ``> 0`` (``>= 0`` unless ``strict``), as a
    read-only ``(N,)`` float array."""
    a = check_real_array(value, name, shapes=[(n,)], broadcast=(n,), low=0.0, low_open=strict)
    return _frozen(a)


def _per_agent_input(name: str, value: object, n: int, strict: bool = True) -> np.ndarray:
    """A scalar, a ``(2,)`` or an ``(N, 2)`` array, finite, ``> 0`` (``>= 0`` unless
    ``strict``), as a read-only ``(N, 2)`` float array."""
    a = check_real_array(
        value, name, shapes=[(2,), (n, 2)], broadcast=(n, 2), low=0.0, low_open=strict
    )
    return _frozen(np.broadcast_to(a, (n, 2)))


def _per_input(name: str, value: object, strict: bool = True) -> np.ndarray:
    """A trigger parameter: a scalar, a ``(2,)`` or an ``(N, 2)`` array, finite, ``> 0``
    (``>= 0`` unless ``strict``), as a read-only ``(2,)`` or ``(N, 2)`` float array."""
    a = check_real_array(
        value, name, shapes=[(2,), ("N", 2)], broadcast=(2,), low=0.0, low_open=strict
    )
    return _frozen(a)


# --------------------------------------------------------------------------------------
# RBF networks
# --------------------------------------------------------------------------------------

#: Names of the five inputs of each network, docs/model.md section 5 / paper (23):
#: ``Xbar_m = [X_m^T, v_m]^T`` with X_1, X_2 after (1d).
RBF_INPUT_NAMES: tuple[tuple[str, ...], tuple[str, ...]] = (
    ("xd(l)", "x(l)", "y'(l)", "y''(l)", "v1"),
    ("thetad", "theta", "y(l)", "y''(0)", "v2"),
)

# Expected ranges of the inputs in the paper scenario (docs/model.md sections 1, 7 and 8):
# +-0.5 m / rad for x(l), theta (the leader is theta_d = 0.5 rad, l = 1 m),
# +-2 m/s, rad/s for the velocities, +-0.2 for y'(l), +-0.1 m for the tip deflection y(l)
# (docs/model.md section 8: vibration of order 1 cm), +-1 1/m for y''(0), commands v of a
# few hundred (at t = 0 the paper gains ask for v1 ~ 400 N, v2 ~ 200 N m on agent 1; in
# steady state v is of the order of the disturbances, a few N).  y''(l) is identically 0
# by (1b): scale 1 (any value would do) and centre 0.
_RBF_SCALES = (
    (2.0, 0.5, 0.2, 1.0, 200.0),  # xd(l) [m/s], x(l) [m], y'(l) [-], y''(l) [1/m], v1 [N]
    (2.0, 0.5, 0.1, 1.0, 200.0),  # thetad [rad/s], theta [rad], y(l) [m], y''(0) [1/m], v2
)
_RBF_N_NODES = 7  # our choice, see default_rbf()
_RBF_WIDTH = 1.0  # our choice, in scaled units, see default_rbf()
_RBF_ZERO_INPUT = (3, None)  # index of an input known to be identically zero: y''(l) in Xbar_1


def default_rbf() -> tuple[
    tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]
]:
    """The RBF networks' centres, widths and input scales (our choice; the paper gives none).

    Each network ``m = 1, 2`` is ``Phi_j(X) = exp(-|(X - C_j) / S|^2 / B_j^2)``,
    ``j = 1..P``: the paper's Gaussian (12) evaluated on the input divided
    element-wise by a fixed scale vector ``S`` (shape ``(5,)``). With ``S = 1``
    it is exactly (12). The scaling is needed because the inputs differ by three
    orders of magnitude (``v`` ~ 100 N against ``y'(l)`` ~ 0.1): an isotropic
    Gaussian on the raw inputs would see ``v`` only. Lemma 3 holds for any fixed
    homeomorphic input map, so this is a choice of coordinates, not a change of
    the controller's structure.

    Choice, and why:

    * ``S`` = the signals' expected half-ranges in the paper scenario,
      input 1: ``[xd(l), x(l), y'(l), y''(l), v1]`` -> ``[2 m/s, 0.5 m, 0.2, 1 1/m, 200 N]``,
      input 2: ``[thetad, theta, y(l), y''(0), v2]`` -> ``[2 rad/s, 0.5 rad, 0.1 m, 1 1/m,
      200 N m]``.
    * ``P = 7`` centres on the main diagonal of the scaled box ``[-1, 1]^5``:
      ``C_j = c_j * S`` with ``c_j`` in ``linspace(-1, 1, 7)``. A full grid
      (``3^5 = 243`` nodes per agent and input) would be far too big to adapt
      with the paper's small rates; in the paper scenario the five signals of
      one agent move together (during the transient of an agent with
      ``a_i = +1`` the angle, tip displacement, velocities and command are all
      positive, with ``a_i = -1`` all negative), i.e. along the diagonal, so a
      diagonal string of nodes covers the visited region with few nodes. The
      coordinate of ``y''(l)`` (identically zero by (1b)) is 0 in every centre,
      so it scales no feature down.
    * Width ``B_j = 1`` (scaled units) for every node: adjacent nodes are
      ``1/3`` apart along each of the 4 active axes (``|dC| = 2/3``), so a
      feature is ``exp(-4/9) ~ 0.64`` at its neighbours' centres: smooth
      overlap without near-collinear features; a steady state off the
      diagonal such as scaled ``(0, 1, 0, 0, 0)`` (tip at rest at 0.5 m) still
      sees ``max_j Phi_j = exp(-7/9) ~ 0.46``, and the far corner
      ``(1, -1, 1, 0, -1)`` ``exp(-4) ~ 0.02``. The initial command spike
      (``v1 ~ 390 N``, scaled ~1.9, with the states still at 0) lies outside
      the box and sees ``max_j Phi_j ~ 0.06``: the networks mostly act after
      the first instants, where the signals are inside the box.

    Returns
    -------
    centres : tuple of two ndarray, shape (7, 5)
        ``C_j`` in the inputs' physical units, network 1 then network 2.
    widths : tuple of two ndarray, shape (7,)
        ``B_j``, dimensionless (in scaled units).
    scales : tuple of two ndarray, shape (5,)
        ``S``, in the inputs' physical units.
    """
    c = np.linspace(-1.0, 1.0, _RBF_N_NODES)
    centres = []
    widths = []
    scales = []
    for m in range(2):
        s = np.asarray(_RBF_SCALES[m], dtype=float)
        unit = np.ones(5)
        zero = _RBF_ZERO_INPUT[m]
        if zero is not None:
            unit[zero] = 0.0
        centres.append(_frozen(c[:, None] * unit[None, :] * s[None, :] + 0.0))
        widths.append(_frozen(np.full(_RBF_N_NODES, _RBF_WIDTH)))
        scales.append(_frozen(s))
    return (
        (centres[0], centres[1]),
        (widths[0], widths[1]),
        (scales[0], scales[1]),
    )


def rbf_features(
    X: np.ndarray, centres: np.ndarray, widths: np.ndarray, scales: np.ndarray | None = None
) -> np.ndarray:
    """Gaussian RBF features ``Phi_j(X) = exp(-|(X - C_j) / S|^2 / B_j^2)``, paper (12).

    Parameters
    ----------
    X : ndarray, shape (..., q)
        Network inputs, in physical units (any leading batch shape, e.g. ``(B, N, 5)``).
    centres : ndarray, shape (P, q)
        ``C_j``, physical units.
    widths : ndarray, shape (P,)
        ``B_j`` > 0, in scaled units.
    scales : ndarray, shape (q,), optional
        ``S`` > 0; ``None`` means 1 (the paper's unscaled form).

    Returns
    -------
    ndarray, shape (..., P)
        Features in ``(0, 1]`` for finite inputs (they underflow to 0 only for
        inputs hundreds of widths away).
    """
    X = np.asarray(X, dtype=float)
    diff = X[..., None, :] - centres
    if scales is not None:
        diff = diff / scales
    d2 = np.einsum("...k,...k->...", diff, diff)
    return np.exp(-d2 / (widths * widths))


# --------------------------------------------------------------------------------------
# controller gains
# --------------------------------------------------------------------------------------


def _default_centres() -> tuple[np.ndarray, np.ndarray]:
    return default_rbf()[0]


def _default_widths() -> tuple[np.ndarray, np.ndarray]:
    return default_rbf()[1]


def _default_scales() -> tuple[np.ndarray, np.ndarray]:
    return default_rbf()[2]


@dataclass(frozen=True, eq=False)
class ControllerGains:
    """Gains of the boundary controller (26)-(28), diagonal per agent (docs/model.md section 5).

    Parameters
    ----------
    k : array_like, shape (N, 2)
        ``[k1, k2]``: gains on ``betad_m`` in (26) [N s/m per unit beta, N m s].
        Its shape fixes ``N``.
    kappa : array_like, shape (N, 2) or (2,) or scalar
        ``[kappa1, kappa2]``: gains on ``s_m`` in (26).
    kappabar : array_like, shape (N, 2) or (2,) or scalar
        ``[kappabar1, kappabar2]``: gains on ``beta_m`` in (26).
    mu, nu : array_like, shape (N,) or scalar
        Weights of the sliding variables ``s_m = mu*beta_m + nu*(velocity)``; ``nu``
        also divides the BLF term of (26).
    sigma : array_like, shape (N, 2) or (2,) or scalar
        NN adaptation rates of (27).
    varpi : array_like, shape (N, 2) or (2,) or scalar
        Disturbance-bound adaptation rates of (28).
    decay_rate : float
        Rate [1/s] of ``varrho_m,i(t) = phi_m,i(t) = exp(-decay_rate * t)``,
        the leakage of (27)-(28) and the boundary layer of (26); the paper's
        value is 1 (section 4: ``varrho = phi = e^{-t}``). Both functions must be
        in L1 for Theorem 1.
    phi_floor, varrho_floor : float
        ``phi(t) = max(exp(-decay_rate t), phi_floor)``, likewise ``varrho``.
        0 (default) is the paper; a positive floor is the later "practical"
        variant (a boundary layer / a leakage that do not vanish; no longer L1).
    rbf_centres : tuple of two ndarray, shape (P_m, 5)
        Network centres ``C_j`` (physical units), see :func:`default_rbf`.
    rbf_widths : tuple of two ndarray, shape (P_m,)
        Network widths ``B_j`` (scaled units).
    rbf_scales : tuple of two ndarray, shape (5,)
        Input scales ``S`` (physical units).

    Notes
    -----
    The output-constraint magnitudes ``h_lo, h_hi`` of (8), which the barrier
    term of (26) uses, are not gains: they are part of the scenario
    (:attr:`flexmas_env.network.scenario.NetworkScenario.h_lo` / ``h_hi``), the one
    place the environment (termination, margins) and the controller read them.
    """

    k: np.ndarray
    kappa: np.ndarray
    kappabar: np.ndarray
    mu: np.ndarray
    nu: np.ndarray
    sigma: np.ndarray
    varpi: np.ndarray
    decay_rate: float = 1.0  # paper section 4: varrho_mi = phi_mi = e^{-t}
    phi_floor: float = 0.0  # paper: 0 (phi in L1); > 0 only for the "practical" variant
    varrho_floor: float = 0.0  # paper: 0 (varrho in L1)
    rbf_centres: tuple[np.ndarray, np.ndarray] = field(default_factory=_default_centres)
    rbf_widths: tuple[np.ndarray, np.ndarray] = field(default_factory=_default_widths)
    rbf_scales: tuple[np.ndarray, np.ndarray] = field(default_factory=_default_scales)

    def __post_init__(self) -> None:
        k = check_real_array(self.k, "k", shapes=[("N", 2)])
        n = k.shape[0]
        set_ = object.__setattr__
        set_(self, "k", _per_agent_input("k", k, n))
        for name in ("kappa", "kappabar", "sigma", "varpi"):
            set_(self, name, _per_agent_input(name, getattr(self, name), n))
        for name in ("mu", "nu"):
            set_(self, name, _per_agent(name, getattr(self, name), n))
        for name, strict in (("decay_rate", True), ("phi_floor", False), ("varrho_floor", False)):
            set_(self, name, check_real(getattr(self, name), name, low=0.0, low_open=strict))
        if len(self.rbf_centres) != 2 or len(self.rbf_widths) != 2 or len(self.rbf_scales) != 2:
            raise ValueError("rbf_centres, rbf_widths and rbf_scales need one entry per input (2)")
        centres, widths, scales = [], [], []
        for m in range(2):
            c = check_real_array(self.rbf_centres[m], f"rbf_centres[{m}]", shapes=[("P", 5)])
            p = c.shape[0]
            w = check_real_array(
                self.rbf_widths[m], f"rbf_widths[{m}]", shapes=[(p,)], low=0.0, low_open=True
            )
            s = check_real_array(
                self.rbf_scales[m], f"rbf_scales[{m}]", shapes=[(5,)], low=0.0, low_open=True
            )
            centres.append(_frozen(c))
            widths.append(_frozen(w))
            scales.append(_frozen(s))
        set_(self, "rbf_centres", tuple(centres))
        set_(self, "rbf_widths", tuple(widths))
        set_(self, "rbf_scales", tuple(scales))

    @property
    def n_agents(self) -> int:
        """Number of agents ``N``."""
        return int(self.k.shape[0])

    @property
    def k1(self) -> np.ndarray:
        """``k1``, shape (N,)."""
        return self.k[:, 0]

    @property
    def k2(self) -> np.ndarray:
        """``k2``, shape (N,)."""
        return self.k[:, 1]

    @property
    def n_nodes(self) -> tuple[int, int]:
        """Number of RBF nodes of network 1 and network 2."""
        return (int(self.rbf_centres[0].shape[0]), int(self.rbf_centres[1].shape[0]))

    def varrho(self, t: float) -> float:
        """Leakage ``varrho(t) = max(exp(-decay_rate t), varrho_floor)`` of (27)-(28)."""
        return max(math.exp(-self.decay_rate * t), self.varrho_floor)

    def phi(self, t: float) -> float:
        """Boundary layer ``phi(t) = max(exp(-decay_rate t), phi_floor)`` of (26), (28)."""
        return max(math.exp(-self.decay_rate * t), self.phi_floor)

    def features(self, m: int, X: np.ndarray) -> np.ndarray:
        """RBF features of network ``m`` (1 or 2) at ``X`` (..., 5) -> (..., P_m)."""
        if m not in (1, 2):
            raise ValueError(f"m must be 1 or 2, got {m!r}")
        j = m - 1
        return rbf_features(X, self.rbf_centres[j], self.rbf_widths[j], self.rbf_scales[j])

    def replace(self, **changes: Any) -> ControllerGains:
        """A copy with some fields changed (re-validated)."""
        return replace(self, **changes)


def paper_gains(n_agents: int = PAPER_N_AGENTS, *, generic: bool = False) -> ControllerGains:
    """The paper's controller gains (section 4, Case 2; docs/model.md section 5).

    Parameters
    ----------
    n_agents : int
        Number of agents. The paper lists gains for exactly 6 agents.
    generic : bool
        If False (default) any ``n_agents != 6`` raises ``ValueError``. If True,
        the *generic rule* is used for any ``n_agents >= 1``: agent 1 (the only
        agent pinned to the leader in our default graph, docs/model.md section 3)
        gets agent 1's gains and agents 2..N get agent 2's gains (agents 2..6
        share their gains in the paper). With ``n_agents = 6`` both give the
        same result.

    Returns
    -------
    ControllerGains
        With the default RBF design of :func:`default_rbf`.
    """
    n = check_int(n_agents, "paper_gains: n_agents", low=1)
    if n != PAPER_N_AGENTS and not generic:
        raise ValueError(
            f"the paper gives gains for {PAPER_N_AGENTS} agents, got n_agents={n}; "
            "pass generic=True to give agent 1 its own gains and agents 2..N agent 2's"
        )

    def agent1_then_rest(first: float, rest: float) -> np.ndarray:
        a = np.full(n, rest, dtype=float)
        a[0] = first
        return a

    # paper section 4: k1 = diag{25, 100, 100, 100, 100, 100}, k2 = diag{2, 4, 4, 4, 4, 4}
    k = np.stack([agent1_then_rest(25.0, 100.0), agent1_then_rest(2.0, 4.0)], axis=1)
    # paper section 4: kappa1 = diag{7.5, 30, ...}, kappa2 = diag{5, 10, ...}
    kappa = np.stack([agent1_then_rest(7.5, 30.0), agent1_then_rest(5.0, 10.0)], axis=1)
    kappabar = np.array((30.0, 5.0))  # paper section 4: kappabar1 = 30 I6, kappabar2 = 5 I6
    mu = agent1_then_rest(10.0, 20.0)  # paper section 4: mu = diag{10, 20, 20, 20, 20, 20}
    nu = np.array(2.0)  # paper section 4: nu = 2 I6
    sigma = np.array((1.0, 2.0))  # paper section 4: sigma1 = 1 I6, sigma2 = 2 I6
    varpi = np.array((5.0, 0.1))  # paper section 4: varpi1 = 5 I6, varpi2 = 0.1 I6
    # The output bounds h1 = 25, h2 = 26 of (8) are NOT here: they belong to the scenario
    # (flexmas_env.network.scenario.paper_scenario: NetworkScenario.h_lo / h_hi), which the env and
    # the controller both read.
    return ControllerGains(
        k=k,
        kappa=kappa,
        kappabar=kappabar,
        mu=mu,
        nu=nu,
        sigma=sigma,
        varpi=varpi,
        decay_rate=1.0,  # paper section 4: varrho_mi = phi_mi = e^{-t}
        phi_floor=0.0,
        varrho_floor=0.0,
    )


# --------------------------------------------------------------------------------------
# trigger parameters
# --------------------------------------------------------------------------------------


_P = TypeVar("_P", bound="_TriggerParams")


@dataclass(frozen=True, eq=False)
class _TriggerParams:
    """Shared behaviour of the trigger parameter sets (``(2,)`` or ``(N, 2)`` arrays)."""

    #: Per field, whether it must be ``> 0`` (True, the default) or may be 0 (False).
    _STRICT: ClassVar[Mapping[str, bool]] = MappingProxyType({})

    def __post_init__(self) -> None:
        shapes = set()
        for f in fields(self):
            a = _per_input(f.name, getattr(self, f.name), self._STRICT.get(f.name, True))
            object.__setattr__(self, f.name, a)
            shapes.add(a.shape)
        non_default = {s for s in shapes if s != (2,)}
        if len(non_default) > 1:
            raise ValueError(f"{type(self).__name__}: inconsistent parameter shapes {shapes}")

    @property
    def n_agents(self) -> int | None:
        """``N`` if some parameter is ``(N, 2)``, else None (same value for every agent)."""
        for f in fields(self):
            a = getattr(self, f.name)
            if a.ndim == 2:
                return int(a.shape[0])
        return None

    def broadcast(self: _P, n_agents: int) -> _P:
        """A copy whose every array has shape ``(n_agents, 2)``.

        Raises ``ValueError`` if the set already holds ``(N, 2)`` arrays with
        another ``N``.
        """
        n = check_int(n_agents, f"{type(self).__name__}.broadcast: n_agents", low=1)
        own = self.n_agents
        if own is not None and own != n:
            raise ValueError(f"{type(self).__name__} is for {own} agents, not {n}")
        return replace(
            self,
            **{f.name: np.broadcast_to(getattr(self, f.name), (n, 2)) for f in fields(self)},
        )


@dataclass(frozen=True, eq=False)
class PaperDynamicETCParams(_TriggerParams):
    """The paper's dynamic event trigger (29)-(32), docs/model.md section 6.

    Trigger when ``e^2 - gamma s^2 - g - phibar >= 0``,
    ``d/dt g = deltabar (gamma s^2 - e^2 + phibar)``,
    ``phibar(t) = phibar_amplitude * exp(-phibar_decay * t)``.

    Parameters
    ----------
    gamma : array_like, shape (2,) or (N, 2)
        Relative weight of ``s_m^2`` (units of ``(v / s)^2``), > 0.
    deltabar : array_like, shape (2,) or (N, 2)
        Rate of the internal variable [1/s], > 0.
    g0 : array_like, shape (2,) or (N, 2)
        ``g_m(0)`` > 0 (units of ``v^2``).
    phibar_amplitude : array_like, shape (2,) or (N, 2)
        Amplitude ``mu_mi`` of ``phibar`` (units of ``v^2``), >= 0.
    phibar_decay : array_like, shape (2,) or (N, 2)
        Decay ``iota_mi`` of ``phibar`` [1/s], > 0 (``phibar`` must be L1).
    """

    gamma: np.ndarray
    deltabar: np.ndarray
    g0: np.ndarray
    phibar_amplitude: np.ndarray
    phibar_decay: np.ndarray

    _STRICT = MappingProxyType({"phibar_amplitude": False})


@dataclass(frozen=True, eq=False)
class Etc39Params(_TriggerParams):
    """The relative-threshold dynamic trigger of the paper's ref. [39], docs/model.md section 6.

    Trigger when ``pi (|e| - omega |vartheta|) - n >= 0``,
    ``d/dt n = -pibar n + epsbar (omega |vartheta| - |e|)``.

    Parameters
    ----------
    pi : array_like, shape (2,) or (N, 2)
        Gain of the trigger function (dimensionless), > 0.
    pibar : array_like, shape (2,) or (N, 2)
        Decay rate of ``n`` [1/s], > 0.
    omega : array_like, shape (2,) or (N, 2)
        Relative threshold (dimensionless), > 0.
    epsbar : array_like, shape (2,) or (N, 2)
        Input gain of the ``n`` dynamics [1/s], > 0.
    n0 : array_like, shape (2,) or (N, 2)
        ``n(0)`` > 0 (units of ``v``).
    """

    pi: np.ndarray
    pibar: np.ndarray
    omega: np.ndarray
    epsbar: np.ndarray
    n0: np.ndarray


@dataclass(frozen=True, eq=False)
class Etc43Params(_TriggerParams):
    """The static decaying-threshold trigger of the paper's ref. [43], docs/model.md section 6.

    Trigger when ``e^2 - o s^2 - eps exp(-epsdecay t) >= 0``.

    Parameters
    ----------
    o : array_like, shape (2,) or (N, 2)
        Relative weight of ``s^2``, > 0.
    eps : array_like, shape (2,) or (N, 2)
        Amplitude of the decaying threshold (units of ``v^2``), > 0.
    epsdecay : array_like, shape (2,) or (N, 2)
        Decay rate [1/s], > 0.
    """

    o: np.ndarray
    eps: np.ndarray
    epsdecay: np.ndarray


@dataclass(frozen=True, eq=False)
class SendOnDeltaParams(_TriggerParams):
    """The mixed send-on-delta trigger (not the paper's: the tuned classic rule).

    Transmit input ``m`` when ``|vartheta_{k-1} - v_k| >= c_m S_m + r_m |vartheta_{k-1}|``,
    ``S_m`` the env's action scale of that input (docs/reference_controller.md).

    Parameters
    ----------
    c : array_like, shape (2,) or (N, 2)
        Absolute part of the threshold, a fraction of the action scale, > 0.
    r : array_like, shape (2,) or (N, 2)
        Relative part (a fraction of the held command's magnitude), >= 0.
    """

    c: np.ndarray
    r: np.ndarray

    _STRICT = MappingProxyType({"r": False})


def _pair(input1: float, input2: float) -> np.ndarray:
    """A trigger parameter of the two inputs, the same for every agent: shape ``(2,)``."""
    return np.array((input1, input2))


def _maybe_broadcast(params: _P, n_agents: int | None) -> _P:
    return params if n_agents is None else params.broadcast(n_agents)


def paper_trigger_params(n_agents: int | None = None) -> PaperDynamicETCParams:
    """The paper's trigger parameters of Case 2 (section 4), the default set.

    ``n_agents=None`` gives ``(2,)`` arrays (input 1, input 2), else ``(N, 2)``.
    """
    return _maybe_broadcast(
        PaperDynamicETCParams(
            gamma=_pair(5.0, 0.8),  # paper section 4, (29)-(32): gamma1 = 5 I6, gamma2 = 0.8 I6
            deltabar=_pair(2.0, 1.0),  # paper section 4: deltabar1 = 2 I6, deltabar2 = 1 I6
            g0=_pair(1.5, 0.5),  # paper section 4: g1(0) = 1.5 I6, g2(0) = 0.5 I6
            phibar_amplitude=_pair(2.0, 2.0),  # paper section 4: phibar_mi = 2 e^{-0.5 t}
            phibar_decay=_pair(0.5, 0.5),  # paper section 4: phibar_mi = 2 e^{-0.5 t}
        ),
        n_agents,
    )


def paper_alt_trigger_params(n_agents: int | None = None) -> PaperDynamicETCParams:
    """The second trigger set the paper quotes in its Theorem-1 check (section 4).

    ``deltabar1 = 5, deltabar2 = 1.5, gamma1 = 1, gamma2 = 0.6`` (docs/model.md section 6
    keeps it as a named variant); ``g(0)`` and ``phibar`` as in the default set.
    """
    return _maybe_broadcast(
        PaperDynamicETCParams(
            gamma=_pair(1.0, 0.6),  # paper section 4, Theorem-1 check: gamma_1i = 1, gamma_2i = 0.6
            deltabar=_pair(5.0, 1.5),  # paper section 4, Theorem-1 check: deltabar_1i = 5, 2i = 1.5
            g0=_pair(1.5, 0.5),  # same as the default set (paper section 4)
            phibar_amplitude=_pair(2.0, 2.0),  # same as the default set: phibar = 2 e^{-0.5 t}
            phibar_decay=_pair(0.5, 0.5),
        ),
        n_agents,
    )


def paper_etc39_params(n_agents: int | None = None) -> Etc39Params:
    """Parameters of the comparison trigger [39] (paper section 4, docs/model.md section 6).

    The paper's subscripts are garbled ("pi1 = pibar2", "omega1 = epsbar2");
    docs/model.md section 6 reads them per input as below.
    """
    return _maybe_broadcast(
        Etc39Params(
            pi=_pair(20.0, 20.0),  # docs/model.md section 6: pi = pibar = 20, both inputs
            pibar=_pair(20.0, 20.0),
            omega=_pair(0.2, 0.3),  # docs/model.md section 6: omega = epsbar = 0.2 / 0.3
            epsbar=_pair(0.2, 0.3),
            n0=_pair(1.5, 0.5),  # paper section 4: n1(0) = 1.5 I6, n2(0) = 0.5 I6
        ),
        n_agents,
    )


def paper_etc43_params(n_agents: int | None = None) -> Etc43Params:
    """Parameters of the comparison trigger [43] (paper section 4, docs/model.md section 6)."""
    return _maybe_broadcast(
        Etc43Params(
            o=_pair(5.0, 0.8),  # paper section 4: o1 = 5 I6, o2 = 0.8 I6
            eps=_pair(5.0, 0.8),  # paper section 4: varepsilon1 = 5 I6, varepsilon2 = 0.8 I6
            epsdecay=_pair(0.5, 0.5),  # paper section 4: epsilon1 = epsilon2 = 0.5 I6
        ),
        n_agents,
    )


#: The tuned mixed send-on-delta rule: (c1, c2) and (r1, r2). Not from the paper: the fewest
#: events on the training seeds 100000-100015 of the randomized scenario (init_angle 0.2,
#: init_deflection 0.01, param_spread 10, random disturbance phases; 20 s at 1 ms; practical
#: law) subject to int |alpha1|, int |alpha2| and the largest deflection after 5 s at most
#: 1.1 x those of paper-etc-practical and no broken constraint, by the two-stage grid of
#: ``python benchmarks/tune_send_on_delta.py`` (49 candidates; results/tuning/, its table in
#: docs/reference_controller.md): 0.618 x paper-etc-practical's events there, tracking
#: integrals 1.000 / 1.001 x, deflection after 5 s 0.949 x.
TUNED_SEND_ON_DELTA: Mapping[str, tuple[float, float]] = MappingProxyType(
    {"c": (0.028, 0.02), "r": (0.28, 0.2)}
)


def tuned_send_on_delta_params(n_agents: int | None = None) -> SendOnDeltaParams:
    """The tuned mixed send-on-delta rule (:data:`TUNED_SEND_ON_DELTA`)."""
    return _maybe_broadcast(
        SendOnDeltaParams(c=_pair(*TUNED_SEND_ON_DELTA["c"]), r=_pair(*TUNED_SEND_ON_DELTA["r"])),
        n_agents,
    )


@dataclass(frozen=True)
class CoDesign:
    """Send-on-delta thresholds and command-law knobs chosen jointly (:data:`CODESIGN`)."""

    c: tuple[float, float]  # c_m of SendOnDeltaParams (fractions of the action scale)
    r: tuple[float, float]  # r_m of SendOnDeltaParams (relative)
    k_scale: tuple[float, float]  # ControllerOptions.k_scale: on k1, k2 of (26)
    kappa_scale: tuple[float, float]  # ControllerOptions.kappa_scale: on kappa1, kappa2
    phi_floor: float  # ControllerOptions.phi_floor
    threshold_factor: float  # the factor on TUNED_SEND_ON_DELTA that gave c, r (a record)


#: The co-tuned ``send-on-delta-codesign`` (not from the paper): the fewest events on the
#: training seeds 100000-100015 (the scenario and the limits of TUNED_SEND_ON_DELTA's tuning)
#: of ``OMP_NUM_THREADS=1 python benchmarks/tune_codesign.py --json
#: results/tuning/codesign.json`` (90 candidates, 451 s on one core): 0.435 x
#: paper-etc-practical's events (0.700 x send-on-delta-practical's), tracking integrals
#: 1.058 / 0.998 x, deflection after 5 s 1.050 x. The soft ``k`` leaves Theorem 1's (54b),
#: (55a) and Xi < 1 (they need k_scale > 0.52; docs/reference_controller.md).
CODESIGN = CoDesign(
    c=(0.028, 0.02), r=(0.28, 0.2), k_scale=(0.25, 0.25), kappa_scale=(1.0, 1.0),
    phi_floor=1.0, threshold_factor=1.0,
)  # fmt: skip


def codesign_send_on_delta_params(n_agents: int | None = None) -> SendOnDeltaParams:
    """The thresholds of the co-tuned policy ``send-on-delta-codesign`` (:data:`CODESIGN`)."""
    p = SendOnDeltaParams(c=_pair(*CODESIGN.c), r=_pair(*CODESIGN.r))
    return _maybe_broadcast(p, n_agents)
