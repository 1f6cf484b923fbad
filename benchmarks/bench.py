"""`make bench`: prints the speed tables and writes results/bench.json (+ results/bench_growth.png).

One thread (the Makefile exports OMP_NUM_THREADS=1; this script sets it too if it
is unset, before NumPy is imported): every number is per core. Wall times, best
of several repeats (the machine may be shared: the CPU time of the best repeat
is recorded next to it, and the load average before and after the run).

Items (issue 16's targets are ratios measured in the same run):

1. The core (``NetworkSimulator.step``), the vector env (``step_arrays``) and the bare
   batched product of the core's shapes at B = 1, 64, 1024, 4096
   (``benchmarks/bench_core.py``); B = 4096 with and without ``param_spread=10`` in a
   fresh process each: the first reset's cost, the step rates, the peak memory; the
   single env through the PettingZoo dict API (``benchmarks/bench_env.py``). Targets:
   env / core >= 0.7 and core / bare >= 0.7 at B = 64, 1024, 4096; the single env's
   dict step <= 2 times its simulator's step.
2. The reference controller: 64 randomized seeds of the 20 s paper run on the
   vector env against one seed on the single env (``benchmarks/bench_reference.py``),
   target <= 4 times; the paper run against its simulator's 20,000 steps and the
   controller's own cost per copy-step (``benchmarks/bench_controller.py``), target
   <= 3 times (issue 25: 4); the compiled calls of one paper-run sample at B = 1, each
   replayed alone, against what the single-env targets leave beside them, the physics'
   product three ways and the costs of a compiled record (``benchmarks/bench_calls.py``).
3. PPO end to end: ``benchmarks/bench_ppo.py``, with and without staggered starts,
   target >= 0.8 of the do-nothing ceiling.
4. Growth against n_segments and N (``benchmarks/bench_growth.py``): a table and
   ``results/bench_growth.png``.
5. Peak memory at B = 4096 (item 1's subprocesses).
6. ``param_spread=10`` at B = 4096 (``benchmarks/bench_param_spread.py``): construction
   and first reset <= 1.5 times the bare ``expm`` of its blocks, peak RSS <= 1.15 times
   the block store.
7. The compiled passes' first call with a cold, an installed (``make install``'s warm-up)
   and a warm numba cache, and the cold compile per kernel (``benchmarks/bench_compile.py``);
   target: installed <= 0.5 of cold.
8. The engine's threads (``num_threads``): the vector env and the core at 1, 2, 4, ...
   threads up to the usable cores, B = 1024 and 4096 (``benchmarks/bench_threads.py``);
   target: two threads >= 1.7 times one thread.

Also each compiled pass alone at B = 1024 (``benchmarks/bench_core.py --passes``) and
inside the vector env's step (``--in-step``), and a cProfile of one vector-env step at
B = 1024 and B = 1 (top functions by own time), for the engine's author.

Options: ``--quick`` (a short check of the script: fewer batch sizes, a 1 s
reference run, no B = 4096 subprocesses, no PPO), ``--no-ppo``, ``--out DIR``,
``--markdown results/bench.json`` (print the speed table of docs/performance.md from a run).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before NumPy: one BLAS thread
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import pstats  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import scipy  # noqa: E402

import flexmas_env  # noqa: E402
from benchmarks import bench_compile, bench_controller, bench_param_spread  # noqa: E402
from benchmarks.bench_calls import (  # noqa: E402
    call_costs,
    print_calls,
    print_product,
    print_records,
    product_check,
    record_costs,
)
from benchmarks.bench_core import (  # noqa: E402
    BATCH_SIZES,
    bench_throughput,
    pass_costs,
    pass_costs_in_step,
    random_actions,
)
from benchmarks.bench_env import bench_env  # noqa: E402
from benchmarks.bench_growth import bench_growth, plot_growth, print_growth  # noqa: E402
from benchmarks.bench_reference import bench_reference  # noqa: E402
from benchmarks.bench_report import (  # noqa: E402
    MEMORY_BATCH,
    markdown,
    print_compile,
    print_configs,
    print_controller,
    print_env,
    print_passes,
    print_profile,
    print_reference,
    print_spread,
    print_throughput,
)
from benchmarks.bench_threads import BATCH_SIZES as THREAD_BATCH_SIZES  # noqa: E402
from benchmarks.bench_threads import bench_threads, print_threads  # noqa: E402


# ------------------------------------------------------------------ machine
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _blas() -> str:
    try:
        cfg = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        return f"{cfg.get('name')} {cfg.get('version')}"
    except Exception:  # noqa: BLE001 - a description only
        return "unknown"


def _blas_threads() -> int | str:
    try:
        from threadpoolctl import threadpool_info

        return max(int(p["num_threads"]) for p in threadpool_info()) if threadpool_info() else 1
    except ImportError:
        return int(os.environ["OMP_NUM_THREADS"])


def _caches() -> dict[str, str]:
    out = {}
    for d in sorted(Path("/sys/devices/system/cpu/cpu0/cache").glob("index*")):
        try:
            level, kind = (d / "level").read_text().strip(), (d / "type").read_text().strip()
            out[f"L{level} {kind.lower()}"] = (d / "size").read_text().strip()
        except OSError:
            pass
    return out


def git_commit(*measured: str) -> str:
    """HEAD, with ``+dirty`` if the measured code (flexmas_env/ and ``measured`` paths) has
    uncommitted changes."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "flexmas_env", *measured],
            capture_output=True,
            text=True,
            cwd=ROOT,
        ).stdout.strip()
    except OSError:
        return "unknown"
    return (head or "unknown") + ("+dirty" if dirty else "")


