"""Analysis: recorded episodes and what they cost.

Imports the envs layer and below; the reference controller only as a policy to run.

* :mod:`.rollout`: run any policy on ``flexmas_v0`` (one env or a batch) and record it.
* :mod:`.trajectory`: one recorded episode and the statistics of its time series.
* :mod:`.memory`: the memory a run needs, estimated from its shapes.
"""

from flexmas_env.analysis.memory import estimate_memory
from flexmas_env.analysis.rollout import rollout, rollout_batch
from flexmas_env.analysis.trajectory import Trajectory, event_statistics, settling_time

__all__ = [
    "Trajectory",
    "estimate_memory",
    "event_statistics",
    "rollout",
    "rollout_batch",
    "settling_time",
]
