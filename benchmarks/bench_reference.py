"""The reference controller on the vector env: 64 seeds of the full 20 s paper run.

``bench_reference()`` returns a dict that ``benchmarks/bench.py`` merges into its
results. Run alone: ``OMP_NUM_THREADS=1 python benchmarks/bench_reference.py``.

The paper scenario with randomized starts, so that the seeds are different
episodes (without randomization every seed is the same episode):
``init_angle=0.2, init_deflection=0.01, param_spread=10,
randomize_disturbance_phase=True`` (the defaults otherwise: all physics on,
terminate on a broken output constraint, 20 s at 1 ms = 20000 steps).

* vector: ``flexmas_env.vector_env(num_envs=64, **kw)`` reset with seeds 0..63,
  ``PaperETCController(venv, trigger="paper", variant="faithful")`` with
  ``reset_batch(64)``; per step ``ctl.act(obs)`` then ``venv.step_arrays``. A copy
  that ends early (autoreset ``next_step``) gets ``ctl.reset_copies`` when its
  reset observation arrives, and the loop stops after 20000 steps (every copy's
  full episode, none cut short: an early ending is counted and reported).
* single: ``flexmas_env.parallel_env(**kw)`` reset with seed 0, the same
  controller through its dict call ``ctl(obs)``, ``env.step`` until the episode ends.

The two loops run in the same process in alternating chunks of 1000 steps, so
that both see the same machine load; each loop's wall time is the sum of its
chunks (the resets are timed separately). Target (issue 16): the 64 seeds in at
most 4 times the wall time of the one seed.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import flexmas_env  # noqa: E402
from flexmas_env.reference import PaperETCController  # noqa: E402

RANDOMIZED = {
    "init_angle": 0.2,
    "init_deflection": 0.01,
    "param_spread": 10.0,
    "randomize_disturbance_phase": True,
}
#: Target: 64 seeds on the vector env in under this many single-env seeds' wall time.
TARGET_RATIO = 4.0


class _VectorRun:
    def __init__(self, B: int, kw: dict) -> None:
        self.env = flexmas_env.vector_env(num_envs=B, **kw)
        self.ctl = PaperETCController(self.env, trigger="paper", variant="faithful")
        t0 = time.perf_counter()
        self.obs, _ = self.env.reset_arrays(seed=0)  # copy k: seed k
        self.ctl.reset_batch(B)
        self.reset_s = time.perf_counter() - t0
        self.pending = np.zeros(B, dtype=bool)
        self.ended_early = 0
        self.steps = 0
        self.act_s = self.step_s = 0.0
        self.cpu_s = 0.0

    def run(self, n: int) -> float:
        env, ctl = self.env, self.ctl
        n = min(n, env.max_cycles - self.steps)
        c0 = time.process_time()
        t0 = time.perf_counter()
        act_s = 0.0
        for _ in range(n):
            ta = time.perf_counter()
            a = ctl.act(self.obs)
            tb = time.perf_counter()
            act_s += tb - ta
            self.obs, _, term, trunc, _ = env.step_arrays(a)
            if self.pending.any():  # these copies restarted in this step
                ctl.reset_copies(self.pending)
            self.ended_early += int(term.sum())
            self.pending = term | trunc
        wall = time.perf_counter() - t0
        self.cpu_s += time.process_time() - c0
        self.act_s += act_s
        self.step_s += wall - act_s
        self.steps += n
        return wall


class _SingleRun:
    def __init__(self, kw: dict) -> None:
        self.env = flexmas_env.parallel_env(**kw)
        self.ctl = PaperETCController(self.env, trigger="paper", variant="faithful")
        t0 = time.perf_counter()
        self.obs, _ = self.env.reset(seed=0)
        self.ctl.reset()
        self.reset_s = time.perf_counter() - t0
        self.steps = 0
        self.act_s = self.step_s = 0.0
        self.cpu_s = 0.0
        self.terminated = False

    def run(self, n: int) -> float:
        env, ctl = self.env, self.ctl
        c0 = time.process_time()
        t0 = time.perf_counter()
        act_s = 0.0
        k = 0
        while env.agents and k < n:
            ta = time.perf_counter()
            a = ctl(self.obs)
            act_s += time.perf_counter() - ta
            self.obs, _, term, _, _ = env.step(a)
            self.terminated |= any(term.values())
            k += 1
        wall = time.perf_counter() - t0
        self.cpu_s += time.process_time() - c0
        self.act_s += act_s
        self.step_s += wall - act_s
        self.steps += k
        return wall

    @property
    def done(self) -> bool:
        return not self.env.agents


def bench_reference(n_seeds: int = 64, chunk: int = 1000, horizon: float | None = None) -> dict:
    """Wall times of ``n_seeds`` paper runs on the vector env and of one on the single env.

    Parameters
    ----------
    n_seeds : int
        Copies of the vector env (seeds 0..n_seeds-1).
    chunk : int
        Steps per alternating chunk.
    horizon : float, optional
        Episode length [s] (default the env's 20 s); shorter for a quick check.
    """
    kw = dict(RANDOMIZED)
    if horizon is not None:
        kw["horizon"] = horizon
    vec = _VectorRun(n_seeds, kw)
    single = _SingleRun(kw)
    T = vec.env.max_cycles
    vec_wall = single_wall = 0.0
    while vec.steps < T or not single.done:
        if vec.steps < T:
            vec_wall += vec.run(chunk)
        if not single.done:
            single_wall += single.run(chunk)

    final = vec.obs.reshape(n_seeds, -1)
    ratio = vec_wall / single_wall
    return {
        "scenario": "paper, " + ", ".join(f"{k}={v}" for k, v in RANDOMIZED.items()),
        "n_seeds": n_seeds,
        "steps_per_episode": T,
        "vector_wall_s": vec_wall,
        "vector_cpu_s": vec.cpu_s,
        "vector_controller_s": vec.act_s,
        "vector_env_s": vec.step_s,
        "vector_reset_s": vec.reset_s,
        "vector_us_per_step": 1e6 * vec_wall / vec.steps,
        "vector_copies_ended_early": vec.ended_early,
        "vector_distinct_final_observations": int(np.unique(final, axis=0).shape[0]),
        "single_wall_s": single_wall,
        "single_cpu_s": single.cpu_s,
        "single_controller_s": single.act_s,
        "single_env_s": single.step_s,
        "single_reset_s": single.reset_s,
        "single_us_per_step": 1e6 * single_wall / max(single.steps, 1),
        "single_steps": single.steps,
        "single_ended_early": bool(single.terminated),
        "ratio_vector_over_single": ratio,
        "ratio_with_resets": (vec_wall + vec.reset_s) / (single_wall + single.reset_s),
        "seeds_per_single_seed_time": n_seeds / ratio,
        "target_ratio": TARGET_RATIO,
        "meets_target": bool(ratio <= TARGET_RATIO),
    }


if __name__ == "__main__":
    for key, value in bench_reference().items():
        print(f"{key}: {value}")
