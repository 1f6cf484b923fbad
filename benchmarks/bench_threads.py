"""The engine's threads: the vector env and the core at 1, 2, 4, ... threads.

For ``B`` = 1024 and 4096 copies of the paper network (the setup of
:func:`benchmarks.bench_core.bench_throughput`: n = 20, dt = 1 ms, frame_skip 1, every
physics term on, random actions sampled outside the timed loop), the vector env
(``vector_env(B, num_threads=T).step_arrays``) and the core
(``NetworkSimulator(..., num_threads=T).step``) are timed at each thread count ``T`` of
1, 2, 4, ... up to the cores this process may use (and that count itself), every count
in every round of repeats (so that all see the same load); each reports its best repeat
and its speed-up over one thread.
Issue 25's target: two threads at least 1.7 times one thread's throughput at both sizes
on a machine with two cores or more. BLAS runs single-threaded inside each thread
(``OMP_NUM_THREADS=1``): the engine's threads are the only ones.

What the machine itself gives is measured beside it (:func:`process_ceiling`): ``T``
independent processes, one thread each, stepping the same vector env for the same few
seconds from the same moment; their summed throughput over one process's is the most
that ``T`` threads could reach (no shared state, no GIL). On a virtual machine whose
vCPUs share one physical core, or that a quota holds to one core, it stays near 1.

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


#: What each process of :func:`process_ceiling` runs: a vector env at B copies, one thread,
#: stepping from a common start time for a fixed duration; it prints agent-steps/s.
_WORKER = """
import sys, time
sys.path.insert(0, {root!r})
import flexmas_env
from benchmarks.bench_core import random_actions
B, start, duration = {B}, {start}, {duration}
env = flexmas_env.vector_env(num_envs=B, num_threads=1, terminate_on_violation=False,
                             max_cycles=10**6)
env.reset_arrays(seed=0)
acts = list(random_actions(20, B, env.n_agents, 1))
for a in acts[:3]:
    env.step_arrays(a)
time.sleep(max(0.0, start - time.time()))
n, t0 = 0, time.perf_counter()
while time.perf_counter() - t0 < duration:
    env.step_arrays(acts[n % 20])
    n += 1
print(B * env.n_agents * n / (time.perf_counter() - t0))
"""


def process_ceiling(B: int, counts: tuple[int, ...], duration: float = 3.0) -> dict[int, float]:
    """Per ``T`` in ``counts``: the summed throughput of ``T`` concurrent single-thread
    processes over one process's (the machine's own scaling, see the module docstring)."""
    import subprocess

    root = str(Path(__file__).resolve().parent.parent)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "FLEXMAS_NUM_THREADS": "1"}
    out, one = {}, None
    for T in counts:
        start = time.time() + 6.0  # every process imported and warmed up by then
        code = _WORKER.format(root=root, B=B, start=start, duration=duration)
        procs = [
            subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                             env=env)
            for _ in range(T)
        ]  # fmt: skip
        total = sum(float(p.communicate()[0]) for p in procs)
        one = one or total
        out[T] = total / one
    return out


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
        envs = {
            T: flexmas_env.vector_env(num_envs=B, num_threads=T, terminate_on_violation=False)
            for T in counts
        }
        sims = {T: NetworkSimulator(sc, batch_size=B, num_threads=T) for T in counts}
        probe = random_actions(2, B, N, 0)
        for env in envs.values():
            env.reset_arrays(seed=0)
            for a in probe:
                env.step_arrays(a)
        t0 = time.perf_counter()
        envs[counts[0]].step_arrays(probe[0])
        n = steps_for(time.perf_counter() - t0, budget_s)
        acts = list(random_actions(n, B, N, 1))
        v = [a[..., :2] * envs[counts[0]].action_scale for a in acts]
        best = {T: [float("inf"), float("inf")] for T in counts}
        for _ in range(repeats):  # every count in each round: all see the same load
            for T in counts:
                env = envs[T]
                if int(env.engine.cycles.max()) + n >= env.max_cycles:
                    env.reset_arrays(seed=0)
                best[T][0] = min(best[T][0], _best(env.step_arrays, acts, 1))
                best[T][1] = min(best[T][1], _best(sims[T].step, v, 1))
        for T in counts:
            env_s, core_s = best[T]
            rows.append(
                {
                    "batch_size": B,
                    "threads": T,
                    "threads_used": envs[T].engine.sim.spans.threads,
                    "env_us_per_step": 1e6 * env_s,
                    "core_us_per_step": 1e6 * core_s,
                    "env_agent_steps_per_s": B * N / env_s,
                    "core_agent_steps_per_s": B * N / core_s,
                    "env_speedup": best[counts[0]][0] / env_s,
                    "core_speedup": best[counts[0]][1] / core_s,
                }
            )
        del envs, sims
    targets = {}
    for B in batch_sizes:
        two = next((r for r in rows if r["batch_size"] == B and r["threads"] == 2), None)
        if two is not None:
            targets[f"env_two_threads_B{B}"] = {
                "value": two["env_speedup"],
                "target": TARGET_TWO_THREADS,
                "met": two["env_speedup"] >= TARGET_TWO_THREADS,
            }
    ceiling = process_ceiling(batch_sizes[0], counts)
    for r in rows:
        r["process_ceiling"] = ceiling[r["threads"]] if r["batch_size"] == batch_sizes[0] else None
    return {
        "cores": cores,
        "rows": rows,
        "targets": targets,
        "process_ceiling": {"batch_size": batch_sizes[0], "by_threads": ceiling},
    }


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
    c = r["process_ceiling"]
    print(
        f"   the machine's own scaling at B = {c['batch_size']}: T independent single-thread "
        "processes, summed throughput over one: "
        + ", ".join(f"T = {t}: {v:.2f}x" for t, v in c["by_threads"].items())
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
