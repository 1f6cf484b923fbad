"""The exact ZOH step blocks of one agent's physics, one construction for every block.

An agent's semi-discrete system (:mod:`flexmas_env.physics.beam`) ``zd = A z + Bz F`` (the
linear uncertainty folded into ``A``) is stepped exactly by
``[[Phi, Gamma], [0, I]] = expm([[A, Bz], [0, 0]] dt)``; its *step block* ``G`` maps
the simulator's row ``[z, F]`` to ``[z+, 0, 0, signals(z+)]`` in one product.

* :func:`step_blocks` builds the blocks of many parameter sets of one agent in
  batches (the matrices ``M, K, C`` of all sets assembled at once by
  :func:`flexmas_env.physics.beam.assemble`, one stacked solve, ``scipy.linalg.expm`` on the
  stack): the one construction, used by the shared blocks and by the per-copy store
  of :class:`flexmas_env.core.simulator.NetworkSimulator` alike.
* :func:`step_block` is the shared block of one set, cached by value in
  :data:`STEP_CACHE`.
* :func:`augmented_matrices`: the matrices whose exponentials are taken.

The readable oracles the tests check these against (the continuous system written out,
the blocks as ``(Phi, Gamma)``) are in :mod:`flexmas_env.physics.formulas`.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
from scipy.linalg import expm

from flexmas_env.physics.beam import (
    SIGNAL_NAMES,
    BeamGeometry,
    assemble,
    beam_geometry,
    discretize,
)
from flexmas_env.physics.parameters import ManipulatorParams

__all__ = [
    "N_SIGNALS",
    "PARAMETER_FIELDS",
    "BLOCK_CHUNK",
    "augmented_matrices",
    "step_blocks",
    "step_block",
    "StepBlockCache",
    "STEP_CACHE",
    "write_step_blocks",
    "parameter_array",
    "check_parameter_array",
    "energy_basis",
]

N_SIGNALS = len(SIGNAL_NAMES)
#: Per-copy parameters (the energies and the matrices ``M, K, C`` are linear in them), in
#: the order of a parameter array of :meth:`NetworkSimulator.set_parameters`.
PARAMETER_FIELDS = ("rho", "m", "Ih", "EI", "T", "c")
_COEF_FIELDS = PARAMETER_FIELDS
_SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


def _first_order(
    M: np.ndarray,
    C: np.ndarray,
    K: np.ndarray,
    Bmap: np.ndarray,
    signals: np.ndarray,
    linear_gain: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The lower rows of ``(A, Bz)`` of a stack of second-order models, without a loop.

    ``A = [[0, I], lower]`` and ``Bz = [[0], lower_B]`` (the upper rows are the same for
    every model): ``lower = -M^-1 [K, C] + M^-1 B linear_gain signals``, ``lower_B = M^-1 B``.

    Parameters
    ----------
    M, C, K : ndarray, shape (k, n + 1, n + 1)
    Bmap : ndarray, shape (n + 1, 2) or (k, n + 1, 2)
    signals : ndarray, shape (n_signals, 2 n + 2)
    linear_gain : ndarray, shape (2, n_signals) or (k, 2, n_signals), or None

    Returns
    -------
    lower : ndarray, shape (k, n + 1, 2 n + 2)
    lower_B : ndarray, shape (k, n + 1, 2)
    """
    k, nq = M.shape[0], M.shape[-1]
    rhs = np.empty((k, nq, 2 * nq + 2))
    rhs[:, :, :nq] = K
    rhs[:, :, nq : 2 * nq] = C
    rhs[:, :, 2 * nq :] = Bmap
    X = np.linalg.solve(M, rhs)  # [M^-1 K, M^-1 C, M^-1 B]: one factorization per model
    lower_B = X[:, :, 2 * nq :]
    lower = np.negative(X[:, :, : 2 * nq])
    if linear_gain is not None:
        lower += lower_B @ (np.asarray(linear_gain) @ signals)
    return lower, lower_B


def parameter_array(manipulators: Sequence[ManipulatorParams]) -> np.ndarray:
    """The :data:`PARAMETER_FIELDS` of parameter sets, shape ``(k, 6)``."""
    return np.array([[getattr(p, f) for f in _COEF_FIELDS] for p in manipulators], dtype=float)


