"""Record one episode of any policy on ``flexmas_v0``: :func:`rollout` -> :class:`Trajectory`.

A *policy* is a callable ``observations (dict agent -> obs) -> actions (dict
agent -> action)``, optionally with ``reset(seed)`` (called after
``env.reset``) and ``continuous_command`` / ``held_command`` attributes
(``(N, 2)`` raw commands, as :class:`flexmas_env.reference.PaperETCController`
has), which are recorded when present.

A policy that acts on a batch (:func:`is_batched_policy`, as ``PaperETCController``)
runs on the env's arrays instead (``reset_arrays``, ``step_arrays``: one copy, no
per-agent dicts): ``reset_batch(1, seeds=[seed])`` (or ``reset_batch(1)``) after the
reset, ``act`` at every step; its ``(1, N, 2)`` commands are recorded as ``(N, 2)``. The
records are the dict path's bit for bit (the same engine steps, the same numbers
copied), at a fraction of the cost. Dict-only policies, and envs whose ``reset`` /
``step`` are not those of their array interface (:func:`drives_arrays`), keep the dicts.

The recorded arrays and their time indexing: :mod:`flexmas_env.analysis.trajectory`
(:class:`Trajectory`, exported here too, with its statistics functions).

Everything is preallocated for ``env.max_cycles`` steps and trimmed to the
steps actually taken (termination ends an episode early). Per step the
recorder only copies (the observations, the beam's nodal deflections, the
info entries); unscaling, ``max_s |y|`` and the profiles are computed once
after the loop (the recording adds about 0.25 s to a 20000-step paper run on the
dicts, 0.15 s on the arrays: ``docs/performance.md``).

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
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from flexmas_env.analysis.trajectory import Trajectory
from flexmas_env.core.engine import TERMINATION_REASONS
from flexmas_env.core.reward import REWARD_TERMS  # the env's info keys
from flexmas_env.validation import readonly as _readonly

__all__ = [
    "rollout",
    "rollout_batch",
    "rollout_batch_iter",
    "is_batched_policy",
    "drives_arrays",
    "Policy",
]

#: Raw observation entries copied into the state arrays, by name.
_STATE_ENTRIES = ("theta", "thetad", "x_tip", "y_tip", "alpha1", "alpha2", "beta1", "beta2")

Policy = Callable[[Mapping[str, np.ndarray]], Mapping[str, np.ndarray]]


class Ending(NamedTuple):
    """How an episode ended (the fields of the same names of :class:`Trajectory`).

    Attributes
    ----------
    terminated, truncated : bool
    reason : str or None
        The termination reason's name (None without a termination).
    detail : str or None
        The env's sentence on it (``termination_message``).
    culprits : tuple of str
        The agents that caused it.
    """

    terminated: bool
    truncated: bool
    reason: str | None
    detail: str | None
    culprits: tuple[str, ...]


#: The ending of an episode that is still running (or stopped at the horizon of the buffers).
_RUNNING = Ending(False, False, None, None, ())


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
    ending: Ending,
    wall: float,
    extras: Mapping[str, Any] | None = None,
) -> Trajectory:
    """One :class:`Trajectory` of ``n`` steps from the recorded arrays of one episode.

    ``state32`` (n + 1, N, 8) float32: the scaled observation entries of
    :data:`_STATE_ENTRIES`; ``maxdef`` (n + 1, N); ``profiles`` (P, N, n_nodes);
    ``rec`` (n, N, 6 + terms + 1) float64: u, command, triggered, the reward terms,
    the reward; ``cont`` / ``held`` (n, N, 2) or None; ``ending`` how it ended. Both
    recorders end here, so their trajectories are built by the same arithmetic.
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
        terminated=bool(ending.terminated),
        truncated=bool(ending.truncated),
        termination_reason=ending.reason,
        termination_detail=ending.detail,
        termination_agents=ending.culprits,
        wall_time=float(wall),
        extras=dict(extras or {}),
    )


