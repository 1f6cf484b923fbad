"""One recorded episode, :class:`Trajectory`, and the statistics of its time series.

:func:`flexmas_env.analysis.rollout.rollout` (one env) and
:func:`flexmas_env.analysis.rollout.rollout_batch` (one episode per copy of a vector env)
record the episodes; :func:`settling_time`, :func:`inter_event_times` and
:func:`event_statistics` are pure functions of the recorded arrays.

Time indexing
-------------
``T`` env steps of length ``sample_time`` give ``T + 1`` sample times
``t[k] = k * sample_time``, ``k = 0..T``.

* *State* arrays (leading axis ``T + 1``) hold the values observed at ``t[k]``:
  index 0 is the initial observation (from ``env.reset``), index ``k`` the
  observation returned by the ``k``-th ``env.step``.
* *Step* arrays (leading axis ``T``) belong to the step ``[t[k], t[k+1])``: the
  action decided from the observation at ``t[k]``, the transmit flags, the
  held command and actuator output applied over the step, the reward and its
  terms (``infos`` of the ``k+1``-th ``env.step`` call, i.e. the env's
  ``infos`` after that step).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Trajectory", "settling_time", "inter_event_times", "event_statistics"]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One recorded episode (arrays are read-only). ``N`` agents, ``T`` env steps.

    Attributes
    ----------
    agents : tuple of str
        Agent names, the order of every ``N`` axis.
    sample_time : float
        Env step [s] (``dt * frame_skip``).
    t : ndarray, shape (T + 1,)
        Sample times [s], ``t[0] = 0``.
    theta, thetad : ndarray, shape (T + 1, N)
        Hub angle [rad] and rate [rad/s].
    x_tip, y_tip : ndarray, shape (T + 1, N)
        Tip position ``x(l)`` and tip deflection ``y(l)`` [m].
    alpha : ndarray, shape (T + 1, N, 2)
        Tracking errors (6) ``[alpha1 (m), alpha2 (rad)]``.
    beta : ndarray, shape (T + 1, N, 2)
        Protocol outputs (7) ``[beta1 (m), beta2 (rad)]``, constrained by (8).
    max_deflection : ndarray, shape (T + 1, N)
        ``max_s |y_i(s, t)|`` over the grid [m].
    command : ndarray, shape (T, N, 2)
        Command held by the env's actuators over each step (the transmitted,
        clipped command) [N, N m].
    triggered : ndarray of bool, shape (T, N, 2)
        Transmit flags of each step.
    u : ndarray, shape (T, N, 2)
        Actuator outputs (after backlash and saturation) [N, N m].
    rewards : ndarray, shape (T, N)
        Per-agent rewards.
    reward_terms : Mapping[str, ndarray (T, N)]
        The unweighted terms of :data:`flexmas_env.core.reward.REWARD_TERMS`.
    continuous_command : ndarray (T, N, 2) or None
        The policy's ``continuous_command`` after each decision (its raw,
        time-triggered command ``v``), if it has one.
    policy_held_command : ndarray (T, N, 2) or None
        The policy's ``held_command`` (raw, unclipped ``vartheta``), if it has one.
    profile_t : ndarray, shape (P,)
        Times of the recorded deflection profiles (every ``profile_every`` samples
        from ``t = 0``).
    profiles : ndarray, shape (P, N, n + 1)
        Deflection ``y_i(s, t)`` on the grid [m], clamp node included.
    s : ndarray, shape (N, n + 1)
        Each agent's grid [m].
    references : ndarray, shape (N, 2)
        ``[a_i theta_d (rad), a_i l_i theta_d (m)]``: the targets of theta and x(l).
    gauge : ndarray, shape (N,)
        ``a_i = +-1``.
    h_lo, h_hi : ndarray, shape (2,)
        Output bounds (8): ``-h_lo_m < beta_m < h_hi_m``.
    terminated, truncated : bool
        How the episode ended.
    termination_reason, termination_detail : str or None
        From the env's infos on termination.
    termination_agents : tuple of str
        Agents that caused the termination (empty if none).
    wall_time : float
        Seconds spent in the episode loop (env steps, policy calls, recording).
    extras : Mapping[str, Any]
        Free-form additions by a consumer (empty from :func:`rollout`).
    """

    agents: tuple[str, ...]
    sample_time: float
    t: np.ndarray
    theta: np.ndarray
    thetad: np.ndarray
    x_tip: np.ndarray
    y_tip: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    max_deflection: np.ndarray
    command: np.ndarray
    triggered: np.ndarray
    u: np.ndarray
    rewards: np.ndarray
    reward_terms: Mapping[str, np.ndarray]
    continuous_command: np.ndarray | None
    policy_held_command: np.ndarray | None
    profile_t: np.ndarray
    profiles: np.ndarray
    s: np.ndarray
    references: np.ndarray
    gauge: np.ndarray
    h_lo: np.ndarray
    h_hi: np.ndarray
    terminated: bool
    truncated: bool
    termination_reason: str | None
    termination_detail: str | None
    termination_agents: tuple[str, ...] = ()
    wall_time: float = 0.0
    extras: Mapping[str, Any] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        """Number of env steps ``T``."""
        return int(self.triggered.shape[0])

    @property
    def n_agents(self) -> int:
        """Number of agents ``N``."""
        return len(self.agents)

    @property
    def t_step(self) -> np.ndarray:
        """Start times of the steps, shape (T,): the time axis of the step arrays."""
        return self.t[:-1]

    @property
    def event_counts(self) -> np.ndarray:
        """Transmissions per agent and input over the episode, shape (N, 2) int."""
        return self.triggered.sum(axis=0)

    def constraint_margin(self) -> np.ndarray:
        """``min(h_hi - beta, beta + h_lo)`` per sample, agent and input, shape (T + 1, N, 2).

        Positive while the output constraint (8) holds.
        """
        return np.minimum(self.h_hi - self.beta, self.beta + self.h_lo)

    def tracking_error(self) -> np.ndarray:
        """``[|theta - a theta_d|, |x(l) - a l theta_d|]``, shape (T + 1, N, 2)."""
        ref = self.references
        return np.stack([np.abs(self.theta - ref[:, 0]), np.abs(self.x_tip - ref[:, 1])], axis=-1)

    def settling_time(
        self, tol: float | np.ndarray, signal: np.ndarray | None = None
    ) -> np.ndarray:
        """First time after which ``|signal| <= tol`` for good, per agent and input.

        Parameters
        ----------
        tol : float or ndarray broadcastable to (N, 2)
            Tolerance (units of the signal).
        signal : ndarray, shape (T + 1, N, 2), optional
            Default :meth:`tracking_error`.

        Returns
        -------
        ndarray, shape (N, 2)
            Seconds; ``inf`` where the signal is outside the band at the last sample.
        """
        x = self.tracking_error() if signal is None else np.asarray(signal)
        return settling_time(self.t, x, tol)

    def events(self) -> dict[str, Any]:
        """:func:`event_statistics` of the recorded transmit flags."""
        return event_statistics(self.triggered, self.sample_time)


