"""Record one episode of any policy on ``flexmas_v0``: :func:`rollout` -> :class:`Trajectory`.

A *policy* is a callable ``observations (dict agent -> obs) -> actions (dict
agent -> action)``, optionally with ``reset(seed)`` (called after
``env.reset``) and ``continuous_command`` / ``held_command`` attributes
(``(N, 2)`` raw commands, as :class:`flexmas_env.reference.PaperETCController`
has), which are recorded when present.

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

Everything is preallocated for ``env.max_cycles`` steps and trimmed to the
steps actually taken (termination ends an episode early). Per step the
recorder only copies (the observations, the beam's nodal deflections, the
info entries); unscaling, ``max_s |y|`` and the profiles are computed once
after the loop (the recording adds about 0.5 s to a 20000-step paper run).

Batched recording
-----------------
:func:`rollout_batch` records ``B`` episodes at once on a vector env
(:func:`flexmas_env.vector_env`, ``autoreset_mode="next_step"``), one per copy,
with a policy that acts on a batch (``act(obs (B, N, D)) -> (B, N, 4)`` and
``reset_batch(B)``, :func:`is_batched_policy`). It returns the same
:class:`Trajectory` objects as :func:`rollout` (both end in one builder), so
everything computed from them is unchanged: for an open-loop policy copy ``k``
equals ``rollout(parallel_env(...), ..., seed=seeds[k])`` bit for bit; in closed
loop the batched matrix products may differ in the last bits, which the
feedback carries on (``docs/evaluation.md`` quotes the measured tolerance).
Memory: the buffers are time-major ``(T + 1, B, N, ...)``, about 18 MB per copy
for a 20000-step episode of 6 agents, plus the trajectories (about 23 MB each).
"""

from __future__ import annotations

import inspect
import operator
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexmas_env.engine import TERMINATION_REASONS
from flexmas_env.reward import REWARD_TERMS  # the env's info keys

__all__ = [
    "Trajectory",
    "rollout",
    "rollout_batch",
    "rollout_batch_iter",
    "is_batched_policy",
    "event_statistics",
    "inter_event_times",
    "settling_time",
    "Policy",
]

#: Raw observation entries copied into the state arrays, by name.
_STATE_ENTRIES = ("theta", "thetad", "x_tip", "y_tip", "alpha1", "alpha2", "beta1", "beta2")

Policy = Callable[[Mapping[str, np.ndarray]], Mapping[str, np.ndarray]]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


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
        The unweighted terms of :data:`flexmas_env.reward.REWARD_TERMS`.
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


def _check_profile_every(profile_every: Any) -> int:
    if isinstance(profile_every, bool) or int(profile_every) != profile_every or profile_every < 1:
        raise ValueError(f"profile_every must be an integer >= 1, got {profile_every!r}")
    return int(profile_every)


def _static(env: Any) -> dict[str, Any]:
    """What the recorders read of an env (single or vector) once per episode."""
    names = tuple(env.observation_names)
    scale = np.asarray(env.observation_scale, dtype=np.float64)
    cols = np.array([names.index(nm) for nm in _STATE_ENTRIES])
    sc = env.scenario
    gauge = np.asarray(sc.graph.gauge, dtype=float)
    lengths = np.array([p.l for p in sc.manipulators], dtype=float)
    return {
        "agents": tuple(env.possible_agents),
        "sample_time": float(env.sample_time),
        "cols": cols,
        "col_scale": scale[cols],
        "n_obs": len(names),
        "gauge": gauge,
        "refs": np.stack([gauge * sc.theta_d, gauge * lengths * sc.theta_d], axis=1),
        "h_lo": np.array(sc.h_lo, dtype=float),
        "h_hi": np.array(sc.h_hi, dtype=float),
    }