def _terms_getter(keys: Sequence[str]) -> Callable[[Mapping[str, Any]], tuple[Any, ...]]:
    """``mapping -> (mapping[key] for key in keys)`` as a tuple, in one C call."""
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
    policy : callable or batched policy
        ``observations -> actions``; ``policy.reset(seed)`` is called after
        ``env.reset(seed=seed)`` if it exists. A batched policy (:func:`is_batched_policy`)
        on an env with the array interface (:func:`drives_arrays`) runs on the arrays
        (the module docstring): ``policy.reset_batch(1, seeds=[seed])`` (or
        ``reset_batch(1)``) after ``env.reset_arrays(seed=seed)``, then ``policy.act``;
        the policy is left in its batched state (``B = 1``).
    seed : int, optional
        Passed to ``env.reset`` and ``policy.reset`` (``reset_batch``).
    profile_every : int
        Record the deflection profiles every this many samples (>= 1).

    Returns
    -------
    Trajectory
        The same on either path, bit for bit.
    """
    profile_every = _check_profile_every(profile_every)
    st = _static(env)
    rec = _EpisodeRecorder(env, st, policy)
    if is_batched_policy(policy) and drives_arrays(env):
        return _rollout_arrays(env, policy, seed, rec, st, profile_every)
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(seed)
    rec.start(obs)
    ending = _RUNNING
    k = 0
    a0 = st["agents"][0]
    t0 = time.perf_counter()
    while env.agents:
        actions = policy(obs)
        rec.policy_state(k, policy)
        obs, rewards, terms, truncs, infos = env.step(actions)
        rec.step(k, infos, rewards)
        k += 1
        rec.state(k, obs)
        if terms[a0] or truncs[a0]:
            ending = _ending(env, infos[a0], bool(terms[a0]), bool(truncs[a0]))
            break
    return rec.trajectory(st, k, profile_every, ending, time.perf_counter() - t0)


def _rollout_arrays(
    env: Any,
    policy: Any,
    seed: int | None,
    rec: _EpisodeRecorder,
    st: Mapping[str, Any],
    profile_every: int,
) -> Trajectory:
    """:func:`rollout`'s loop on the env's arrays (one copy) with a batched policy."""
    obs, _ = env.reset_arrays(seed=seed)
    _reset_batch(policy, [seed])
    rec.start(obs)
    act, step = policy.act, env.step_arrays
    k = 0
    t0 = time.perf_counter()
    while True:  # the env truncates at max_cycles
        actions = act(obs)
        rec.policy_state(k, policy)
        obs, rew, term, trunc, infos = step(actions)
        rec.step_and_state_arrays(k, infos, rew, obs)
        k += 1
        if term[0] or trunc[0]:
            break
    last = {key: infos[key][0] for key in ("termination_agents", "termination_reason")}
    ending = _ending(env, last, bool(term[0]), bool(trunc[0]))
    return rec.trajectory(st, k, profile_every, ending, time.perf_counter() - t0)


def drives_arrays(env: Any) -> bool:
    """Whether :func:`rollout` can drive ``env`` through its array interface: a single-copy
    front (``FlexMASParallelEnv``) whose ``reset_arrays`` / ``step_arrays`` come from the
    class of its ``reset`` / ``step``. Not a batched front (``num_envs``: see
    :func:`rollout_batch`), a wrapper reaching the arrays through ``__getattr__``, or a
    subclass or instance replacing ``reset`` or ``step`` alone (the dicts see its change)."""
    if hasattr(env, "num_envs"):
        return False
    cls, own = type(env), getattr(env, "__dict__", {})
    for dict_api, array_api in (("reset", "reset_arrays"), ("step", "step_arrays")):
        if dict_api in own or array_api in own:
            return False
        owner = _defined_by(cls, array_api)
        if owner is None or _defined_by(cls, dict_api) is not owner:
            return False
    return True


def _defined_by(cls: type, name: str) -> type | None:
    """The first class of ``cls``'s MRO that defines ``name`` (None: none does)."""
    return next((c for c in cls.__mro__ if name in vars(c)), None)


