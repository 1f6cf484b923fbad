"""flexmas_v0 for RLlib (new API stack): the env from plain data, registered by one call.

``pip install -e ".[ray]"`` (Ray pins its own gymnasium: use a virtualenv of its own,
as ``make test-ray`` does). Nothing here is imported by ``flexmas_env``.

>>> from training.rllib_env import register_rllib_env
>>> name = register_rllib_env()          # "flexmas_v0"
>>> # PPOConfig().environment(name, env_config={"scenario": "paper", "horizon": 5.0, ...})

``env_config`` is plain data (:mod:`flexmas_env.core.plain_data`): every option of
:func:`flexmas_env.parallel_env` (``scenario`` as ``"paper"``,
``{"generator": "random", "n_agents": 12, "seed": 3}``, a dict of fields, user
functions as ``"module:callable"``), plus two keys of this module:

``variant`` : ``"parallel"`` (default) or ``"batched"``
    ``"parallel"``: one ``parallel_env`` wrapped in RLlib's ``ParallelPettingZooEnv``
    (RLlib vectorizes it as a list of copies, ``num_envs_per_env_runner``).
    ``"batched"``: :class:`BatchedFlexMASEnv`, ``num_copies`` copies of the env in
    one batched engine (:func:`flexmas_env.vector_env`), presented to RLlib as one
    ``MultiAgentEnv`` of ``num_copies * N`` agents (``"manipulator_3#1"`` is agent 3
    of copy 1).
``num_copies`` : int, ``"batched"`` only
    ``B >= 1`` (default 8).

Which is faster
---------------
RLlib's multi-agent env runner vectorizes a ``MultiAgentEnv`` only as a list of copies
(``SyncVectorMultiAgentEnv``), and its per-agent bookkeeping, not the physics, bounds
the sampling. Measured here (2 cores, one local env runner sampling with PPO's default
module, paper scenario N = 6, ``python benchmarks/bench_rllib.py``), in copy-steps/s
(one copy-step = one step of one N-agent env; agent-steps/s = 6 x):

==========  ====  ======================  ======================
frame_skip  B     parallel (B copies)     batched (B in one)
==========  ====  ======================  ======================
10          1     394                     362
10          8     594                     1124
10          32    733                     1272
1           1     360                     458
1           8     858                     1419
1           32    803                     1450
==========  ====  ======================  ======================

The env alone (random actions through the same ``MultiAgentEnv`` API) gives
1.6-1.9 k (parallel) against 9-14 k (batched, B = 8-32) copy-steps/s at frame_skip 10:
RLlib then takes 70-90 % of the time. The batched variant wins by 1.7-1.9x from
B = 8 on, so :func:`training.rllib_train.train_rllib` defaults to it (8 copies).

Either way every agent has the single env's spaces, so one shared module
(``policy_mapping_fn`` to a single module id) serves both, and a policy trained
on one acts on the other. Never rely on the order of ``agents``: RLlib's
PettingZoo wrapper builds it from a set.

Endings (RLlib's ``MultiAgentEnv`` contract)
--------------------------------------------
An agent that ends (``terminated`` or ``truncated``) gets its last observation,
reward and flags in the step that ends it, and nothing after; ``"__all__"`` marks
the end of the RLlib episode. ``agents`` lists the agents of the dicts the last
``reset``/``step`` returned, those that ended in that step included: RLlib's env
check (``check_multiagent_environments``, run by ``build_algo()``) refuses a step
whose dicts name an agent missing from ``agents``, so an adapter that empties
``agents`` in the step that ends it (as PettingZoo's ``ParallelEnv`` does) fails it
whenever the episode ends on the check's single step. An ended agent leaves
``agents`` with the next step; after the last step ``agents`` keeps the agents
that ended in it until :meth:`reset`, and another ``step`` raises ``RuntimeError``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

import flexmas_env
from flexmas_env.core.plain_data import env_kwargs_from_data
from flexmas_env.validation import is_integer

__all__ = [
    "ENV_NAME",
    "VARIANTS",
    "BatchedFlexMASEnv",
    "env_creator",
    "register_rllib_env",
    "split_env_config",
    "copy_agent_id",
    "parse_agent_id",
]

#: The default registered name.
ENV_NAME = "flexmas_v0"
#: The values of ``env_config["variant"]``.
VARIANTS = ("parallel", "batched")
#: Default ``num_copies`` of the batched variant.
DEFAULT_COPIES = 8


def copy_agent_id(agent: str, copy: int) -> str:
    """The RLlib agent id of ``agent`` in copy ``copy`` of the batched variant."""
    return f"{agent}#{copy}"


def parse_agent_id(agent_id: str) -> tuple[str, int]:
    """``("manipulator_3", 1)`` from ``"manipulator_3#1"``; ``(id, 0)`` without ``#``."""
    name, sep, copy = agent_id.rpartition("#")
    return (name, int(copy)) if sep else (agent_id, 0)


