"""Fill numba's cache: every compiled kernel that a run of ``flexmas_v0`` may call, once.

The engine's passes (:mod:`flexmas_env.core.passes`) and the reference controller's
(:mod:`flexmas_env.reference.compiled`) are compiled on their first call and cached on disk
(``cache=True``; :mod:`flexmas_env.compile_cache` says where). In a fresh checkout that
first call costs about ten seconds; afterwards a process loads them in a fraction of a
second. :func:`warm` makes those first calls ahead of time: the single env and the
vector env (reset, a step), the paper's controller on both (faithful and practical
laws, the paper's trigger and a send-on-delta rule, per-copy knobs) and the physics'
pieces outside a step (energies, actuators, the uncertainty), so that a user's first run
starts at once. ``make install`` runs it (``python -m
flexmas_env.analysis.warmup``); running it again only loads the cache.

Nothing here is measured: ``benchmarks/bench_compile.py`` times the cold and the warm
first use, kernel by kernel.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from flexmas_env.analysis.rollout import rollout, rollout_batch
from flexmas_env.envs.parallel import FlexMASParallelEnv
from flexmas_env.envs.vector import FlexMASVectorEnv
from flexmas_env.reference.controller import PaperETCController
from flexmas_env.reference.gains import codesign_send_on_delta_params
from flexmas_env.reference.interface import CODESIGN_OPTIONS
from flexmas_env.reference.triggers import SendOnDeltaETC

__all__ = ["warm", "main"]

#: Samples of each warm-up run: enough for every kernel of a step to run.
_CYCLES = 3


def warm() -> float:
    """Call every compiled kernel once (loading or compiling it); the seconds it took."""
    t0 = time.perf_counter()
    env = FlexMASParallelEnv(max_cycles=_CYCLES)
    env.reset(seed=0)
    env.step({a: np.zeros(4, dtype=np.float32) for a in env.possible_agents})
    for variant in ("faithful", "practical"):
        rollout(env, PaperETCController(env, variant=variant), seed=0)
    venv = FlexMASVectorEnv(2, max_cycles=_CYCLES)
    venv.reset_arrays(seed=0)
    venv.step_arrays(np.zeros((2, venv.n_agents, 4)))
    rollout_batch(venv, PaperETCController(venv, variant="practical"), seeds=[0, 1])
    scale = np.asarray(env.action_scale)
    sod = SendOnDeltaETC(codesign_send_on_delta_params(env.n_agents), scale=scale)
    ctrl = PaperETCController(venv, trigger=sod, variant="practical", options=CODESIGN_OPTIONS)
    obs, _ = venv.reset_arrays(seed=0)
    ctrl.reset_batch(2)
    ctrl.law.set_copy_knobs(
        k=ctrl.gains.k * np.ones((2, 1, 1)), phi_floor=np.ones((2, venv.n_agents))
    )
    ctrl.act(obs)
    sim = venv.engine.sim  # the physics' own compiled pieces, outside the step
    sim.vibration_energy_parts_nb()
    sim.actuator(np.zeros((2, venv.n_agents, 2)))
    if sim.uncertainty is not None:
        sim.uncertainty.nonlinear(sim.signals, 0.0)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """``python -m flexmas_env.analysis.warmup``: fill the cache, say how long it took."""
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    seconds = warm()
    print(f"flexmas_env: compiled kernels ready in {seconds:.1f} s (numba cache filled)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
