"""The batched network engine: the only place where a ``flexmas_v0`` step happens.

:class:`NetworkEngine` runs ``B`` independent copies of one ``N``-agent network
on ``(B, N, ...)`` arrays, with no dicts and no agent names in its interface:

* :meth:`NetworkEngine.reset` restarts all copies or a masked subset (autoreset),
  each copy drawing its randomized start from its own generator;
* :meth:`NetworkEngine.step` takes actions ``(B, N, 4)`` and does trigger and
  hold, the ``frame_skip`` physics steps with the trapezoid integration of the
  cost rates, the observations ``(B, N, D)`` float32, the rewards ``(B, N)``
  (through :mod:`flexmas_env.core.reward`), the constraint margins (8), and the
  endings per copy; the infos are a fixed set of numeric arrays
  (:data:`INFO_KEYS`).

The fronts are thin adapters on it: :class:`flexmas_env.envs.parallel.FlexMASParallelEnv`
(PettingZoo, ``B = 1``), :class:`flexmas_env.envs.vector.FlexMASVectorEnv` (dicts of
``(B, ...)`` arrays, autoreset) and the SB3 ``VecEnv`` in ``training/``.

Seeds: copy ``b`` keeps its own ``numpy.random.Generator``; a reset with seed
``s`` makes it ``default_rng(s)``, a reset without a seed continues it, and the
draws of one episode come from :func:`draw_episode` alone. So copy ``k`` of an
engine reset with seeds ``s + k`` plays exactly the episodes of a ``B = 1`` engine
reset with ``s + k`` (up to the last bits of batched matrix products).

The state of an episode is plain data (simulator state, actuator memory,
clocks, held commands, generators, counters): pickling or deep-copying an
engine copies it, and the copy continues bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import partial
from typing import Any

import numpy as np

from flexmas_env.core import observations as _obs
from flexmas_env.core import passes as _k
from flexmas_env.core import score_pass as _ks
from flexmas_env.core.env_config import EnvConfig, check_max_cycles
from flexmas_env.core.initial_states import check_initial_states, start_episodes
from flexmas_env.core.observations import OBS_LIMIT, ObservationLayout, ProtocolConstants
from flexmas_env.core.observing import ObservingMixin
from flexmas_env.core.operands import (
    EpisodeState,
    Packed,
    RateBuffers,
    observation_constants,
    own,
    rate_constants,
    score_constants,
    step_bounds,
)
from flexmas_env.core.reward import REWARD_TERMS, terminal_penalty
from flexmas_env.core.simulator import NetworkSimulator
from flexmas_env.physics.actuator import Actuator
from flexmas_env.physics.arrays import fresh_arrays

__all__ = [
    "NetworkEngine",
    "ACTION_MARGIN",
    "TERMINATION_REASONS",
    "INFO_KEYS",
    "REASON_NONE",
    "REASON_CONSTRAINT",
    "REASON_NON_FINITE",
    "REASON_OUT_OF_BOUNDS",
]

#: ``action_scale = ACTION_MARGIN * max |end of the unsaturated command range|``.
ACTION_MARGIN = 1.25
#: Names of the termination codes: ``TERMINATION_REASONS[infos["termination_reason"]]``.
TERMINATION_REASONS = ("none", "constraint_violation", "non_finite_state", "out_of_bounds")
REASON_NONE, REASON_CONSTRAINT, REASON_NON_FINITE, REASON_OUT_OF_BOUNDS = range(4)

#: The info keys, present with numeric values at every step from reset on.
INFO_KEYS = (
    "u",
    "command",
    "triggered",
    "alpha",
    "beta",
    "margin",
    "violation",
    *REWARD_TERMS,
    "termination_reason",
    "termination_agents",
    "observation_clipped",
)


class NetworkEngine(ObservingMixin):
    """``B`` copies of one ``N``-agent network: arrays in, arrays out.

    The observations of the copies' current state, the global states and the profiles are
    :class:`~flexmas_env.core.observing.ObservingMixin`'s.

    Parameters
    ----------
    config : EnvConfig
        The validated options (:func:`flexmas_env.core.env_config.make_config`).
    num_envs : int
        ``B >= 1``.

    Attributes
    ----------
    sim : NetworkSimulator
        The physics of all copies.
    action_scale : ndarray, shape (N, 2)
        Command per unit action [N, N m].
    layout : ObservationLayout
        Names, units, scales and bounds of the ``D`` observation entries.
    """

    def __init__(self, config: EnvConfig, num_envs: int = 1) -> None:
        if not isinstance(config, EnvConfig):
            raise TypeError(f"engine: config must be an EnvConfig, got {type(config).__name__}")
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or num_envs < 1
        ):
            raise ValueError(f"engine: num_envs must be an integer >= 1, got {num_envs!r}")
        c = config
        sc = c.scenario
        self.config = c
        self.num_envs = B = int(num_envs)
        self.n_agents = N = sc.n_agents
        self.agents: tuple[str, ...] = tuple(sc.agent_names)
        self.dt = c.dt
        self.frame_skip = c.frame_skip
        self.sample_time = c.sample_time
        self._max_cycles = c.max_cycles

        lo, hi = Actuator.from_params(sc.actuators, nonlinear=True).unsaturated_command_range
        action_scale = ACTION_MARGIN * np.maximum(np.abs(lo), np.abs(hi))
        action_scale.flags.writeable = False
        self.action_scale: np.ndarray = action_scale
        self.time_scale = _obs.TIME_SCALE  # fixed: the time entries do not depend on the horizon
        layout = _obs.build_layout(
            sc, c.n_segments, action_scale, time_scale=self.time_scale, mode=c.observation_mode
        )
        self.layout: ObservationLayout = layout
        self.n_obs = layout.n_obs
        self._scale = layout.scale
        self._inv_scale = 1.0 / layout.scale
        self._low, self._high = layout.low, layout.high
        self.consts = consts = ProtocolConstants.from_scenario(sc)
        self.h_lo = np.array(sc.h_lo, dtype=np.float64)
        self.h_hi = np.array(sc.h_hi, dtype=np.float64)

        self.sim = NetworkSimulator(
            sc,
            c.n_segments,
            c.dt,
            B,
            actuator_nonlinearity=c.actuator_nonlinearity,
            disturbances=c.disturbances,
            uncertainties=c.uncertainties,
            num_threads=c.num_threads,
        )
        bounds = step_bounds(
            self.sim, layout, sc, self.sample_time, c.reward_weights, c.param_spread
        )
        #: The state entries' bounds (S,).
        self.zlim = bounds.zlim
        #: Per-step bounds of the physical costs (N, 3) and the largest step cost (N,).
        self.cost_bounds = bounds.cost_bounds
        self.step_penalty = bounds.step_penalty

        # --------------------------------- the compiled passes' records (.operands), packed
        S = self.sim.n_state
        self._rate_consts: Packed = tuple(rate_constants(consts, S))
        self._obs_consts: Packed = tuple(observation_constants(consts, layout, S, c.dt))
        self._score: Packed = tuple(
            score_constants(bounds, c.reward_weights, self.h_hi, self.h_lo, N, c.dt)
        )
        self._action_scale_k = own(self.action_scale)
        self._rate = np.empty((N, B, 3))
        self._acc = np.empty((N, B, 3))
        self._pot = np.zeros((N, B))
        self._kin = np.zeros((N, B))
        self._no_raw = np.empty((0, N, self.n_obs))  # the step's observations: none raw

        # ------------------------------------------------------------ episode state
        self.held = np.zeros((B, N, 2))
        self.last_trigger = np.zeros((B, N, 2))
        self.counts = np.zeros((B, N, 2), dtype=np.int64)
        self.last_triggered = np.zeros((B, N, 2), dtype=bool)
        self.cycles = np.zeros(B, dtype=np.int64)
        self._prev_rate = np.zeros((N, B, 3))
        self._rngs: list[np.random.Generator | None] = [None] * B
        self._final: dict[int, tuple] = {}
        self.started = False
        self._bind_records()
        check_initial_states(self)

    def _bind_records(self) -> None:
        """The records of the episode's arrays and of the cost rates' work arrays (packed),
        built on construction and again on unpickling (the arrays are fresh then): the
        inner physics steps' rates go to ``_rate``, the last one's to ``_prev_rate``."""
        self._episode: Packed = tuple(EpisodeState(self.held, self.last_trigger, self.sim.clocks))
        self._work: Packed = tuple(RateBuffers(self._acc, self._rate, self._pot, self._kin))
        last = RateBuffers(self._acc, self._prev_rate, self._pot, self._kin)
        self._last_work: Packed = tuple(last)

    # ================================================================ properties
    @property
    def max_cycles(self) -> int:
        """Episode length in env steps (truncation)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        v = check_max_cycles(value)
        limit = int(OBS_LIMIT * self.time_scale / self.sample_time)
        if v > limit:
            raise ValueError(
                f"flexmas_v0: max_cycles must be <= {limit} for this env (the observed times "
                f"are scaled by {self.time_scale:g} s and bounded by {OBS_LIMIT:g} times it, "
                f"a horizon of {OBS_LIMIT * self.time_scale:g} s); got {v}"
            )
        self._max_cycles = v

    @property
    def terminal_penalty(self) -> float:
        """The largest terminal penalty: a termination at the first step, worst agent.

        A termination with ``r`` steps left costs agent ``i`` ``r * step_penalty[i]`` on
        top of its bounded step cost (:func:`flexmas_env.core.reward.terminal_penalty`).
        """
        return float(self.step_penalty.max()) * (self._max_cycles - 1)

    @property
    def horizon(self) -> float:
        """Episode length [s]."""
        return self._max_cycles * self.sample_time

    @property
    def times(self) -> np.ndarray:
        """Each copy's elapsed time [s], ``(B,)``."""
        return self.sim.times

    # ===================================================================== reset
    def reset(
        self, seeds: Sequence[int | None] | None = None, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Start new episodes in all copies, or in the copies of ``mask``.

        Parameters
        ----------
        seeds : sequence of int or None, optional
            One per reset copy (in copy order); ``None`` continues the copy's
            generator (a fresh unseeded one before its first seed).
        mask : ndarray of bool, shape (B,), optional

        Returns
        -------
        obs : ndarray float32, shape (B, N, D)
            Observations of every copy (the others' are those of their current state).
        infos : dict of arrays
            :data:`INFO_KEYS`, rows of the reset copies at their start values.
        """
        B = self.num_envs
        rows = np.arange(B) if mask is None else np.flatnonzero(mask)
        if seeds is not None and len(seeds) != rows.size:
            raise ValueError(
                f"engine: need {rows.size} seeds (one per reset copy), got {len(seeds)}"
            )
        rngs = self._rngs
        for j, b in enumerate(rows):
            s = None if seeds is None else seeds[j]
            if s is not None or rngs[b] is None:
                rngs[b] = np.random.default_rng(s)
        sim = self.sim
        z0 = start_episodes(sim, self.config, [self.generator(int(b)) for b in rows], mask)
        sim.reset(z0, mask)
        sel = slice(None) if mask is None else rows
        self.held[sel] = 0.0
        self.last_trigger[sel] = 0.0
        self.counts[sel] = 0
        self.last_triggered[sel] = False
        self.cycles[sel] = 0
        for b in rows:
            self._final.pop(int(b), None)
        self.started = True

        self._prev_rate[...] = self._rates()
        obs32, raw, ok = self._copies_ok()
        if not ok[sel].all():
            first = int(rows[~ok[sel]][0])
            raise ValueError(
                f"flexmas_v0: copy {first}: the initial state is outside the observation bounds "
                f"({self._bound_detail(first, raw, obs32)})"
            )
        infos = self._reset_infos(raw)
        return obs32, infos

    def get_rows(self, rows: np.ndarray) -> dict[str, Any]:
        """The dynamic state of the copies ``rows`` (indices), for :meth:`set_rows`:
        the simulator's (:meth:`NetworkSimulator.get_rows`), the held commands, the
        trigger times and flags and the cost rates of the last sample."""
        rows = np.asarray(rows, dtype=np.int64)
        return {
            "sim": self.sim.get_rows(rows),
            "held": self.held[rows].copy(),
            "last_trigger": self.last_trigger[rows].copy(),
            "last_triggered": self.last_triggered[rows].copy(),
            "prev_rate": self._prev_rate[:, rows].transpose(1, 0, 2).copy(),
        }

    def set_rows(self, rows: np.ndarray, state: Mapping[str, Any]) -> None:
        """Start new episodes in the copies ``rows`` (increasing) from ``state``.

        A staggered start (:mod:`flexmas_env.learning.modes`): the copies take the state (of any
        copies of an engine of the same config, :meth:`get_rows`), their clocks
        included, and start an episode there: event counts and cycles at 0, so the
        episode lasts ``max_cycles`` steps from the copy's clock.
        """
        rows = np.asarray(rows, dtype=np.int64)
        self.sim.set_rows(rows, state["sim"])
        self.held[rows] = state["held"]
        self.last_trigger[rows] = state["last_trigger"]
        self.last_triggered[rows] = state["last_triggered"]
        self._prev_rate[:, rows] = state["prev_rate"].transpose(1, 0, 2)
        self.counts[rows] = 0
        self.cycles[rows] = 0
        for b in rows.tolist():
            self._final.pop(b, None)

    def generator(self, copy: int) -> np.random.Generator:
        """Copy ``copy``'s random generator (seeded at its reset; drawn on by the modes)."""
        rng = self._rngs[copy]
        if rng is None:
            raise RuntimeError(f"engine: copy {copy} has not been reset")
        return rng

    def _reset_infos(self, raw: np.ndarray) -> dict[str, np.ndarray]:
        B, N = self.num_envs, self.n_agents
        beta = raw[..., _obs.SL_BETA]
        margin, viol = self.margins(beta)
        zeros2 = np.zeros((B, N, 2))
        return {
            "u": zeros2,
            "command": self.held.copy(),
            "triggered": self.last_triggered.copy(),
            "alpha": raw[..., _obs.SL_ALPHA].copy(),
            "beta": beta.copy(),
            "margin": margin,
            "violation": viol,
            "cost_alpha1": np.zeros((B, N)),
            "cost_alpha2": np.zeros((B, N)),
            "cost_vibration": np.zeros((B, N)),
            "cost_triggers": np.zeros((B, N), dtype=np.int64),
            "termination_reason": np.zeros(B, dtype=np.int64),
            "termination_agents": np.zeros((B, N), dtype=bool),
            "observation_clipped": np.zeros(B, dtype=bool),
        }

    # ====================================================================== step
    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Advance every copy by one env step (``frame_skip`` physics steps).

        Parameters
        ----------
        actions : ndarray, shape (B, N, 4)
            Real actions; commands are clipped to ``[-1, 1]`` (the only clipping),
            a transmit flag ``> 0`` sends the command. NaN or inf is refused.

        Returns
        -------
        obs : ndarray float32 (B, N, D)
        rewards : ndarray float64 (B, N)
        terminated, truncated : ndarray bool (B,)
        infos : dict of arrays (:data:`INFO_KEYS`)
        """
        if not self.started:
            raise RuntimeError("flexmas_v0: call reset() before step()")
        hold, trig, ntrig = self._take_actions(actions)
        with np.errstate(over="ignore", invalid="ignore"):
            # the trapezoid sums (N, B, 3) start from the last sample's rates (_prev_rate):
            # the step's first cost-rate pass reads them there
            if self.frame_skip > 1:
                self._inner_steps(hold)
                hold = None
            u, (obs32, alpha, beta, costs, rewards, margin, viol, ok, flags) = self._last_step(
                ntrig, hold
            )
            B, N = self.num_envs, self.n_agents
            reason = np.zeros(B, dtype=np.int64)
            culprits = np.zeros((B, N), dtype=bool)
            abnormal = np.zeros(B, dtype=bool)
            # bit 0: a copy out of bounds; bit 1: a violation (ends a copy if so configured)
            quiet = not (flags & 1 or (flags & 2 and self.config.terminate_on_violation))
            if quiet:  # the common step: no copy ends, nothing to annotate
                terminated = abnormal.copy()
                if self.config.shared_reward:
                    rewards[...] = rewards.mean(axis=1, keepdims=True)
            else:
                terminated, abnormal, culprits = self._endings(ok, reason, rewards, obs32, viol)
        truncated = self.cycles >= self._max_cycles
        infos = {
            "u": u,
            "command": self.held.copy(),
            "triggered": trig,
            "alpha": alpha,
            "beta": beta,
            "margin": margin,
            "violation": viol,
            "cost_alpha1": costs[..., 0],
            "cost_alpha2": costs[..., 1],
            "cost_vibration": costs[..., 2],
            "cost_triggers": ntrig,
            "termination_reason": reason,
            "termination_agents": culprits,
            "observation_clipped": abnormal,
        }
        return obs32, rewards, terminated, truncated, infos

    def _take_actions(self, actions: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray]:
        """Check the actions (:func:`.passes.check_actions`); the hold of a span, to run first
        in the step's first pass over the spans (:func:`.passes.hold_actions`: clip, trigger,
        hold), and the triggers ``(B, N, 2)`` and their count per agent ``(B, N)`` it fills.

        Refuses a wrong shape or dtype and NaN or inf before anything changed.
        """
        B, N = self.num_envs, self.n_agents
        A = np.asarray(actions)
        if A.shape != (B, N, 4) or A.dtype.kind not in "fiu":
            raise ValueError(
                f"flexmas_v0: actions must be a real array of shape ({B}, {N}, 4), got "
                f"{A.dtype} {A.shape}"
            )
        if A.dtype.kind == "f" and A.dtype != np.float64 and A.dtype != np.float32:
            # float32 (the action space's dtype: what PettingZoo, SB3 and RLlib pass) and
            # float64 have compiled signatures of their own; a float32 array is not copied
            A = A.astype(np.float64)
        bad = _k.check_actions(A)
        if bad >= 0:  # NaN or inf: refused before anything changed
            b, i = divmod(bad, N)
            raise ValueError(
                f"flexmas_v0: copy {b}, {self.agents[i]}: action must be finite (NaN "
                f"and inf are refused; finite values are clipped to [-1, 1]), got "
                f"{np.asarray(actions)[b, i].tolist()}"
            )
        trig = np.empty((B, N, 2), dtype=bool)
        ntrig = np.empty((B, N), dtype=np.int64)
        self.last_triggered = trig
        args = (A, self._action_scale_k, self.sim.clocks, self.dt, self.held, self.last_trigger,
                self.counts, trig, ntrig)  # fmt: skip
        return partial(_k.hold_actions, *args), trig, ntrig

    def _inner_steps(self, hold: Any) -> None:
        """The env step's physics steps but the last: span by span (on the engine's
        threads, :attr:`NetworkSimulator.spans`; the first pass holds the actions first,
        ``hold(b0, b1)``), each copy's step and its cost rates, added twice to the
        trapezoid sums (:func:`.passes.cost_rates`)."""
        sim, rates, work = self.sim, self._rate_consts, self._work
        vib = tuple(sim.vibration_operands())

        def span(
            hold: Any, force: tuple, nxt: np.ndarray, start: np.ndarray, b0: int, b1: int
        ) -> None:
            if hold is not None:
                hold(b0, b1)
            sim.advance(force, b0, b1)
            _k.cost_rates(nxt, rates, vib, work, start, True, b0, b1)

        start = self._prev_rate  # the sums start from the last sample's rates, then go on
        for _ in range(self.frame_skip - 1):
            sim.spans.run(partial(span, hold, sim.forcing(self.held), sim.next_rows, start))
            sim.swap()
            hold = None
            start = self._acc

    def _last_step(self, ntrig: np.ndarray, hold: Any = None) -> tuple[np.ndarray, tuple]:
        """The env step's last physics step and its end, span by span (on the engine's
        threads): the hold of the actions if not done yet (``hold(b0, b1)``, ``frame_skip``
        1), each copy's step, then in one pass (:func:`.passes.finish`) its cost rates into
        the trapezoid sums, its observations, bounded costs, rewards, margins and bound
        checks (``cycles`` advance).

        Returns the actuator outputs ``u`` and ``obs32, alpha, beta, costs, rewards, margin,
        violation, ok`` with the kernel's flags (bit 0: a copy out of bounds, bit 1: a
        violation), or-ed over the spans.
        """
        sim = self.sim
        B, N = self.num_envs, self.n_agents
        obs32 = np.empty((B, N, self.n_obs), dtype=np.float32)
        alpha = np.empty((B, N, 2))
        beta = np.empty((B, N, 2))
        costs = np.empty((B, N, 4))
        rewards = np.empty((B, N))
        margin = np.empty((B, N, 2))
        viol = np.empty((B, N, 2), dtype=bool)
        ok = np.empty(B, dtype=bool)
        observed = (obs32, self._no_raw, alpha, beta, ok)  # ObservationOutputs, packed
        scores = (costs, rewards, margin, viol)  # ScoreOutputs, packed
        rates, obs_c, work = self._rate_consts, self._obs_consts, self._last_work
        episode, score, cycles = self._episode, self._score, self.cycles
        vib = tuple(sim.vibration_operands())
        force = sim.forcing(self.held)
        nxt = sim.next_rows
        start = self._prev_rate if self.frame_skip == 1 else self._acc  # the sums so far

        def span(b0: int, b1: int) -> int:
            if hold is not None:
                hold(b0, b1)
            sim.advance(force, b0, b1)
            return _k.finish(
                nxt, ntrig, rates, obs_c, vib, work, start, episode, score, observed, scores,
                cycles, b0, b1,
            )

        flags = sim.spans.run(span)
        sim.swap()
        return force[1], (obs32, alpha, beta, costs, rewards, margin, viol, ok, flags)

    def _endings(
        self,
        ok: np.ndarray,
        reason: np.ndarray,
        rewards: np.ndarray,
        obs32: np.ndarray,
        viol: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A step where some copy ends: reasons (in place), penalties, culprits, clipping.

        Returns ``terminated``, ``abnormal`` (B,) and the culprit agents ``(B, N)``.
        """
        sim = self.sim
        raw = self._observe()  # the rare path: the raw observations of every copy
        B, N = reason.shape[0], self.n_agents
        if not ok.all():
            reason[~ok] = np.where(sim.is_finite()[~ok], REASON_OUT_OF_BOUNDS, REASON_NON_FINITE)
        if self.config.terminate_on_violation:
            reason[(reason == REASON_NONE) & viol.any(axis=(1, 2))] = REASON_CONSTRAINT
        terminated = reason != REASON_NONE
        abnormal = reason >= REASON_NON_FINITE
        culprits = np.zeros((B, N), dtype=bool)
        if terminated.any():  # every termination: ending early must never pay off
            left = self._max_cycles - self.cycles[terminated]
            rewards[terminated] -= terminal_penalty(self.step_penalty, np.maximum(left, 0))
        if self.config.shared_reward:
            rewards[...] = rewards.mean(axis=1, keepdims=True)
        if terminated.any():
            culprits = self._culprits(reason, raw, obs32, viol)
            for b in np.flatnonzero(terminated):  # the ending copies only: their last data
                self._final[int(b)] = (
                    int(reason[b]),
                    raw[b].copy(),
                    obs32[b].copy(),
                    sim.z[b].copy(),
                )
        if abnormal.any():  # keep the returned observation inside its space
            clipped = np.clip(np.nan_to_num(obs32[abnormal], nan=0.0), self._low, self._high)
            obs32[abnormal] = clipped
        return terminated, abnormal, culprits

    # ================================================================== helpers
    def margins(self, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Constraint margins ``min(h_hi - beta, beta + h_lo)`` and violations (margin <= 0)."""
        beta = np.ascontiguousarray(beta, dtype=np.float64)
        lead = beta.shape[:-2]
        flat = beta.reshape(-1, *beta.shape[-2:])
        margin = np.empty(flat.shape)
        viol = np.empty(flat.shape, dtype=bool)
        _ks.margins(flat, self._score, margin, viol)
        return margin.reshape(*lead, *margin.shape[1:]), viol.reshape(*lead, *viol.shape[1:])

    def _rates(self) -> np.ndarray:
        """Cost rates ``[alpha1^2, alpha2^2, E_vib]`` of the current state into ``_rate``
        ``(N, B, 3)`` (a reset's: what the first step's trapezoid sums start from).

        ``alpha1 = x(l) - a l theta_d`` and ``alpha2 = theta - a theta_d`` (6), from the
        boundary signals the step already computed; the energy's parts go to ``_pot``
        and ``_kin`` (they bound the state cheaply, see
        :func:`~flexmas_env.core.score_pass.state_inside`).
        """
        sim = self.sim
        sums = np.zeros_like(self._rate)  # the pass's sums: not used here
        work = tuple(RateBuffers(sums, self._rate, self._pot, self._kin))
        vib = tuple(sim.vibration_operands())
        _k.cost_rates(sim.rows, self._rate_consts, vib, work, sums, False, 0, self.num_envs)
        return self._rate

    def _culprits(
        self, reason: np.ndarray, raw: np.ndarray, obs32: np.ndarray, viol: np.ndarray
    ) -> np.ndarray:
        """The agents that caused each copy's termination, ``(B, N)`` bool."""
        out = np.zeros(viol.shape[:2], dtype=bool)
        c = reason == REASON_CONSTRAINT
        out[c] = viol[c].any(axis=2)
        z = self.sim.z
        nf = reason == REASON_NON_FINITE
        out[nf] = ~np.isfinite(z[nf]).all(axis=2)
        ob = reason == REASON_OUT_OF_BOUNDS
        if ob.any():
            bad_obs = ~(np.abs(obs32[ob]) <= OBS_LIMIT).all(axis=2)
            bad_z = ~(np.abs(z[ob]) <= self.zlim).all(axis=2)
            out[ob] = bad_obs | bad_z
        return out

    def termination_message(self, copy: int = 0) -> str | None:
        """A sentence on copy ``copy``'s last termination (entry, agent, value), or None."""
        final = self._final.get(int(copy))
        if final is None:
            return None
        reason, raw, obs32, z = final
        names = self.agents
        if reason == REASON_CONSTRAINT:
            _, viol = self.margins(raw[:, _obs.SL_BETA])
            i, m = (int(k) for k in np.argwhere(viol)[0])
            b = raw[i, _obs.SL_BETA.start + m]
            return (
                f"{names[i]}: output constraint (8) broken, beta{m + 1} = {b:.6g} not in "
                f"(-{self.h_lo[m]:g}, {self.h_hi[m]:g})"
            )
        if reason == REASON_NON_FINITE:
            bad = [names[i] for i in np.flatnonzero(~np.isfinite(z).all(axis=1))]
            return f"{', '.join(bad)}: the state is no longer finite"
        return self._bound_detail(None, raw, obs32, z)

    def _bound_detail(
        self, copy: int | None, raw: np.ndarray, obs32: np.ndarray, z: np.ndarray | None = None
    ) -> str:
        """Name the first observation or state entry outside its bounds."""
        if copy is not None:
            raw, obs32, z = raw[copy], obs32[copy], self.sim.z[copy]
        assert z is not None  # given with a copy's last data, or the copy's current state
        names = self.agents
        bad = ~((obs32 >= self._low) & (obs32 <= self._high))
        if bad.any():
            i, k = (int(v) for v in np.argwhere(bad)[0])
            return (
                f"{names[i]}: observation entry {self.layout.names[k]!r} = {raw[i, k]:.6g} "
                f"(scaled {raw[i, k] / self._scale[k]:.6g}) outside its bounds "
                f"[{self._low[k]:g}, {self._high[k]:g}] (scaled)"
            )
        i, k = (int(v) for v in np.argwhere(~(np.abs(z) <= self.zlim))[0])
        return f"{names[i]}: state entry {k} = {z[i, k]:.6g} outside +-{self.zlim[k]:g}"

    # ============================================================= construction
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for key in ("_episode", "_work", "_last_work"):  # records of arrays: rebuilt
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(fresh_arrays(state))
        self._bind_records()