def _augmented(geo: BeamGeometry, coef: np.ndarray, dt: float, gain: np.ndarray) -> np.ndarray:
    """``[[A, Bz], [0, 0]] dt`` of ``k`` parameter sets on one grid, ``(k, S + 2, S + 2)``.

    ``coef`` ``(k, 6)``: :data:`PARAMETER_FIELDS`; ``gain`` ``(2, n_signals)``. The
    matrices of all sets are assembled at once (:func:`flexmas_env.physics.beam.assemble`,
    :func:`_first_order`): the same numbers, bit for bit, as one set at a time.
    """
    rho, m, Ih, EI, T, c = np.asarray(coef, float).T
    gain = np.asarray(gain, float)
    lower, lower_B = _first_order(
        *assemble(geo, rho, m, Ih, EI, T, c),
        geo.B,
        geo.signals,
        gain if np.any(gain) else None,
    )
    k, nq = lower.shape[:2]
    S = 2 * nq
    aug = np.zeros((k, S + 2, S + 2))
    aug[:, :nq, nq:S] = np.eye(nq) * dt
    np.multiply(lower, dt, out=aug[:, nq:S, :S])
    np.multiply(lower_B, dt, out=aug[:, nq:S, S:])
    return aug


def _one_length(manipulators: Sequence[ManipulatorParams]) -> float:
    lengths = {p.l for p in manipulators}
    if len(lengths) != 1:
        raise ValueError(f"simulator: the parameter sets must share one link length, got {lengths}")
    return lengths.pop()


def augmented_matrices(
    manipulators: Sequence[ManipulatorParams], n: int, dt: float, linear_gain: np.ndarray
) -> np.ndarray:
    """The augmented matrices ``[[A, Bz], [0, 0]] dt`` whose exponentials :func:`step_blocks`
    takes, shape ``(k, S + 2, S + 2)`` (one agent's parameter sets: one link length)."""
    geo = beam_geometry(_one_length(manipulators), n)
    return _augmented(geo, parameter_array(manipulators), dt, linear_gain)


def _phys(p: ManipulatorParams) -> tuple[float, ...]:
    return (p.l, p.EI, p.T, p.Ih, p.m, p.rho, p.c)


#: Parameter sets per batch of :func:`step_blocks`: its temporaries are about
#: ``14 x BLOCK_CHUNK`` augmented matrices (0.2 MB each at n = 20), so that building
#: the blocks of many copies adds little to the memory of the blocks themselves.
BLOCK_CHUNK = 32


def step_blocks(
    manipulators: Sequence[ManipulatorParams],
    n: int,
    dt: float,
    linear_gain: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Step blocks ``G`` of one agent's parameter sets: the one construction of the blocks.

    The row ``[z, F] @ G`` is ``[z+, 0, 0, signals(z+)]``: the exact ZOH step and
    the boundary signals of the new state in one product (``S = 2 n + 2``). The
    simulator's shared blocks (:func:`step_block`) and every copy's own blocks
    (:meth:`NetworkSimulator.set_parameters`) come from here.

    Parameters
    ----------
    manipulators : sequence of k ManipulatorParams
        Parameter sets of one agent (one link length).
    n : int
        Segments.
    dt : float
        Step [s].
    linear_gain : ndarray, shape (2, n_signals)
        The agent's linear uncertainty gain (folded into ``A``).
    out : ndarray, shape (k, S + 2, S + 2 + n_signals), optional
        Where to write the blocks (C order); a new array if None.

    Returns
    -------
    ndarray, shape (k, S + 2, S + 2 + n_signals)
        ``out``.

    Notes
    -----
    The matrices ``M, K, C`` of all sets are assembled at once (they are linear in the
    parameters) and ``A`` with stacked solves, in batches of :data:`BLOCK_CHUNK`; the
    exponential of each augmented matrix is ``scipy.linalg.expm``'s (called on the
    stack: the same computation per matrix as one call each). The blocks are the same
    numbers, bit for bit, as those of one set at a time, and to rounding the matrix
    exponentials of the readable
    :func:`flexmas_env.physics.formulas.continuous_system` of ``discretize(p, n)``
    (tests/core/test_simulator.py).
    """
    geo = beam_geometry(_one_length(manipulators), n)
    return write_step_blocks(geo, parameter_array(manipulators), dt, linear_gain, out)


def write_step_blocks(
    geo: BeamGeometry,
    coef: np.ndarray,
    dt: float,
    gain: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`step_blocks` of the sets ``coef`` ``(k, 6)`` (:data:`PARAMETER_FIELDS`) on ``geo``."""
    k = coef.shape[0]
    S = 2 * (geo.n + 1)
    shape = (k, S + 2, S + 2 + N_SIGNALS)
    if out is None:
        out = np.empty(shape)
    elif out.shape != shape or not out.flags.c_contiguous:
        raise ValueError(f"simulator: out must be a C-ordered array of shape {shape}")
    for c0 in range(0, k, BLOCK_CHUNK):
        c1 = min(c0 + BLOCK_CHUNK, k)
        step = expm(_augmented(geo, coef[c0:c1], dt, gain))[:, :S, :]  # [Phi, Gamma]
        G = out[c0:c1]
        G[:, :, :S] = step.transpose(0, 2, 1)
        G[:, :, S : S + 2] = 0.0
        G[:, :, S + 2 :] = (geo.signals @ step).transpose(0, 2, 1)
    return out


