"""The energies of the simulator's state, for the reward and the physics checks.

:class:`EnergyMixin` is a base of :class:`flexmas_env.core.simulator.NetworkSimulator`: the
discrete total energy (docs/model.md section 1), the vibration energy the reward
integrates (through the compiled pass :func:`flexmas_env.physics.pointwise.vibration_energy`, the
one the engine's cost rates use), the dissipation and the input power. It reads the
simulator's rows ``_buf`` ``(N, B, S + 2 + n_signals)``, its matrices ``_M, _K, _C``
(shared) or, with per-copy parameters, the energy basis ``_basis`` and the coefficients
``_coef`` ``(N, B, 6)`` (:data:`flexmas_env.physics.step_blocks.PARAMETER_FIELDS`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flexmas_env.physics import pointwise as _k
from flexmas_env.physics.beam import SIGNAL_NAMES
from flexmas_env.physics.step_blocks import PARAMETER_FIELDS

__all__ = ["EnergyMixin"]

_SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


class EnergyMixin:
    """Energies per agent and copy (a base of ``NetworkSimulator``; see the module)."""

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
        total = np.zeros(x.shape[:2])
        for basis, field in terms:
            coef = self._coef[..., PARAMETER_FIELDS.index(field)]
            total += coef * self._quad(x, self._basis[basis])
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

    def vibration_operands(
        self,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The vibration energy's operands of the compiled passes.

        Returns
        -------
        k_band : ndarray, shape (N, n_f, n + 1, w + 1)
            Stiffness matrices in band storage: ``K`` (``n_f = 1``), or with per-copy
            parameters the basis ``K_EI, K_T`` (``n_f = 2``).
        k_coef : ndarray, shape (N, 1 or B, n_f)
            Their coefficients: 1, or ``EI, T`` per copy.
        kv : ndarray, shape (N, n + 1)
            The diagonal of the vibrational kinetic matrix (per unit ``rho`` with
            per-copy parameters).
        kv_coef : ndarray, shape (N, 1 or B)
            1, or ``rho`` per copy.
        """
        if self._coef is None:
            if self._vib_shared is None:
                N = self.n_agents
                self._vib_shared = (
                    _k.to_band(self._K)[:, None],
                    np.ones((N, 1, 1)),
                    np.ascontiguousarray(self._kv_diag[:, 0, :]),
                    np.ones((N, 1)),
                )
            return self._vib_shared
        if self._vib_basis is None:
            basis = self._basis
            self._vib_basis = (
                _k.to_band(np.stack([basis["K_EI"], basis["K_T"]], axis=1)),
                np.ascontiguousarray(np.diagonal(basis["Kv_rho"], axis1=-2, axis2=-1)),
            )
        band, kv = self._vib_basis
        c = PARAMETER_FIELDS.index
        return band, self._coef[..., c("EI") : c("T") + 1], kv, self._coef[..., c("rho")]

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
