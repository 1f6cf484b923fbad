"""What it costs to pass a pass's constants as one compiled record (a numba ``structref``).

A probe for ``benchmarks/bench_calls.py --records``, which runs it in fresh processes. The
package does not use records; this measures what a design with them would pay:

* ``first_record_s``: building the first record in a process. numba compiles the record's
  constructor then, and its cache does not keep that compile.
* ``record_call_us``: a compiled call that gets one record of ``FIELDS`` arrays and one
  array;
* ``tuple_call_us``: the same call with the same arrays as a plain tuple, the form the
  package's passes take today;
* ``flat_call_us``: the other way to pass few operands, one flat array and a table of
  offsets and shapes, from which the call cuts ``FIELDS`` views (``(6, 3)`` each).

Both kernels are cached (``cache=True``), so a second process loads them. The arrays have
the shape of a ``B = 1`` operand, ``(6, 1, 3)``.

Run it as ``benchmarks.record_probe`` only, as ``bench_calls.py --records`` does. numba's
cache index pickles the record's type with its module's name. Run as a script, this file
is ``__main__``, and loading the cache written under the module's name fails inside numba
(``ModuleNotFoundError: No module named 'benchmarks.record_probe'``). That is one of the
reasons the package does not use records.
"""

from __future__ import annotations

import time
import timeit

import numpy as np
from numba import njit, types
from numba.experimental import structref

#: The arrays in the record: about what a step's constants would be (the kernels below
#: read the last one, ``a39``, by name).
FIELDS = 40


@structref.register
class ConstantsType(types.StructRef):
    """The numba type of :class:`Constants`."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Constants(structref.StructRefProxy):
    """A record of ``FIELDS`` arrays, ``a0`` ... ``a{FIELDS - 1}``."""


structref.define_proxy(Constants, ConstantsType, [f"a{i}" for i in range(FIELDS)])


@njit(cache=True)
def read_record(c, x):
    """Read the record's first and last arrays and ``x``."""
    return c.a0[0, 0, 0] + c.a39[0, 0, 0] + x[0]


@njit(cache=True)
def read_tuple(t, x):
    """Read the tuple's first and last arrays and ``x``."""
    return t[0][0, 0, 0] + t[39][0, 0, 0] + x[0]


@njit(cache=True)
def read_flat(flat, table, x):
    """Cut a ``(rows, cols)`` view per row ``[offset, rows, cols]`` of ``table`` out of
    ``flat`` and read each view's first entry, then ``x``."""
    total = 0.0
    for k in range(table.shape[0]):
        o, r, c = table[k, 0], table[k, 1], table[k, 2]
        total += flat[o : o + r * c].reshape((r, c))[0, 0]
    return total + x[0]


def probe(n: int = 100_000, repeats: int = 5) -> dict[str, float]:
    """The three costs of the module docstring, in this process (the first record first)."""
    arrays = [np.zeros((6, 1, 3)) for _ in range(FIELDS)]
    t0 = time.perf_counter()
    record = Constants(*arrays)
    first = time.perf_counter() - t0
    x = np.zeros(3)
    packed = tuple(arrays)
    flat = np.concatenate([a.ravel() for a in arrays])
    table = np.array([[18 * k, 6, 3] for k in range(FIELDS)], dtype=np.int64)
    t0 = time.perf_counter()
    read_record(record, x)
    read_tuple(packed, x)
    read_flat(flat, table, x)
    first_calls = time.perf_counter() - t0

    def best(fn) -> float:
        return 1e6 * min(timeit.repeat(fn, number=n, repeat=repeats)) / n

    return {
        "first_record_s": first,
        "first_calls_s": first_calls,
        "record_call_us": best(lambda: read_record(record, x)),
        "tuple_call_us": best(lambda: read_tuple(packed, x)),
        "flat_call_us": best(lambda: read_flat(flat, table, x)),
        "fields": FIELDS,
    }