_PARAMETER_RANGES = {"rho": ">0", "m": ">=0", "Ih": ">0", "EI": ">0", "T": ">=0", "c": ">=0"}


def check_parameter_array(coef: np.ndarray, manipulators: Sequence[ManipulatorParams]) -> None:
    """Raise ``ValueError`` unless ``coef`` ``(M, N, 6)`` holds valid :data:`PARAMETER_FIELDS`
    (the ranges of :class:`~flexmas_env.physics.parameters.ManipulatorParams`)."""
    for k, field in enumerate(PARAMETER_FIELDS):
        v = coef[..., k]
        bad = ~np.isfinite(v) | ((v <= 0) if _PARAMETER_RANGES[field] == ">0" else (v < 0))
        if bad.any():
            j, i = (int(x[0]) for x in np.nonzero(bad))
            words = "> 0" if _PARAMETER_RANGES[field] == ">0" else ">= 0"
            raise ValueError(
                f"{manipulators[i].name}: field {field!r} must be finite and {words}, "
                f"got {v[j, i]} (copy {j} of the call)"
            )


class StepBlockCache:
    """LRU cache of one agent's step block (see :func:`step_block`), keyed by value.

    It holds the blocks a simulator shares among its copies (one per agent and
    distinct scenario); the blocks of copies with their own parameters live only in
    the simulator's per-copy store (:meth:`NetworkSimulator.set_parameters`), never
    here. ``capacity`` grows (never shrinks) with :meth:`reserve`. An entry of
    ``n = 20`` is 19 kB.
    """

    def __init__(self, capacity: int = 256) -> None:
        self.capacity = int(capacity)
        self._data: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def reserve(self, capacity: int) -> None:
        """Make room for at least ``capacity`` entries."""
        self.capacity = max(self.capacity, int(capacity))

    def get(self, key: tuple, build) -> np.ndarray:
        """The entry of ``key``, built by ``build()`` on a miss."""
        try:
            value = self._data[key]
        except KeyError:
            self.misses += 1
            value = build()
            self._data[key] = value
            while len(self._data) > self.capacity:
                self._data.popitem(last=False)
            return value
        self.hits += 1
        self._data.move_to_end(key)
        return value

    def __len__(self) -> int:
        return len(self._data)

    def clear(self) -> None:
        """Drop every entry."""
        self._data.clear()


#: The process-wide cache of the shared per-agent step blocks.
STEP_CACHE = StepBlockCache()


def step_block(
    p: ManipulatorParams, n: int, dt: float, linear_gain: np.ndarray
) -> np.ndarray:
    """One agent's shared step block ``G`` (read-only, cached in :data:`STEP_CACHE`).

    Shape ``(S + 2, S + 2 + n_signals)``; :func:`step_blocks` of the one set.
    """
    gain = np.asarray(linear_gain, float)
    key = (_phys(p), int(n), float(dt), tuple(gain.ravel().tolist()))

    def build() -> np.ndarray:
        G = step_blocks([p], n, dt, gain)[0]
        G.flags.writeable = False
        return G

    return STEP_CACHE.get(key, build)


def energy_basis(p: ManipulatorParams, n: int) -> dict[str, np.ndarray]:
    """Matrices of one agent's energies per unit parameter (they are linear in them).

    ``M = rho M_rho + m M_m + Ih M_Ih``, ``K = EI K_EI + T K_T``, ``C = c C_c``,
    kinetic vibration matrix ``rho Kv_rho``; the grid depends on ``l`` only.
    """
    unit = dataclasses.replace(p, EI=1.0, T=0.0, Ih=1.0, m=0.0, rho=1.0, c=1.0)
    m0 = discretize(unit, n)
    m_t = discretize(dataclasses.replace(unit, T=1.0), n)
    m_m = discretize(dataclasses.replace(unit, m=1.0), n)
    m_ih = discretize(dataclasses.replace(unit, Ih=2.0), n)
    M_Ih = m_ih.M - m0.M
    M_m = m_m.M - m0.M
    return {
        "M_rho": m0.M - M_Ih,
        "M_m": M_m,
        "M_Ih": M_Ih,
        "K_EI": m0.K,
        "K_T": m_t.K - m0.K,
        "C_c": m0.C,
        "Kv_rho": m0.kinetic_vib,
    }