def settling_time(t: np.ndarray, error: np.ndarray, tol: float | np.ndarray) -> np.ndarray:
    """First time after which ``|error| <= tol`` for good, per column.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Sample times [s].
    error : ndarray, shape (K, ...)
        The signal at those times; NaN counts as outside the band.
    tol : float or ndarray broadcastable to ``error[0]``
        Band half-width (units of the error).

    Returns
    -------
    ndarray, shape ``error.shape[1:]``
        Seconds: 0 if never outside, the sample after the last excursion
        otherwise, ``inf`` where the error is outside at the last sample.
    """
    outside = ~(np.abs(np.asarray(error, dtype=float)) <= tol)
    K = outside.shape[0]
    rev = outside[::-1]
    last_out = np.where(rev.any(axis=0), K - 1 - np.argmax(rev, axis=0), -1)
    out = np.asarray(t, dtype=float)[np.minimum(last_out + 1, K - 1)]
    out = np.where(last_out >= K - 1, np.inf, out)
    return np.where(last_out < 0, 0.0, out)


def inter_event_times(triggered: np.ndarray, sample_time: float) -> list[list[np.ndarray]]:
    """Event times and the interval to the next event, per agent and input.

    Parameters
    ----------
    triggered : ndarray of bool, shape (T, N, 2)
        Transmit flags; step ``k`` starts at ``k * sample_time``.
    sample_time : float
        Sample period [s].

    Returns
    -------
    list (N) of list (2) of ndarray, shape (E_im - 1, 2)
        Rows ``[t_h, t_{h+1} - t_h]`` for consecutive events ``h`` of agent ``i``,
        input ``m`` (empty with fewer than two events).
    """
    trig = np.asarray(triggered, dtype=bool)
    out: list[list[np.ndarray]] = []
    for i in range(trig.shape[1]):
        row = []
        for m in range(trig.shape[2]):
            tk = np.flatnonzero(trig[:, i, m]) * float(sample_time)
            row.append(
                np.stack([tk[:-1], np.diff(tk)], axis=1) if tk.size >= 2 else np.zeros((0, 2))
            )
        out.append(row)
    return out


