"""Physical parameters of one manipulator and of its actuator.

Frozen dataclasses, validated on construction: a bad value raises a
:class:`ValueError` that names the agent (``name``), the field and the allowed
range. ``dataclasses.replace`` gives variants (and re-validates).

Units are SI throughout: m, kg, N, N m, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["ManipulatorParams", "ActuatorParams", "check_finite", "check_range", "check_int"]


def check_int(name: str, field: str, value: object, minimum: int) -> int:
    """Return ``value`` as an int or raise ``ValueError`` unless it is an integer >= minimum."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if isinstance(value, float) and value.is_integer():
        ok = True
    if not ok or int(value) < minimum:
        raise ValueError(f"{name}: field {field!r} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_finite(name: str, field: str, value: float) -> float:
    """Return ``float(value)`` or raise ``ValueError`` if it is NaN or infinite."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: field {field!r} must be a real number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ValueError(f"{name}: field {field!r} must be finite, got {v}")
    return v


def check_range(name: str, field: str, value: float, allowed: str) -> float:
    """Check ``value`` against ``allowed`` (one of ``'>0'``, ``'>=0'``, ``'<0'``, ``'<=0'``)."""
    v = check_finite(name, field, value)
    ok = {
        ">0": v > 0,
        ">=0": v >= 0,
        "<0": v < 0,
        "<=0": v <= 0,
    }[allowed]
    if not ok:
        words = {">0": "> 0", ">=0": ">= 0", "<0": "< 0", "<=0": "<= 0"}[allowed]
        raise ValueError(f"{name}: field {field!r} must be {words}, got {v}")
    return v


@dataclass(frozen=True)
class ManipulatorParams:
    """One flexible-link manipulator: beam on a rotating hub with a tip payload.

    Parameters
    ----------
    l : float
        Link length [m], > 0.
    EI : float
        Bending stiffness [N m^2], > 0.
    T : float
        Axial tension [N], >= 0.
    Ih : float
        Hub inertia [kg m^2], > 0.
    m : float
        Tip payload mass [kg], >= 0 (zero is allowed: no payload).
    rho : float
        Mass per unit length [kg/m], > 0.
    c : float
        Viscous damping per unit length [N s/m^2], >= 0.
    name : str
        Agent name used in error messages.
    """

    l: float
    EI: float
    T: float
    Ih: float
    m: float
    rho: float
    c: float
    name: str = "manipulator"

    _RANGES = {"l": ">0", "EI": ">0", "T": ">=0", "Ih": ">0", "m": ">=0", "rho": ">0", "c": ">=0"}

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in self._RANGES:
                v = check_range(self.name, f.name, getattr(self, f.name), self._RANGES[f.name])
                object.__setattr__(self, f.name, v)


@dataclass(frozen=True)
class ActuatorParams:
    """Backlash (play operator) followed by saturation, for the two inputs of one agent.

    Each field is a pair: input 1 (tip force [N]) and input 2 (hub torque [N m]).

    Parameters
    ----------
    p : tuple of float
        Backlash slope, > 0.
    Br, Bl : tuple of float
        Right (> 0) and left (< 0) backlash offsets, in command units.
    uL, uR : tuple of float
        Lower (< 0) and upper (> 0) saturation bounds, in N / N m.
    name : str
        Agent name used in error messages.
    """

    p: tuple[float, float]
    Br: tuple[float, float]
    Bl: tuple[float, float]
    uL: tuple[float, float]
    uR: tuple[float, float]
    name: str = "manipulator"

    _RANGES = {"p": ">0", "Br": ">0", "Bl": "<0", "uL": "<0", "uR": ">0"}

    def __post_init__(self) -> None:
        for field, allowed in self._RANGES.items():
            raw = getattr(self, field)
            try:
                pair = tuple(raw)
            except TypeError:
                pair = (raw, raw)
            if len(pair) != 2:
                raise ValueError(
                    f"{self.name}: field {field!r} needs one value per input (2), got {raw!r}"
                )
            checked = tuple(
                check_range(self.name, f"{field}[{k}]", v, allowed) for k, v in enumerate(pair)
            )
            object.__setattr__(self, field, checked)
