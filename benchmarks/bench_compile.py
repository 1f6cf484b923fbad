"""The first-call cost of the engine's compiled passes (:mod:`flexmas_env.core.passes`, numba).

numba compiles each pass for the argument types it first sees and caches the
machine code on disk (``cache=True``, in the package's ``__pycache__``, or
``NUMBA_CACHE_DIR``). This measures, each in a fresh process:

``cold``       an empty cache directory: the compile a checkout pays on first use
               without ``make install``'s warm-up;
``installed``  a fresh cache directory filled by ``python -m flexmas_env.analysis.warmup``
               first (the last step of ``make install``): a fresh clone's first use;
``warm``       the cold run's directory again: what every later process pays (loading);

for one script: ``import flexmas_env``, ``parallel_env().reset()`` and one step, then
the same for ``vector_env(2)`` (the batched signatures), so the time covers the
kernels every front uses, then a first reference rollout (the paper's controller, 10 ms:
its kernels), and numba's compile events of the cold run (seconds per
kernel). ``make demo`` and ``make test`` install first, so they run installed.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_compile.py`` (prints a table and JSON).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Issue 25's target: the first resets and steps of a fresh clone (installed) over the cold.
TARGET = 0.5

#: What a fresh process runs; it prints (JSON) its import time, its first reset + step time
#: and numba's compile events: seconds per kernel (a kernel's time includes the kernels it
#: compiles inside it, so the column does not add up to the total).
SCRIPT = """
import json, time
t0 = time.perf_counter()
import numpy as np
from numba.core import event
import flexmas_env
t1 = time.perf_counter()
rec = event.RecordingListener()
event.register("numba:compile", rec)
env = flexmas_env.parallel_env()
env.reset(seed=0)
env.step({a: np.zeros(4, dtype=np.float32) for a in env.possible_agents})
v = flexmas_env.vector_env(2)
v.reset_arrays(seed=[0, 1])
v.step_arrays(np.zeros((2, v.n_agents, 4)))
t2 = time.perf_counter()
from flexmas_env.analysis.rollout import rollout
from flexmas_env.reference.controller import PaperETCController
short = flexmas_env.parallel_env(horizon=0.01)
rollout(short, PaperETCController(short), seed=0)
t3 = time.perf_counter()
starts, kernels = {}, {}
for ts, e in rec.buffer:
    d = e.data["dispatcher"]
    key = (id(d), str(e.data["args"]))
    if e.is_start:
        starts[key] = ts
    else:
        name = d.py_func.__module__ + "." + d.py_func.__name__
        kernels[name] = kernels.get(name, 0.0) + ts - starts[key]
print(json.dumps({"import_s": t1 - t0, "first_steps_s": t2 - t1, "first_rollout_s": t3 - t2,
                  "kernels": kernels}))
"""


def _once(cache_dir: str) -> tuple[float, float, float, dict, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir, "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    out = json.loads(
        subprocess.run(
            [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, cwd=ROOT,
            check=True,
        ).stdout
    )
    total = time.perf_counter() - t0
    return out["import_s"], out["first_steps_s"], total, out["kernels"], out["first_rollout_s"]


def install_warmup(cache_dir: str) -> float:
    """Seconds of ``python -m flexmas_env.analysis.warmup`` in a fresh process (``make
    install``'s last step) on ``cache_dir``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir, "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "flexmas_env.analysis.warmup"], capture_output=True, env=env,
        cwd=ROOT, check=True,
    )
    return time.perf_counter() - t0


def run(repeats: int = 2) -> dict:
    """Cold, installed and warm first calls, each the best of ``repeats`` fresh processes.

    Returns
    -------
    dict
        ``cold`` (an empty cache), ``installed`` (after ``make install``'s warm-up, in a
        fresh cache) and ``warm`` (the cold run's cache again): ``import_s`` (``import
        flexmas_env``), ``first_steps_s`` (the first resets and steps of a single and a
        vector env: compile or load), ``first_rollout_s`` (then a 10 ms rollout of the
        paper's controller: its kernels), ``process_s`` (the whole process, interpreter
        start included); ``kernels``: the cold run's compile seconds per kernel;
        ``warmup_s``: the warm-up itself on an empty cache (paid once, at install).
    """
    cold, warm, installed, warmups = [], [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="flexmas_numba_") as d:
            cold.append(_once(d))
            warm.append(_once(d))
        with tempfile.TemporaryDirectory(prefix="flexmas_numba_") as d:
            warmups.append(install_warmup(d))
            installed.append(_once(d))
    out: dict = {}
    for name, runs in (("cold", cold), ("installed", installed), ("warm", warm)):
        best = min(runs, key=lambda r: r[2])
        out[name] = {
            "import_s": best[0],
            "first_steps_s": best[1],
            "process_s": best[2],
            "first_rollout_s": best[4],
        }
    best_cold = min(cold, key=lambda r: r[2])
    out["kernels"] = dict(sorted(best_cold[3].items(), key=lambda kv: -kv[1]))
    out["warmup_s"] = min(warmups)
    out["repeats"] = repeats
    # issue 25's target: a fresh clone's first use at most half the cold one (first steps)
    ratio = out["installed"]["first_steps_s"] / out["cold"]["first_steps_s"]
    out["target"] = {"installed_over_cold": ratio, "target": TARGET, "met": ratio <= TARGET}
    return out


def table(r: dict) -> str:
    lines = [
        "| numba cache | import flexmas_env s | first reset + step (single, vector) s "
        "| then a first reference rollout s | process s |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in ("cold", "installed", "warm"):
        x = r[name]
        lines.append(
            f"| {name} | {x['import_s']:.2f} | {x['first_steps_s']:.2f} "
            f"| {x['first_rollout_s']:.2f} | {x['process_s']:.2f} |"
        )
    lines += ["", f"warm-up at install (python -m flexmas_env.analysis.warmup, empty cache): "
              f"{r['warmup_s']:.1f} s", "", "| kernel (cold compile) | s |", "|---|---:|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in r["kernels"].items()]
    return "\n".join(lines)


if __name__ == "__main__":
    result = run()
    print(table(result))
    print(json.dumps(result, indent=2))
