"""The project's validation rules: one checker per kind of value, one rule per kind.

Every check of an env option, a plain-data field, a generator argument, a mode option, a
physical parameter or a controller gain goes through the checkers here, so a value of a
kind gets the same answer everywhere. Nothing is converted leniently:

integer (:func:`check_int`)
    A Python ``int`` or a numpy integer. Not a bool (``True`` is not 1), not a float
    (``5.0`` is refused: ``"... must be an integer, got 5.0"``), not a string.
real number (:func:`check_real`)
    An ``int`` or a ``float``, numpy's too; not a bool, not a string. Finite, and inside
    the allowed range.
bool (:func:`check_bool`)
    ``True``/``False`` or a numpy bool; not ``0``/``1``, not a string.
choice (:func:`check_choice`)
    One of the allowed values (of the same type: a ``str`` subclass is a ``str``).
array of real numbers (:func:`check_real_array`)
    An array (or nested sequence) whose dtype is an integer or a float (not bool, not a
    string, not object), of the allowed shapes, finite, inside the allowed range.
read-only view (:func:`readonly`)
    How the frozen dataclasses and the records hand out their arrays.
a size (:func:`check_size`)
    What a request would allocate, against the available memory, before any work.

Messages
--------
One line, ``"<where> must be <what>, got <value>"``. ``where`` is the subject of the
sentence and names the agent (where there is one) and the field:
``"manipulator_3: field 'EI'"`` (:func:`field_of`), ``"flexmas_v0: dt"``, or a plain-data
path ``"scenario.graph.n_agents:"``. ``what`` names the kind and the allowed range
(:func:`range_text`): ``"an integer in [1, 10000]"``, ``"a finite number > 0 [s]"``,
``"None or an integer >= 0"``. Every checker raises ``ValueError``.

This module is the lowest layer of the package: it imports only numpy and the standard
library.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Sequence
from typing import Literal, TypeGuard, TypeVar, overload

import numpy as np

__all__ = [
    "available_memory",
    "check_size",
    "format_bytes",
    "is_integer",
    "is_real",
    "field_of",
    "range_text",
    "in_range",
    "check_int",
    "check_real",
    "check_bool",
    "check_choice",
    "check_real_array",
    "readonly",
]

_C = TypeVar("_C")


def is_integer(value: object) -> TypeGuard[int | np.integer]:
    """Whether ``value`` is an integer: an ``int`` or a numpy integer, not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_real(value: object) -> TypeGuard[numbers.Real]:
    """Whether ``value`` is a real number: an ``int`` or ``float`` (numpy's too), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def field_of(who: str, field: str) -> str:
    """The subject of a message about ``field`` of ``who``: ``"manipulator_3: field 'EI'"``."""
    return f"{who}: field {field!r}"


def _num(x: float) -> str:
    """A bound as the messages write it: an int as it is, a float in ``%g``."""
    return str(x) if isinstance(x, (int, np.integer)) else f"{x:g}"


def range_text(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> str:
    """The allowed numbers in words: ``"> 0"``, ``">= 1"``, ``"< 0"``, ``"in [4, 500]"``,
    ``"in [0, 100)"``; ``""`` without bounds."""
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{_num(low)}, {_num(high)}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {_num(low)}"
    if high is not None:
        return f"{'<' if high_open else '<='} {_num(high)}"
    return ""


def in_range(
    value: float,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> bool:
    """Whether the number ``value`` lies inside the bounds (a NaN never does)."""
    if math.isnan(value):
        return False
    if low is not None and (value <= low if low_open else value < low):
        return False
    if high is not None and (value >= high if high_open else value > high):
        return False
    return True


def _what(kind: str, allowed: str, unit: str = "", optional: bool = False) -> str:
    text = f"{kind} {allowed}" if allowed else kind
    if unit:
        text += f" [{unit}]"
    return f"None or {text}" if optional else text


@overload
def check_int(
    value: object,
    where: str,
    *,
    low: int | None = ...,
    high: int | None = ...,
    high_open: bool = ...,
    optional: Literal[False] = ...,
) -> int: ...
@overload
def check_int(
    value: object,
    where: str,
    *,
    low: int | None = ...,
    high: int | None = ...,
    high_open: bool = ...,
    optional: bool,
) -> int | None: ...
def check_int(
    value: object,
    where: str,
    *,
    low: int | None = None,
    high: int | None = None,
    high_open: bool = False,
    optional: bool = False,
) -> int | None:
    """``value`` as an ``int``: an integer (:func:`is_integer`) in ``[low, high]`` (``high``
    excluded with ``high_open``); ``None`` too with ``optional``.

    Raises
    ------
    ValueError
        ``"<where> must be an integer >= 1, got 5.0"`` (``"None or an integer ..."`` with
        ``optional``).
    """
    if value is None and optional:
        return None
    if is_integer(value):
        v = int(value)
        if in_range(v, low, high, high_open=high_open):
            return v
    allowed = range_text(low, high, high_open=high_open)
    raise ValueError(
        f"{where} must be {_what('an integer', allowed, optional=optional)}, got {value!r}"
    )


@overload
def check_real(
    value: object,
    where: str,
    *,
    low: float | None = ...,
    high: float | None = ...,
    low_open: bool = ...,
    high_open: bool = ...,
    unit: str = ...,
    optional: Literal[False] = ...,
) -> float: ...
@overload
def check_real(
    value: object,
    where: str,
    *,
    low: float | None = ...,
    high: float | None = ...,
    low_open: bool = ...,
    high_open: bool = ...,
    unit: str = ...,
    optional: bool,
) -> float | None: ...
def check_real(
    value: object,
    where: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
    optional: bool = False,
) -> float | None:
    """``value`` as a ``float``: a real number (:func:`is_real`), finite, inside the bounds
    (each closed unless ``low_open``/``high_open``); ``None`` too with ``optional``.

    ``unit`` is named in the message (``"[s]"``).

    Raises
    ------
    ValueError
        ``"<where> must be a finite number > 0 [s], got -1.0"``, the same sentence for a
        string, a bool, a NaN or a value out of range.
    """
    if value is None and optional:
        return None
    if is_real(value):
        v = float(value)
        if math.isfinite(v) and in_range(v, low, high, low_open=low_open, high_open=high_open):
            return v
    allowed = range_text(low, high, low_open=low_open, high_open=high_open)
    raise ValueError(
        f"{where} must be {_what('a finite number', allowed, unit, optional)}, got {value!r}"
    )


def check_bool(value: object, where: str) -> bool:
    """``value`` as a ``bool``: ``True``/``False`` or a numpy bool (not 0/1, not a string).

    Raises
    ------
    ValueError
        ``"<where> must be a bool (True or False), got 1"``.
    """
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{where} must be a bool (True or False), got {value!r}")


@overload
def check_choice(
    value: object, where: str, choices: Sequence[_C], *, optional: Literal[False] = ...
) -> _C: ...
@overload
def check_choice(
    value: object, where: str, choices: Sequence[_C], *, optional: bool
) -> _C | None: ...
def check_choice(
    value: object, where: str, choices: Sequence[_C], *, optional: bool = False
) -> _C | None:
    """The entry of ``choices`` equal to ``value`` (and of its type); ``None`` too with
    ``optional``.

    Raises
    ------
    ValueError
        ``"<where> must be one of ('a', 'b'), got 'c'"`` (``"None or one of ..."`` with
        ``optional``).
    """
    if value is None and optional:
        return None
    for c in choices:
        if isinstance(value, type(c)) and value == c:
            return c
    raise ValueError(
        f"{where} must be {_what('one of', repr(tuple(choices)), optional=optional)}, got {value!r}"
    )


def _shape_text(shapes: Sequence[tuple[int | str, ...]]) -> str:
    def one(s: tuple[int | str, ...]) -> str:
        dims = [str(d) for d in s]
        return f"({dims[0]},)" if len(dims) == 1 else f"({', '.join(dims)})"

    texts = [one(s) for s in shapes]
    return texts[0] if len(texts) == 1 else ", ".join(texts[:-1]) + " or " + texts[-1]


def _shape_fits(shape: tuple[int, ...], allowed: tuple[int | str, ...]) -> bool:
    return len(shape) == len(allowed) and all(
        d >= 1 if isinstance(a, str) else d == a for d, a in zip(shape, allowed, strict=True)
    )


def check_real_array(
    value: object,
    where: str,
    *,
    shapes: Sequence[tuple[int | str, ...]] | None = None,
    broadcast: tuple[int, ...] | None = None,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    finite: bool = True,
) -> np.ndarray:
    """``value`` as a float64 array: real numbers (an integer or float dtype: not bool,
    not a string, not object), of one of ``shapes``, finite, inside the bounds.

    Parameters
    ----------
    value : array_like
    where : str
        The subject of the messages.
    shapes : sequence of tuple, optional
        The allowed shapes; a name in a shape is any size ``>= 1`` (``("N", 2)`` is
        ``(N, 2)`` for every ``N >= 1``). Default any shape.
    broadcast : tuple of int, optional
        The shape a scalar is broadcast to first (a scalar is then allowed: the message
        says so).
    low, high, low_open, high_open : optional
        Bounds every entry must satisfy, as :func:`check_real`'s.
    finite : bool
        Refuse NaN and infinite entries (default); False leaves them to a caller that
        names them itself (a graph's NaN weight by its position). Bounds imply finite.

    Returns
    -------
    ndarray of float64
        A new array unless ``value`` is a float64 array already (then ``value`` itself, or
        its broadcast view); the caller takes a :func:`readonly` copy to keep it.

    Raises
    ------
    ValueError
        ``"<where> must be an array of real numbers, got ..."``, ``"<where> must have shape
        (2,) or (N, 2), got shape (3,)"``, ``"<where> must be finite, got ..."`` or
        ``"<where> must be > 0 everywhere, got ..."`` (the array's repr).
    """
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):  # a ragged nested sequence
        a = np.empty(0, dtype=object)
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{where} must be an array of real numbers, got {value!r}")
    a = a.astype(np.float64, copy=False)
    if broadcast is not None and a.ndim == 0:
        a = np.broadcast_to(a, broadcast)
    if shapes is not None and not any(_shape_fits(a.shape, s) for s in shapes):
        scalar = "be a scalar or " if broadcast is not None else ""
        raise ValueError(
            f"{where} must {scalar}have shape {_shape_text(shapes)}, got shape {a.shape}"
        )
    allowed = range_text(low, high, low_open=low_open, high_open=high_open)
    if (finite or allowed) and not np.all(np.isfinite(a)):
        raise ValueError(f"{where} must be finite, got {a!r}")
    if allowed and not np.all(_inside(a, low, high, low_open, high_open)):
        raise ValueError(f"{where} must be {allowed} everywhere, got {a!r}")
    return a


def _inside(
    a: np.ndarray, low: float | None, high: float | None, low_open: bool, high_open: bool
) -> np.ndarray:
    """Elementwise :func:`in_range` of a finite array."""
    ok = np.ones(a.shape, dtype=bool)
    if low is not None:
        ok &= (a > low) if low_open else (a >= low)
    if high is not None:
        ok &= (a < high) if high_open else (a <= high)
    return ok


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view of the array ``a`` (``a`` itself keeps its flags).

    The one way the package hands out arrays it keeps: the view shares ``a``'s memory,
    so an owner that keeps ``a`` private (a copy it made) hands out a frozen value, and
    an owner that updates ``a`` in place (a trigger's internal variable) hands out a
    live view the caller cannot write through.
    """
    v = a.view()
    v.flags.writeable = False
    return v


# ----------------------------------------------------------------- sizes, up front
def format_bytes(n: float) -> str:
    """``1.5 GiB``, ``20 MiB``, ``3.2e+290 GiB``: a size for people."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size or unit == "KiB":
            v = n / size
            return f"{v:.3g} {unit}" if v < 1e6 else f"{v:.2g} {unit}"
    return f"{n:g} B"  # pragma: no cover


def available_memory() -> int | None:
    """Bytes the system can give this process now: ``MemAvailable`` of ``/proc/meminfo``
    (Linux), else the free physical pages; None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_size(need: float, where: str, what: str, hint: str) -> None:
    """Refuse, before any work, what would need more than the available memory.

    ``need`` bytes (a float: a huge size cannot overflow) of ``what``; the message (one
    line, ``ValueError``) names ``where``, the estimate, what is available and ``hint``.
    When the available memory is unknown, only more than 2**63 bytes is refused.
    """
    free = available_memory()
    limit = float(free) if free is not None else float(2**63)
    if not math.isfinite(need) or need > limit:
        have = f"the {format_bytes(free)} available" if free is not None else "what can exist"
        raise ValueError(
            f"{where} would need about {format_bytes(need)} of memory ({what}), more than "
            f"{have}; {hint}"
        )
