"""The first-call cost of the engine's compiled passes (:mod:`flexmas_env.core.passes`, numba).

numba compiles each pass for the argument types it first sees and caches the
machine code on disk (``cache=True``, in the package's ``__pycache__``, or
``NUMBA_CACHE_DIR``). This measures, each in a fresh process:

``cold``   an empty cache directory: the compile a new checkout pays once;
``warm``   the same directory again: what every later process pays (loading);

for one script: ``import flexmas_env``, ``parallel_env().reset()`` and one step, then
the same for ``vector_env(2)`` (the batched signatures), so the time covers the
kernels every front uses. ``make demo`` and ``make test`` run warm after the
first one.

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

#: What a fresh process runs; it prints its import time and its first reset + step time.
SCRIPT = """
import time
t0 = time.perf_counter()
import numpy as np
import flexmas_env
t1 = time.perf_counter()
env = flexmas_env.parallel_env()
env.reset(seed=0)
env.step({a: np.zeros(4, dtype=np.float32) for a in env.possible_agents})
v = flexmas_env.vector_env(2)
v.reset_arrays(seed=[0, 1])
v.step_arrays(np.zeros((2, v.n_agents, 4)))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def _once(cache_dir: str) -> tuple[float, float, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir, "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, cwd=ROOT,
        check=True,
    ).stdout.split()
    total = time.perf_counter() - t0
    return float(out[0]), float(out[1]), total


def run(repeats: int = 2) -> dict:
    """Cold and warm first calls, each the best of ``repeats`` fresh processes.

    Returns
    -------
    dict
        ``cold`` and ``warm``: ``import_s`` (``import flexmas_env``), ``first_steps_s``
        (the first resets and steps of a single and a vector env: compile or load),
        ``process_s`` (the whole process, interpreter start included).
    """
    cold, warm = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="flexmas_numba_") as d:
            cold.append(_once(d))
            warm.append(_once(d))
    out = {}
    for name, runs in (("cold", cold), ("warm", warm)):
        best = min(runs, key=lambda r: r[2])
        out[name] = {"import_s": best[0], "first_steps_s": best[1], "process_s": best[2]}
    out["repeats"] = repeats
    return out


def table(r: dict) -> str:
    lines = [
        "| numba cache | import flexmas_env s | first reset + step (single, vector) s "
        "| process s |",
        "|---|---:|---:|---:|",
    ]
    for name in ("cold", "warm"):
        x = r[name]
        lines.append(
            f"| {name} | {x['import_s']:.2f} | {x['first_steps_s']:.2f} | {x['process_s']:.2f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    result = run()
    print(table(result))
    print(json.dumps(result, indent=2))
