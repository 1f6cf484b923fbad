"""Benchmark of the reference controller: the full paper run (env + controller, 20000 steps).

``bench_reference()`` returns a dict that ``benchmarks/bench.py`` merges into its
results. Run alone: ``OMP_NUM_THREADS=1 python benchmarks/bench_reference.py``.
Target: the paper run (env + controller, 20 s at 1 ms) under 3 s.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flexmas_env.flexmas_v0 import parallel_env  # noqa: E402
from flexmas_env.reference import PaperETCController, make_trigger  # noqa: E402
from flexmas_env.rollout import rollout  # noqa: E402


def _paper_run(env, policy) -> float:
    """Seconds for one episode of ``policy`` (plain loop, nothing recorded)."""
    obs, _ = env.reset(seed=0)
    if hasattr(policy, "reset"):
        policy.reset(0)
    t0 = time.perf_counter()
    while env.agents:
        obs, *_ = env.step(policy(obs))
    return time.perf_counter() - t0


def bench_reference(repeats: int = 3) -> dict:
    """Wall times of the paper run and per-call costs (best of ``repeats``).

    Returns
    -------
    dict
        ``reference_paper_run_s``: env + faithful controller, 20000 steps (plain loop);
        ``reference_env_only_s``: the same episode with a constant action (env alone);
        ``reference_rollout_s``: env + controller through :func:`flexmas_env.rollout.rollout`
        (everything recorded); ``reference_controller_us``, ``reference_trigger_us``
        (paper trigger, B = 1): per call.
    """
    env = parallel_env()
    ctl = PaperETCController(env)
    zero = {a: np.zeros(4, dtype=np.float32) for a in env.possible_agents}

    def const(_obs):
        return zero

    run = min(_paper_run(env, ctl) for _ in range(repeats))
    env_only = min(_paper_run(env, const) for _ in range(repeats))
    roll = min(rollout(env, ctl, seed=0).wall_time for _ in range(repeats))

    obs, _ = env.reset(seed=0)
    ctl.reset()
    for _ in range(200):
        obs, *_ = env.step(ctl(obs))
    n = 5000
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            ctl(obs)
        best = min(best, (time.perf_counter() - t0) / n)
    trig = make_trigger("paper", 6)
    trig.reset(1, 6)
    rng = np.random.default_rng(0)
    e, s, vt = (rng.normal(size=(1, 6, 2)) for _ in range(3))
    tbest = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(n):
            trig.should_trigger(e, s, vt, k * 1e-3, 1e-3)
        tbest = min(tbest, (time.perf_counter() - t0) / n)
    return {
        "reference_paper_run_s": round(run, 3),
        "reference_env_only_s": round(env_only, 3),
        "reference_rollout_s": round(roll, 3),
        "reference_controller_us": round(best * 1e6, 1),
        "reference_trigger_us": round(tbest * 1e6, 1),
    }


if __name__ == "__main__":
    for key, value in bench_reference().items():
        print(f"{key}: {value}")
