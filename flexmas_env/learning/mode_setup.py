"""What a mode wrapper is built from: its options checked and resolved, its extended spaces.

Pure functions of the options and of the wrapped vector env's static attributes, called
once by :class:`flexmas_env.learning.modes.ModeVectorEnv` when it is built (the modes and
their options are documented in :mod:`flexmas_env.learning.modes`). Every message starts
with ``modes:``, the wrapper's.

* :func:`check_mode_options`: the mode, and only the options the mode takes;
* :func:`resolve_options`: the mode's options, checked, with their defaults
  (:class:`ModeOptions`): :func:`check_rule`, :func:`check_e_max` (``safe-trigger``'s
  bound), :func:`decision_samples` (``decision_interval`` as a whole number of samples),
  :func:`check_free_knobs` (``schedule``'s ``free_knobs``);
* :func:`check_start_time`: ``start_time_max`` of the staggered starts;
* :func:`extra_entries`: the names and scales of the mode's extra observation entries;
  :func:`extended_spaces`: the observation spaces with them and the mode's action spaces.

Defaults (and why)
------------------
* :data:`~.decisions.DEFAULT_RESIDUAL_FRACTION` ``= 0.1``: the correction is at most a tenth
  of the action scale (2.1 N, 2.5 N m on the paper scenario), the size of the
  law's own command after its transient (the paper run's ``v`` has rms 2.6 N /
  1.9 N m after the first second): enough to reshape the steady command, not
  enough to overrule the law's transient (``|v|`` up to 387 N / 212 N m).
* ``safe-trigger``'s bound ``c_s S + r_s |vartheta_{k-1}|``: by default
  (:data:`~.decisions.DEFAULT_SAFE_FACTOR`) twice the tuned send-on-delta values, so the bound
  alone (a policy that never transmits) is the tuned rule at twice its thresholds:
  its event count is the floor no policy of this mode can go below
  (``python benchmarks/safe_trigger_floor.py`` prints it; docs/learning.md). With
  ``e_max`` given instead, the bound is absolute: ``|e_k| >= e_max`` (the old default,
  :data:`~.decisions.DEFAULT_E_MAX_FRACTION` ``= 0.1`` of the action scale, gives a floor of
  1.125 times the paper's practical trigger's events on the randomized scenario).
* The old default bound ``e_max = 0.1 * action_scale`` (2.11 N, 2.53 N m on the paper
  scenario): the size of the paper run's command after its transient (rms 2.6 N /
  1.9 N m, median 1.5 N / 1.0 N m after the first second; the paper trigger fires
  at a median error of 1.7 N / 1.0 N m), so the hold error never exceeds the
  command's own size, where the paper's trigger lets it reach 34 N / 4.5 N m
  after the transient. Measured on the paper run (20 s, seed 0, practical law):
  the paper's trigger or-ed with this bound transmits 13 % / 10 % more than alone
  (4189 / 5351 events against 3721 / 4870, inputs 1 / 2, all agents) with the same
  tracking (integral of ``sum_i |alpha|``: 1.309 / 0.736 against 1.319 / 0.740);
  a policy that never transmits (the bound alone, a send-on-delta rule) gets
  4079 / 6436 events with the same tracking and no constraint violation, so even
  a degenerate policy is a working controller. (0.2 gives 4361 / 7184 events to
  that policy and a larger steady error: a larger bound is not fewer events.)
  It is an engineering bound on the hold error, not a theorem's: Theorem 1 does
  not hold with the paper's first gain set (:mod:`flexmas_env.reference.theorem`).
  The error is the raw ``vartheta - v``, as the paper's triggers use it, also
  where both commands are beyond the action scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium
import numpy as np

from flexmas_env.core.observations import MAX_HORIZON, OBS_LIMIT
from flexmas_env.learning.decisions import (
    CODESIGN_LAW,
    COMMAND_LAWS,
    DEFAULT_DECISION_INTERVAL,
    DEFAULT_E_MAX_FRACTION,
    DEFAULT_RESIDUAL_FRACTION,
    DEFAULT_SAFE_FACTOR,
    MODES,
    RULE_MODES,
    S_SCALE,
    _positive_float,
)
from flexmas_env.learning.schedule import SCHEDULE_EXTRAS, SCHEDULE_KNOBS, schedule_extra_scale
from flexmas_env.reference.gains import (
    codesign_send_on_delta_params,
    tuned_send_on_delta_params,
)

__all__ = [
    "ModeOptions",
    "GivenOptions",
    "check_mode_options",
    "resolve_options",
    "check_rule",
    "check_e_max",
    "decision_samples",
    "check_free_knobs",
    "check_start_time",
    "extra_entries",
    "extended_spaces",
]


class GivenOptions(NamedTuple):
    """The wrapper's mode options as given (None: not given), one record from
    :class:`~flexmas_env.learning.modes.ModeVectorEnv` to :func:`check_mode_options` and
    :func:`resolve_options`; its fields are :data:`~flexmas_env.learning.decisions.
    MODE_OPTIONS` but ``start_time_max`` (checked on its own)."""

    command_law: str | None = None
    residual_fraction: float | None = None
    e_max: Any = None
    safe_c: Any = None
    safe_r: Any = None
    decision_interval: float | None = None
    free_knobs: Any = None


def check_mode_options(mode: str, given: GivenOptions) -> str | None:
    """Refuse a bad mode or an option the mode does not take.

    Parameters
    ----------
    mode : str
        One of :data:`~flexmas_env.learning.decisions.MODES`.
    given : GivenOptions
        The wrapper's options (None: not given).

    Returns
    -------
    str or None
        The command law: ``command_law``, ``"practical"`` by default, None in ``full``.
    """
    command_law, residual_fraction, e_max, safe_c, safe_r, decision_interval, free_knobs = given
    if not isinstance(mode, str) or mode not in MODES:
        raise ValueError(f"modes: mode must be one of {MODES}, got {mode!r}")
    if mode == "full" and command_law is not None:
        raise ValueError("modes: command_law does not apply to mode 'full' (no command law)")
    if mode == "schedule":
        if command_law is not None:
            raise ValueError(
                "modes: command_law does not apply to mode 'schedule' (its law is "
                "send-on-delta-codesign's, scheduled by the action)"
            )
        command_law = CODESIGN_LAW
    if mode != "residual" and residual_fraction is not None:
        raise ValueError(f"modes: residual_fraction applies to mode 'residual', not {mode!r}")
    for name, val in (("e_max", e_max), ("safe_c", safe_c), ("safe_r", safe_r)):
        if mode != "safe-trigger" and val is not None:
            raise ValueError(f"modes: {name} applies to mode 'safe-trigger', not {mode!r}")
    if e_max is not None and (safe_c is not None or safe_r is not None):
        raise ValueError("modes: give e_max (an absolute bound) or safe_c/safe_r, not both")
    if mode not in RULE_MODES and decision_interval is not None:
        raise ValueError(
            f"modes: decision_interval applies to modes 'threshold', 'residual' and "
            f"'schedule', not {mode!r}"
        )
    if mode != "schedule" and free_knobs is not None:
        raise ValueError(f"modes: free_knobs applies to mode 'schedule', not {mode!r}")
    if command_law is None and mode != "full":
        command_law = "practical"
    if command_law is not None and command_law != CODESIGN_LAW and (
        not isinstance(command_law, str) or command_law not in COMMAND_LAWS
    ):
        raise ValueError(
            f"modes: command_law must be one of {COMMAND_LAWS}, got {command_law!r}"
        )
    return command_law


@dataclass(frozen=True)
class ModeOptions:
    """A mode's resolved options (:func:`resolve_options`).

    Attributes
    ----------
    residual_fraction : float or None
        ``residual``: the correction's largest fraction of the action scale.
    e_max : ndarray (N, 2) or None
        ``safe-trigger`` with an absolute bound: the bound [N, N m].
    bound : tuple of ndarray or None
        The transmissions' ``(c, r)`` (``|vartheta - v| >= c + r |vartheta|``): ``c`` [N, N m]
        ``(N, 2)``, ``r`` ``(N, 2)`` or ``(2,)``; ``safe-trigger``'s forced bound, or the
        tuned send-on-delta rule of ``threshold`` and ``residual``.
    decision_samples : int
        Samples per decision (1 but in ``threshold`` and ``residual``).
    decision_interval : float or None
        ``decision_samples * sample_time`` [s] in ``threshold`` and ``residual``.
    free_knobs : tuple of str or None
        ``schedule``: the knobs its action sets (:func:`check_free_knobs`).
    """

    residual_fraction: float | None = None
    e_max: np.ndarray | None = None
    bound: tuple[np.ndarray, np.ndarray] | None = None
    decision_samples: int = 1
    decision_interval: float | None = None
    free_knobs: tuple[str, ...] | None = None


def resolve_options(
    mode: str, n_agents: int, action_scale: np.ndarray, sample_time: float, given: GivenOptions
) -> ModeOptions:
    """The options of a mode with a command law, checked, with their defaults.

    Parameters
    ----------
    mode : str
        Not ``full``; the options already checked by :func:`check_mode_options`.
    n_agents : int
    action_scale : ndarray, shape (N, 2)
        The env's action scale [N, N m].
    sample_time : float
        The env's sample [s].
    given : GivenOptions
        The wrapper's options (None: the default).

    Returns
    -------
    ModeOptions
    """
    _, residual_fraction, e_max, safe_c, safe_r, decision_interval, free_knobs = given
    N = n_agents
    fraction: float | None = None
    e_abs: np.ndarray | None = None
    bound: tuple[np.ndarray, np.ndarray] | None = None
    samples = 1
    interval: float | None = None
    if mode == "residual":
        f = DEFAULT_RESIDUAL_FRACTION if residual_fraction is None else residual_fraction
        fraction = _positive_float("residual_fraction", f, 1.0)
    if mode == "safe-trigger":
        if e_max is not None:
            e_abs = check_e_max(e_max, N, action_scale)
            bound = (e_abs, np.zeros((N, 2)))
        else:
            tuned = tuned_send_on_delta_params(N)
            c = check_rule("safe_c", safe_c, DEFAULT_SAFE_FACTOR * tuned.c, True, N)
            r = check_rule("safe_r", safe_r, DEFAULT_SAFE_FACTOR * tuned.r, False, N)
            bound = (c * action_scale, r)
    if mode in RULE_MODES:
        rule = codesign_send_on_delta_params if mode == "schedule" else tuned_send_on_delta_params
        tuned = rule(N)
        bound = (tuned.c * action_scale, np.array(tuned.r))
        samples = decision_samples(decision_interval, sample_time)
        interval = samples * sample_time
    free = check_free_knobs(free_knobs) if mode == "schedule" else None
    return ModeOptions(fraction, e_abs, bound, samples, interval, free)


def check_rule(
    name: str, value: Any, default: np.ndarray, strict: bool, n_agents: int
) -> np.ndarray:
    """``safe_c`` / ``safe_r``: a number or an array (2,) or (N, 2), in (0, 10] / [0, 10].

    Parameters
    ----------
    name : str
        ``"safe_c"`` or ``"safe_r"`` (for the message).
    value : number, array_like or None
        The option (None: ``default``).
    default : ndarray, shape (N, 2)
    strict : bool
        ``> 0`` (``safe_c``) rather than ``>= 0`` (``safe_r``).
    n_agents : int

    Returns
    -------
    ndarray, shape (N, 2)
        A fraction of the action scale (``safe_c``) or of ``|vartheta|`` (``safe_r``).
    """
    N = n_agents
    if value is None:
        return np.array(default, dtype=np.float64)
    msg = (
        f"modes: {name} must be a number in {'(0, 10]' if strict else '[0, 10]'} or an "
        f"array of them of shape (2,) or ({N}, 2), got {value!r}"
    )
    if isinstance(value, (bool, str)):
        raise ValueError(msg)
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(msg) from None
    ok = np.isfinite(a) & (a <= 10.0) & ((a > 0.0) if strict else (a >= 0.0))
    if a.shape not in ((), (2,), (N, 2)) or not np.all(ok):
        raise ValueError(msg)
    return np.broadcast_to(a, (N, 2)).copy()


def check_e_max(e_max: Any, n_agents: int, action_scale: np.ndarray) -> np.ndarray:
    """``safe-trigger``'s absolute bound on ``|vartheta - v|`` [N, N m], ``(N, 2)``.

    ``e_max`` is a number or an array (2,) or (N, 2), finite and > 0; None gives
    :data:`~flexmas_env.learning.decisions.DEFAULT_E_MAX_FRACTION` times ``action_scale``
    ``(N, 2)`` [N, N m].
    """
    N = n_agents
    if e_max is None:
        return DEFAULT_E_MAX_FRACTION * action_scale
    if isinstance(e_max, bool):
        raise ValueError(f"modes: e_max must be > 0 in the command's units, got {e_max!r}")
    try:
        a = np.array(e_max, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"modes: e_max must be a number or an array of shape (2,) or ({N}, 2), got "
            f"{e_max!r}"
        ) from None
    if a.shape not in ((), (2,), (N, 2)):
        raise ValueError(
            f"modes: e_max must be a number or an array of shape (2,) or ({N}, 2), got "
            f"shape {a.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(a > 0.0)):
        raise ValueError(f"modes: e_max must be finite and > 0 [N, N m], got {e_max!r}")
    return np.broadcast_to(a, (N, 2)).copy()


def decision_samples(value: Any, sample_time: float) -> int:
    """``decision_interval`` as a whole number ``K >= 1`` of samples, ``K dt <= 1 s``.

    Parameters
    ----------
    value : float or None
        The interval [s]; None gives ``max(DEFAULT_DECISION_INTERVAL, sample_time)``
        (:data:`~flexmas_env.learning.decisions.DEFAULT_DECISION_INTERVAL`).
    sample_time : float
        The env's sample ``dt`` [s].

    Returns
    -------
    int
        ``K``; the decision interval is ``K * sample_time``.
    """
    dt = sample_time
    if value is None:
        value = max(DEFAULT_DECISION_INTERVAL, dt)
    msg = (
        f"modes: decision_interval must be a number of seconds in [{dt:g}, 1], a whole "
        f"number of samples of {dt:g} s, got {value!r}"
    )
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(msg)
    k = float(value) / dt
    K = round(k) if math.isfinite(k) else 0
    if not (1 <= K and K * dt <= 1.0 + 1e-12 and abs(k - K) <= 1e-9 * max(1.0, k)):
        raise ValueError(msg)
    return K


def check_free_knobs(value: Any) -> tuple[str, ...]:
    """``free_knobs`` of ``schedule``: which knobs its action sets.

    Parameters
    ----------
    value : list or tuple of str, or None
        Distinct names of :data:`~flexmas_env.learning.schedule.SCHEDULE_KNOBS` (``"k"``,
        ``"phi"``, ``"thresholds"``), at least one; None: all of them.

    Returns
    -------
    tuple of str
        The names in :data:`~flexmas_env.learning.schedule.SCHEDULE_KNOBS`' order.
    """
    names = tuple(SCHEDULE_KNOBS)
    if value is None:
        return names
    msg = (
        f"modes: free_knobs must be a non-empty list of distinct knobs from {list(names)}, "
        f"got {value!r}"
    )
    if not isinstance(value, (list, tuple)) or not value:
        raise ValueError(msg)
    if not all(isinstance(v, str) and v in SCHEDULE_KNOBS for v in value):
        raise ValueError(msg)
    if len(set(value)) != len(value):
        raise ValueError(msg)
    return tuple(n for n in names if n in value)


def check_start_time(value: Any, horizon: float) -> float:
    """``start_time_max``: seconds in ``[0, 20000 - horizon]`` (0: every episode at t = 0).

    Parameters
    ----------
    value : float or None
        The option [s] (None: 0).
    horizon : float
        The env's episode length [s].
    """
    if value is None:
        return 0.0
    top = MAX_HORIZON - horizon
    msg = f"modes: start_time_max must be a number of seconds in [0, {top:.10g}], got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(msg)
    v = float(value)
    if not (math.isfinite(v) and 0.0 <= v <= top):
        raise ValueError(msg)
    return v


def extra_entries(
    mode: str, cmd_scale: np.ndarray, base_names: tuple[str, ...]
) -> tuple[tuple[str, ...], np.ndarray]:
    """The extra observation entries of a mode with a command law: names and scales.

    ``err1, err2`` (scale ``cmd_scale``), ``s1, s2`` (:data:`S_SCALE`) and in ``residual``
    ``law1, law2`` (``cmd_scale``), in ``schedule`` the held knobs' exponents and the
    event rates (:data:`~flexmas_env.learning.schedule.SCHEDULE_EXTRAS`); refused if the
    env's observation (``base_names``) has an entry of one of these names.

    Parameters
    ----------
    mode : str
        Not ``full``.
    cmd_scale : ndarray, shape (2,)
        The env's ``cmd1``, ``cmd2`` scales [N, N m].
    base_names : tuple of str
        The env's observation entries.

    Returns
    -------
    names : tuple of str
    scale : ndarray, shape (len(names),)
    """
    extra_names: tuple[str, ...] = ("err1", "err2", "s1", "s2")
    scales = [cmd_scale, np.array(S_SCALE)]
    if mode == "residual":
        extra_names += ("law1", "law2")
        scales.append(cmd_scale)
    elif mode == "schedule":
        extra_names += SCHEDULE_EXTRAS
        scales.append(schedule_extra_scale())
    extra_scale = np.concatenate(scales)
    clash = sorted(set(extra_names) & set(base_names))
    if clash:
        raise ValueError(f"modes: the env's observation has entries named {clash} already")
    return extra_names, extra_scale


def extended_spaces(
    base_obs: gymnasium.spaces.Box, n_extra: int, n_act: int, num_envs: int
) -> tuple[gymnasium.spaces.Box, gymnasium.spaces.Box, gymnasium.spaces.Box, gymnasium.spaces.Box]:
    """A mode's spaces: the env's observation with ``n_extra`` entries in ``+-OBS_LIMIT``.

    Parameters
    ----------
    base_obs : gymnasium.spaces.Box
        The env's per-copy observation space of one agent, ``(D,)``.
    n_extra : int
        Extra observation entries (the mode's).
    n_act : int
        The policy's action entries per agent.
    num_envs : int
        Copies ``B``.

    Returns
    -------
    single_obs, single_act, obs, act : gymnasium.spaces.Box
        Per copy ``(D + n_extra,)`` and ``Box(-1, 1, (n_act,))``; batched ``(B, D + n_extra)``
        and ``(B, n_act)``; all float32.
    """
    B = num_envs
    lim = np.full(n_extra, OBS_LIMIT, dtype=np.float32)
    lo = np.concatenate([base_obs.low, -lim]).astype(np.float32)
    hi = np.concatenate([base_obs.high, lim]).astype(np.float32)
    single_obs = gymnasium.spaces.Box(lo, hi, dtype=np.float32)
    single_act = gymnasium.spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
    obs = gymnasium.spaces.Box(
        np.broadcast_to(lo, (B, lo.size)),
        np.broadcast_to(hi, (B, hi.size)),
        dtype=np.float32,
    )
    act = gymnasium.spaces.Box(-1.0, 1.0, shape=(B, n_act), dtype=np.float32)
    return single_obs, single_act, obs, act
