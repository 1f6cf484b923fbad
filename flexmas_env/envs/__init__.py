"""Envs: the API adapters ("fronts") on the engine.

Each front is a thin adapter on :class:`flexmas_env.core.engine.NetworkEngine`: names,
dicts, autoreset and each API's conventions, no physics. Imports core and below.

* :mod:`.parallel`: the PettingZoo parallel environment (``flexmas_v0``; the AEC form is
  PettingZoo's ``parallel_to_aec`` of it, see :mod:`flexmas_env.flexmas_v0`).
* :mod:`.vector`: ``B`` copies in one batched engine (Gymnasium-style vector env).
* :mod:`.base`: what every front shares; :mod:`.render`: drawing the beams.
* :mod:`.torchrl_env` (needs torch and torchrl) and :mod:`.benchmarl_task` (needs
  BenchMARL) are imported only when asked for.
"""

from flexmas_env.envs.parallel import ENV_ID, FlexMASParallelEnv
from flexmas_env.envs.vector import FlexMASVectorEnv, vector_env

__all__ = ["ENV_ID", "FlexMASParallelEnv", "FlexMASVectorEnv", "vector_env"]