def split_env_config(env_config: Mapping[str, Any]) -> tuple[str, int | None, dict[str, Any]]:
    """``(variant, num_copies, parallel_env kwargs)`` from an ``env_config`` (checked).

    Raises
    ------
    ValueError
        For an unknown variant, a bad ``num_copies``, or a bad env option (naming it).
    """
    if not isinstance(env_config, Mapping):
        raise ValueError(f"env_config: must be a dict, got {type(env_config).__name__}")
    cfg = dict(env_config)
    variant = cfg.pop("variant", "parallel")
    if variant not in VARIANTS:
        raise ValueError(f"env_config.variant: must be one of {VARIANTS}, got {variant!r}")
    copies = cfg.pop("num_copies", None)
    if variant == "parallel":
        if copies is not None:
            raise ValueError(
                "env_config.num_copies: only the 'batched' variant takes it (the 'parallel' "
                "variant is vectorized by RLlib's num_envs_per_env_runner)"
            )
    else:
        copies = DEFAULT_COPIES if copies is None else copies
        if not is_integer(copies) or copies < 1:
            raise ValueError(f"env_config.num_copies: must be an integer >= 1, got {copies!r}")
        copies = int(copies)
    if cfg.get("render_mode") is not None:
        raise ValueError("env_config.render_mode: RLlib never renders; leave it out")
    return variant, copies, env_kwargs_from_data(cfg)


class _PettingZooEnv(ParallelPettingZooEnv):
    """RLlib's wrapper with the per-agent spaces of the new API stack and without infos.

    The infos of ``parallel_env`` (per-agent dicts of arrays) are dropped: RLlib
    stores every info of every agent in its episodes and reads none of them.
    """

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.possible_agents = list(env.possible_agents)
        self.agents = list(env.possible_agents)
        self.observation_spaces = {a: env.observation_space(a) for a in self.possible_agents}
        self.action_spaces = {a: env.action_space(a) for a in self.possible_agents}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, _ = self.par_env.reset(seed=seed, options=options)
        self.agents = list(self.par_env.possible_agents)
        return obs, {}

    def step(self, action_dict):
        # par_env.step raises RuntimeError after the end (its agents are empty then)
        obs, rew, term, trunc, _ = self.par_env.step(action_dict)
        # The agents of this step's dicts, the ended ones included (module docstring,
        # "Endings"); par_env.agents is empty after the last step, ours is not.
        self.agents = list(obs)
        term["__all__"] = all(term.values())
        trunc["__all__"] = all(trunc.values())
        return obs, rew, term, trunc, {}

    def render(self):
        return self.par_env.render()


