"""External disturbances ``d`` and modelling uncertainties ``f`` (docs/model.md section 1).

Both enter the boundary equations (1c)-(1d) beside the actuator output:
``F = u + f + d`` with ``F = [tip force (N), hub torque (N m)]`` per agent.

* A *disturbance* is any callable ``d(t) -> array`` broadcastable to ``(N, 2)``
  or ``(B, N, 2)``; it depends on time only. :class:`SinusoidalDisturbance`
  covers the paper's ``d`` and randomized phases.
* An *uncertainty* depends on the state through the boundary signals
  (:data:`flexmas_env.physics.beam.SIGNAL_NAMES`). It has a linear part, a gain matrix
  ``linear_gain`` of shape ``(N, 2, n_signals)`` that the simulator folds into
  its exact linear step, and a nonlinear part ``nonlinear(signals, t)`` that
  is held over a step. :class:`FunctionUncertainty` wraps a user function.

Everything here is deterministic given the time and the state.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from flexmas_env.physics import pointwise as _kernels
from flexmas_env.physics.beam import SIGNAL_NAMES

__all__ = [
    "Disturbance",
    "Uncertainty",
    "SinusoidalDisturbance",
    "PaperUncertainty",
    "FunctionUncertainty",
    "paper_disturbance",
    "paper_uncertainty",
]

_SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


@runtime_checkable
class Disturbance(Protocol):
    """``d(t)`` [N, N m], shape broadcastable to ``(N, 2)`` or ``(B, N, 2)``."""

    def __call__(self, t: float) -> np.ndarray: ...


@runtime_checkable
class Uncertainty(Protocol):
    """State-dependent force ``f = linear_gain @ signals + nonlinear(signals, t)``."""

    @property
    def linear_gain(self) -> np.ndarray:
        """Shape ``(N, 2, n_signals)``: folded into the exact linear step."""
        ...

    def nonlinear(self, signals: np.ndarray, t: float) -> np.ndarray:
        """Nonlinear part, signals ``(..., N, n_signals)`` -> ``(..., N, 2)``."""
        ...


@dataclass(frozen=True, eq=False)
class SinusoidalDisturbance:
    """``d_m,i(t) = offset_m,i + sum_k amplitude_m,i,k sin(omega_m,i,k t + phase_m,i,k)``.

    Parameters
    ----------
    offset : ndarray, shape (N, 2)
        Constant part [N, N m].
    amplitude, omega : ndarray, shape (N, 2, K)
        Amplitudes [N, N m] and angular frequencies [rad/s].
    phase : ndarray, shape (N, 2, K) or (B, N, 2, K)
        Phases [rad]; a leading batch axis gives each copy its own phases.
    """

    offset: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def __post_init__(self) -> None:
        for name in ("offset", "amplitude", "omega", "phase"):
            arr = np.array(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"disturbance: field {name!r} must be finite")
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if self.amplitude.shape != self.omega.shape or self.amplitude.ndim != 3:
            raise ValueError(
                "disturbance: fields 'amplitude' and 'omega' must share a shape (N, 2, K), "
                f"got {self.amplitude.shape} and {self.omega.shape}"
            )
        if self.offset.shape != self.amplitude.shape[:2]:
            raise ValueError(
                f"disturbance: field 'offset' must have shape {self.amplitude.shape[:2]}, "
                f"got {self.offset.shape}"
            )
        if self.phase.shape[-3:] != self.amplitude.shape or self.phase.ndim > 4:
            raise ValueError(
                f"disturbance: field 'phase' must have shape {self.amplitude.shape} or "
                f"(B, *{self.amplitude.shape}), got {self.phase.shape}"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SinusoidalDisturbance):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f), getattr(other, f))
            for f in ("offset", "amplitude", "omega", "phase")
        )

    __hash__ = None  # type: ignore[assignment]  # array fields: not hashable

    def __call__(self, t: float) -> np.ndarray:
        return self.offset + np.sum(self.amplitude * np.sin(self.omega * t + self.phase), axis=-1)

    def at_times(self, t: np.ndarray) -> np.ndarray:
        """``d`` at many times at once, shape ``(K, *shape of d(t))`` for ``t`` of shape (K,)."""
        t = np.asarray(t, dtype=float).reshape((-1,) + (1,) * self.phase.ndim)
        return self.offset + np.sum(self.amplitude * np.sin(self.omega * t + self.phase), axis=-1)

    def with_phase(self, phase: np.ndarray) -> SinusoidalDisturbance:
        """The same disturbance with other phases (e.g. randomized per batch copy)."""
        return SinusoidalDisturbance(self.offset, self.amplitude, self.omega, phase)


def paper_disturbance(n_agents: int = 6) -> SinusoidalDisturbance:
    """The paper's section-4 disturbances for agents ``i = 1..n_agents``.

    ``d1_i = 0.1 i + sin(i t) + sin(0.5 i t)``, ``d2_i = 0.1 i + cos t + cos 0.5 t``
    (paper section 4; docs/model.md section 1).
    """
    i = np.arange(1, n_agents + 1, dtype=float)
    ones = np.ones_like(i)
    offset = np.stack([0.1 * i, 0.1 * i], axis=1)
    amplitude = np.ones((n_agents, 2, 2))
    omega = np.stack([np.stack([i, 0.5 * i], axis=1), np.stack([ones, 0.5 * ones], axis=1)], axis=1)
    phase = np.zeros((n_agents, 2, 2))
    phase[:, 1, :] = np.pi / 2  # cos = sin(. + pi/2)
    return SinusoidalDisturbance(offset, amplitude, omega, phase)


@dataclass(frozen=True)
class PaperUncertainty:
    """The paper's modelling uncertainties (section 4), unknown to the controller.

    ``f1_i = 0.2 sin(x_i(l)) xd_i(l) + 0.1 y_i'''(l)``,
    ``f2_i = 0.1 i sin(theta_i thetad_i) + 0.2 y_i''(0)``.

    The terms ``0.1 y'''(l)`` and ``0.2 y''(0)`` are linear in the state and go
    into ``linear_gain``; the rest is ``nonlinear``.

    Parameters
    ----------
    n_agents : int
        Agents ``i = 1..n_agents``.
    """

    n_agents: int = 6
    coef_tip: float = 0.2  # f1: 0.2 sin(x(l)) xd(l)        (paper section 4)
    coef_shear: float = 0.1  # f1: 0.1 y'''(l)                (paper section 4)
    coef_hub: float = 0.1  # f2: 0.1 i sin(theta thetad)    (paper section 4)
    coef_root: float = 0.2  # f2: 0.2 y''(0)                  (paper section 4)
    _coef: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        idx = np.arange(1, self.n_agents + 1, dtype=float)
        coef = np.stack([np.full_like(idx, self.coef_tip), self.coef_hub * idx], axis=1)
        coef.flags.writeable = False
        object.__setattr__(self, "_coef", coef)  # (N, 2): [0.2, 0.1 i]

    @property
    def linear_gain(self) -> np.ndarray:
        g = np.zeros((self.n_agents, 2, len(SIGNAL_NAMES)))
        g[:, 0, _SIG["dddy_tip"]] = self.coef_shear
        g[:, 1, _SIG["ddy_root"]] = self.coef_root
        return g

    #: The nonlinear part does not depend on time (the simulator may batch it over clocks).
    time_invariant = True

    def nonlinear(self, signals: np.ndarray, t: float) -> np.ndarray:
        return self._nonlinear(signals, self._coef)

    @property
    def kernel_coef(self) -> np.ndarray:
        """``(N, 2)`` coefficients ``[0.2, 0.1 i]`` of
        :func:`flexmas_env.physics.pointwise.paper_nonlinear` (the simulator evaluates the
        nonlinear part inside its step's pass)."""
        return self._coef

    @staticmethod
    def _nonlinear(signals: np.ndarray, coef: np.ndarray) -> np.ndarray:
        sig = np.asarray(signals, dtype=np.float64)
        flat = np.ascontiguousarray(sig.reshape(-1, sig.shape[-2], sig.shape[-1]))
        out = np.empty(flat.shape[:-1] + (2,))
        idx = np.array([_SIG[k] for k in ("x_tip", "xd_tip", "theta", "thetad")])
        _kernels.paper_nonlinear_rows(flat, np.ascontiguousarray(coef, float), idx, out)
        return out.reshape(sig.shape[:-1] + (2,))


@dataclass(frozen=True)
class FunctionUncertainty:
    """A user's uncertainty ``f(signals, t) -> (..., N, 2)``, held over each step.

    Parameters
    ----------
    fn : callable
        ``fn(signals, t)`` with ``signals`` of shape ``(..., N, n_signals)`` in the
        order of :data:`flexmas_env.physics.beam.SIGNAL_NAMES`.
    n_agents : int
        Number of agents.
    linear : ndarray, optional
        A linear part ``(N, 2, n_signals)`` to fold into the exact step.
    """

    fn: Callable[[np.ndarray, float], np.ndarray]
    n_agents: int
    linear: np.ndarray | None = None

    @property
    def linear_gain(self) -> np.ndarray:
        if self.linear is None:
            return np.zeros((self.n_agents, 2, len(SIGNAL_NAMES)))
        return np.asarray(self.linear, dtype=float)

    def nonlinear(self, signals: np.ndarray, t: float) -> np.ndarray:
        return np.asarray(self.fn(signals, t), dtype=float)


def paper_uncertainty(n_agents: int = 6) -> PaperUncertainty:
    """The paper's section-4 modelling uncertainties for ``n_agents`` agents."""
    return PaperUncertainty(n_agents=n_agents)
