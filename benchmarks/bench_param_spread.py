"""Per-copy parameters (``param_spread``): the cost of building every copy's step blocks.

With ``param_spread=10`` every copy-agent of ``vector_env(num_envs=B)`` gets its own
step block (one exact ZOH matrix exponential of a ``(S + 2) x (S + 2)`` augmented
matrix, :func:`flexmas_env.core.simulator.step_blocks`). In a fresh subprocess (so that
its peak memory is its own; :func:`benchmarks.bench_core.maxrss_mb`) this measures:

* ``construct_reset_s``: ``vector_env(num_envs=B, param_spread=10)`` plus its first
  ``reset(seed=0)`` (every copy draws its parameters, ``B N`` blocks are built);
* ``bare_expm_s``: a loop of ``scipy.linalg.expm`` over the augmented matrices of the
  same ``B N`` blocks (built beforehand, outside the timed loop), in the same process,
  and ``ratio = construct_reset_s / bare_expm_s`` (issue 16's target: at most 1.5);
* ``peak_over_warmup_mb``: the peak resident memory over its value after the imports
  and a warm-up (a ``num_envs=1`` env reset and stepped once: it loads the compiled
  kernels, whose tens of MB do not grow with B; ``peak_over_imports_mb`` counts them),
  and ``store_mb``, the bytes of the per-copy block store (``N B (S + 2) (S + 2 +
  n_signals)`` doubles), ``memory_ratio`` their ratio (target: at most 1.15: every
  block held once, no second copy in a cache, no full-size temporaries);
* ``same_seeds_s``: ``reset(seed=0)`` again (unchanged parameters keep their blocks,
  no exponential is computed), and ``autoreset_us_per_copy``: a masked reset of
  ``autoreset_copies`` copies with new seeds (each redraws its parameters: ``N`` new
  blocks per copy), per copy, against ``bare_expm_us_per_copy`` (``N`` bare ``expm``);
* ``max_rel_diff``: the largest difference of the store's blocks, relative to the
  block's largest entry, against blocks built from one-at-a-time ``expm`` (a sample
  of copies; the construction is the same computation, so 0 is expected).

The CPU time (``time.process_time``) of each timed part is kept beside its wall time:
on a shared machine wall > CPU shows waits for a core. ``OMP_NUM_THREADS=1``.

``python benchmarks/bench_param_spread.py [--quick] [--batch B]`` prints a table and
the JSON; ``run(quick)`` returns the dict (``quick``: B = 256).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before NumPy: one BLAS thread
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from scipy.linalg import expm  # noqa: E402

import flexmas_env  # noqa: E402
from benchmarks.bench_core import maxrss_mb  # noqa: E402
from flexmas_env.physics.step_blocks import N_SIGNALS, augmented_matrices  # noqa: E402

#: Copies of the full measurement and of ``--quick``.
BATCH = 4096
QUICK_BATCH = 256
SPREAD = 10.0
#: Copies restarted (with new seeds) by the timed masked reset.
AUTORESET_COPIES = 64
#: Copies whose blocks are checked against one-at-a-time ``expm``.
CHECK_COPIES = 16
#: The issue's targets.
TARGET_RATIO = 1.5
TARGET_MEMORY_RATIO = 1.15


def _timed(fn) -> tuple[float, float, object]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def _blocks_from_expm(params, n: int, dt: float, gain: np.ndarray) -> np.ndarray:
    """Blocks built from one ``expm`` call per parameter set (the reference)."""
    out = []
    for p in params:
        E = expm(augmented_matrices([p], n, dt, gain)[0])
        S = E.shape[0] - 2
        step = E[:S]
        G = np.zeros((S + 2, S + 2 + N_SIGNALS))
        G[:, :S] = step.T
        G[:, S + 2 :] = (flexmas_env.physics.beam.beam_geometry(p.l, n).signals @ step).T
        out.append(G)
    return np.array(out)


def measure(B: int) -> dict:
    """The measurement, in this process (call it in a fresh one: see :func:`run`)."""
    rss_imports = maxrss_mb()
    # warm-up: one copy's env (loads the compiled kernels and fills the one-time caches,
    # which do not grow with B), so that the peak over ``rss0`` is what B copies cost
    warm = flexmas_env.vector_env(num_envs=1, param_spread=SPREAD)
    warm.reset(seed=1)
    warm.step_arrays(np.zeros((1, warm.n_agents, 4), dtype=np.float32))
    del warm
    rss0 = maxrss_mb()

    def build():
        env = flexmas_env.vector_env(num_envs=B, param_spread=SPREAD)
        env.reset(seed=0)
        return env

    wall, cpu, env = _timed(build)
    peak = maxrss_mb()
    sim = env.simulator
    N, n, dt = sim.n_agents, sim.n_segments, sim.dt
    store = sim._Gc
    store_bytes = int(store.nbytes)

    same_wall, same_cpu, _ = _timed(lambda: env.reset(seed=0))

    # a masked reset of a few copies with new seeds: each redraws its parameters
    mask = np.zeros(B, dtype=bool)
    k = min(AUTORESET_COPIES, B)
    mask[np.linspace(0, B - 1, k).astype(int)] = True
    seeds = list(range(10_000, 10_000 + k))
    auto_wall, auto_cpu, _ = _timed(lambda: env.engine.reset(seeds, mask=mask))

    # the bare exponentials of the first reset's blocks (its parameters: reset(seed=0))
    env.reset(seed=0)
    params = [sim.copy_parameters(b) for b in range(B)]
    bare_wall = bare_cpu = 0.0
    for i in range(N):
        gain = sim._gains[i]
        agent = [params[b][i] for b in range(B)]
        for c0 in range(0, B, 512):
            augs = augmented_matrices(agent[c0 : c0 + 512], n, dt, gain)
            w, c, _ = _timed(lambda augs=augs: [expm(a) for a in augs])
            bare_wall += w
            bare_cpu += c

    # the store against one-at-a-time expm
    worst = 0.0
    rows = np.linspace(0, B - 1, min(CHECK_COPIES, B)).astype(int)
    for i in range(N):
        ref = _blocks_from_expm([params[b][i] for b in rows], n, dt, sim._gains[i])
        got = store[i, rows]
        scale = np.abs(ref).max(axis=(1, 2))
        worst = max(worst, float((np.abs(got - ref).max(axis=(1, 2)) / scale).max()))

    over = peak - rss0
    return {
        "batch_size": B,
        "n_agents": N,
        "n_segments": n,
        "param_spread": SPREAD,
        "blocks": B * N,
        "construct_reset_s": wall,
        "construct_reset_cpu_s": cpu,
        "bare_expm_s": bare_wall,
        "bare_expm_cpu_s": bare_cpu,
        "ratio": wall / bare_wall,
        "ratio_target": TARGET_RATIO,
        "ratio_met": bool(wall / bare_wall <= TARGET_RATIO),
        "ratio_cpu": cpu / bare_cpu,
        "same_seeds_s": same_wall,
        "same_seeds_cpu_s": same_cpu,
        "autoreset_copies": k,
        "autoreset_us_per_copy": auto_wall / k * 1e6,
        "autoreset_cpu_us_per_copy": auto_cpu / k * 1e6,
        "bare_expm_us_per_copy": bare_wall / B * 1e6,
        "maxrss_after_imports_mb": rss_imports,
        "maxrss_after_warmup_mb": rss0,
        "maxrss_peak_mb": peak,
        "peak_over_imports_mb": peak - rss_imports,
        "peak_over_warmup_mb": over,
        "store_mb": store_bytes / 2**20,
        "memory_ratio": over / (store_bytes / 2**20),
        "memory_ratio_target": TARGET_MEMORY_RATIO,
        "memory_ratio_met": bool(over / (store_bytes / 2**20) <= TARGET_MEMORY_RATIO),
        "max_rel_diff": worst,
    }


def run(quick: bool = False, batch: int | None = None) -> dict:
    """:func:`measure` in a fresh subprocess (its own peak memory); B = 256 if ``quick``."""
    B = int(batch if batch is not None else (QUICK_BATCH if quick else BATCH))
    out = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--child", str(B)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")},
    )
    return json.loads(out.stdout)


def table(r: dict) -> str:
    """The measurement as a text table."""

    def met(ok: bool) -> str:
        return "met" if ok else "MISSED"

    lines = [
        f"param_spread={r['param_spread']:g}, B = {r['batch_size']}, N = {r['n_agents']}, "
        f"n = {r['n_segments']}: {r['blocks']} step blocks",
        f"  construction + first reset  {r['construct_reset_s']:8.2f} s "
        f"(CPU {r['construct_reset_cpu_s']:.2f} s)",
        f"  bare expm of its blocks     {r['bare_expm_s']:8.2f} s "
        f"(CPU {r['bare_expm_cpu_s']:.2f} s)",
        f"  ratio                       {r['ratio']:8.2f}   (target <= {r['ratio_target']:g}: "
        f"{met(r['ratio_met'])}; CPU time ratio {r['ratio_cpu']:.2f})",
        f"  peak RSS over the warm-up   {r['peak_over_warmup_mb']:8.0f} MB "
        f"(peak {r['maxrss_peak_mb']:.0f} MB; after the imports {r['maxrss_after_imports_mb']:.0f} "
        f"MB, after a B = 1 warm-up {r['maxrss_after_warmup_mb']:.0f} MB: "
        f"{r['peak_over_imports_mb']:.0f} MB over the imports)",
        f"  block store                 {r['store_mb']:8.0f} MB",
        f"  memory ratio                {r['memory_ratio']:8.3f}   (target <= "
        f"{r['memory_ratio_target']:g}: {met(r['memory_ratio_met'])})",
        f"  same seeds again            {r['same_seeds_s']:8.3f} s",
        f"  masked reset, new seeds     {r['autoreset_us_per_copy']:8.0f} us per copy "
        f"({r['autoreset_copies']} copies; bare expm {r['bare_expm_us_per_copy']:.0f} us per copy)",
        f"  blocks vs one-at-a-time expm: max rel diff {r['max_rel_diff']:.1e}",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"B = {QUICK_BATCH}")
    ap.add_argument("--batch", type=int, default=None, help="number of copies")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        print(json.dumps(measure(args.child)))
        return 0
    r = run(args.quick, args.batch)
    print(table(r))
    print(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
