"""`make bench`: prints a table and writes results/bench.json.

Run with one thread (the Makefile sets OMP_NUM_THREADS=1): the targets are
per core. Targets: one 6-agent network step < 30 µs; > 2e6 agent-steps/s at
B = 1024; env > 10,000 steps/s; the full paper run < 3 s.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.bench_core import bench_core  # noqa: E402


def _optional(name: str):
    """Benchmarks of later layers, if present."""
    try:
        module = __import__(f"benchmarks.{name}", fromlist=[name])
    except ImportError:
        return None
    return getattr(module, name)


def main() -> int:
    results: dict = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        }
    }
    results.update(bench_core())
    print("Physics core (paper network, 6 agents, n = 20, dt = 1 ms, all physics on)")
    print(f"{'B':>6} {'µs/step':>10} {'agent-steps/s':>15}")
    for row in results["core"]:
        b, us, rate = row["batch_size"], row["us_per_step"], row["agent_steps_per_s"]
        print(f"{b:>6} {us:>10.1f} {rate:>15.3g}")
    print(f"build with uncached expm: {results['core_build_s_uncached'] * 1e3:.1f} ms")
    for name in ("bench_env", "bench_reference"):
        fn = _optional(name)
        if fn is None:
            continue
        section = name.removeprefix("bench_")
        results[section] = fn()
        print(f"\n{section}")
        for key, value in results[section].items():
            shown = f"{value:.4g}" if isinstance(value, float) else value
            print(f"  {key:<28} {shown}")
    out_dir = Path("results")
    out_dir.mkdir(exist_ok=True)
    (out_dir / "bench.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out_dir / 'bench.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
