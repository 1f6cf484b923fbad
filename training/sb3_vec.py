"""stable-baselines3 ``VecEnv`` adapters with parameter sharing: every agent is a slot.

One SB3 policy is trained on all agents' experience (parameter sharing): each
agent of each network copy is one slot of the SB3 vector env.

:class:`VectorEnvVecEnv` (what :mod:`training.train` uses)
    Over :func:`flexmas_env.vector_env`: ``B`` copies of the ``N``-agent network in
    one batched engine are the ``B * N`` slots (slot ``i = k * N + j`` is agent
    ``j`` of copy ``k``). A step is one ``step_arrays`` call and reshapes; no
    loop over env objects. ``VectorEnvVecEnv(env=...)`` wraps an already-built env
    with that array API instead, e.g. a control mode
    (:func:`flexmas_env.learning.modes.make_mode_env` with ``autoreset_mode="same_step"``),
    whose action and observation widths it takes.
:class:`ParallelEnvVecEnv` (kept for any PettingZoo ``ParallelEnv``)
    Loops over a list of parallel envs, one ``step`` each. It is the generic
    adapter for envs that are not flexmas' own (or flexmas envs wrapped by
    PettingZoo/SuperSuit wrappers), and the reference path of
    ``benchmarks/bench_ppo.py``; for flexmas_env it is ~5x slower end to end.

Both keep what SB3 relies on:

* seeding: ``vec_env.seed(s)`` seeds the next reset of copy (or parallel env)
  ``k`` with ``s + k``; all its agent slots share that episode, and copy ``k``
  plays exactly ``flexmas_env.parallel_env(...).reset(seed=s + k)``;
* auto-reset in SB3's sense: when a copy ends, its slots are ``done``, the
  returned observations are the new episode's first and
  ``infos[i]["terminal_observation"]`` is the last one;
* time-limit bootstrapping: every slot's info has ``TimeLimit.truncated``, True
  on a horizon end (so SB3 bootstraps from the value of the terminal
  observation) and False on a termination (a constraint violation, ...).

Example
-------
>>> from training.sb3_vec import VectorEnvVecEnv
>>> venv = VectorEnvVecEnv(num_envs=2, horizon=1.0, frame_skip=10)
>>> venv.num_envs, venv.n_copies, venv.n_agents
(12, 2, 6)
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

import flexmas_env
from flexmas_env.core.engine import INFO_KEYS
from flexmas_env.core.env_config import check_seed
from flexmas_env.learning.decisions import MODE_INFO_KEYS

__all__ = ["VectorEnvVecEnv", "ParallelEnvVecEnv", "DEFAULT_RENDER_COPIES"]

#: Frames of :meth:`VectorEnvVecEnv.get_images`: one per copy for the first this
#: many copies (a frame costs ~40-90 ms and ~1 MB, so not one per slot).
DEFAULT_RENDER_COPIES = 4

_TRUNC = "TimeLimit.truncated"
_TERMINAL = "terminal_observation"


def _draw_seed(seed: int | None) -> int:
    """The base seed: checked as ``reset(seed=...)`` checks it (an integer >= 0, not a
    bool, not a float or a string: one line naming ``seed``), or for ``seed(None)`` SB3's
    choice, a random base seed, so copies still differ."""
    seed = check_seed(seed)
    if seed is None:
        # as SB3's VecEnv.seed: the global generator, which SB3's set_random_seed seeds
        seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))  # noqa: NPY002
    return seed


class VectorEnvVecEnv(VecEnv):
    """SB3 vector env whose ``B * N`` slots are the agent-copies of one flexmas vector env.

    Parameters
    ----------
    num_envs : int
        ``B``, the network copies (the SB3 ``num_envs`` is ``B * N``). Ignored when
        ``env`` is given (its ``num_envs`` is ``B``).
    env : object, optional
        An already-built env with the vector env's array API instead of a new
        :func:`flexmas_env.vector_env`: ``reset_arrays``, ``step_arrays``,
        ``num_envs``, ``n_agents``, ``possible_agents``, ``single_observation_space``,
        ``single_action_space``, ``autoreset_mode == "same_step"`` (e.g. a
        :class:`flexmas_env.learning.modes.ModeVectorEnv` from
        ``make_mode_env(mode, B, "same_step", ...)``). Then no ``env_kwargs``.
    render_copies : int
        :meth:`get_images` draws copies ``0 .. min(render_copies, B) - 1``, one frame
        each (:data:`DEFAULT_RENDER_COPIES`); :meth:`render` tiles them.
    info_keys : iterable of str
        Entries of :data:`flexmas_env.core.engine.INFO_KEYS` (and, with a mode env,
        :data:`flexmas_env.learning.modes.MODE_INFO_KEYS`) to copy into every slot's
        info dict at every step (the slot's agent row, or its copy's value for the
        per-copy keys), e.g. for ``VecMonitor(info_keywords=...)``. Default none:
        per-slot Python work is one small dict per slot.
    **env_kwargs
        Every keyword argument of :func:`flexmas_env.parallel_env` (e.g.
        ``render_mode="rgb_array"`` for :meth:`get_images`).

    Attributes
    ----------
    vector_env : flexmas_env.FlexMASVectorEnv or the ``env`` given
        The wrapped env (``autoreset_mode="same_step"``); it is every slot's env
        for :meth:`get_attr`, :meth:`set_attr` and :meth:`env_method`.
    n_copies, n_agents : int
        ``B`` and ``N``.
    last_infos : dict of arrays
        The vector env's infos of the last ``reset``/``step`` (``(B, N, ...)`` and
        ``(B,)`` arrays, with ``final_observation``/``final_info`` after a step):
        all of the env's infos, at no per-slot cost.

    Infos
    -----
    ``step`` returns one fresh dict per slot: ``{"TimeLimit.truncated": bool}``,
    plus ``"terminal_observation"`` (the ``(D,)`` last observation) in the slots
    of a copy that ended, plus the ``info_keys``. The values describe the
    transition (for an ended copy: its final step, not the reset). ``reset_infos``
    are empty dicts (the reset values are in ``last_infos``). SB3 reads
    ``TimeLimit.truncated`` with ``.get(key, False)`` and ``terminal_observation``
    only in done slots (``collect_rollouts``, the replay buffers, ``VecNormalize``,
    ``VecMonitor``); the key is in every slot as with ``DummyVecEnv``, for code that
    indexes it. Building these dicts costs ~40 us per step at 384 slots, ~5% of the
    env step and ~1% of a PPO step (``benchmarks/bench_ppo.py``). An ended copy is
    reset within the step, so ``vector_env.termination_message(k)`` is then None:
    the ending is in ``last_infos["final_info"]`` (``termination_reason``,
    ``termination_agents``) or, per slot, through ``info_keys``.
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        env: Any = None,
        render_copies: int = DEFAULT_RENDER_COPIES,
        info_keys: Iterable[str] = (),
        **env_kwargs: Any,
    ) -> None:
        if "autoreset_mode" in env_kwargs:
            raise ValueError(
                "VectorEnvVecEnv: autoreset_mode is fixed to 'same_step' (SB3's semantics)"
            )
        if isinstance(render_copies, bool) or not isinstance(render_copies, (int, np.integer)):
            raise ValueError(
                f"VectorEnvVecEnv: render_copies must be an integer >= 1, got {render_copies!r}"
            )
        if render_copies < 1:
            raise ValueError(
                f"VectorEnvVecEnv: render_copies must be an integer >= 1, got {render_copies!r}"
            )
        allowed = list(INFO_KEYS)
        if env is not None:
            if env_kwargs:
                raise ValueError(
                    "VectorEnvVecEnv: give env or the env's keyword arguments, not both (got "
                    f"{sorted(env_kwargs)})"
                )
            missing = [
                a
                for a in (
                    "reset_arrays",
                    "step_arrays",
                    "num_envs",
                    "n_agents",
                    "possible_agents",
                    "single_observation_space",
                    "single_action_space",
                )
                if not hasattr(env, a)
            ]
            if missing:
                raise ValueError(
                    f"VectorEnvVecEnv: env ({type(env).__name__}) lacks the vector env's array "
                    f"API: {missing}"
                )
            if getattr(env, "autoreset_mode", None) != "same_step":
                raise ValueError(
                    "VectorEnvVecEnv: env must use autoreset_mode='same_step' (SB3's semantics), "
                    f"got {getattr(env, 'autoreset_mode', None)!r}"
                )
            if getattr(env, "law", None) is not None:  # a mode env with a command law
                allowed += list(MODE_INFO_KEYS)
        info_keys = tuple([info_keys] if isinstance(info_keys, str) else info_keys)
        unknown = [k for k in info_keys if k not in allowed]
        if unknown:
            raise ValueError(f"VectorEnvVecEnv: unknown info_keys {unknown}; they are {allowed}")
        if env is None:
            env = flexmas_env.vector_env(num_envs, autoreset_mode="same_step", **env_kwargs)
        self.vector_env = venv = env
        self.n_copies = B = venv.num_envs
        self.n_agents = N = venv.n_agents
        self.agents = tuple(venv.possible_agents)
        self.render_copies = int(render_copies)
        self.info_keys = info_keys
        agent = self.agents[0]
        super().__init__(
            B * N, venv.single_observation_space(agent), venv.single_action_space(agent)
        )
        self.metadata = {**self.metadata, "render_fps": venv.metadata["render_fps"]}
        self._obs_dim = self.observation_space.shape[0]
        self._act_dim = self.action_space.shape[0]
        self._actions: np.ndarray | None = None
        self.last_infos: dict[str, Any] = {}

    # ------------------------------------------------------------------ seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next reset: copy ``k`` (slots ``k N .. k N + N - 1``) gets ``seed + k``.

        Returns the seed of each slot (its copy's). ``None`` draws a random base seed
        (as SB3 does), so the copies still differ.
        """
        seed = _draw_seed(seed)
        self._seeds = [seed + k for k in range(self.n_copies) for _ in range(self.n_agents)]
        return self._seeds

    def reset(self) -> VecEnvObs:
        """Reset every copy (with the seeds of :meth:`seed`, once); obs ``(B N, D)``."""
        N = self.n_agents
        seeds = self._seeds[::N]
        options = self._options[0] or None  # flexmas_env takes no options; checked only
        obs, infos = self.vector_env.reset_arrays(
            seed=None if all(s is None for s in seeds) else seeds, options=options
        )
        self.last_infos = infos
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        self._actions = None
        return obs.reshape(self.num_envs, self._obs_dim)

    # --------------------------------------------------------------------- step
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("VectorEnvVecEnv: step_wait() without step_async()")
        B, N, n = self.n_copies, self.n_agents, self.num_envs
        actions = np.asarray(self._actions)
        self._actions = None
        A = self._act_dim
        if actions.shape != (n, A):
            raise ValueError(
                f"VectorEnvVecEnv: actions must have shape ({n}, {A}) (one row per slot), got "
                f"{actions.shape}"
            )
        obs, rew, term, trunc, infos = self.vector_env.step_arrays(actions.reshape(B, N, A))
        self.last_infos = infos
        ended = infos["_final_observation"]
        dones = np.repeat(ended, N)
        rewards = rew.reshape(n).astype(np.float32)
        slot_infos = [{_TRUNC: False} for _ in range(n)]
        if ended.any():
            final_obs = infos["final_observation"]
            limit = trunc & ~term
            for k in np.flatnonzero(ended).tolist():
                t = bool(limit[k])
                for j in range(N):
                    slot_infos[k * N + j] = {_TRUNC: t, _TERMINAL: final_obs[k, j]}
        if self.info_keys:
            self._add_info_keys(slot_infos, infos["final_info"])
        return obs.reshape(n, self._obs_dim), rewards, dones, slot_infos

    def _add_info_keys(self, slot_infos: list[dict], step_info: dict[str, np.ndarray]) -> None:
        B, N = self.n_copies, self.n_agents
        for key in self.info_keys:
            arr = step_info[key]
            if arr.ndim >= 2 and arr.shape[:2] == (B, N):
                flat = arr.reshape(B * N, *arr.shape[2:])
            else:  # per copy
                flat = np.repeat(arr, N, axis=0)
            for info, value in zip(slot_infos, flat, strict=True):
                info[key] = value

    # ------------------------------------------------------------------- render
    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``rgb_array`` frame per copy for copies ``0 .. min(render_copies, B) - 1``."""
        n = min(self.render_copies, self.n_copies)
        venv = self.vector_env
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"VectorEnvVecEnv: the render mode is {self.render_mode}, but get_images() needs "
                "'rgb_array' (pass render_mode='rgb_array')",
                stacklevel=2,
            )
            return [None] * n
        keep = venv.render_copy
        try:
            frames = []
            for k in range(n):
                venv.render_copy = k
                frames.append(venv.render())
        finally:
            venv.render_copy = keep
        return frames

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """The frames of :meth:`get_images` tiled into one image (SB3's ``VecEnv.render``)."""
        return super().render(mode=mode)

    def close(self) -> None:
        self.vector_env.close()

    # ------------------------------------------------ attribute access per slot
    # Every slot's env is the one vector env: these act on it once.
    def _count(self, indices: VecEnvIndices) -> int:
        return len(list(self._get_indices(indices)))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """``getattr(vector_env, attr_name)``, once per index (the same object)."""
        return [getattr(self.vector_env, attr_name)] * self._count(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set it on the vector env; all slots share it, so ``indices`` must be all of them."""
        idx = set(self._get_indices(indices))
        if idx != set(range(self.num_envs)):
            raise ValueError(
                "VectorEnvVecEnv: set_attr acts on the one vector env that every slot shares; "
                "pass indices=None (all slots)"
            )
        setattr(self.vector_env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Call the vector env's method once; its result, once per index."""
        result = getattr(self.vector_env, method_name)(*method_args, **method_kwargs)
        return [result] * self._count(indices)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """False per index (the vector env is no ``gymnasium.Wrapper``), unless it is one."""
        return [isinstance(self.vector_env, wrapper_class)] * self._count(indices)

    def __repr__(self) -> str:
        return (
            f"VectorEnvVecEnv(num_envs={self.num_envs}: {self.n_copies} copies x "
            f"{self.n_agents} agents)"
        )


class ParallelEnvVecEnv(VecEnv):
    """SB3 vector env whose slots are the agents of one or more parallel envs.

    A Python loop over the parallel envs at every step: for flexmas_env prefer
    :class:`VectorEnvVecEnv`; this one serves any other ``ParallelEnv`` (or a
    wrapped one). The parallel envs must end all their agents at once (flexmas_env
    does).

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

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next reset: parallel env ``k`` (all its slots) gets ``seed + k``."""
        seed = _draw_seed(seed)
        self._seeds = [seed + k for k in range(len(self.envs)) for _ in range(self.n_agents)]
        return self._seeds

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