def _ending(env: Any, info: Mapping[str, Any], terminated: bool, truncated: bool) -> Ending:
    """The :class:`Ending` of a single env's last step (``info``: agent 1's infos)."""
    if not terminated:
        return Ending(terminated, truncated, None, None, ())
    mask = info["termination_agents"]
    culprits = tuple(a for a, c in zip(env.possible_agents, mask, strict=True) if c)
    reason = _reason_name(info["termination_reason"])
    detail = getattr(env, "termination_message", None)
    return Ending(terminated, truncated, reason, detail, culprits)


#: The reward terms in the order :func:`_record_step` writes them (the env's, checked).
_RECORDED_TERMS = ("cost_alpha1", "cost_alpha2", "cost_vibration", "cost_triggers")


@njit(cache=True)
def _record_step(
    k: int,
    steps: np.ndarray,
    u: np.ndarray,
    command: np.ndarray,
    triggered: np.ndarray,
    cost_alpha1: np.ndarray,
    cost_alpha2: np.ndarray,
    cost_vibration: np.ndarray,
    cost_triggers: np.ndarray,
    rew: np.ndarray,
    obs_buf: np.ndarray,
    obs: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    n_nodes: int,
) -> None:
    """One step of the array path into the recorder's buffers, in one compiled call.

    What :meth:`_EpisodeRecorder.step_arrays` and :meth:`_EpisodeRecorder.state_arrays`
    copy, as plain copies (the same numbers; ``triggered`` as 0.0 / 1.0 and
    ``cost_triggers`` as float, as NumPy's assignment converts them): step ``k``'s infos
    ``(1, N, .)`` and rewards ``(1, N)`` into ``steps[k]`` (the layout of
    :attr:`_EpisodeRecorder.steps`), the next observation ``(1, N, D)`` into
    ``obs_buf[k + 1]``, and the deflection at nodes ``1..n_nodes-1`` of the simulator's
    state ``z`` ``(N, 1, S)`` into ``y[k + 1, :, 1:]``. About a dozen NumPy assignments
    a step cost more than this call (``docs/performance.md``).
    """
    N = steps.shape[1]
    for i in range(N):
        row = steps[k, i]
        for m in range(2):
            row[m] = u[0, i, m]
            row[2 + m] = command[0, i, m]
            row[4 + m] = np.float64(triggered[0, i, m])
        row[6] = cost_alpha1[0, i]
        row[7] = cost_alpha2[0, i]
        row[8] = cost_vibration[0, i]
        row[9] = np.float64(cost_triggers[0, i])
        row[10] = rew[0, i]
        for j in range(obs.shape[2]):
            obs_buf[k + 1, i, j] = obs[0, i, j]
        for j in range(1, n_nodes):
            y[k + 1, i, j] = z[i, 0, j]