def _trajectory(
    st: Mapping[str, Any],
    *,
    n: int,
    state32: np.ndarray,
    maxdef: np.ndarray,
    profiles: np.ndarray,
    profile_every: int,
    s_grid: np.ndarray,
    rec: np.ndarray,
    cont: np.ndarray | None,
    held: np.ndarray | None,
    terminated: bool,
    truncated: bool,
    reason: str | None,
    detail: str | None,
    culprits: tuple[str, ...],
    wall: float,
    extras: Mapping[str, Any] | None = None,
) -> Trajectory:
    """One :class:`Trajectory` of ``n`` steps from the recorded arrays of one episode.

    ``state32`` (n + 1, N, 8) float32: the scaled observation entries of
    :data:`_STATE_ENTRIES`; ``maxdef`` (n + 1, N); ``profiles`` (P, N, n_nodes);
    ``rec`` (n, N, 6 + terms + 1) float64: u, command, triggered, the reward terms,
    the reward; ``cont`` / ``held`` (n, N, 2) or None. Both recorders end here, so
    their trajectories are built by the same arithmetic.
    """
    state = state32 * st["col_scale"]  # raw, float64
    prof_idx = np.arange(0, n + 1, profile_every)
    profile_t = prof_idx * st["sample_time"]
    E = {nm: j for j, nm in enumerate(_STATE_ENTRIES)}
    n_terms = len(REWARD_TERMS)
    terms_out = {nm: _readonly(rec[:, :, 6 + j].copy()) for j, nm in enumerate(REWARD_TERMS)}
    return Trajectory(
        agents=st["agents"],
        sample_time=st["sample_time"],
        t=_readonly(np.arange(n + 1) * st["sample_time"]),
        theta=_readonly(state[:, :, E["theta"]].copy()),
        thetad=_readonly(state[:, :, E["thetad"]].copy()),
        x_tip=_readonly(state[:, :, E["x_tip"]].copy()),
        y_tip=_readonly(state[:, :, E["y_tip"]].copy()),
        alpha=_readonly(state[:, :, [E["alpha1"], E["alpha2"]]].copy()),
        beta=_readonly(state[:, :, [E["beta1"], E["beta2"]]].copy()),
        max_deflection=_readonly(np.ascontiguousarray(maxdef)),
        command=_readonly(rec[:, :, 2:4].copy()),
        triggered=_readonly(rec[:, :, 4:6] > 0.5),
        u=_readonly(rec[:, :, 0:2].copy()),
        rewards=_readonly(rec[:, :, 6 + n_terms].copy()),
        reward_terms=terms_out,
        continuous_command=None if cont is None else _readonly(cont.copy()),
        policy_held_command=None if held is None else _readonly(held.copy()),
        profile_t=_readonly(profile_t),
        profiles=_readonly(np.ascontiguousarray(profiles)),
        s=_readonly(s_grid.copy()),
        references=_readonly(st["refs"].copy()),
        gauge=_readonly(st["gauge"].copy()),
        h_lo=_readonly(st["h_lo"].copy()),
        h_hi=_readonly(st["h_hi"].copy()),
        terminated=bool(terminated),
        truncated=bool(truncated),
        termination_reason=reason,
        termination_detail=detail,
        termination_agents=culprits,
        wall_time=float(wall),
        extras=dict(extras or {}),
    )


def _terms_getter(keys: Sequence[str]) -> Callable[[Mapping[str, Any]], tuple[Any, ...]]:
    """``info -> (info[key] for key in keys)`` as a tuple, in one C call."""
    get = operator.itemgetter(*keys)
    if len(keys) == 1:
        return lambda info: (get(info),)
    return get


def _reason_name(code: Any) -> str | None:
    """The name of a termination code; ``"none"`` is None."""
    name = TERMINATION_REASONS[int(code)]
    return None if name == "none" else name


