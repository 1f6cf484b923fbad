"""Aligned float64 arrays for the episode state and the step matrices.

The simulator's rows and step blocks start on :data:`ALIGNMENT`-byte boundaries (page
aligned: BLAS and the compiled passes read them in full cache lines, and a large store
can take huge pages); :func:`fresh_arrays` gives a copied object (pickle, deepcopy) its
own aligned arrays.
"""

from __future__ import annotations

import mmap

import numpy as np

__all__ = ["ALIGNMENT", "aligned", "aligned_empty", "store_empty", "fresh_arrays"]

#: Alignment [bytes] of the arrays that hold an episode's state and the step matrices.
ALIGNMENT = 4096


def aligned(a: np.ndarray) -> np.ndarray:
    """A copy of ``a`` (C order) whose data starts on an :data:`ALIGNMENT`-byte boundary.

    BLAS kernels split their sums by the address of the data: the same product on
    the same numbers at another address can differ in the last bits. Keeping the
    state and the step matrices on a fixed boundary makes a pickled or copied
    simulator continue bit for bit.
    """
    a = np.asarray(a)
    raw = np.empty(a.nbytes + ALIGNMENT, dtype=np.uint8)
    start = -raw.ctypes.data % ALIGNMENT
    out = raw[start : start + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


def aligned_empty(shape: tuple[int, ...]) -> np.ndarray:
    """An uninitialized float64 array of ``shape`` (C order) on an :data:`ALIGNMENT`-byte
    boundary (see :func:`aligned`), without the copy :func:`aligned` makes."""
    nbytes = int(np.prod(shape)) * 8
    raw = np.empty(nbytes + ALIGNMENT, dtype=np.uint8)
    start = -raw.ctypes.data % ALIGNMENT
    return raw[start : start + nbytes].view(np.float64).reshape(shape)


def store_empty(shape: tuple[int, ...]) -> np.ndarray:
    """An uninitialized, :data:`ALIGNMENT`-aligned float64 array of ``shape`` for the
    per-copy block store, its pages touched once in one sequential pass.

    Faulting the store in while its blocks are written, one block at a time, cost more
    than building them (about 1 s for the 450 MB of B = 4096, N = 6, n = 20 on a machine
    with transparent huge pages on ``madvise``, which NumPy requests for large arrays;
    about 0.1 s touched in one pass). The huge pages stay: the per-copy step reads the
    whole store and runs about 12 % slower on 4 kB pages.
    """
    out = aligned_empty(shape)
    out.reshape(-1)[:: max(mmap.PAGESIZE // 8, 1)] = 0.0
    return out


def fresh_arrays(state: dict) -> dict:
    """``state`` with every ndarray value in a fresh, :func:`aligned` allocation.

    Unpickled arrays sit at any address of the pickle's buffer; see :func:`aligned`.
    """
    return {k: aligned(v) if isinstance(v, np.ndarray) else v for k, v in state.items()}