class _EpisodeRecorder:
    """The buffers of one single-env episode, preallocated for ``env.max_cycles`` steps.

    Per step only copies are made (the observations, the beam's nodes, the info
    entries as one flat row of Python numbers converted by NumPy in one assignment);
    everything derived (unscaling, ``max |y|``, profiles) is computed once by
    :meth:`trajectory`.
    """

    def __init__(self, env: Any, st: Mapping[str, Any], policy: Any) -> None:
        self.env = env
        self.agents = agents = st["agents"]
        N, T = len(agents), int(env.max_cycles)
        n_terms = len(REWARD_TERMS)
        self.obs = np.empty((T + 1, N, st["n_obs"]), dtype=np.float32)
        # per step: u (2), command (2), triggered (2), the reward terms, the reward
        self.steps = np.empty((T, N, 6 + n_terms + 1))
        self._flat = self.steps.reshape(T, -1)
        self._terms_of = _terms_getter(REWARD_TERMS)
        self._per_agent = _terms_getter(agents)  # mapping -> its values in agent order
        self._arrays_of = _terms_getter(("u", "command", "triggered"))
        self.cont = np.empty((T, N, 2)) if hasattr(policy, "continuous_command") else None
        self.held = np.empty((T, N, 2)) if hasattr(policy, "held_command") else None
        # the array path: the same rows, written through views (T, N, ...) of them
        steps = self.steps
        self._u, self._cmd, self._trig = steps[..., 0:2], steps[..., 2:4], steps[..., 4:6]
        self._term_cols = tuple(steps[..., 6 + j] for j in range(n_terms))
        self._rew = steps[..., 6 + n_terms]

    def start(self, obs: Mapping[str, np.ndarray] | np.ndarray) -> None:
        """After the reset: the grid, the deflection source, the first state (the dict of
        observations, or the array path's ``(1, N, D)``)."""
        env = self.env
        first = env.beam_profiles()
        self.s_grid = np.stack([np.asarray(first[a]["s"], dtype=float) for a in self.agents])
        n_nodes = self.n_nodes = self.s_grid.shape[1]
        # deflection at the grid nodes 1..n: from the simulator's state when there is one
        # (a view, cheap), else from env.beam_profiles()
        sim = getattr(env, "simulator", None)
        if sim is not None and not (
            hasattr(sim, "z_nb") and np.shape(sim.z_nb)[1:] == (1, 2 * n_nodes)
        ):
            sim = None
        self.sim = sim
        self.y = np.zeros((self.obs.shape[0], len(self.agents), n_nodes))
        # the compiled copy knows the steps' layout of these terms and the state's rows
        self._compiled_record = sim is not None and REWARD_TERMS == _RECORDED_TERMS
        if isinstance(obs, np.ndarray):
            self.state_arrays(0, obs)
        else:
            self.state(0, obs)

    def state(self, k: int, observations: Mapping[str, np.ndarray]) -> None:
        """The observation and the deflection at sample ``k``."""
        self.obs[k] = self._per_agent(observations)
        self._deflection(k)

    def state_arrays(self, k: int, obs: np.ndarray) -> None:
        """:meth:`state` of the array path: observations ``(1, N, D)``."""
        self.obs[k] = obs
        self._deflection(k)

    def _deflection(self, k: int) -> None:
        """The beam's deflection at the grid nodes at sample ``k``."""
        if self.sim is not None:
            self.y[k, :, 1:] = self.sim.z_nb[:, 0, 1 : self.n_nodes]  # (N, n): a view
        else:
            bp = self.env.beam_profiles()
            self.y[k] = [bp[a]["y"] for a in self.agents]

    def policy_state(self, k: int, policy: Any) -> None:
        """The policy's ``continuous_command`` / ``held_command`` after its decision ``k``."""
        if self.cont is not None:
            self.cont[k] = policy.continuous_command
        if self.held is not None:
            self.held[k] = policy.held_command

    def step(self, k: int, infos: Mapping[str, Any], rewards: Mapping[str, float]) -> None:
        """The infos and rewards of step ``k``."""
        vals: list[Any] = []
        terms_of, arrays_of = self._terms_of, self._arrays_of
        per_agent = self._per_agent
        for inf, r in zip(per_agent(infos), per_agent(rewards), strict=True):
            u, command, triggered = arrays_of(inf)
            vals += u
            vals += command
            vals += triggered
            vals += terms_of(inf)
            vals.append(r)
        self._flat[k] = vals

    def step_arrays(self, k: int, infos: Mapping[str, np.ndarray], rew: np.ndarray) -> None:
        """:meth:`step` of the array path: the info arrays and rewards ``(1, N, ...)``."""
        self._u[k] = infos["u"]
        self._cmd[k] = infos["command"]
        self._trig[k] = infos["triggered"]
        for col, key in zip(self._term_cols, REWARD_TERMS, strict=True):
            col[k] = infos[key]
        self._rew[k] = rew

    def step_and_state_arrays(
        self, k: int, infos: Mapping[str, np.ndarray], rew: np.ndarray, obs: np.ndarray
    ) -> None:
        """:meth:`step_arrays` of step ``k``, then :meth:`state_arrays` of sample ``k + 1``:
        in one compiled call (:func:`_record_step`) where the layout allows it."""
        sim = self.sim
        if self._compiled_record and sim is not None:
            _record_step(
                k, self.steps, infos["u"], infos["command"], infos["triggered"],
                infos["cost_alpha1"], infos["cost_alpha2"], infos["cost_vibration"],
                infos["cost_triggers"], rew, self.obs, obs, self.y, sim.z_nb,
                self.n_nodes,
            )  # fmt: skip
        else:
            self.step_arrays(k, infos, rew)
            self.state_arrays(k + 1, obs)

    def trajectory(
        self,
        st: Mapping[str, Any],
        k: int,
        profile_every: int,
        ending: Ending,
        wall: float,
    ) -> Trajectory:
        """The :class:`Trajectory` of the ``k`` steps taken (``ending`` from :func:`_ending`)."""
        y = self.y[: k + 1]
        return _trajectory(
            st,
            n=k,
            state32=self.obs[: k + 1, :, st["cols"]],
            maxdef=np.abs(y).max(axis=2),
            profiles=y[np.arange(0, k + 1, profile_every)],
            profile_every=profile_every,
            s_grid=self.s_grid,
            rec=self.steps[:k],
            cont=None if self.cont is None else self.cont[:k],
            held=None if self.held is None else self.held[:k],
            ending=ending,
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
    params: Mapping[str, inspect.Parameter]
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
    _check_batch(venv, policy, seeds)
    st = _static(venv)
    rec = _BatchRecorder(venv, st, policy, profile_every)
    obs, _ = venv.reset_arrays(seed=seeds)
    _reset_batch(policy, seeds)
    rec.state(0, obs)
    T = rec.T
    t0 = time.perf_counter()
    k = 0
    while k < T and rec.active.any():
        act = np.asarray(policy.act(obs))
        rec.policy_state(k, policy)
        if not rec.active.all():
            act = act.astype(np.float32, copy=True)
            act[~rec.active] = _IDLE_ACTION
        obs, rew, term, trunc, infos = venv.step_arrays(act)
        rec.step(k, infos, rew)
        k += 1
        rec.state(k, obs)
        rec.ends(k, term, trunc, infos)
    wall = (time.perf_counter() - t0) / rec.B
    for b in range(rec.B):
        yield rec.trajectory(st, b, wall)


def _check_batch(venv: Any, policy: Any, seeds: Sequence[int | None]) -> None:
    """ValueError / TypeError unless one seed per copy, ``next_step`` autoreset and a
    batched policy."""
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


class _BatchRecorder:
    """The buffers of ``B`` episodes on a vector env, time-major, and their endings.

    Each step writes whole contiguous blocks (the layouts the env hands out: the
    infos (B, N, ...), the state (N, B, ...)); the per-copy arrays are cut by
    :meth:`trajectory`. A copy's recording stops at its episode's end (``active``).
    """

    def __init__(self, venv: Any, st: Mapping[str, Any], policy: Any, profile_every: int) -> None:
        self.venv = venv
        self.agents = agents = st["agents"]
        self.B, N, T = int(venv.num_envs), len(agents), int(venv.max_cycles)
        B = self.B
        self.T = T
        self.profile_every = profile_every
        self.cols = st["cols"]
        self.sim = venv.simulator
        self.s_grid = np.asarray(self.sim.grid, dtype=float).copy()  # (N, n + 1)
        n_nodes = self.n_nodes = self.s_grid.shape[1]
        self.n_terms = n_terms = len(REWARD_TERMS)
        P = T // profile_every + 1
        self.state_rec = np.empty((T + 1, B, N, len(self.cols)), dtype=np.float32)
        self.maxdef_nb = np.empty((T + 1, N, B))
        self.prof_nb = np.zeros((P, N, B, n_nodes))
        self.u = np.empty((T, B, N, 2))
        self.cmd = np.empty((T, B, N, 2))
        self.trig = np.empty((T, B, N, 2), dtype=bool)
        self.terms = np.empty((T, n_terms, B, N))
        self.rew = np.empty((T, B, N))
        self.cont = np.empty((T, B, N, 2)) if hasattr(policy, "continuous_command") else None
        self.held = np.empty((T, B, N, 2)) if hasattr(policy, "held_command") else None
        self.active = np.ones(B, dtype=bool)
        self.length = np.full(B, T, dtype=np.int64)
        self.terminated = np.zeros(B, dtype=bool)
        self.truncated = np.zeros(B, dtype=bool)
        self.reasons: list[str | None] = [None] * B
        self.details: list[str | None] = [None] * B
        self.culprits: list[tuple[str, ...]] = [()] * B

    def state(self, k: int, obs: np.ndarray) -> None:
        """The observation entries, ``max |y|`` and (every ``profile_every``) the profiles."""
        np.take(obs, self.cols, axis=2, out=self.state_rec[k])
        y = self.sim.z_nb[:, :, 1 : self.n_nodes]  # (N, B, n): a view of the state
        np.abs(y).max(axis=2, out=self.maxdef_nb[k])
        if k % self.profile_every == 0:
            self.prof_nb[k // self.profile_every, :, :, 1:] = y

    def policy_state(self, k: int, policy: Any) -> None:
        """The policy's batched ``continuous_command`` / ``held_command`` after decision ``k``."""
        if self.cont is not None:
            self.cont[k] = policy.continuous_command
        if self.held is not None:
            self.held[k] = policy.held_command

    def step(self, k: int, infos: Mapping[str, np.ndarray], rew: np.ndarray) -> None:
        """The info arrays and rewards of step ``k``."""
        self.u[k] = infos["u"]
        self.cmd[k] = infos["command"]
        self.trig[k] = infos["triggered"]
        for j, key in enumerate(REWARD_TERMS):
            self.terms[k, j] = infos[key]
        self.rew[k] = rew

    def ends(
        self, k: int, term: np.ndarray, trunc: np.ndarray, infos: Mapping[str, np.ndarray]
    ) -> None:
        """Record the endings of the active copies that ended at step ``k``."""
        done = self.active & (term | trunc)
        if not done.any():
            return
        for b in np.flatnonzero(done):
            self.length[b] = k
            self.terminated[b] = bool(term[b])
            self.truncated[b] = bool(trunc[b])
            if term[b]:
                self.reasons[b] = _reason_name(infos["termination_reason"][b])
                self.details[b] = self.venv.termination_message(int(b))
                mask = infos["termination_agents"][b]
                self.culprits[b] = tuple(a for a, c in zip(self.agents, mask, strict=True) if c)
        self.active &= ~done

    def trajectory(self, st: Mapping[str, Any], b: int, wall: float) -> Trajectory:
        """Copy ``b``'s :class:`Trajectory` (its recorded steps, the single recorder's layout)."""
        n, N, n_terms = int(self.length[b]), len(self.agents), self.n_terms
        rec = np.empty((n, N, 6 + n_terms + 1))
        rec[..., 0:2] = self.u[:n, b]
        rec[..., 2:4] = self.cmd[:n, b]
        rec[..., 4:6] = self.trig[:n, b]
        rec[..., 6 : 6 + n_terms] = self.terms[:n, :, b].transpose(0, 2, 1)
        rec[..., 6 + n_terms] = self.rew[:n, b]
        pe = self.profile_every
        return _trajectory(
            st,
            n=n,
            state32=self.state_rec[: n + 1, b],
            maxdef=self.maxdef_nb[: n + 1, :, b],
            profiles=self.prof_nb[: n // pe + 1, :, b],
            profile_every=pe,
            s_grid=self.s_grid,
            rec=rec,
            cont=None if self.cont is None else self.cont[:n, b],
            held=None if self.held is None else self.held[:n, b],
            ending=Ending(
                bool(self.terminated[b]),
                bool(self.truncated[b]),
                self.reasons[b],
                self.details[b],
                self.culprits[b],
            ),
            wall=wall,
            extras={"batch_size": self.B, "copy": b},
        )