def rollout(
    env: Any,
    policy: Policy,
    seed: int | None = None,
    profile_every: int = 10,
) -> Trajectory:
    """Run one episode of ``policy`` on ``env`` and record it.

    Parameters
    ----------
    env : FlexMASParallelEnv
        The ``flexmas_v0`` parallel env (``observation_names``,
        ``unscale_observation``, ``max_cycles``, ``sample_time``, ``scenario``,
        ``beam_profiles()``).
    policy : callable
        ``observations -> actions``; ``policy.reset(seed)`` is called after
        ``env.reset(seed=seed)`` if it exists.
    seed : int, optional
        Passed to ``env.reset`` and ``policy.reset``.
    profile_every : int
        Record the deflection profiles every this many samples (>= 1).

    Returns
    -------
    Trajectory
    """
    profile_every = _check_profile_every(profile_every)
    st = _static(env)
    agents = st["agents"]
    N = len(agents)
    T = int(env.max_cycles)
    n_obs = st["n_obs"]

    has_cont = hasattr(policy, "continuous_command")
    has_held = hasattr(policy, "held_command")

    # ------------------------------------------------------------ buffers
    # Per step only copies are made (observations, the beam nodes, the info entries);
    # everything derived (unscaling, max |y|, profiles) is computed once after the loop.
    obs_rec = np.empty((T + 1, N, n_obs), dtype=np.float32)
    n_terms = len(REWARD_TERMS)
    # per step: u (2), command (2), triggered (2), the reward terms, the reward
    step_rec = np.empty((T, N, 6 + n_terms + 1))
    step_flat = step_rec.reshape(T, -1)
    terms_of = _terms_getter(REWARD_TERMS)
    cont = np.empty((T, N, 2)) if has_cont else None
    held = np.empty((T, N, 2)) if has_held else None

    obs, infos = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(seed)
    first = env.beam_profiles()
    s_grid = np.stack([np.asarray(first[a]["s"], dtype=float) for a in agents])
    n_nodes = s_grid.shape[1]
    # deflection at the grid nodes 1..n: from the simulator's state when there is one
    # (a view, cheap), else from env.beam_profiles()
    sim = getattr(env, "simulator", None)
    if sim is not None and not (
        hasattr(sim, "z_nb") and np.shape(sim.z_nb)[1:] == (1, 2 * n_nodes)
    ):
        sim = None
    y_rec = np.zeros((T + 1, N, n_nodes))

    def record(k: int, observations: Mapping[str, np.ndarray]) -> None:
        obs_rec[k] = [observations[a] for a in agents]
        if sim is not None:
            y_rec[k, :, 1:] = sim.z_nb[:, 0, 1:n_nodes]  # (N, n): a view of the state
        else:
            bp = env.beam_profiles()
            y_rec[k] = [bp[a]["y"] for a in agents]

    record(0, obs)
    reason = detail = None
    culprits: tuple[str, ...] = ()
    terminated = truncated = False
    k = 0
    a0 = agents[0]
    t0 = time.perf_counter()
    while env.agents:
        actions = policy(obs)
        if has_cont:
            cont[k] = policy.continuous_command  # type: ignore[index, attr-defined]
        if has_held:
            held[k] = policy.held_command  # type: ignore[index, attr-defined]
        obs, rewards, terms, truncs, infos = env.step(actions)
        # one flat row of Python numbers per step, converted by NumPy in one assignment
        vals: list[Any] = []
        put = vals.extend
        for a in agents:
            inf = infos[a]
            put(inf["u"])
            put(inf["command"])
            put(inf["triggered"])
            put(terms_of(inf))
            vals.append(rewards[a])
        step_flat[k] = vals
        k += 1
        record(k, obs)
        if terms[a0] or truncs[a0]:
            terminated, truncated = bool(terms[a0]), bool(truncs[a0])
            if terminated:
                inf = infos[a0]
                reason = _reason_name(inf["termination_reason"])
                detail = getattr(env, "termination_message", None)
                mask = inf["termination_agents"]
                culprits = tuple(a for a, c in zip(env.possible_agents, mask, strict=True) if c)
            break
    wall = time.perf_counter() - t0

    y = y_rec[: k + 1]
    return _trajectory(
        st,
        n=k,
        state32=obs_rec[: k + 1, :, st["cols"]],
        maxdef=np.abs(y).max(axis=2),
        profiles=y[np.arange(0, k + 1, profile_every)],
        profile_every=profile_every,
        s_grid=s_grid,
        rec=step_rec[:k],
        cont=None if cont is None else cont[:k],
        held=None if held is None else held[:k],
        terminated=terminated,
        truncated=truncated,
        reason=reason,
        detail=detail,
        culprits=culprits,
        wall=wall,
    )


# --------------------------------------------------------------------------------------
# batched recording
# --------------------------------------------------------------------------------------

#: The action of a copy whose episode has ended (its later steps are not recorded):
#: zero command, no transmission, so whatever the policy computes for it never reaches
#: the engine (which refuses NaN) and the copy cannot disturb the others.
_IDLE_ACTION = np.array([0.0, 0.0, -1.0, -1.0], dtype=np.float32)


def is_batched_policy(policy: Any) -> bool:
    """Whether ``policy`` acts on a batch: callable ``act`` and ``reset_batch`` attributes."""
    return callable(getattr(policy, "act", None)) and callable(getattr(policy, "reset_batch", None))


