"""Reward of ``flexmas_v0``: the terms, their weights and their bounds.

Per agent and env step (``[t_k, t_k + sample_time]``)::

    reward = -( w_alpha1 * cost_alpha1 + w_alpha2 * cost_alpha2
              + w_vibration * cost_vibration + w_trigger * cost_triggers )

    cost_alpha1    = int alpha1^2 dt          [m^2 s]     (tracking error (6))
    cost_alpha2    = int alpha2^2 dt          [rad^2 s]
    cost_vibration = int E_vib dt             [J s]
    cost_triggers  = number of triggers in the step (0, 1 or 2)

with the vibration energy ``E_vib = 1/2 int (T y'^2 + EI y''^2) ds + 1/2 int rho yd^2 ds``
(each of the three physical terms is ``min(raw, bound)`` per step, :func:`cost_bounds`:
``alpha`` bounded through (8), ``E_vib`` by :data:`VIBRATION_RATE_BOUND`; inside the
bounds the terms are the raw integrals, bit for bit)
(elastic plus vibrational kinetic; the rigid rotation is not vibration). The
integrals use the trapezoid rule over the physics steps (``dt``) of the env
step. The engine's compiled passes (:func:`flexmas_env.core.passes.cost_rates` and
:func:`~flexmas_env.core.passes.finish`, which scores a step with
:mod:`flexmas_env.core.score_pass`) are the one implementation of the terms and the
reward; :mod:`flexmas_env.core.formulas` states them readably (the tests' oracles).

Default weights and why (measured on the paper scenario, 20 s, all six agents
summed): a simple PD policy that transmits every sample gives
``int alpha1^2 = 1.22``, ``int alpha2^2 = 1.10`` and ``int E_vib = 1.09``, so unit
weights make the three physical terms comparable for a controlled run (the
uncontrolled run gives 313, 316 and 10.6: tracking dominates, as it should).
That PD run transmits 240000 times (every sample, both inputs); the paper's
event-triggered controller about 1 % of that. ``w_trigger = 1e-4`` makes
transmitting every sample cost about 10 times the PD run's physical cost
(24 against 3.4), a 1 % trigger rate about 7 % of it (0.24): communication is
worth saving but never worth losing track for.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields

import numpy as np

__all__ = [
    "REWARD_TERMS",
    "RewardWeights",
    "VIBRATION_RATE_BOUND",
    "alpha_bounds",
    "cost_bounds",
    "step_penalty",
    "terminal_penalty",
]

#: The unweighted terms, as the keys of ``infos[agent]``.
REWARD_TERMS: tuple[str, ...] = ("cost_alpha1", "cost_alpha2", "cost_vibration", "cost_triggers")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (all finite and >= 0).

    Parameters
    ----------
    alpha1 : float
        Weight of ``int alpha1^2 dt`` [1 / (m^2 s)]. Default 1.
    alpha2 : float
        Weight of ``int alpha2^2 dt`` [1 / (rad^2 s)]. Default 1.
    vibration : float
        Weight of ``int E_vib dt`` [1 / (J s)]. Default 1.
    trigger : float
        Cost of one trigger (one transmitted command of one input). Default 1e-4.

    See the module docstring for why these defaults.
    """

    alpha1: float = 1.0
    alpha2: float = 1.0
    vibration: float = 1.0
    trigger: float = 1e-4

    def __post_init__(self) -> None:
        for f in fields(self):
            raw = getattr(self, f.name)
            if isinstance(raw, (bool, np.bool_)) or not isinstance(raw, numbers.Real):
                raise ValueError(f"reward_weights: field {f.name!r} must be a number, got {raw!r}")
            v = float(raw)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(
                    f"reward_weights: field {f.name!r} must be finite and >= 0, got {v}"
                )
            object.__setattr__(self, f.name, v)

    @classmethod
    def coerce(cls, value: RewardWeights | Mapping[str, float] | None) -> RewardWeights:
        """Accept ``None`` (defaults), a ``RewardWeights`` or a mapping of field -> weight."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            known = {f.name for f in fields(cls)}
            unknown = sorted(set(value) - known)
            if unknown:
                raise ValueError(
                    f"reward_weights: unknown field(s) {unknown}; allowed: {sorted(known)}"
                )
            return cls(**value)
        raise ValueError(
            "reward_weights must be None, a RewardWeights or a dict of "
            f"{[f.name for f in fields(cls)]}, got {type(value).__name__}"
        )

    def as_array(self) -> np.ndarray:
        """The weights in the order of :data:`REWARD_TERMS`, float64 (4,)."""
        return np.array([self.alpha1, self.alpha2, self.vibration, self.trigger])

    def as_dict(self) -> dict[str, float]:
        """Field -> weight."""
        return asdict(self)


#: Bound of the vibration energy rate ``E_vib`` in the cost [J], per agent. About 14 times
#: the largest rate the ``zero`` policy reaches on the randomized scenario (0.727 J, printed
#: by ``python benchmarks/cost_bounds.py``;
#: init_angle 0.2, init_deflection 0.01, param_spread 10, random disturbance phases, seeds
#: 100000-100007, 20 s at 1 ms): only a run far outside the controlled regime reaches it.
VIBRATION_RATE_BOUND = 10.0


def alpha_bounds(Hbar: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The bounds on ``|alpha_m,i|`` that the output constraints (8) imply, shape (N, 2).

    ``beta_m = Hbar alpha_m`` (7) with ``|beta_m,j| < h_m`` for every agent gives
    ``|alpha_m,i| <= sum_j |Hbar^{-1}|_ij h_m`` (``Hbar`` is nonsingular under Assumption 1).

    Parameters
    ----------
    Hbar : ndarray, shape (N, N)
    h : ndarray, shape (2,)
        ``max(h_lo_m, h_hi_m)`` [m, rad].
    """
    row = np.abs(np.linalg.inv(np.asarray(Hbar, dtype=float))).sum(axis=1)  # (N,)
    return row[:, None] * np.asarray(h, dtype=float)[None, :]