def event_statistics(triggered: np.ndarray, dt: float) -> dict[str, Any]:
    """Event counts, rates and inter-event statistics of transmit flags.

    Parameters
    ----------
    triggered : ndarray of bool, shape (T, N, 2)
        Transmit flags per sample, agent and input.
    dt : float
        Sample period [s].

    Returns
    -------
    dict
        ``counts`` (N, 2) int: events per agent and input;
        ``rate`` (N, 2): events / samples;
        ``max_rate`` (2,): the largest rate over agents per input;
        ``min_interval``, ``mean_interval`` (N, 2) [s]: minimum and mean time
        between consecutive events (``inf`` / ``nan`` with fewer than 2 events);
        ``histogram`` (N, 2, G) int: counts of inter-event gaps of ``g`` samples
        in bin ``g - 1``, for ``g = 1..G - 1``, and the last bin counts every
        gap of ``G`` samples or more (``G = 20``);
        ``one_sample_share`` (N, 2): share of the gaps that are one sample (the
        discrete trace of chattering; ``nan`` without gaps);
        ``one_sample_share_total`` (2,): the same over all agents, per input;
        ``n_samples``: ``T``.
    """
    trig = np.asarray(triggered, dtype=bool)
    if trig.ndim != 3 or trig.shape[2] != 2:
        raise ValueError(f"triggered must have shape (T, N, 2), got {trig.shape}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    T, N, _ = trig.shape
    G = 20
    counts = trig.sum(axis=0)
    min_int = np.full((N, 2), np.inf)
    mean_int = np.full((N, 2), np.nan)
    hist = np.zeros((N, 2, G), dtype=np.int64)
    share = np.full((N, 2), np.nan)
    ones = np.zeros(2, dtype=np.int64)
    gaps_total = np.zeros(2, dtype=np.int64)
    intervals = inter_event_times(trig, 1.0)  # gaps in samples
    for i in range(N):
        for m in range(2):
            gaps = np.rint(intervals[i][m][:, 1]).astype(np.int64)
            if gaps.size == 0:
                continue
            min_int[i, m] = gaps.min() * dt
            mean_int[i, m] = gaps.mean() * dt
            hist[i, m] = np.bincount(np.minimum(gaps, G) - 1, minlength=G)
            n1 = int(np.count_nonzero(gaps == 1))
            share[i, m] = n1 / gaps.size
            ones[m] += n1
            gaps_total[m] += gaps.size
    with np.errstate(invalid="ignore", divide="ignore"):
        share_total = np.where(gaps_total > 0, ones / np.maximum(gaps_total, 1), np.nan)
    rate = counts / max(T, 1)
    return {
        "counts": counts,
        "rate": rate,
        "max_rate": rate.max(axis=0) if N else np.zeros(2),
        "min_interval": min_int,
        "mean_interval": mean_int,
        "histogram": hist,
        "histogram_bins": np.arange(1, G + 1),
        "one_sample_share": share,
        "one_sample_share_total": share_total,
        "n_samples": T,
    }
