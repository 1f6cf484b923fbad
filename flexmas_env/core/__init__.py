"""Core: the batched simulator and the engine, the one place a step happens.

Imports physics and network (and :mod:`flexmas_env.validation`); not the reference
controller, no API adapter. Arrays in and out, ``(B, N, ...)`` over ``B`` copies of
``N`` agents; no dicts, no agent names.

* :mod:`.simulator`: exact ZOH stepping of a batch of manipulator networks.
* :mod:`.engine`: :class:`~.engine.NetworkEngine`, actions to observations, rewards and
  endings (:mod:`.observing` what it observes of its copies); :mod:`.passes`,
  :mod:`.observation_pass` and :mod:`.score_pass` its compiled passes (numba), the only
  implementation of them, on the named records of :mod:`.operands`.
* :mod:`.copy_parameters`: the per-copy parameters of the simulator.
* :mod:`.observations`, :mod:`.reward`: the observation layout and the reward terms'
  weights and bounds; :mod:`.formulas` the readable oracles of the observations and
  rewards the tests check the compiled passes against (nothing in the runtime path
  calls them).
* :mod:`.initial_states`: the randomized start of an episode.
* :mod:`.options`: every option of every front, declared once; :mod:`.env_config` the
  validated options of one environment; :mod:`.plain_data` the options as plain data.
"""

from flexmas_env.core.engine import INFO_KEYS, TERMINATION_REASONS, NetworkEngine
from flexmas_env.core.env_config import EnvConfig, make_config
from flexmas_env.core.options import OPTIONS
from flexmas_env.core.plain_data import env_kwargs_from_data, env_kwargs_to_data
from flexmas_env.core.reward import REWARD_TERMS, RewardWeights
from flexmas_env.core.simulator import DEFAULT_SEGMENTS, NetworkSimulator

__all__ = [
    "DEFAULT_SEGMENTS",
    "INFO_KEYS",
    "OPTIONS",
    "REWARD_TERMS",
    "TERMINATION_REASONS",
    "EnvConfig",
    "NetworkEngine",
    "NetworkSimulator",
    "RewardWeights",
    "env_kwargs_from_data",
    "env_kwargs_to_data",
    "make_config",
]