class BatchedFlexMASEnv(MultiAgentEnv):
    """``B`` copies of flexmas_v0 (one batched engine) as one ``MultiAgentEnv`` of ``B * N`` agents.

    Agent ``"manipulator_i#b"`` is agent ``i`` of copy ``b``; all copies start
    together at :meth:`reset` (copy ``b`` seeded ``seed + b``). A copy that
    terminates (a violation) drops out: its agents send ``terminated`` once, with
    their last observation, and are absent from the dicts until the next reset,
    while its slot in the engine runs on unread. ``agents`` keeps them for the step
    that ends them and drops them with the next one (the module docstring's
    "Endings": RLlib's env check needs it). The RLlib episode ends when every copy
    has ended (all copies truncate together at the horizon); stepping it then
    raises ``RuntimeError`` until :meth:`reset`. Infos are empty.

    Parameters
    ----------
    num_copies : int
        ``B >= 1``.
    **kwargs
        The keyword arguments of :func:`flexmas_env.parallel_env` (objects).
    """

    def __init__(self, num_copies: int = DEFAULT_COPIES, **kwargs: Any) -> None:
        super().__init__()
        self._venv = venv = flexmas_env.vector_env(
            num_envs=num_copies, autoreset_mode="next_step", **kwargs
        )
        self.num_copies = B = venv.num_envs
        self.base_agents = tuple(venv.possible_agents)
        N = len(self.base_agents)
        self._ids = [[copy_agent_id(a, b) for a in self.base_agents] for b in range(B)]
        self._flat_ids = [aid for row in self._ids for aid in row]
        self.possible_agents = list(self._flat_ids)
        self.agents = list(self._flat_ids)
        obs_space = venv.single_observation_space(self.base_agents[0])
        act_space = venv.single_action_space(self.base_agents[0])
        self.observation_spaces = dict.fromkeys(self._flat_ids, obs_space)
        self.action_spaces = dict.fromkeys(self._flat_ids, act_space)
        self._alive = np.ones(B, dtype=bool)  # copies whose agents act in the next step
        self._listed = np.ones(B, dtype=bool)  # copies whose agents are in self.agents
        self._actions = np.zeros((B, N, 4))
        self._index = {aid: (b, i) for b, row in enumerate(self._ids) for i, aid in enumerate(row)}

    @property
    def vector_env(self) -> flexmas_env.FlexMASVectorEnv:
        """The batched env underneath."""
        return self._venv

    def _obs_dict(self, obs: np.ndarray, copies: np.ndarray) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for b in np.flatnonzero(copies):
            row = self._ids[b]
            for i, aid in enumerate(row):
                out[aid] = obs[b, i]
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, _ = self._venv.reset_arrays(seed=seed, options=options)
        obs = obs.copy()  # RLlib keeps the arrays: never hand out the engine's buffers
        self._alive[:] = True
        self._set_agents(self._alive)
        return self._obs_dict(obs, self._alive), {}

    def _set_agents(self, copies: np.ndarray) -> None:
        """``agents``: the agents of the copies ``copies`` (B,), rebuilt only on a change."""
        if not np.array_equal(copies, self._listed):
            self.agents = [aid for b in np.flatnonzero(copies) for aid in self._ids[b]]
            self._listed = copies.copy()

    def step(self, action_dict: Mapping[str, Any]):
        live = self._alive
        if not live.any():
            raise RuntimeError(
                "BatchedFlexMASEnv: step() after every copy has ended; call reset() first"
            )
        A = self._actions
        A[:] = 0.0
        index = self._index
        for aid, act in action_dict.items():
            b, i = index[aid]
            A[b, i] = act
        obs, rew, term, trunc, _ = self._venv.step_arrays(A)
        obs = obs.copy()
        ended = (term | trunc) & live
        obs_d: dict[str, np.ndarray] = {}
        rew_d: dict[str, float] = {}
        term_d: dict[str, bool] = {}
        trunc_d: dict[str, bool] = {}
        for b in np.flatnonzero(live):
            t, tr = bool(term[b]), bool(trunc[b])
            rb = rew[b]
            for i, aid in enumerate(self._ids[b]):
                obs_d[aid] = obs[b, i]
                rew_d[aid] = float(rb[i])
                term_d[aid] = t
                trunc_d[aid] = tr
        # agents: those of this step's dicts, the copies ended now included (RLlib's env
        # check); they leave it with the next step, when they are no longer in the dicts.
        self._set_agents(live)
        self._alive = live = live & ~ended
        done = not live.any()
        # The episode ends with the last copy. Truncated when some copy truncated now (the
        # horizon: those agents bootstrap), else terminated; each agent keeps its own flags.
        trunc_d["__all__"] = done and bool((trunc & ended).any())
        term_d["__all__"] = done and not trunc_d["__all__"]
        return obs_d, rew_d, term_d, trunc_d, {}

    def render(self):
        return self._venv.render()

    def close(self) -> None:
        self._venv.close()


def env_creator(env_config: Mapping[str, Any]) -> MultiAgentEnv:
    """The RLlib env of ``env_config`` (plain data; the module docstring lists the keys)."""
    variant, copies, kwargs = split_env_config(env_config)
    if variant == "parallel":
        return _PettingZooEnv(flexmas_env.parallel_env(**kwargs))
    return BatchedFlexMASEnv(num_copies=copies, **kwargs)


def register_rllib_env(name: str = ENV_NAME) -> str:
    """Register :func:`env_creator` with RLlib / Tune under ``name``; returns ``name``.

    Call it in the driver before building the algorithm; RLlib ships the registry
    to its env runners.
    """
    from ray.tune.registry import register_env

    if not isinstance(name, str) or not name:
        raise ValueError(f"register_rllib_env: name must be a non-empty str, got {name!r}")
    register_env(name, env_creator)
    return name


def single_spaces(env_config: Mapping[str, Any]) -> tuple[gymnasium.Space, gymnasium.Space]:
    """The per-agent observation and action spaces of ``env_config`` (no episode run)."""
    _, _, kwargs = split_env_config(env_config)
    env = flexmas_env.parallel_env(**kwargs)
    agent = env.possible_agents[0]
    return env.observation_space(agent), env.action_space(agent)
