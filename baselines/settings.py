"""The settings of ``flexmas-eval`` that other modules share (``flexmas-train``'s final
evaluation uses :data:`EVAL_DEFAULTS` and :data:`MAX_EPISODES`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

PROG = "flexmas-eval"


FORMATS = ("table", "json", "csv", "markdown")


MANIFEST = "manifest.json"


#: Env kwargs of an evaluation unless a model's config or an option says otherwise: run
#: through constraint violations so every policy is measured over the whole horizon.
EVAL_DEFAULTS: Mapping[str, Any] = {"terminate_on_violation": False}


#: Default number of deflection profiles kept per episode (for the heat maps).
MAX_PROFILES = 1000


#: Default bound on the episodes per policy of one run (``--max-episodes`` raises it).
MAX_EPISODES = 10000


#: Default ``--batch``: episodes of one policy run together as copies of one vector env.
#: A recorded 20 s episode at 1 ms (6 agents) takes about 20 MB of recording buffers
#: while its chunk runs (plus 23 MB for its trajectory while it is measured), so a chunk
#: of 32 needs about 0.7 GB per worker process; larger batches gain little speed.
DEFAULT_BATCH = 32


#: ``--sampling`` modes.
SAMPLING_MODES = ("native", "common")


#: ``--backend`` choices (:mod:`baselines.ray_backend` for ``ray``).
BACKENDS = ("local", "ray")
