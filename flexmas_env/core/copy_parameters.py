"""Per-copy manipulator parameters of the simulator: their step blocks and coefficients.

:class:`CopyParametersMixin` is a base of :class:`flexmas_env.core.simulator.NetworkSimulator`
(one concept: the copies' own parameters). :meth:`~CopyParametersMixin.set_parameters`
gives copies their own manipulator parameters: their step blocks are built in batches by
:func:`flexmas_env.physics.step_blocks.write_step_blocks` (one ``scipy.linalg.expm`` per
distinct parameter set) straight into the per-copy store ``_Gc`` ``(N, B, S + 2, X)``,
the only place they are held; the parameters are kept as the array ``_coef`` ``(N, B, 6)``
(:data:`~flexmas_env.physics.step_blocks.PARAMETER_FIELDS`), with the energy basis
``_basis`` that the energies (:class:`~flexmas_env.physics.energies.EnergyMixin`) combine
with them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from flexmas_env.network.scenario import NetworkScenario
from flexmas_env.physics.arrays import store_empty
from flexmas_env.physics.beam import beam_geometry
from flexmas_env.physics.energies import VibrationOperands
from flexmas_env.physics.parameters import ManipulatorParams
from flexmas_env.physics.step_blocks import (
    BLOCK_CHUNK,
    PARAMETER_FIELDS,
    check_parameter_array,
    energy_basis,
    parameter_array,
    write_step_blocks,
)

__all__ = ["CopyParametersMixin"]


class CopyParametersMixin:
    """The copies' own manipulator parameters (a base of ``NetworkSimulator``; see the module)."""

    # what the mixin reads of the simulator (set by its constructor)
    scenario: NetworkScenario
    n_agents: int
    batch_size: int
    n_segments: int
    dt: float
    _gains: np.ndarray
    _G: np.ndarray
    #: The per-copy blocks (N, B, S + 2, X) once some copy has parameters of its own.
    _Gc: np.ndarray | None
    #: The copies' parameters (N, B, 6) (:data:`PARAMETER_FIELDS`), with ``_Gc``.
    _coef: np.ndarray | None
    #: (agent, copy) -> a manipulator name that is not the scenario's.
    _names: dict[tuple[int, int], str]
    _basis: dict[str, np.ndarray] | None
    _vib_per_copy: VibrationOperands | None

    def _copies(self, mask: np.ndarray | None) -> np.ndarray | slice:
        """Indices of the copies selected by a boolean mask ``(B,)`` (all for None)."""
        if mask is None:
            return slice(None)
        m = np.asarray(mask)
        if m.dtype != bool or m.shape != (self.batch_size,):
            raise ValueError(
                f"simulator: mask must be a boolean array of shape ({self.batch_size},), "
                f"got {m.dtype} {m.shape}"
            )
        return np.flatnonzero(m)

    @property
    def per_copy_parameters(self) -> bool:
        """Whether some copy has parameters of its own (:meth:`set_parameters`)."""
        return self._Gc is not None

    def set_parameters(
        self,
        mask: np.ndarray | None,
        manipulators: Sequence[Sequence[ManipulatorParams]] | np.ndarray | None,
    ) -> None:
        """Give the selected copies their own manipulator parameters.

        Parameters
        ----------
        mask : ndarray of bool, shape (B,), or None (all copies)
        manipulators : sequence of M sequences of N ManipulatorParams, ndarray, or None
            ``manipulators[j][i]`` for agent ``i`` of the ``j``-th selected copy
            (in copy order); or an array ``(M, N, 6)`` of the :data:`PARAMETER_FIELDS`
            values (rho [kg/m], m [kg], Ih [kg m^2], EI [N m^2], T [N], c [N s/m^2]);
            None restores the scenario's parameters. The link lengths must be the
            scenario's (the grid and the signal stencils depend on them).

        Notes
        -----
        The blocks of the selected copies are computed by :func:`step_blocks` in batches
        and written straight into the simulator's per-copy store (one array ``(N, B, S +
        2, S + 2 + n_signals)``), the only place they are held: no cache keeps a second
        copy, and the parameters are kept as an array ``(N, B, 6)``, not as objects. A
        copy-agent whose parameters do not change keeps its block (re-running the same
        seeds computes no matrix exponential), equal parameter sets within one call share
        one computation, and the scenario's own parameters take the shared block. Call it
        before :meth:`reset` of the same copies. The state is not touched.
        """
        idx = self._copies(mask)
        rows = np.arange(self.batch_size)[idx]
        N = self.n_agents
        if manipulators is None:
            store, store_coef = self._Gc, self._coef
            if store is None or store_coef is None:
                return
            store[:, rows] = self._G[:, None]
            store_coef[:, rows] = self._coef_rows(self.scenario.manipulators)[:, None, :]
            self._vib_per_copy = None  # its coefficients are copies: built anew
            self._rename(rows, None)
            return
        names = None
        if isinstance(manipulators, np.ndarray):
            coef = np.asarray(manipulators, dtype=float)
            if coef.shape != (rows.size, N, len(PARAMETER_FIELDS)):
                raise ValueError(
                    f"simulator: a parameter array must have shape "
                    f"{(rows.size, N, len(PARAMETER_FIELDS))}, got {coef.shape}"
                )
            check_parameter_array(coef, self.scenario.manipulators)
        else:
            base = [list(ps) for ps in manipulators]
            if len(base) != rows.size or any(len(ps) != N for ps in base):
                raise ValueError(
                    f"simulator: manipulators must hold {rows.size} sequences of {N} "
                    "ManipulatorParams (one per selected copy and agent)"
                )
            for j, ps in enumerate(base):
                for i, p in enumerate(ps):
                    if not isinstance(p, ManipulatorParams):
                        raise ValueError(
                            f"simulator: manipulators[{j}][{i}] must be a ManipulatorParams, "
                            f"got {type(p).__name__}"
                        )
                    if p.l != self.scenario.manipulators[i].l:
                        raise ValueError(
                            f"simulator: {p.name}: field 'l' must stay "
                            f"{self.scenario.manipulators[i].l} (the grid depends on it), "
                            f"got {p.l}"
                        )
            coef = np.array([self._coef_rows(ps) for ps in base]).reshape(
                rows.size, N, len(PARAMETER_FIELDS)
            )
            names = [[p.name for p in ps] for ps in base]
        fresh = self._Gc is None
        if fresh:
            self._new_store(rows)
        self._write_blocks(rows, coef.transpose(1, 0, 2), keep_unchanged=not fresh)
        store_coef = self._coef
        assert store_coef is not None  # made with the store
        store_coef[:, rows] = coef.transpose(1, 0, 2)
        self._vib_per_copy = None  # its coefficients are copies: built anew
        self._rename(rows, names)

    def _rename(self, rows: np.ndarray, names: list[list[str]] | None) -> None:
        """Record the agent names of the copies ``rows`` where they differ from the scenario's."""
        own = [p.name for p in self.scenario.manipulators]
        for j, b in enumerate(rows.tolist()):
            for i, name in enumerate(own):
                given = name if names is None else names[j][i]
                if given == name:
                    self._names.pop((i, b), None)
                else:
                    self._names[(i, b)] = given

    def _new_store(self, rows: np.ndarray) -> None:
        """Allocate the per-copy block store; the copies outside ``rows`` get the shared
        blocks (those of ``rows`` are written next), so no full-size temporary is made."""
        N, B = self.n_agents, self.batch_size
        store = self._Gc = store_empty((N, B, *self._G.shape[1:]))
        others = np.setdiff1d(np.arange(B), rows)
        for i in range(N):  # one agent at a time: no (N, B, ...) broadcast temporary
            store[i, others] = self._G[i]
        coef = self._coef = np.empty((N, B, len(PARAMETER_FIELDS)))
        coef[...] = self._coef_rows(self.scenario.manipulators)[:, None, :]
        self._names = {}
        self._basis = self._build_basis()
        self._vib_per_copy = None  # the vibration operands copy the new coefficients

    def _write_blocks(self, rows: np.ndarray, coef: np.ndarray, keep_unchanged: bool) -> None:
        """Write the blocks of ``coef[i, j]`` ``(N, M, 6)`` at (agent ``i``, copy ``rows[j]``).

        Blocks whose parameters equal the copy's current ones are kept (unless
        ``keep_unchanged`` is False: a new store's slots hold nothing yet); the others
        come from :func:`step_blocks`, once per distinct parameter set of the call, in
        batches of :data:`BLOCK_CHUNK`, written straight into the store where the
        copies of a batch are consecutive (through one batch-sized buffer otherwise).
        """
        G, current = self._Gc, self._coef
        assert G is not None and current is not None  # written after _new_store
        shared = self._coef_rows(self.scenario.manipulators)
        for i, p in enumerate(self.scenario.manipulators):
            geo = beam_geometry(p.l, self.n_segments)
            todo = np.ones(rows.size, dtype=bool)
            if keep_unchanged:
                todo &= np.any(coef[i] != current[i, rows], axis=1)
            is_shared = np.all(coef[i] == shared[i], axis=1) & todo
            if is_shared.any():
                G[i, rows[is_shared]] = self._G[i]
                todo &= ~is_shared
            if not todo.any():
                continue
            sets, first, inverse = np.unique(
                coef[i, todo], axis=0, return_index=True, return_inverse=True
            )
            order = np.argsort(first)  # in copy order: consecutive copies stay consecutive
            sets, first = sets[order], first[order]
            targets = rows[todo]
            slots = targets[first]
            for c0 in range(0, len(sets), BLOCK_CHUNK):
                c1 = min(c0 + BLOCK_CHUNK, len(sets))
                b = slots[c0:c1]
                if b[-1] - b[0] == c1 - c0 - 1:  # consecutive copies: a slice of the store
                    out = G[i, b[0] : b[-1] + 1]
                    write_step_blocks(geo, sets[c0:c1], self.dt, self._gains[i], out)
                else:
                    G[i, b] = write_step_blocks(geo, sets[c0:c1], self.dt, self._gains[i])
            if len(sets) < targets.size:  # copies given a set another copy of the call has
                rank = np.empty(len(order), dtype=np.int64)
                rank[order] = np.arange(len(order))
                src = slots[rank[np.ravel(inverse)]]
                dup = src != targets
                for b, s in zip(targets[dup].tolist(), src[dup].tolist(), strict=True):
                    G[i, b] = G[i, s]

    @staticmethod
    def _coef_rows(manipulators: Sequence[ManipulatorParams]) -> np.ndarray:
        return parameter_array(manipulators)

    def _build_basis(self) -> dict[str, np.ndarray]:
        per_agent = [energy_basis(p, self.n_segments) for p in self.scenario.manipulators]
        return {k: np.stack([b[k] for b in per_agent]) for k in per_agent[0]}

    def copy_parameters(self, copy: int) -> tuple[ManipulatorParams, ...]:
        """The manipulator parameters of one copy (the scenario's unless set)."""
        coef = self._coef
        if coef is None:
            return tuple(self.scenario.manipulators)
        b = int(copy)
        return tuple(
            dataclasses.replace(
                p,
                name=self._names.get((i, b), p.name),
                **{f: float(v) for f, v in zip(PARAMETER_FIELDS, coef[i, b], strict=True)},
            )
            for i, p in enumerate(self.scenario.manipulators)
        )
