"""The energies of the simulator's state, for the reward and the physics checks.

:class:`EnergyMixin` is a base of :class:`flexmas_env.core.simulator.NetworkSimulator`: the
discrete total energy (docs/model.md section 1), the vibration energy the reward
integrates (through the compiled pass :func:`flexmas_env.physics.pointwise.vibration_energy`, the
one the engine's cost rates use), the dissipation and the input power. It reads the
simulator's rows ``_buf`` ``(N, B, S + 2 + n_signals)``, its matrices ``_M, _K, _C``
(shared) or, with per-copy parameters, the energy basis ``_basis`` and the coefficients
``_coef`` ``(N, B, 6)`` (:data:`flexmas_env.physics.step_blocks.PARAMETER_FIELDS`).

:class:`VibrationOperands` is the record of the vibration energy's operands the compiled
passes take (:meth:`EnergyMixin.vibration_operands`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from flexmas_env.physics import pointwise as _k
from flexmas_env.physics.beam import SIGNAL_NAMES
from flexmas_env.physics.step_blocks import PARAMETER_FIELDS

__all__ = ["EnergyMixin", "VibrationOperands"]

_SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


class VibrationOperands(NamedTuple):
    """The vibration energy's operands of the compiled passes (one record).

    ``E_vib = 1/2 q' K q + 1/2 sum_j kv_j qd_j^2`` with ``K = sum_f k_coef[f] K_f`` and
    ``kv = kv_coef kv`` (:func:`flexmas_env.physics.pointwise.vibration_energy`).

    Attributes
    ----------
    k_band : ndarray, shape (N, n_f, n + 1, w + 1)
        Stiffness matrices in band storage (:func:`~flexmas_env.physics.pointwise.to_band`):
        ``K`` (``n_f = 1``), or with per-copy parameters the basis ``K_EI, K_T`` (``n_f = 2``).
    k_coef : ndarray, shape (N, 1 or B, n_f)
        Their coefficients: 1, or ``EI, T`` per copy (a view of the simulator's
        coefficients, which change in place).
    kv : ndarray, shape (N, n + 1)
        The diagonal of the vibrational kinetic matrix [kg] (per unit ``rho`` with per-copy
        parameters).
    kv_coef : ndarray, shape (N, 1 or B)
        1, or ``rho`` per copy (a view, as ``k_coef``).
    """

    k_band: np.ndarray
    k_coef: np.ndarray
    kv: np.ndarray
    kv_coef: np.ndarray


class EnergyMixin:
    """Energies per agent and copy (a base of ``NetworkSimulator``; see the module)."""

    # what the mixin reads of the simulator (set by its constructor)
    n_agents: int
    batch_size: int
    n_segments: int
    n_state: int
    _buf: np.ndarray
    _M: np.ndarray
    _K: np.ndarray
    _C: np.ndarray
    _kv_diag: np.ndarray
    _coef: np.ndarray | None
    _basis: dict[str, np.ndarray] | None
    #: The vibration operands, built on first use: shared (scenario parameters) or per copy
    #: (dropped when the coefficient array is replaced).
    _vib_shared: VibrationOperands | None
    _vib_per_copy: VibrationOperands | None

    @property
    def signals(self) -> np.ndarray:
        """Boundary signals of the current state, ``(B, N, n_signals)`` (view, read-only).

        Order: :data:`flexmas_env.physics.beam.SIGNAL_NAMES`.
        """
        v = self._buf[..., self.n_state + 2 :].transpose(1, 0, 2)
        v.flags.writeable = False
        return v

    def _split(self) -> tuple[np.ndarray, np.ndarray]:
        nq = self.n_segments + 1
        z = self._buf[..., : self.n_state]
        return z[..., :nq], z[..., nq:]

    def _quad(self, x: np.ndarray, matrix: np.ndarray) -> np.ndarray:
        """``x' A x`` per agent and copy, ``(N, B)``, for one matrix per agent ``(N, m, m)``.

        Two two-operand ``einsum`` s (2.5 times faster than one three-operand ``einsum`` at
        ``B = 64``; the same value to rounding). Not a BLAS product: each copy's value
        must not depend on the batch size (batched and single runs agree bit for bit)."""
        return np.einsum("nbj,nbj->nb", np.einsum("nbi,nij->nbj", x, matrix), x)

    def _per_copy(self, x: np.ndarray, terms: Sequence[tuple[str, str]]) -> np.ndarray:
        """``sum_f coef_f x' A_f x`` with per-copy coefficients (energies are linear in them)."""
        coef_all, basis = self._coef, self._basis
        assert coef_all is not None and basis is not None  # only with per-copy parameters
        total = np.zeros(x.shape[:2])
        for name, field in terms:
            coef = coef_all[..., PARAMETER_FIELDS.index(field)]
            total += coef * self._quad(x, basis[name])
        return total

    def energy(self) -> np.ndarray:
        """Discrete total energy per agent [J], ``(B, N)``.

        ``1/2 qd' M qd + 1/2 q' K q``: the discrete form of docs/model.md section 1's E.
        """
        q, qd = self._split()
        if self._coef is None:
            kin, pot = self._quad(qd, self._M), self._quad(q, self._K)
        else:
            kin = self._per_copy(qd, (("M_rho", "rho"), ("M_m", "m"), ("M_Ih", "Ih")))
            pot = self._per_copy(q, (("K_EI", "EI"), ("K_T", "T")))
        return (0.5 * (kin + pot)).T

    def vibration_energy(self) -> np.ndarray:
        """Elastic plus vibrational kinetic energy per agent [J], ``(B, N)``.

        ``1/2 int (T y'^2 + EI y''^2) + 1/2 int rho yd^2`` (discrete).
        """
        pot, kin = self.vibration_energy_parts_nb()
        return (pot + kin).T

    def vibration_energy_parts_nb(self) -> tuple[np.ndarray, np.ndarray]:
        """The elastic ``1/2 q' K q`` and the vibrational kinetic ``1/2 sum kv_j yd_j^2`` parts
        of :meth:`vibration_energy`, each ``(N, B)`` [J] (new arrays).

        One compiled pass (:func:`flexmas_env.physics.pointwise.vibration_energy`, the one the
        engine's cost rates use): ``K`` is banded
        (:func:`~flexmas_env.physics.pointwise.to_band`), so
        each value costs ``O(n)``; with per-copy parameters ``K = EI K_EI + T K_T`` and
        ``kv = rho kv_rho`` per copy.
        """
        pot = np.empty((self.n_agents, self.batch_size))
        kin = np.empty_like(pot)
        _k.vibration_energy(self._buf, self.n_segments + 1, *self.vibration_operands(), pot, kin)
        return pot, kin

    def vibration_operands(self) -> VibrationOperands:
        """The vibration energy's operands of the compiled passes (:class:`VibrationOperands`).

        Built once: the shared record while the copies have the scenario's parameters, the
        per-copy one after :meth:`set_parameters` (its coefficients are contiguous copies of
        the simulator's, built again after each change: the compiled passes then see one
        array layout, one specialization, whatever the parameters).
        """
        coef = self._coef
        if coef is None:
            if self._vib_shared is None:
                N = self.n_agents
                self._vib_shared = VibrationOperands(
                    _k.to_band(self._K)[:, None],
                    np.ones((N, 1, 1)),
                    np.ascontiguousarray(self._kv_diag[:, 0, :]),
                    np.ones((N, 1)),
                )
            return self._vib_shared
        if self._vib_per_copy is None:
            basis = self._basis
            assert basis is not None  # built with the coefficients
            c = PARAMETER_FIELDS.index
            self._vib_per_copy = VibrationOperands(
                _k.to_band(np.stack([basis["K_EI"], basis["K_T"]], axis=1)),
                np.ascontiguousarray(coef[..., c("EI") : c("T") + 1]),
                np.ascontiguousarray(np.diagonal(basis["Kv_rho"], axis1=-2, axis2=-1)),
                np.ascontiguousarray(coef[..., c("rho")]),
            )
        return self._vib_per_copy

    def dissipation_rate(self) -> np.ndarray:
        """``c int xd^2`` per agent [W], ``(B, N)``."""
        _, qd = self._split()
        if self._coef is None:
            return self._quad(qd, self._C).T
        return self._per_copy(qd, (("C_c", "c"),)).T

    def input_power(self, force: np.ndarray) -> np.ndarray:
        """``xd(l) F1 + thetad F2`` per agent [W] for a force ``(B, N, 2)``."""
        sig = self.signals
        return sig[..., _SIG["xd_tip"]] * force[..., 0] + sig[..., _SIG["thetad"]] * force[..., 1]
