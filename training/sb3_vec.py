"""A stable-baselines3 ``VecEnv`` over PettingZoo parallel envs, with parameter sharing.

Every agent of every wrapped :class:`pettingzoo.ParallelEnv` becomes one slot
of the vector env, so one SB3 policy is trained on all agents' experience
(parameter sharing). Unlike SuperSuit's vector wrappers this keeps what SB3
relies on:

* seeding: ``vec_env.seed(s)`` seeds the next reset of parallel env ``k`` with
  ``s + k`` (all its agent slots share that episode);
* time-limit bootstrapping: on a horizon end (``truncations``) the slot's info has
  ``TimeLimit.truncated = True`` and ``terminal_observation``, so SB3 bootstraps
  from the value of the last observation instead of treating it as terminal.

The parallel envs must end all their agents at once (flexmas_env does).

Example
-------
>>> import flexmas_env
>>> from training.sb3_vec import ParallelEnvVecEnv
>>> venv = ParallelEnvVecEnv([lambda: flexmas_env.parallel_env(horizon=1.0, frame_skip=10)])
>>> venv.num_envs
6
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

__all__ = ["ParallelEnvVecEnv"]


class ParallelEnvVecEnv(VecEnv):
    """SB3 vector env whose slots are the agents of one or more parallel envs.

    Parameters
    ----------
    env_fns : sequence of callables
        Each returns a fresh :class:`pettingzoo.ParallelEnv`; all must have the same
        agents and the same observation and action spaces for every agent.
    """

    def __init__(self, env_fns: Sequence[Callable[[], ParallelEnv]]) -> None:
        if len(env_fns) == 0:
            raise ValueError("ParallelEnvVecEnv: env_fns must not be empty")
        self.envs = [fn() for fn in env_fns]
        first = self.envs[0]
        self.agents = tuple(first.possible_agents)
        obs_space = first.observation_space(self.agents[0])
        act_space = first.action_space(self.agents[0])
        for env in self.envs:
            if tuple(env.possible_agents) != self.agents:
                raise ValueError("ParallelEnvVecEnv: all envs must have the same agents")
            for agent in self.agents:
                if (
                    env.observation_space(agent) != obs_space
                    or env.action_space(agent) != act_space
                ):
                    raise ValueError(
                        f"ParallelEnvVecEnv: {agent}: every agent must share one observation "
                        "and one action space (parameter sharing)"
                    )
        self.n_agents = len(self.agents)
        super().__init__(len(self.envs) * self.n_agents, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self._obs = np.zeros((self.num_envs, *obs_space.shape), dtype=obs_space.dtype)

    def _slots(self, k: int) -> slice:
        return slice(k * self.n_agents, (k + 1) * self.n_agents)

    def _store(self, k: int, obs: dict[str, np.ndarray]) -> None:
        self._obs[self._slots(k)] = np.stack([obs[a] for a in self.agents])

    def reset(self) -> VecEnvObs:
        for k, env in enumerate(self.envs):
            seed = self._seeds[k * self.n_agents]
            options = self._options[k * self.n_agents] or None
            obs, infos = env.reset(seed=seed, options=options)
            self._store(k, obs)
            for j, agent in enumerate(self.agents):
                self.reset_infos[k * self.n_agents + j] = infos.get(agent, {})
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("ParallelEnvVecEnv: step_wait() without step_async()")
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for k, env in enumerate(self.envs):
            acts = self._actions[self._slots(k)]
            obs, rew, term, trunc, info = env.step({a: acts[j] for j, a in enumerate(self.agents)})
            ended = [bool(term[a] or trunc[a]) for a in self.agents]
            if any(ended) and not all(ended):
                raise RuntimeError(
                    "ParallelEnvVecEnv: the parallel env ended some agents but not all"
                )
            for j, a in enumerate(self.agents):
                i = k * self.n_agents + j
                rewards[i] = rew[a]
                dones[i] = ended[j]
                infos[i] = dict(info.get(a, {}))
                infos[i]["TimeLimit.truncated"] = bool(trunc[a] and not term[a])
            if all(ended):
                for j, a in enumerate(self.agents):
                    infos[k * self.n_agents + j]["terminal_observation"] = obs[a]
                obs, reset_infos = env.reset()
                for j, a in enumerate(self.agents):
                    self.reset_infos[k * self.n_agents + j] = reset_infos.get(a, {})
            self._store(k, obs)
        self._actions = None
        return self._obs.copy(), rewards, dones, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    # -- attribute access, per slot (a slot's env is its parallel env) --------
    def _env_of(self, indices: VecEnvIndices) -> list[ParallelEnv]:
        return [self.envs[i // self.n_agents] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._env_of(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for env in self._env_of(indices):
            setattr(env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        return [
            getattr(env, method_name)(*method_args, **method_kwargs)
            for env in self._env_of(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [isinstance(env, wrapper_class) for env in self._env_of(indices)]
