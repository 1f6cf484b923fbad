"""What the reference controller knows of the env, as plain data, and its options.

* :class:`InterfaceSpec`: the env's static interface (agents, observation names
  and scales, action scale, sample time, output bounds) as frozen, picklable plain
  data with a JSON-ready dict round trip, built from an env
  (:meth:`InterfaceSpec.from_env`, a single or a vector env) or a dict, so a
  worker process or a learner can build a controller without an env;
  :data:`OBSERVATION_INPUTS` the observation entries the controller reads.
* :class:`ControllerOptions`: the switches between the paper's controller
  (:data:`FAITHFUL_OPTIONS`) and the practical changes (:data:`PRACTICAL_OPTIONS`),
  by variant name in :data:`VARIANTS` (``docs/reference_controller.md`` has the
  measured effect of each).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from flexmas_env.network.graph import agent_name
from flexmas_env.validation import check_bool, check_real, check_real_array

__all__ = [
    "InterfaceSpec",
    "as_interface_spec",
    "ControllerOptions",
    "FAITHFUL_OPTIONS",
    "PRACTICAL_OPTIONS",
    "VARIANTS",
    "OBSERVATION_INPUTS",
]

#: Observation entries the controller reads (looked up by name in ``env.observation_names``).
OBSERVATION_INPUTS: tuple[str, ...] = (
    "theta",
    "thetad",
    "y_tip",
    "x_tip",
    "xd_tip",
    "dy_tip",
    "ddy_root",
    "beta1",
    "beta2",
    "betad1",
    "betad2",
    "hbeta1",
    "hbeta2",
    "time",
)

# --------------------------------------------------------------------------------------
# options and variants
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerOptions:
    """Switches between the paper's controller and the practical changes, one field each.

    Parameters
    ----------
    phi_floor : float
        (a) ``phi(t) = max(e^{-t}, phi_floor)`` in the robust term of (26) and in
        (28): a boundary layer that does not vanish (0 = the paper).
    network_command_input : bool
        (b) False removes ``v`` from the network inputs (its coordinate is 0);
        True (the paper) feeds the previous sample's ``v``.
    g_max : float or None
        (c) Upper bound on the paper trigger's internal variable ``g`` (units of
        ``v^2``); None = unbounded (the paper). Only for ``paper`` / ``paper-alt``.
    varrho_floor : float
        (d) ``varrho(t) = max(e^{-t}, varrho_floor)`` in the leakage of (27)-(28)
        (0 = the paper).
    """

    phi_floor: float = 0.0
    network_command_input: bool = True
    g_max: float | None = None
    varrho_floor: float = 0.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("phi_floor", "varrho_floor"):
            set_(self, name, check_real(getattr(self, name), name, low=0.0))
        flag = check_bool(self.network_command_input, "network_command_input")
        set_(self, "network_command_input", flag)
        g_max = check_real(self.g_max, "g_max", low=0.0, low_open=True, optional=True)
        set_(self, "g_max", g_max)

    def changes(self) -> dict[str, Any]:
        """The fields that differ from the paper (:data:`FAITHFUL_OPTIONS`)."""
        base = ControllerOptions()
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if getattr(self, f.name) != getattr(base, f.name)
        }


#: The paper as specified.
FAITHFUL_OPTIONS = ControllerOptions()

#: The practical variant: the smallest set of changes that brings the event rate down
#: while keeping tracking, vibration and the constraints (docs/reference_controller.md).
PRACTICAL_OPTIONS = ControllerOptions(phi_floor=0.01)

#: ``variant`` name -> options.
VARIANTS: Mapping[str, ControllerOptions] = MappingProxyType(
    {"faithful": FAITHFUL_OPTIONS, "practical": PRACTICAL_OPTIONS}
)

# --------------------------------------------------------------------------------------
# the interface: what a policy may know about the env, as plain data
# --------------------------------------------------------------------------------------


def _float_tuple(name: str, value: Any, shape: tuple[int, ...]) -> Any:
    """``value`` as (nested) tuples of Python floats of ``shape``, finite and > 0."""
    a = check_real_array(value, name, shapes=[shape], low=0.0, low_open=True)
    return tuple(tuple(row) for row in a.tolist()) if a.ndim == 2 else tuple(a.tolist())


def _names(name: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        raise TypeError(f"{name} must be a sequence of names, not a string")
    out = tuple(value)
    if not out or not all(isinstance(x, str) for x in out):
        raise ValueError(f"{name} must be a non-empty sequence of str, got {value!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name} has duplicates: {out}")
    return out


@dataclass(frozen=True)
class InterfaceSpec:
    """Everything the controller knows about the env, as plain data.

    Picklable, hashable, and a round trip through :meth:`to_dict` /
    :meth:`from_dict` (lists, floats and strings only: JSON-ready), so a worker
    process or an RLlib learner can build a controller without an env.
    Numbers are stored as Python floats (exactly the env's float64 values).

    Parameters
    ----------
    agents : tuple of str
        The ``N`` agent names, in the order of the observation's agent axis.
    observation_names : tuple of str
        The ``D`` entries of one agent's observation (``env.observation_names``);
        every name of :data:`OBSERVATION_INPUTS` must be among them.
    observation_scale : tuple of float, length D
        ``raw = scaled * observation_scale`` (``env.observation_scale``).
    action_scale : tuple of (float, float), length N
        ``command = action[:2] * action_scale[i]`` (``env.action_scale``).
    sample_time : float
        The controller's sample period [s] (``env.sample_time``), > 0.
    h_lo, h_hi : tuple of (float, float)
        Output bounds of (8): ``-h_lo < beta_m < h_hi`` (``env.scenario.h_lo`` / ``h_hi``).
    """

    agents: tuple[str, ...]
    observation_names: tuple[str, ...]
    observation_scale: tuple[float, ...]
    action_scale: tuple[tuple[float, float], ...]
    sample_time: float
    h_lo: tuple[float, float]
    h_hi: tuple[float, float]

    def __post_init__(self) -> None:
        agents = _names("agents", self.agents)
        names = _names("observation_names", self.observation_names)
        n, k = len(agents), len(names)
        st = check_real(self.sample_time, "sample_time", low=0.0, low_open=True, unit="s")
        for fld, value in (
            ("agents", agents),
            ("observation_names", names),
            ("observation_scale", _float_tuple("observation_scale", self.observation_scale, (k,))),
            ("action_scale", _float_tuple("action_scale", self.action_scale, (n, 2))),
            ("sample_time", st),
            ("h_lo", _float_tuple("h_lo", self.h_lo, (2,))),
            ("h_hi", _float_tuple("h_hi", self.h_hi, (2,))),
        ):
            object.__setattr__(self, fld, value)

    @property
    def n_agents(self) -> int:
        """``N``."""
        return len(self.agents)

    @property
    def n_obs(self) -> int:
        """``D``, the length of one agent's observation."""
        return len(self.observation_names)

    @classmethod
    def from_env(cls, env: Any) -> InterfaceSpec:
        """Read the static attributes of an env (single or vector).

        Uses ``possible_agents`` (else ``agents``; else the names
        ``manipulator_1 ..`` for the ``N`` rows of ``action_scale``),
        ``observation_names``, ``observation_scale``, ``action_scale``,
        ``sample_time`` and ``scenario.h_lo`` / ``scenario.h_hi``. Never the simulator.
        """
        agents = getattr(env, "possible_agents", None)
        if agents is None:
            agents = getattr(env, "agents", None)
        if agents is None:
            agents = [agent_name(i) for i in range(np.shape(env.action_scale)[0])]
        sc = env.scenario
        return cls(
            agents=tuple(agents),
            observation_names=tuple(env.observation_names),
            observation_scale=env.observation_scale,
            action_scale=env.action_scale,
            sample_time=env.sample_time,
            h_lo=sc.h_lo,
            h_hi=sc.h_hi,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain lists, floats and strings (JSON-ready); :meth:`from_dict` inverts it exactly."""
        return {
            "agents": list(self.agents),
            "observation_names": list(self.observation_names),
            "observation_scale": list(self.observation_scale),
            "action_scale": [list(row) for row in self.action_scale],
            "sample_time": self.sample_time,
            "h_lo": list(self.h_lo),
            "h_hi": list(self.h_hi),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InterfaceSpec:
        """Build from the mapping :meth:`to_dict` gives (every field, nothing else)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        missing = sorted(known - set(data))
        if unknown or missing:
            raise ValueError(f"InterfaceSpec.from_dict: unknown keys {unknown}, missing {missing}")
        return cls(**{name: data[name] for name in known})


def as_interface_spec(source: Any) -> InterfaceSpec:
    """An :class:`InterfaceSpec` from a spec (itself), a mapping (:meth:`~InterfaceSpec.from_dict`)
    or an env (:meth:`~InterfaceSpec.from_env`)."""
    if isinstance(source, InterfaceSpec):
        return source
    if isinstance(source, Mapping):
        return InterfaceSpec.from_dict(source)
    return InterfaceSpec.from_env(source)


def _resolve_options(
    variant: str, options: ControllerOptions | None, overrides: Mapping[str, Any]
) -> ControllerOptions:
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {tuple(VARIANTS)}, got {variant!r}")
    known = {f.name for f in fields(ControllerOptions)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown}; allowed: {sorted(known)}")
    if options is None:
        options = VARIANTS[variant]
    elif not isinstance(options, ControllerOptions):
        raise TypeError(f"options must be a ControllerOptions, got {type(options).__name__}")
    return replace(options, **overrides) if overrides else options


def _copy_mask(mask: Any, batch_size: int) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != (batch_size,) or m.dtype != bool:
        raise ValueError(
            f"mask must be a bool array of shape ({batch_size},), got {m.dtype} {m.shape}"
        )
    return m