def _reset_batch(policy: Any, seeds: Sequence[int | None]) -> None:
    """``policy.reset_batch(B, seeds=...)`` if it takes the seeds, else ``reset_batch(B)``."""
    fn = policy.reset_batch
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):  # pragma: no cover - a builtin without a signature
        params = {}
    takes_seeds = "seeds" in params or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()
    )
    if takes_seeds:
        fn(len(seeds), seeds=list(seeds))
    else:
        fn(len(seeds))


def rollout_batch(
    venv: Any,
    policy: Any,
    seeds: Sequence[int | None],
    profile_every: int = 10,
) -> list[Trajectory]:
    """Run one episode per copy of a vector env with a batched policy; record each copy.

    Copy ``k`` plays the episode of ``parallel_env(...).reset(seed=seeds[k])`` (the
    vector env's seeding contract), and its :class:`Trajectory` is built exactly as
    :func:`rollout` builds that episode's (same fields, shapes and post-processing;
    for an open-loop policy the two are equal bit for bit). A copy that ends
    (termination) stops being recorded at that step; the others go on, so one batch
    holds episodes of different lengths. From then on the ended copy gets the idle
    action ``[0, 0, -1, -1]`` whatever the policy computes for it: the vector env
    restarts it (``autoreset_mode="next_step"``) and steps it alongside, unrecorded,
    until every copy has ended, and nothing of it reaches the other copies.

    Parameters
    ----------
    venv : FlexMASVectorEnv
        ``flexmas_env.vector_env(num_envs=len(seeds), autoreset_mode="next_step", ...)``.
        ``"same_step"`` is refused: it restarts an ending copy before its last state
        (the beam's deflection) can be read.
    policy : object
        ``policy.act(obs (B, N, D)) -> actions (B, N, 4)`` and ``policy.reset_batch(B)``
        (called after the reset, with ``seeds=`` if it accepts that keyword: one
        seed per copy); optional batched ``continuous_command`` / ``held_command``
        ``(B, N, 2)`` attributes are recorded as :func:`rollout` records them.
        :class:`flexmas_env.reference.PaperETCController` is such a policy.
    seeds : sequence of int or None
        One per copy, passed to ``venv.reset_arrays(seed=...)``.
    profile_every : int
        Record the deflection profiles every this many samples (>= 1).

    Returns
    -------
    list of Trajectory
        One per copy, in copy order. ``wall_time`` is the batch's loop time divided
        by ``B`` (each episode's share); ``extras`` holds ``batch_size`` and ``copy``.

    See Also
    --------
    rollout_batch_iter : the same, one trajectory at a time (less memory).
    """
    return list(rollout_batch_iter(venv, policy, seeds, profile_every))


