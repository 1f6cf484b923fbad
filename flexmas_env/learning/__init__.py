"""Learning: control modes that put a learned policy in the loop with the reference law.

The top layer: it wraps the vector env (envs) and composes the reference controller's
command law with a policy's actions. Nothing here imports torch or stable-baselines3.

* :mod:`.modes`: the mode vector envs (threshold, residual, trigger, safe-trigger, full,
  schedule); :mod:`.schedule` the ``schedule`` mode's knobs of the co-design's law;
  :mod:`.mode_setup` what they are built from (their options checked, their spaces).
* :mod:`.decisions`: the one implementation of a mode's decisions, shared with the
  trained-policy loader, and the modes' constants.
* :mod:`.staggered_starts`: training episodes that begin out of phase.
"""

from flexmas_env.learning.decisions import MODES
from flexmas_env.learning.modes import ModeVectorEnv, make_mode_env

__all__ = ["MODES", "ModeVectorEnv", "make_mode_env"]