def machine() -> dict:
    """The machine's description."""
    return {
        "cpu_model": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "caches_per_core_cpu0": _caches(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "blas": _blas(),
        "blas_threads": _blas_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "flexmas_env": flexmas_env.__version__,
        "git_commit": git_commit(),
        "load_average_start": [round(v, 2) for v in os.getloadavg()],
    }


# ------------------------------------------------------------------ pieces
def batch_configs(B: int = MEMORY_BATCH, spreads=(0.0, 10.0)) -> list[dict]:
    """:func:`benchmarks.bench_core.bench_batch_config` in a fresh process per spread."""
    rows = []
    for spread in spreads:
        cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_core.py"), "--config"]
        out = subprocess.run(
            [*cmd, str(B), str(spread)], capture_output=True, text=True, check=True, cwd=ROOT
        )
        rows.append(json.loads(out.stdout))
    return rows


def profile_step(B: int, n_steps: int, top: int = 12) -> dict:
    """cProfile of ``n_steps`` vector-env steps at ``B``; the top functions by own time."""
    env = flexmas_env.vector_env(num_envs=B, terminate_on_violation=False)
    env.reset_arrays(seed=0)
    acts = random_actions(n_steps, B, env.n_agents, 0)
    for a in acts[:3]:
        env.step_arrays(a)
    prof = cProfile.Profile()
    prof.enable()
    for a in acts:
        env.step_arrays(a)
    prof.disable()
    st = pstats.Stats(prof)
    total = st.total_tt
    rows = []
    for (file, line, func), (_cc, nc, tt, ct, _callers) in sorted(
        st.stats.items(), key=lambda kv: -kv[1][2]
    )[:top]:
        where = file
        for base in (str(ROOT) + os.sep, str(Path(np.__file__).parent.parent) + os.sep):
            where = where.replace(base, "")
        rows.append(
            {
                "function": f"{where}:{line}({func})" if line else func,
                "calls_per_step": nc / n_steps,
                "own_us_per_step": 1e6 * tt / n_steps,
                "cum_us_per_step": 1e6 * ct / n_steps,
                "own_fraction": tt / total,
            }
        )
    return {
        "batch_size": B,
        "n_steps": n_steps,
        "us_per_step_profiled": 1e6 * total / n_steps,
        "top": rows,
    }


def ppo(out_dir: Path, timeout_s: float = 400.0) -> dict | None:
    """``benchmarks/bench_ppo.py`` (another engineer's) in a subprocess, if present.

    Run as ``python benchmarks/bench_ppo.py --json OUT/bench_ppo.json`` (its own
    process: torch stays out of this one); its JSON and its printed table.
    """
    path = ROOT / "benchmarks" / "bench_ppo.py"
    if not path.exists():
        return None
    out = Path(out_dir) / "bench_ppo.json"
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            [sys.executable, str(path), "--json", str(out)],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=timeout_s,
        )
    except subprocess.TimeoutExpired:
        return {"source": "benchmarks/bench_ppo.py", "error": f"timeout after {timeout_s:g} s"}
    result: dict = {"source": f"python benchmarks/bench_ppo.py --json {out}"}
    if proc.returncode != 0 or not out.exists():
        result["error"] = f"exit {proc.returncode}: " + " | ".join(proc.stderr.splitlines()[-5:])
        return result
    result.update(json.loads(out.read_text()))
    result["table"] = proc.stdout.strip().splitlines()
    result["wall_s"] = time.perf_counter() - t0
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short check of the script")
    ap.add_argument("--no-ppo", action="store_true", help="skip benchmarks/bench_ppo.py")
    ap.add_argument("--out", default=str(ROOT / "results"), help="output directory")
    ap.add_argument(
        "--markdown",
        metavar="JSON",
        help="print docs/performance.md's table from a bench.json and exit",
    )
    args = ap.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text())), end="")
        return 0
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    results: dict = {"machine": machine(), "command": "make bench"}
    m = results["machine"]
    print(
        f"{m['cpu_model']}, {m['cores']} cores, Python {m['python']}, NumPy {m['numpy']}, "
        f"{m['blas']} with {m['blas_threads']} thread(s); load average {m['load_average_start']}"
    )
    if m["omp_num_threads"] != "1":
        print(f"warning: OMP_NUM_THREADS={m['omp_num_threads']}, the targets are per core")

    sizes = (1, 64, 1024) if args.quick else BATCH_SIZES
    results.update(bench_throughput(sizes))
    print_throughput(
        results["throughput"],
        results["throughput_targets"],
        "1. Core vs vector env: paper network, 6 agents, n = 20, dt = 1 ms, frame_skip 1, all\n"
        "   physics on, random actions sampled outside the timed loop; best of repeats (CPU/wall:\n"
        "   the env's CPU time over its wall time in its best repeat; < 1: it waited for a core)",
    )

    results["passes"] = pass_costs(1024)
    results["passes_in_step"] = pass_costs_in_step(1024)
    print_passes(results["passes"], 1024, results["passes_in_step"])

    results["single_env"] = bench_env(repeats=10 if args.quick else 40)
    print_env(results["single_env"])

    if not args.quick:
        results["batch_4096"] = batch_configs()
        spread_row = next(r for r in results["batch_4096"] if r["param_spread"] > 0)
        results["throughput_spread"] = spread_row
        print_throughput(
            results["batch_4096"], {}, f"1. B = {MEMORY_BATCH} with and without param_spread=10"
        )
        print_configs(results["batch_4096"])

    results["reference"] = bench_reference(horizon=1.0 if args.quick else None)
    print_reference(results["reference"])
    results["controller"] = {
        "controller": bench_controller.controller_cost(
            n_steps=300 if args.quick else 2000, repeats=3 if args.quick else 5
        ),
        "paper_run": bench_controller.paper_run(
            horizon=2.0 if args.quick else None, repeats=1 if args.quick else 3
        ),
    }
    print_controller(results["controller"])
    results["calls"] = call_costs(n=1000 if args.quick else 5000, repeats=3 if args.quick else 7)
    print_calls(results["calls"])
    results["product"] = product_check(n=1000 if args.quick else 5000)
    print_product(results["product"])
    results["records"] = record_costs()
    print_records(results["records"])

    if not args.quick:
        results["param_spread"] = bench_param_spread.run()
        print_spread(results["param_spread"])
    results["compile"] = bench_compile.run(repeats=1 if args.quick else 2)
    print_compile(results["compile"])

    results["threads"] = bench_threads(
        (1024,) if args.quick else THREAD_BATCH_SIZES, repeats=3 if args.quick else 7
    )
    print_threads(results["threads"])

    if not (args.quick or args.no_ppo):
        results["ppo"] = ppo(out_dir)
        if results["ppo"] is None:
            print("\n3. PPO end to end: benchmarks/bench_ppo.py not present")
        else:
            print(f"\n3. PPO end to end ({results['ppo']['source']})")
            for line in results["ppo"].get("table", [results["ppo"].get("error", "")]):
                print(f"   {line}")

    growth = bench_growth()
    results["growth"] = growth
    print_growth(growth)
    png = plot_growth(growth, out_dir / "bench_growth.png")
    print(f"wrote {png}")

    results["profile"] = [profile_step(1024, 30), profile_step(1, 2000)]
    for p in results["profile"]:
        print_profile(p)

    results["machine"]["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    results["total_s"] = time.perf_counter() - t_start
    path = out_dir / "bench.json"
    path.write_text(json.dumps(results, indent=2) + "\n")
    print(f"\nwrote {path} ({results['total_s']:.0f} s in all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