def rollout_batch_iter(
    venv: Any,
    policy: Any,
    seeds: Sequence[int | None],
    profile_every: int = 10,
) -> Iterator[Trajectory]:
    """:func:`rollout_batch` as a generator: runs the whole batch, then yields copy by copy.

    Each :class:`Trajectory` is built when it is asked for, so a consumer that drops
    one before asking for the next holds the recording buffers and one trajectory.
    The arguments are checked when the iteration starts.
    """
    profile_every = _check_profile_every(profile_every)
    seeds = list(seeds)
    B = int(venv.num_envs)
    if len(seeds) != B:
        raise ValueError(f"rollout_batch: need {B} seeds (one per copy), got {len(seeds)}")
    mode = getattr(venv, "autoreset_mode", "next_step")
    if mode != "next_step":
        raise ValueError(
            f"rollout_batch: the vector env must use autoreset_mode='next_step', got {mode!r} "
            "(same_step restarts an ending copy before its last state is read)"
        )
    if not is_batched_policy(policy):
        raise TypeError(
            f"rollout_batch: the policy ({type(policy).__name__}) has no act(obs) and "
            "reset_batch(B); run it one copy at a time with rollout()"
        )
    st = _static(venv)
    agents = st["agents"]
    N = len(agents)
    T = int(venv.max_cycles)
    cols = st["cols"]
    n_terms = len(REWARD_TERMS)
    has_cont = hasattr(policy, "continuous_command")
    has_held = hasattr(policy, "held_command")
    sim = venv.simulator
    s_grid = np.asarray(sim.grid, dtype=float).copy()  # (N, n + 1)
    n_nodes = s_grid.shape[1]
    P = T // profile_every + 1

    # ------------------------------------------------------------ buffers, time-major
    # Each step writes whole contiguous blocks (the layouts the env hands out: the
    # infos (B, N, ...), the state (N, B, ...)); the per-copy arrays are cut at the end.
    state_rec = np.empty((T + 1, B, N, len(cols)), dtype=np.float32)
    maxdef_nb = np.empty((T + 1, N, B))
    prof_nb = np.zeros((P, N, B, n_nodes))
    u_rec = np.empty((T, B, N, 2))
    cmd_rec = np.empty((T, B, N, 2))
    trig_rec = np.empty((T, B, N, 2), dtype=bool)
    terms_rec = np.empty((T, n_terms, B, N))
    rew_rec = np.empty((T, B, N))
    cont = np.empty((T, B, N, 2)) if has_cont else None
    held = np.empty((T, B, N, 2)) if has_held else None

    def record(k: int, obs: np.ndarray) -> None:
        np.take(obs, cols, axis=2, out=state_rec[k])
        y = sim.z_nb[:, :, 1:n_nodes]  # (N, B, n): a view of the state
        np.abs(y).max(axis=2, out=maxdef_nb[k])
        if k % profile_every == 0:
            prof_nb[k // profile_every, :, :, 1:] = y

    obs, _ = venv.reset_arrays(seed=seeds)
    _reset_batch(policy, seeds)
    record(0, obs)
    active = np.ones(B, dtype=bool)
    length = np.full(B, T, dtype=np.int64)
    terminated = np.zeros(B, dtype=bool)
    truncated = np.zeros(B, dtype=bool)
    reasons: list[str | None] = [None] * B
    details: list[str | None] = [None] * B
    culprits: list[tuple[str, ...]] = [()] * B
    t0 = time.perf_counter()
    k = 0
    while k < T and active.any():
        act = np.asarray(policy.act(obs))
        if has_cont:
            cont[k] = policy.continuous_command
        if has_held:
            held[k] = policy.held_command
        if not active.all():
            act = act.astype(np.float32, copy=True)
            act[~active] = _IDLE_ACTION
        obs, rew, term, trunc, infos = venv.step_arrays(act)
        u_rec[k] = infos["u"]
        cmd_rec[k] = infos["command"]
        trig_rec[k] = infos["triggered"]
        for j, key in enumerate(REWARD_TERMS):
            terms_rec[k, j] = infos[key]
        rew_rec[k] = rew
        k += 1
        record(k, obs)
        done = active & (term | trunc)
        if done.any():
            for b in np.flatnonzero(done):
                length[b] = k
                terminated[b] = bool(term[b])
                truncated[b] = bool(trunc[b])
                if term[b]:
                    reasons[b] = _reason_name(infos["termination_reason"][b])
                    details[b] = venv.termination_message(int(b))
                    mask = infos["termination_agents"][b]
                    culprits[b] = tuple(a for a, c in zip(agents, mask, strict=True) if c)
            active &= ~done
    wall = (time.perf_counter() - t0) / B

    for b in range(B):
        n = int(length[b])
        rec = np.empty((n, N, 6 + n_terms + 1))  # the single recorder's step layout
        rec[..., 0:2] = u_rec[:n, b]
        rec[..., 2:4] = cmd_rec[:n, b]
        rec[..., 4:6] = trig_rec[:n, b]
        rec[..., 6 : 6 + n_terms] = terms_rec[:n, :, b].transpose(0, 2, 1)
        rec[..., 6 + n_terms] = rew_rec[:n, b]
        yield (
            _trajectory(
                st,
                n=n,
                state32=state_rec[: n + 1, b],
                maxdef=maxdef_nb[: n + 1, :, b],
                profiles=prof_nb[: n // profile_every + 1, :, b],
                profile_every=profile_every,
                s_grid=s_grid,
                rec=rec,
                cont=None if cont is None else cont[:n, b],
                held=None if held is None else held[:n, b],
                terminated=terminated[b],
                truncated=truncated[b],
                reason=reasons[b],
                detail=details[b],
                culprits=culprits[b],
                wall=wall,
                extras={"batch_size": B, "copy": b},
            )
        )
