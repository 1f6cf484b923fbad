"""Physics-core benchmark: µs per network step and agent-steps per second."""

from __future__ import annotations

import time

import numpy as np

from flexmas_env import NetworkSimulator, paper_scenario


def _time_steps(sim: NetworkSimulator, n_steps: int, repeats: int = 3) -> float:
    """Best-of-``repeats`` seconds per step with a fixed command."""
    v = np.full((sim.batch_size, sim.n_agents, 2), 1.0)
    best = np.inf
    for _ in range(repeats):
        sim.reset()
        t0 = time.perf_counter()
        for _ in range(n_steps):
            sim.step(v)
        best = min(best, (time.perf_counter() - t0) / n_steps)
    return best


def bench_core(n_segments: int = 20) -> dict:
    """Time the paper network (6 agents, all physics on) for B = 1, 64, 1024."""
    sc = paper_scenario()
    rows = []
    for B, n_steps in ((1, 20000), (64, 2000), (1024, 200)):
        sim = NetworkSimulator(sc, n_segments=n_segments, batch_size=B)
        sec = _time_steps(sim, n_steps)
        rows.append(
            {
                "batch_size": B,
                "n_segments": n_segments,
                "us_per_step": sec * 1e6,
                "agent_steps_per_s": B * sc.n_agents / sec,
            }
        )
    t0 = time.perf_counter()
    NetworkSimulator(sc, n_segments=n_segments, dt=1.234e-3)  # uncached expm
    build = time.perf_counter() - t0
    return {"core": rows, "core_build_s_uncached": build}
