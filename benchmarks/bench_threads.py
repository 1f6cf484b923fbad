"""The engine's threads: the vector env and the core at 1, 2, 4, ... threads.

For ``B`` = 1024 and 4096 copies of the paper network (the setup of
:func:`benchmarks.bench_core.bench_throughput`: n = 20, dt = 1 ms, frame_skip 1, every
physics term on, random actions sampled outside the timed loop), the vector env
(``vector_env(B, num_threads=T).step_arrays``) and the core
(``NetworkSimulator(..., num_threads=T).step``) are timed at each thread count ``T`` of
1, 2, 4, ... up to the cores this process may use (and that count itself), in alternating
repeats; each reports its best repeat and its speed-up over one thread in the same run.
Issue 25's target: two threads at least 1.7 times one thread's throughput at both sizes
on a machine with two cores or more. BLAS runs single-threaded inside each thread
(``OMP_NUM_THREADS=1``): the engine's threads are the only ones.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_threads.py`` (a table and JSON); part of
``make bench``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import flexmas_env  # noqa: E402
from benchmarks.bench_core import random_actions, steps_for  # noqa: E402
from flexmas_env import NetworkSimulator, paper_scenario  # noqa: E402

BATCH_SIZES = (1024, 4096)
#: Issue 25's target: the throughput of two threads over one's, at each of BATCH_SIZES.
TARGET_TWO_THREADS = 1.7


def usable_cores() -> int:
    """The cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def thread_counts(cores: int) -> tuple[int, ...]:
    """1, 2, 4, ... below ``cores``, and ``cores`` itself."""
    out, t = [], 1
    while t < cores:
        out.append(t)
        t *= 2
    out.append(cores)
    return tuple(dict.fromkeys(out))


def _best(fn, seq, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in seq:
            fn(a)
        best = min(best, (time.perf_counter() - t0) / len(seq))
    return best


def bench_threads(
    batch_sizes=BATCH_SIZES, counts: tuple[int, ...] | None = None, budget_s: float = 0.1,
    repeats: int = 7,
) -> dict:
    """The rows ``(B, T)``: seconds per step and agent-steps/s of the env and the core, and
    their speed-up over ``T = 1``; ``targets``: two threads against one at each ``B``."""
    cores = usable_cores()
    counts = counts or thread_counts(cores)
    sc = paper_scenario()
    N = sc.n_agents
    rows = []
    for B in batch_sizes:
        pairs = {}
        for T in counts:
            env = flexmas_env.vector_env(num_envs=B, num_threads=T, terminate_on_violation=False)
            sim = NetworkSimulator(sc, batch_size=B, num_threads=T)
            env.reset_arrays(seed=0)
            probe = random_actions(2, B, N, 0)
            for a in probe:
                env.step_arrays(a)
            t0 = time.perf_counter()
            env.step_arrays(probe[0])
            n = steps_for(time.perf_counter() - t0, budget_s)
            acts = list(random_actions(n, B, N, 1))
            v = [a[..., :2] * env.action_scale for a in acts]
            env_s = core_s = float("inf")
            for _ in range(repeats):  # alternate, so that both see the same load
                if int(env.engine.cycles.max()) + n >= env.max_cycles:
                    env.reset_arrays(seed=0)
                env_s = min(env_s, _best(env.step_arrays, acts, 1))
                core_s = min(core_s, _best(sim.step, v, 1))
            pairs[T] = (env_s, core_s)
            rows.append(
                {
                    "batch_size": B,
                    "threads": T,
                    "threads_used": env.engine.sim.spans.threads,
                    "env_us_per_step": 1e6 * env_s,
                    "core_us_per_step": 1e6 * core_s,
                    "env_agent_steps_per_s": B * N / env_s,
                    "core_agent_steps_per_s": B * N / core_s,
                    "env_speedup": pairs[counts[0]][0] / env_s,
                    "core_speedup": pairs[counts[0]][1] / core_s,
                }
            )
            del env, sim
    targets = {}
    for B in batch_sizes:
        two = next((r for r in rows if r["batch_size"] == B and r["threads"] == 2), None)
        if two is not None:
            targets[f"env_two_threads_B{B}"] = {
                "value": two["env_speedup"],
                "target": TARGET_TWO_THREADS,
                "met": two["env_speedup"] >= TARGET_TWO_THREADS,
            }
    return {"cores": cores, "rows": rows, "targets": targets}


def print_threads(r: dict) -> None:
    print(
        f"\n8. Threads (num_threads; {r['cores']} usable cores; BLAS single-threaded): vector "
        "env and core,\n   agent-steps/s and speed-up over one thread in the same run"
    )
    print("   B     threads  env agent-steps/s  speed-up  core agent-steps/s  speed-up")
    for x in r["rows"]:
        print(
            f"   {x['batch_size']:<5d} {x['threads']:>7d}  {x['env_agent_steps_per_s']:17.3g}"
            f"  {x['env_speedup']:7.2f}x  {x['core_agent_steps_per_s']:18.3g}"
            f"  {x['core_speedup']:7.2f}x"
        )
    for key, t in r["targets"].items():
        verdict = "met" if t["met"] else "NOT met"
        print(f"   target {key}: {t['value']:.2f}x >= {t['target']}x: {verdict}")
    if not r["targets"]:
        print("   (one usable core: no two-thread target to check)")


if __name__ == "__main__":
    result = bench_threads()
    print_threads(result)
    print(json.dumps(result, indent=2))
