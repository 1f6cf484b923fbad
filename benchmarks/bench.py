"""`make bench`: prints the speed tables and writes results/bench.json (+ results/bench_growth.png).

One thread (the Makefile exports OMP_NUM_THREADS=1; this script sets it too if it
is unset, before NumPy is imported): every number is per core. Wall times, best
of several repeats (the machine may be shared: the CPU time of the best repeat
is recorded next to it, and the load average before and after the run).

Items (the issue's numbering):

1. The core (``NetworkSimulator.step``) and the vector env (``step_arrays``) at
   B = 1, 64, 1024, 4096 and their ratio (``benchmarks/bench_core.py``); B = 4096
   with and without ``param_spread=10`` in a fresh process each: the first reset's
   cost, the step rates, the peak memory; the single env through the PettingZoo
   dict API (``benchmarks/bench_env.py``). Targets: vector env at B = 1024 over
   2.5e6 agent-steps/s and at least half the core's rate; single env over 2e4 steps/s.
2. The reference controller: 64 randomized seeds of the 20 s paper run on the
   vector env against one seed on the single env (``benchmarks/bench_reference.py``).
   Target: under 10 times the single seed's wall time.
3. PPO end to end: ``benchmarks/bench_ppo.py`` (another engineer's), if present.
4. Growth against n_segments and N (``benchmarks/bench_growth.py``): a table and
   ``results/bench_growth.png``.
5. Peak memory at B = 4096 (item 1's subprocesses).

Also a cProfile of one vector-env step at B = 1024 and B = 1 (top functions by
own time), for the engine's author.

Options: ``--quick`` (a short check of the script: fewer batch sizes, a 1 s
reference run, no B = 4096 subprocesses, no PPO), ``--no-ppo``, ``--out DIR``,
``--markdown results/bench.json`` (print the README's speed table from a run).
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
from benchmarks.bench_core import BATCH_SIZES, bench_throughput, random_actions  # noqa: E402
from benchmarks.bench_env import bench_env  # noqa: E402
from benchmarks.bench_growth import bench_growth, explain, plot_growth, print_growth  # noqa: E402
from benchmarks.bench_reference import bench_reference  # noqa: E402

MEMORY_BATCH = 4096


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


def _met(ok: bool, short_by: float | None = None) -> str:
    """``met``, or ``missed`` with the factor by which the measurement falls short."""
    if ok:
        return "met"
    return "**missed**" + (f" ({short_by:.1f}x short)" if short_by else "")


def _sci(x: float) -> str:
    m, e = f"{x:.2e}".split("e")
    return f"{m} x 10^{int(e)}"


# ------------------------------------------------------------------ printing
def _g(x: float) -> str:
    return f"{x:.3g}"


def print_throughput(rows: list[dict], targets: dict, title: str) -> None:
    print(f"\n{title}")
    head = (
        f"{'B':>5} {'spread':>6} {'core µs/step':>13} {'core agent-steps/s':>19} "
        f"{'env µs/step':>12} {'env agent-steps/s':>18} {'env/core':>9} {'CPU/wall':>9}"
    )
    print(head)
    for r in rows:
        print(
            f"{r['batch_size']:>5} {r['param_spread']:>6g} {r['core_us_per_step']:>13.1f} "
            f"{_g(r['core_agent_steps_per_s']):>19} {r['env_us_per_step']:>12.1f} "
            f"{_g(r['env_agent_steps_per_s']):>18} {r['env_over_core']:>9.2f} "
            f"{r['env_cpu_over_wall']:>9.2f}"
        )
    if targets:
        rate, ratio = targets["env_rate_1024"], targets["env_over_core_1024"]
        print(
            f"   target B = 1024 env > 2.5e6 agent-steps/s: {_g(rate)} "
            f"({_met(targets['env_rate_1024_met'], 2.5e6 / rate).replace('*', '')}); "
            f"env/core >= 0.5: {ratio:.2f} "
            f"({_met(targets['env_over_core_1024_met'], 0.5 / ratio).replace('*', '')})"
        )


def print_configs(rows: list[dict]) -> None:
    print(f"\n1./5. B = {MEMORY_BATCH}, a fresh process per configuration")
    print(
        f"{'spread':>6} {'first reset s':>14} {'reset same seeds s':>19} "
        f"{'peak RSS MB':>12} {'after imports MB':>17} {'increase MB':>12}"
    )
    for r in rows:
        print(
            f"{r['param_spread']:>6g} {r['reset_first_s']:>14.2f} {r['reset_same_seeds_s']:>19.2f} "
            f"{r['maxrss_peak_mb']:>12.0f} {r['maxrss_after_imports_mb']:>17.0f} "
            f"{r['peak_increase_mb']:>12.0f}"
        )


def print_env(r: dict) -> None:
    ok = _met(r["meets_target"], 2e4 / r["env_steps_per_s"]).replace("*", "")
    print("\n1. Single env, PettingZoo parallel API, dict actions (random, pre-sampled)")
    print(
        f"   {r['env_steps_per_s']:.4g} steps/s ({r['us_per_step']:.1f} µs/step, median "
        f"{r['us_per_step_median']:.1f}, CPU {r['cpu_us_per_step']:.1f}; its simulator alone "
        f"{r['physics_us_per_step']:.1f} µs); target > 2e4 steps/s: {ok}"
    )


def print_reference(r: dict) -> None:
    ok = "met" if r["meets_target"] else "MISSED"
    print(f"\n2. Reference controller (faithful, paper trigger), {r['scenario']}")
    print(
        f"   {r['n_seeds']} seeds on the vector env: {r['vector_wall_s']:.1f} s "
        f"(controller {r['vector_controller_s']:.1f} s, env {r['vector_env_s']:.1f} s, "
        f"reset {r['vector_reset_s']:.2f} s; {r['vector_copies_ended_early']} copies ended early,"
        f" {r['vector_distinct_final_observations']} distinct final states)"
    )
    print(
        f"   1 seed on the single env: {r['single_wall_s']:.2f} s (controller "
        f"{r['single_controller_s']:.2f} s, env {r['single_env_s']:.2f} s, "
        f"{r['single_steps']} steps)"
    )
    print(
        f"   ratio {r['ratio_vector_over_single']:.2f} ({r['seeds_per_single_seed_time']:.1f} "
        f"seeds in one seed's time); target < 10: {ok}"
    )


def print_profile(p: dict) -> None:
    print(
        f"\nProfile: one vector-env step at B = {p['batch_size']} "
        f"({p['us_per_step_profiled']:.0f} µs/step under cProfile), top by own time"
    )
    for r in p["top"]:
        print(
            f"   {r['own_us_per_step']:>9.1f} µs {100 * r['own_fraction']:>5.1f} %  {r['function']}"
        )


def _summary(results: dict) -> str:
    """The targets met and missed (with by how much), and what the spread costs."""
    t, e, ref = results["throughput_targets"], results["single_env"], results["reference"]
    met, missed = [], []
    (met if ref["meets_target"] else missed).append(
        f"the reference controller's {ref['n_seeds']} randomized seeds on the vector env in "
        f"{ref['ratio_vector_over_single']:.1f} times the wall time of one seed on the single "
        "env (target < 10)"
    )
    (met if t["env_rate_1024_met"] else missed).append(
        f"the vector env at B = 1024 ({_sci(t['env_rate_1024'])} agent-steps/s"
        + ("" if t["env_rate_1024_met"] else f", {2.5e6 / t['env_rate_1024']:.1f}x short")
        + " of 2.5 x 10^6)"
    )
    (met if t["env_over_core_1024_met"] else missed).append(
        f"its ratio to the core in the same run ({t['env_over_core_1024']:.2f}"
        + ("" if t["env_over_core_1024_met"] else f", {0.5 / t['env_over_core_1024']:.1f}x short")
        + " of 0.5)"
    )
    b1 = next((r for r in results["throughput"] if r["batch_size"] == 1), None)
    b1_text = (
        f"; the same engine at B = 1 through `step_arrays` takes {b1['env_us_per_step']:.1f} µs, "
        f"the core {b1['core_us_per_step']:.1f} µs"
        if b1
        else ""
    )
    (met if e["meets_target"] else missed).append(
        f"the single env ({e['us_per_step']:.1f} µs per dict step"
        + ("" if e["meets_target"] else f", {e['us_per_step'] / 50:.1f}x short")
        + f" of 50 µs{b1_text})"
    )
    p = results.get("ppo")
    if p and "meets_targets" in p:
        (met if p["meets_targets"] else missed).append("`bench_ppo.py`'s own targets")
    ratios = [r["env_over_core"] for r in results["throughput"]]
    own = [1 / x - 1 for x in ratios]
    text = (
        f"**Targets** (this `make bench` took {results['total_s'] / 60:.1f} min): met: "
        + ("; ".join(met) or "none")
        + ". Missed: "
        + ("; ".join(missed) or "none")
        + f". The env's own per-step work (observations, rewards, margins, bound checks, "
        f"infos) costs {min(own):.1f} to {max(own):.1f} times the physics, depending on B."
    )
    cfg = {r["param_spread"]: r for r in results.get("batch_4096", [])}
    if 0.0 in cfg and 10.0 in cfg:
        a, b = cfg[0.0], cfg[10.0]
        text += (
            f" With `param_spread=10` every copy-agent has its own step matrix: at B = "
            f"{b['batch_size']} the core is {b['core_us_per_step'] / a['core_us_per_step']:.1f}x "
            f"slower (one matrix-vector product per copy-agent instead of one matrix product "
            f"per agent), the first reset computes {b['batch_size'] * b['n_agents']} matrix "
            f"exponentials ({b['reset_first_s']:.1f} s, against {a['reset_first_s']:.2f} s "
            f"without), and the peak memory is {b['maxrss_peak_mb']:.0f} MB against "
            f"{a['maxrss_peak_mb']:.0f} MB: the blocks are held twice, in the process-wide "
            f"`STEP_CACHE` and in the per-copy array."
        )
    return text + (
        " Runs on this shared machine vary by up to 2x (the CPU / wall column shows when the "
        "best repeat still waited for a core)."
    )


def markdown(results: dict) -> str:
    """The README's speed table from a results dict (``results/bench.json``)."""
    m = results["machine"]
    lines = [
        f"`make bench` (`python benchmarks/bench.py`, `OMP_NUM_THREADS=1`) on {m['cpu_model']}, "
        f"{m['cores']} cores, Python {m['python']}, NumPy {m['numpy']}, {m['blas']} with "
        f"{m['blas_threads']} BLAS thread; wall time, best of repeats; load average "
        f"{m['load_average_start'][0]:g} at the start and "
        f"{m.get('load_average_end', ['?'])[0]} at the end (shared machine); commit "
        f"{m.get('git_commit', '?')}. "
        f"`python benchmarks/bench.py --markdown results/bench.json` prints this table.",
        "",
        "Core (`NetworkSimulator.step`) and vector env (`vector_env(num_envs=B).step_arrays`), "
        "paper network (6 agents, n = 20, dt = 1 ms, frame_skip 1, all physics on), random "
        "actions sampled outside the timed loop, core and env timed in alternating repeats:",
        "",
        "| B | param_spread | core µs/step | core agent-steps/s | env µs/step "
        "| env agent-steps/s | env / core | env CPU / wall |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    rows = list(results["throughput"])
    rows += [r for r in results.get("batch_4096", []) if r["param_spread"] > 0]
    for r in rows:
        lines.append(
            f"| {r['batch_size']} | {r['param_spread']:g} | {r['core_us_per_step']:.1f} "
            f"| {_sci(r['core_agent_steps_per_s'])} | {r['env_us_per_step']:.1f} "
            f"| {_sci(r['env_agent_steps_per_s'])} | {r['env_over_core']:.2f} "
            f"| {r['env_cpu_over_wall']:.2f} |"
        )
    t = results["throughput_targets"]
    e = results["single_env"]
    ref = results["reference"]
    lines += [
        "",
        "| what | measured | target |",
        "|---|---|---|",
        f"| vector env, B = 1024 | {_sci(t['env_rate_1024'])} agent-steps/s | > 2.5 x 10^6: "
        f"{_met(t['env_rate_1024_met'], t['env_rate_1024_target'] / t['env_rate_1024'])} |",
        f"| vector env / core, B = 1024 (same run) | {t['env_over_core_1024']:.2f} | >= 0.5: "
        f"{_met(t['env_over_core_1024_met'], 0.5 / t['env_over_core_1024'])} |",
        f"| single env, PettingZoo parallel API, dict actions | {_sci(e['env_steps_per_s'])} "
        f"steps/s ({e['us_per_step']:.1f} µs/step, CPU {e['cpu_us_per_step']:.1f} µs; its "
        f"simulator alone {e['physics_us_per_step']:.1f} µs) | > 2 x 10^4 (50 µs): "
        f"{_met(e['meets_target'], e['target_env_steps_per_s'] / e['env_steps_per_s'])} |",
        f"| reference controller, {ref['n_seeds']} randomized seeds of the 20 s paper run on "
        f"the vector env vs 1 seed on the single env (alternating chunks) | "
        f"{ref['vector_wall_s']:.1f} s vs {ref['single_wall_s']:.2f} s (CPU "
        f"{ref['vector_cpu_s']:.1f} s vs {ref['single_cpu_s']:.2f} s): ratio "
        f"{ref['ratio_vector_over_single']:.2f} "
        f"({ref['seeds_per_single_seed_time']:.1f} seeds in one seed's time) | < 10: "
        f"{_met(ref['meets_target'])} |",
    ]
    for r in results.get("batch_4096", []):
        lines.append(
            f"| B = {r['batch_size']}, param_spread = {r['param_spread']:g}: first reset; "
            f"peak memory | {r['reset_first_s']:.2f} s (same seeds again: "
            f"{r['reset_same_seeds_s']:.2f} s); peak RSS {r['maxrss_peak_mb']:.0f} MB "
            f"({r['peak_increase_mb']:.0f} MB over the imports) | |"
        )
    p = results.get("ppo")
    if p and "agent_steps_per_s" in p:
        rows_p, rat, c = p["agent_steps_per_s"], p["ratios"], p["config"]
        shown = "; ".join(
            f"{name} {rows_p[name]['cpu']['end_to_end']:,.0f} (wall "
            f"{rows_p[name]['wall']['end_to_end']:,.0f})"
            for name in rows_p
        )
        lines.append(
            f"| PPO end to end (`benchmarks/bench_ppo.py`, {c['slots']} slots, CPU clock, "
            f"agent-steps/s) | {shown}; vector / null {rat['cpu']['vector_over_null']:.2f}, "
            f"vector / parallel {rat['cpu']['vector_over_parallel']:.2f} | >= 0.5 and >= 3 "
            f"(its targets, CPU clock): {_met(p['meets_targets'])} |"
        )
    elif p:
        lines.append(f"| PPO end to end (`benchmarks/bench_ppo.py`) | {p.get('error')} | |")
    g = results["growth"]
    lines += [
        "",
        f"Growth (`benchmarks/bench_growth.py`, B = {g['batch_size']}, ns per agent-step; "
        "the plot is `results/bench_growth.png`):",
        "",
        "| n_segments | " + " | ".join(str(r["n_segments"]) for r in g["by_segments"]) + " |",
        "|---|" + "---:|" * len(g["by_segments"]),
        "| env | "
        + " | ".join(f"{r['env_ns_per_agent_step']:.0f}" for r in g["by_segments"])
        + " |",
        "| core | "
        + " | ".join(f"{r['core_ns_per_agent_step']:.0f}" for r in g["by_segments"])
        + " |",
        "",
        "| N agents | " + " | ".join(str(r["n_agents"]) for r in g["by_agents"]) + " |",
        "|---|" + "---:|" * len(g["by_agents"]),
        "| env | " + " | ".join(f"{r['env_ns_per_agent_step']:.0f}" for r in g["by_agents"]) + " |",
        "| core | "
        + " | ".join(f"{r['core_ns_per_agent_step']:.0f}" for r in g["by_agents"])
        + " |",
        "",
        explain(g["by_segments"], g["by_agents"]),
    ]
    lines += ["", _summary(results)]
    for prof in results.get("profile", []):
        top = ", ".join(
            f"`{r['function'].split('/')[-1]}` {100 * r['own_fraction']:.0f} %"
            for r in prof["top"][:6]
        )
        lines += [
            "",
            f"Where a B = {prof['batch_size']} vector-env step goes (cProfile, own time): {top}.",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short check of the script")
    ap.add_argument("--no-ppo", action="store_true", help="skip benchmarks/bench_ppo.py")
    ap.add_argument("--out", default=str(ROOT / "results"), help="output directory")
    ap.add_argument(
        "--markdown", metavar="JSON", help="print the README's table from a bench.json and exit"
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
