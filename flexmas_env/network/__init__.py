"""Network: the agents together, as a frozen scenario.

Imports only :mod:`flexmas_env.physics` (and :mod:`flexmas_env.validation`).

* :mod:`.graph`: the signed communication digraph, leader pinning, interaction matrices.
* :mod:`.scenario`: a network scenario (plants, actuators, graph, leader, constraints);
  :func:`~.scenario.paper_scenario` holds every number of the paper's plant.
* :mod:`.generator`: random scenarios satisfying Assumption 1, and the name registry.
* :mod:`.scenario_data`: a scenario as plain data (dicts, lists, numbers, strings) and back.
"""

from flexmas_env.network.generator import SCENARIO_GENERATORS, make_scenario, random_scenario
from flexmas_env.network.graph import SignedDigraph, agent_name, paper_graph
from flexmas_env.network.scenario import NetworkScenario, paper_scenario
from flexmas_env.network.scenario_data import scenario_from_data, scenario_to_data

__all__ = [
    "SCENARIO_GENERATORS",
    "NetworkScenario",
    "SignedDigraph",
    "agent_name",
    "make_scenario",
    "paper_graph",
    "paper_scenario",
    "random_scenario",
    "scenario_from_data",
    "scenario_to_data",
]
