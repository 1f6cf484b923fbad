"""Physical parameters of one manipulator and of its actuator.

Frozen dataclasses, validated on construction: a bad value raises a
:class:`ValueError` that names the agent (``name``), the field and the allowed
range (the rules of :mod:`flexmas_env.validation`: a string or a bool is not a
number). ``dataclasses.replace`` gives variants (and re-validates).

Units are SI throughout: m, kg, N, N m, s.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any

from flexmas_env import validation
from flexmas_env.validation import field_of

__all__ = ["ManipulatorParams", "ActuatorParams", "check_range", "check_int"]

#: The ranges of :func:`check_range`, as bounds of :func:`flexmas_env.validation.check_real`.
_BOUNDS: MappingProxyType[str, dict[str, Any]] = MappingProxyType(
    {
        ">0": {"low": 0.0, "low_open": True},
        ">=0": {"low": 0.0},
        "<0": {"high": 0.0, "high_open": True},
        "<=0": {"high": 0.0},
    }
)


def check_int(name: str, field: str, value: object, minimum: int) -> int:
    """``value`` as an int: an integer ``>= minimum`` (:func:`flexmas_env.validation.check_int`:
    not a bool, not a float), the message naming the agent ``name`` and the field."""
    return validation.check_int(value, field_of(name, field), low=minimum)


def check_range(name: str, field: str, value: object, allowed: str) -> float:
    """``value`` as a float: a finite real number in ``allowed`` (one of ``'>0'``, ``'>=0'``,
    ``'<0'``, ``'<=0'``), the message naming the agent ``name`` and the field."""
    return validation.check_real(value, field_of(name, field), **_BOUNDS[allowed])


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