def cost_bounds(
    alpha_bound: np.ndarray, vibration_bound: float, sample_time: float
) -> np.ndarray:
    """Per-step bounds of the physical cost terms, shape (N, 3).

    Each env step's ``cost_alpha1``, ``cost_alpha2`` and ``cost_vibration`` is
    ``min(raw, bound)`` (a NaN cost becomes the bound): inside the bounds the rewards are
    unchanged bit for bit; outside them a blow-up cannot make a reward unbounded.

    Parameters
    ----------
    alpha_bound : ndarray, shape (N, 2)
        :func:`alpha_bounds` [m, rad].
    vibration_bound : float
        Bound of the rate ``E_vib`` [J] (:data:`VIBRATION_RATE_BOUND`).
    sample_time : float
        Env step [s] (the costs integrate over it).

    Returns
    -------
    ndarray, shape (N, 3)
        ``sample_time * [alpha_bound1^2, alpha_bound2^2, vibration_bound]`` [m^2 s, rad^2 s, J s].
    """
    a = np.asarray(alpha_bound, dtype=float)
    out = np.empty((a.shape[0], 3))
    out[:, :2] = a**2
    out[:, 2] = vibration_bound
    return out * sample_time


def step_penalty(bounds: np.ndarray, weights: RewardWeights | np.ndarray) -> np.ndarray:
    """The largest cost of one env step per agent, ``bounds @ w[:3] + 2 w_trigger``, (N,).

    A termination with ``r`` steps left costs each agent ``r`` times this on top of its
    own (bounded) step cost: the rest of the episode could not have cost more, so ending
    early never pays.
    """
    w = weights.as_array() if isinstance(weights, RewardWeights) else np.asarray(weights)
    return np.asarray(bounds, dtype=float) @ w[:3] + 2.0 * w[3]


def terminal_penalty(step_penalties: np.ndarray, remaining: int | np.ndarray) -> np.ndarray:
    """The terminal penalty per agent: ``remaining * step_penalty`` (B, N) or (N,).

    Parameters
    ----------
    step_penalties : ndarray, shape (N,)
        :func:`step_penalty`.
    remaining : int or ndarray (B,)
        Env steps left in the episode after the terminating one.
    """
    r = np.asarray(remaining, dtype=float)
    return r[..., None] * np.asarray(step_penalties, dtype=float)
