"""What the engine observes of its copies: observations, bound checks, global states, profiles.

:class:`ObservingMixin` is a base of :class:`flexmas_env.core.engine.NetworkEngine`: the
observations of the copies' current state through the step's own observation pass
(:func:`flexmas_env.core.observation_pass.observe`), the raw ones, the copies' bound check
(:func:`flexmas_env.core.score_pass.states_inside`), the observations of given states
(the construction check of the starts), the global states for centralized critics and the
beam profiles for renderers. It reads the engine's records of the compiled passes
(:mod:`flexmas_env.core.operands`, packed).
"""

from __future__ import annotations

import numpy as np

from flexmas_env.core import observation_pass as _ko
from flexmas_env.core import observations as _obs
from flexmas_env.core import score_pass as _ks
from flexmas_env.core.env_config import EnvConfig
from flexmas_env.core.observations import ObservationLayout
from flexmas_env.core.operands import EpisodeState, Packed
from flexmas_env.core.simulator import NetworkSimulator

__all__ = ["ObservingMixin"]


class ObservingMixin:
    """The engine's observations of its copies (a base of ``NetworkEngine``; see the module)."""

    # what the mixin reads of the engine (set by its constructor)
    config: EnvConfig
    num_envs: int
    n_agents: int
    n_obs: int
    agents: tuple[str, ...]
    sim: NetworkSimulator
    layout: ObservationLayout
    _scale: np.ndarray
    _obs_consts: Packed
    _episode: Packed
    _score: Packed
    _pot: np.ndarray
    _kin: np.ndarray

    def observe(self) -> np.ndarray:
        """The scaled observations of every copy's current state, float32 ``(B, N, D)``."""
        return self._observe_all()[0]

    def _observe_all(
        self, want_raw: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Observations of every copy in one pass
        (:func:`flexmas_env.core.observation_pass.observe`).

        Returns ``obs32`` float32 ``(B, N, D)``, ``raw`` float64 ``(B, N, D)`` (``(0, N,
        D)`` unless ``want_raw``), ``alpha`` and ``beta`` ``(B, N, 2)`` and ``inside``
        ``(B,)`` (every entry finite and ``|obs| <= OBS_LIMIT``).
        """
        B, N, D = self.num_envs, self.n_agents, self.n_obs
        obs = np.empty((B, N, D), dtype=np.float32)
        raw = np.empty((B if want_raw else 0, N, D))
        alpha = np.empty((B, N, 2))
        beta = np.empty((B, N, 2))
        inside = np.empty(B, dtype=bool)
        observed = (obs, raw, alpha, beta, inside)  # ObservationOutputs, packed
        _ko.observe(self.sim.rows, self._obs_consts, self._episode, observed)
        return obs, raw, alpha, beta, inside

    def _copies_ok(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The observations ``obs32``, ``raw`` and, per copy, whether every observation
        and state entry is finite and inside its bounds ``(B,)`` (after :meth:`_rates`:
        the state check uses the energy's parts, see
        :func:`~flexmas_env.core.score_pass.state_inside`).
        """
        obs32, raw, _, _, ok = self._observe_all(want_raw=True)
        _ks.states_inside(self.sim.rows, self._score, self._pot, self._kin, ok)
        return obs32, raw, ok

    def observe_states(self, z: np.ndarray) -> np.ndarray:
        """Raw observations ``(M, N, D)`` of states ``z`` ``(M, N, S)`` at ``t = 0`` with
        nothing held or triggered, through the step's own pass
        (:func:`flexmas_env.core.observation_pass.observe`); the engine's copies are not
        touched (the construction check of the starts)."""
        sim = self.sim
        M, N, _ = z.shape
        sig = np.einsum("nks,mns->nmk", sim.signal_maps, z)
        rows = np.concatenate([z.transpose(1, 0, 2), np.zeros((N, M, 2)), sig], axis=2)
        obs = np.empty((M, N, self.n_obs), dtype=np.float32)
        raw = np.empty((M, N, self.n_obs))
        zeros = np.zeros((M, N, 2))
        episode = EpisodeState(zeros, zeros.copy(), np.zeros(M, dtype=np.int64))
        observed = (obs, raw, np.empty((M, N, 2)), np.empty((M, N, 2)), np.empty(M, dtype=bool))
        _ko.observe(np.ascontiguousarray(rows), self._obs_consts, tuple(episode), observed)
        return raw

    def _observe(self) -> np.ndarray:
        """Raw observations of every copy, a fresh float64 ``(B, N, D)`` array."""
        return self._observe_all(want_raw=True)[1]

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
