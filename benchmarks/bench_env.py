"""Env steps per second of ``flexmas_v0`` through the PettingZoo parallel API (dict actions).

The single env is the ``B = 1`` adapter on the batched engine. Random actions
(uniform in the action space, about half of the transmit flags set) are sampled
as dicts *before* the timed loop, so the number measures the environment alone:
action validation, physics, observations, rewards, infos and the returned
dicts. The default scenario (all physics on); ``terminate_on_violation`` is off
so that random actions run full episodes (an episode end inside the loop
triggers a reset, which is timed too but happens at most once per 20000 steps).
Target (issue 16): the dict step in at most twice the time of the env's own
simulator (``NetworkSimulator(batch_size=1).step``) on the same commands.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_env.py``.
"""

from __future__ import annotations

import cProfile
import json
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flexmas_env.flexmas_v0 import parallel_env  # noqa: E402

#: Issue 16's target: the dict step over its simulator's step (same commands, same run).
TARGET_OVER_SIMULATOR = 2.0


def bench_env(n_steps: int = 250, repeats: int = 40, seed: int = 0) -> dict:
    """Time ``env.step`` on the default scenario with pre-sampled random dict actions.

    Parameters
    ----------
    n_steps : int
        Env steps per timed repeat (short repeats: on a shared machine the best of
        many short ones is the least disturbed).
    repeats : int
        Timed repeats; the best (least disturbed) one is reported.
    seed : int
        Seed of the actions and of ``reset``.

    Returns
    -------
    dict
        ``env_steps_per_s``, ``agent_steps_per_s``, ``us_per_step`` (best repeat),
        ``us_per_step_median``, ``cpu_us_per_step`` (CPU time of the best repeat),
        ``physics_us_per_step`` (the env's own simulator stepped alone, best repeat),
        ``calls_per_step`` (Python function calls per dict step, cProfile's count),
        ``over_simulator`` (their ratio), ``n_agents``, ``n_steps``, ``repeats``,
        ``target_over_simulator`` and ``meets_target``.
    """
    env = parallel_env(terminate_on_violation=False)
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    rng = np.random.default_rng(seed)
    samples = rng.uniform(-1.0, 1.0, size=(n_steps, len(agents), 4)).astype(np.float32)
    actions = [dict(zip(agents, samples[k], strict=True)) for k in range(n_steps)]

    for a in actions[:200]:  # warm-up
        env.step(a)
    times, cpus = [], []
    for _ in range(repeats):
        env.reset(seed=seed)
        step = env.step
        c0 = time.process_time()
        t0 = time.perf_counter()
        for a in actions:
            if not env.agents:
                env.reset()
            step(a)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    k_best = int(np.argmin(times))
    best = times[k_best]

    # Python function calls per dict step (cProfile's count, builtins included)
    prof = cProfile.Profile()
    env.reset(seed=seed)
    prof.enable()
    for a in actions:
        if not env.agents:
            env.reset()
        step(a)
    prof.disable()
    calls = pstats.Stats(prof).total_calls / n_steps

    sim = env.simulator
    held = [np.ascontiguousarray(s[None, :, :2] * env.engine.action_scale, float) for s in samples]
    physics = np.inf
    for _ in range(repeats):
        sim.reset()
        t0 = time.perf_counter()
        for v in held:
            sim.step(v)
        physics = min(physics, time.perf_counter() - t0)
    env.close()

    steps_per_s = n_steps / best
    return {
        "env_steps_per_s": steps_per_s,
        "agent_steps_per_s": steps_per_s * len(agents),
        "us_per_step": 1e6 * best / n_steps,
        "us_per_step_median": 1e6 * float(np.median(times)) / n_steps,
        "cpu_us_per_step": 1e6 * cpus[k_best] / n_steps,
        "physics_us_per_step": 1e6 * physics / n_steps,
        "calls_per_step": calls,
        "n_agents": len(agents),
        "n_steps": n_steps,
        "repeats": repeats,
        "over_simulator": best / physics,
        "target_over_simulator": TARGET_OVER_SIMULATOR,
        "meets_target": bool(best / physics <= TARGET_OVER_SIMULATOR),
    }


if __name__ == "__main__":
    print(json.dumps(bench_env(), indent=2))
