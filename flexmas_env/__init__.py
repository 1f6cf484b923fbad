"""flexmas_env: networked flexible-link manipulators under event-triggered boundary control.

A multi-agent RL environment (PettingZoo) built on an energy-consistent
finite-difference model of Euler-Bernoulli beams on rotating hubs, with
backlash/saturation actuators, disturbances, modelling uncertainties and a
signed digraph (bipartite consensus tracking). See the README; the model the
code implements is specified in ``docs/model.md``.

Entry points: :func:`parallel_env` (the parallel environment, the native form),
:func:`vector_env` (``B`` copies in one batched engine, dicts of ``(B, ...)`` arrays),
:func:`env` (the AEC form, PettingZoo's ``parallel_to_aec`` of it) and
:data:`raw_env`, the unwrapped **parallel** class ``FlexMASParallelEnv``
(``raw_env(**kw)`` is the same environment as ``parallel_env(**kw)``). Unlike
PettingZoo's own environments, where ``raw_env`` is the AEC class, the AEC form
here is ``env()``.

``import flexmas_env`` imports neither torch nor stable-baselines3.
"""

import flexmas_env.compile_cache  # noqa: F401  (first: a cache folder for numba)
from flexmas_env.core.reward import RewardWeights
from flexmas_env.core.simulator import DEFAULT_SEGMENTS, NetworkSimulator
from flexmas_env.envs.vector import FlexMASVectorEnv, vector_env
from flexmas_env.flexmas_v0 import env, parallel_env, raw_env
from flexmas_env.network.generator import SCENARIO_GENERATORS, make_scenario, random_scenario
from flexmas_env.network.graph import SignedDigraph, agent_name, paper_graph
from flexmas_env.network.scenario import NetworkScenario, paper_scenario
from flexmas_env.physics.parameters import ActuatorParams, ManipulatorParams

__version__ = "0.2.0"

__all__ = [
    "ActuatorParams",
    "FlexMASVectorEnv",
    "SCENARIO_GENERATORS",
    "DEFAULT_SEGMENTS",
    "ManipulatorParams",
    "NetworkScenario",
    "NetworkSimulator",
    "RewardWeights",
    "SignedDigraph",
    "agent_name",
    "env",
    "make_scenario",
    "paper_graph",
    "paper_scenario",
    "parallel_env",
    "random_scenario",
    "raw_env",
    "vector_env",
]
