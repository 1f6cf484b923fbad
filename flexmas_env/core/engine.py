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
from typing import Any

import numpy as np

from flexmas_env.core import observations as _obs
from flexmas_env.core import passes as _k
from flexmas_env.core.env_config import EnvConfig, check_max_cycles
from flexmas_env.core.initial_states import (
    check_initial_states,
    draw_episode,
    initial_states,
)
from flexmas_env.core.observations import OBS_LIMIT, ObservationLayout, ProtocolConstants
from flexmas_env.core.reward import (
    REWARD_TERMS,
    VIBRATION_RATE_BOUND,
    alpha_bounds,
    cost_bounds,
    step_penalty,
    terminal_penalty,
)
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

_SIG = {name: k for k, name in enumerate(_obs.SIGNAL_NAMES)}
_THETA, _THETAD, _YTIP, _YDTIP, _XTIP = (
    _SIG[k] for k in ("theta", "thetad", "y_tip", "yd_tip", "x_tip")
)


class NetworkEngine:
    """``B`` copies of one ``N``-agent network: arrays in, arrays out.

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
        self._ref = consts.references  # (N, 2)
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
        )
        self._init_bounds()
        self._init_operands()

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
        check_initial_states(self)

    def _init_bounds(self) -> None:
        """The state bounds ``zlim``, the cost bounds and step penalties, and the energy
        levels below which no state entry can be out of bounds."""
        c, sc, sim, layout = self.config, self.config.scenario, self.sim, self.layout
        S = sim.n_state
        nq = S // 2
        idx = layout.index
        zlim = np.empty(S)
        zlim[0] = OBS_LIMIT * self._scale[idx["theta"]]
        zlim[1:nq] = OBS_LIMIT * self._scale[idx["y_tip"]]
        zlim[nq] = OBS_LIMIT * self._scale[idx["thetad"]]
        zlim[nq + 1 :] = OBS_LIMIT * self._scale[idx["yd_tip"]]
        self.zlim = zlim
        self._inv_zlim = 1.0 / zlim
        #: Per-step bounds of the physical costs (N, 3) and the largest step cost (N,).
        self.cost_bounds = cost_bounds(
            alpha_bounds(sc.graph.Hbar, np.maximum(self.h_lo, self.h_hi)),
            VIBRATION_RATE_BOUND,
            self.sample_time,
        )
        self.step_penalty = step_penalty(self.cost_bounds, c.reward_weights)

        # energy levels below which no node's y or yd can leave its bound (see kernels._score_copy);
        # with a parameter spread the smallest stiffness and density factors are 1 - spread
        shrink = 1.0 - c.param_spread / 100.0
        lam = np.array([np.linalg.eigvalsh(m.K[1:, 1:])[0] for m in sim.models])
        kv_min = sim.kinetic_diagonal[:, 1:].min(axis=1)
        self._pot_limit = (0.5 * shrink * lam * zlim[1] ** 2)[:, None]  # (N, 1)
        self._kin_limit = (0.5 * shrink * kv_min * zlim[nq + 1] ** 2)[:, None]


    def _init_operands(self) -> None:
        """The operands of the compiled passes and their scratch arrays."""
        c, consts, N, B = self.config, self.consts, self.n_agents, self.num_envs
        # operands of the compiled passes (flexmas_env.core.passes): private, writeable, C-order
        # copies (numba types a read-only array apart, and checks it more slowly per call)
        def own(x: np.ndarray) -> np.ndarray:
            return np.array(x, dtype=np.float64, order="C", copy=True)

        self._sig_idx = np.array([_THETA, _THETAD, _YTIP, _YDTIP, _obs.N_SIG])
        self._length = own(consts.l)
        self._ref_nb = own(consts.references)
        self._ref_tip_n = own(self._ref[:, 1])
        self._ref_theta_n = own(self._ref[:, 0])
        self._weights = own(c.reward_weights.as_array())
        self._h_hi_n = own(np.broadcast_to(self.h_hi, (N, 2)))
        self._h_lo_n = own(np.broadcast_to(self.h_lo, (N, 2)))
        self._pot_limit_n = own(self._pot_limit[:, 0])
        self._kin_limit_n = own(self._kin_limit[:, 0])
        self._Hbar_k = own(consts.Hbar)
        self._bounds_k = own(self.cost_bounds)
        self._action_scale_k = own(self.action_scale)
        self._rate = np.empty((N, B, 3))
        self._acc = np.empty((N, B, 3))
        self._pot = np.zeros((N, B))
        self._kin = np.zeros((N, B))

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
        for j, b in enumerate(rows):
            s = None if seeds is None else seeds[j]
            if s is not None or self._rngs[b] is None:
                self._rngs[b] = np.random.default_rng(s)
        c = self.config
        sim = self.sim
        z0 = None
        if c.randomized and rows.size:
            draws = [draw_episode(self._rngs[b], c) for b in rows]  # per reset copy: its own rng
            if c.param_spread > 0.0:
                sim.set_parameters(mask, np.stack([d.parameters for d in draws]))
            if c.randomize_disturbance_phase:
                sim.set_disturbance_phase(mask, np.stack([d.phase for d in draws]))
            if draws[0].theta is not None:
                theta = np.stack([d.theta for d in draws])
                amp = np.stack([d.amplitude for d in draws])
                z0 = initial_states(sim.grid, theta, amp, sim.n_state)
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
            b = int(rows[~ok[sel]][0])
            raise ValueError(
                f"flexmas_v0: copy {b}: the initial state is outside the observation bounds "
                f"({self._bound_detail(b, raw, obs32)})"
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

    def observe(self) -> np.ndarray:
        """The scaled observations of every copy's current state, float32 ``(B, N, D)``."""
        return self._observe_all()[0]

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
        trig, ntrig = self._take_actions(actions)
        sim = self.sim
        with np.errstate(over="ignore", invalid="ignore"):
            acc = self._acc
            acc[...] = self._prev_rate  # (N, B, 3): the trapezoid sums
            for _ in range(self.frame_skip - 1):  # the inner physics steps: rates twice
                sim.step(self.held)
                self._rates(acc, twice=True)
            u = sim.step(self.held)
            obs32, alpha, beta, costs, rewards, margin, viol, ok, flags = self._finish(ntrig)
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

    def _take_actions(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Check the actions, clip them, trigger and hold (:func:`kernels.take_actions`).

        Returns the triggers ``(B, N, 2)`` and their count per agent ``(B, N)``; refuses a
        wrong shape or dtype and NaN or inf before anything changed.
        """
        B, N = self.num_envs, self.n_agents
        A = np.asarray(actions)
        if A.shape != (B, N, 4) or A.dtype.kind not in "fiu":
            raise ValueError(
                f"flexmas_v0: actions must be a real array of shape ({B}, {N}, 4), got "
                f"{A.dtype} {A.shape}"
            )
        if A.dtype.kind == "f" and A.dtype != np.float64:
            A = A.astype(np.float64)  # one compiled signature for float actions
        trig = np.empty((B, N, 2), dtype=bool)
        ntrig = np.empty((B, N), dtype=np.int64)
        bad = _k.take_actions(
            A, self._action_scale_k, self.sim.clocks, self.dt, self.held, self.last_trigger,
            self.counts, trig, ntrig,
        )
        if bad >= 0:  # NaN or inf: refused before anything changed
            b, i = divmod(bad, N)
            raise ValueError(
                f"flexmas_v0: copy {b}, {self.agents[i]}: action must be finite (NaN "
                f"and inf are refused; finite values are clipped to [-1, 1]), got "
                f"{np.asarray(actions)[b, i].tolist()}"
            )
        self.last_triggered = trig
        return trig, ntrig

    def _finish(self, ntrig: np.ndarray) -> tuple:
        """The end of the step in one pass (:func:`kernels.finish`): the last physics step's
        cost rates into the trapezoid sums, the observations, the bounded costs, the
        rewards, the margins and the bound checks (``cycles`` advance).

        Returns ``obs32, alpha, beta, costs, rewards, margin, violation, ok`` and the
        kernel's flags (bit 0: a copy out of bounds, bit 1: a violation).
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
        k_band, k_coef, kv, kv_coef = sim.vibration_operands()
        flags = _k.finish(
            sim.rows, sim.n_state // 2, sim.signal_slot, _XTIP, _THETA, self._ref_tip_n,
            self._ref_theta_n, k_band, k_coef, kv, kv_coef, self._acc, self._prev_rate,
            self._pot, self._kin, self._sig_idx, self._length, self._ref_nb, self._Hbar_k,
            self.held, self.last_trigger, sim.clocks, self.dt, self.layout.n_profile,
            self._inv_scale, OBS_LIMIT, obs32, alpha, beta, 0.5 * self.dt, self._bounds_k,
            ntrig, self._weights, self._h_hi_n, self._h_lo_n, self._pot_limit_n,
            self._kin_limit_n, self._inv_zlim, costs, rewards, margin, viol, ok, self.cycles,
        )
        return obs32, alpha, beta, costs, rewards, margin, viol, ok, flags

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
        _k.margins(flat, self._h_hi_n, self._h_lo_n, margin, viol)
        return margin.reshape(*lead, *margin.shape[1:]), viol.reshape(*lead, *viol.shape[1:])

    def _rates(self, acc: np.ndarray | None = None, twice: bool = False) -> np.ndarray:
        """Cost rates ``[alpha1^2, alpha2^2, E_vib]`` of the current state into ``_rate``
        ``(N, B, 3)``, added to the trapezoid sums ``acc`` (once, or twice if ``twice``).

        ``alpha1 = x(l) - a l theta_d`` and ``alpha2 = theta - a theta_d`` (6), from the
        boundary signals the step already computed; the energy's parts go to ``_pot``
        and ``_kin`` (they bound the state cheaply, see
        :func:`~flexmas_env.core.passes._score_copy`).
        """
        sim = self.sim
        if acc is None:
            acc = np.zeros_like(self._rate)
        _k.cost_rates(
            sim.rows, sim.n_state // 2, sim.signal_slot, _XTIP, _THETA, self._ref_tip_n,
            self._ref_theta_n, *sim.vibration_operands(), acc, twice, self._rate, self._pot,
            self._kin,
        )
        return self._rate

    def _observe_all(
        self, want_raw: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Observations of every copy in one pass (:func:`flexmas_env.core.passes.observe`).

        Returns ``obs32`` float32 ``(B, N, D)``, ``raw`` float64 ``(B, N, D)`` (``(0, N,
        D)`` unless ``want_raw``), ``alpha`` and ``beta`` ``(B, N, 2)`` and ``inside``
        ``(B,)`` (every entry finite and ``|obs| <= OBS_LIMIT``).
        """
        sim = self.sim
        B, N, D = self.num_envs, self.n_agents, self.n_obs
        obs = np.empty((B, N, D), dtype=np.float32)
        raw = np.empty((B if want_raw else 0, N, D))
        alpha = np.empty((B, N, 2))
        beta = np.empty((B, N, 2))
        inside = np.empty(B, dtype=bool)
        _k.observe(
            sim.rows, sim.n_state // 2, sim.signal_slot, self._sig_idx, self._length,
            self._ref_nb, self._Hbar_k, self.held, self.last_trigger, sim.clocks, self.dt,
            self.layout.n_profile, self._inv_scale, OBS_LIMIT, obs, raw, alpha, beta, inside,
        )
        return obs, raw, alpha, beta, inside

    def _copies_ok(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The observations ``obs32``, ``raw`` and, per copy, whether every observation
        and state entry is finite and inside its bounds ``(B,)`` (after :meth:`_rates`:
        the state check uses the energy's parts, see :func:`~flexmas_env.core.passes._score_copy`).
        """
        sim = self.sim
        obs32, raw, _, _, ok = self._observe_all(want_raw=True)
        _k.states_inside(
            sim.rows, sim.n_state, self._inv_zlim, self._pot, self._kin, self._pot_limit_n,
            self._kin_limit_n, ok,
        )
        return obs32, raw, ok

    def observe_states(self, z: np.ndarray) -> np.ndarray:
        """Raw observations ``(M, N, D)`` of states ``z`` ``(M, N, S)`` at ``t = 0`` with
        nothing held or triggered, through the step's own pass (:func:`kernels.observe`);
        the engine's copies are not touched (the construction check of the starts)."""
        sim = self.sim
        M, N, S = z.shape
        sig = np.einsum("nks,mns->nmk", sim.signal_maps, z)
        rows = np.concatenate([z.transpose(1, 0, 2), np.zeros((N, M, 2)), sig], axis=2)
        obs = np.empty((M, N, self.n_obs), dtype=np.float32)
        raw = np.empty((M, N, self.n_obs))
        zeros = np.zeros((M, N, 2))
        _k.observe(
            np.ascontiguousarray(rows), S // 2, sim.signal_slot, self._sig_idx, self._length,
            self._ref_nb, self._Hbar_k, zeros, zeros.copy(), np.zeros(M, dtype=np.int64),
            self.dt, self.layout.n_profile, self._inv_scale, OBS_LIMIT, obs, raw,
            np.empty((M, N, 2)), np.empty((M, N, 2)), np.empty(M, dtype=bool),
        )
        return raw

    def _observe(self) -> np.ndarray:
        """Raw observations of every copy, a fresh float64 ``(B, N, D)`` array."""
        return self._observe_all(want_raw=True)[1]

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
    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(fresh_arrays(state))

    # ==================================================================== state
    def state(self) -> np.ndarray:
        """Global states of every copy for centralized critics, float32 ``(B, N * (26 + 2 n + 2))``.

        Per agent: the 26 boundary observation entries (as observed), ``y`` and ``yd`` at nodes
        1..n (scaled by the ``y_tip`` and ``yd_tip`` scales) and the backlash
        states ``tau`` (scaled by the command scales).
        """
        sim = self.sim
        nb = _obs.N_BOUNDARY
        n = self.config.n_segments
        idx = self.layout.index
        obs = self._observe_all()[0]
        z = sim.z
        parts = [
            obs[..., :nb],
            z[..., 1 : n + 1] / self._scale[idx["y_tip"]],
            z[..., n + 2 :] / self._scale[idx["yd_tip"]],
            sim.actuator.tau / self._scale[_obs.SL_CMD],
        ]
        with np.errstate(invalid="ignore", over="ignore"):
            st = np.concatenate(parts, axis=2).astype(np.float32)
        return st.reshape(self.num_envs, -1)

    def profiles(self, copy: int) -> dict[str, dict[str, np.ndarray | float]]:
        """Per agent of copy ``copy``: grid ``s``, ``y``, ``yd`` (clamp node included),
        ``theta`` and ``thetad``."""
        sim = self.sim
        y, yd = sim.profiles()
        z = sim.z[copy]
        nq = sim.n_state // 2
        return {
            name: {
                "s": sim.grid[i].copy(),
                "y": y[copy, i].copy(),
                "yd": yd[copy, i].copy(),
                "theta": float(z[i, 0]),
                "thetad": float(z[i, nq]),
            }
            for i, name in enumerate(self.agents)
        }
