"""How far closed-loop metrics move when the batch layout changes, against a one-ulp perturbation.

A batched run and a single-env run of the same seed differ in the last bits of
some matrix products (BLAS splits sums by the batch layout), and the
event-triggered closed loop amplifies that. This script measures, for the
reference controller on the randomized scenario, how much each episode metric
moves

* under a one-ulp perturbation of the state at step 100 (the floor: no layout can
  do better than the loop's own sensitivity), and
* between copy k of a batched run (``vector_env``, B copies) and the single-env run
  of seed s + k,

and prints both as relative differences (the largest over seeds). docs/environment.md
quotes the result; ``tests/reference/test_batched_closed_loop.py`` asserts the
batched run within these tolerances.

Usage: ``python benchmarks/closed_loop_tolerance.py [--seeds 8] [--horizon 5] [--json PATH]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.reference import PaperETCController  # noqa: E402

#: The one-ulp perturbation is applied before this env step.
PERTURB_STEP = 100
METRICS = ("iae_alpha1", "iae_alpha2", "min_margin", "events", "return")


def _metrics(alpha: np.ndarray, margin: np.ndarray, trig: np.ndarray, rew: np.ndarray, dt: float):
    """Per episode: integrals of |alpha| (means over agents), smallest margin, events, return."""
    iae = np.abs(alpha).sum(axis=0) * dt  # (N, 2)
    return {
        "iae_alpha1": float(iae[:, 0].mean()),
        "iae_alpha2": float(iae[:, 1].mean()),
        "min_margin": float(margin.min()),
        "events": int(trig.sum()),
        "return": float(rew.sum()),
    }


def single_run(seed: int, kwargs: dict, variant: str, perturb: bool = False) -> dict:
    """One episode on the single env with the dict controller; optionally one ulp off."""
    env = flexmas_env.parallel_env(**kwargs)
    ctl = PaperETCController(env, trigger="paper", variant=variant)
    obs, _ = env.reset(seed=seed)
    ctl.reset()
    alpha, margin, trig, rew = [], [], [], []
    k = 0
    while env.agents:
        if perturb and k == PERTURB_STEP:  # one ulp on agent 1's hub angle
            buf = env.simulator._buf  # (N, B, .) layout: agent 0, copy 0, theta
            buf[0, 0, 0] = np.nextafter(buf[0, 0, 0], np.inf)
        k += 1
        obs, r, _, _, info = env.step(ctl(obs))
        alpha.append([info[a]["alpha"] for a in env.possible_agents])
        margin.append([info[a]["margin"] for a in env.possible_agents])
        trig.append([info[a]["triggered"] for a in env.possible_agents])
        rew.append(list(r.values()))
    arrays = (np.array(x) for x in (alpha, margin, trig, rew))
    return _metrics(*arrays, env.sample_time)


def batched_run(seeds: list[int], kwargs: dict, variant: str) -> list[dict]:
    """The same episodes as copies of one vector env, the batched controller acting."""
    B = len(seeds)
    venv = flexmas_env.vector_env(B, **kwargs)
    ctl = PaperETCController(venv, trigger="paper", variant=variant)
    obs, _ = venv.reset_arrays(seed=seeds)
    ctl.reset_batch(B)
    alpha, margin, trig, rew = [], [], [], []
    for _ in range(venv.max_cycles):
        obs, r, _, _, info = venv.step_arrays(ctl.act(obs))
        alpha.append(info["alpha"])
        margin.append(info["margin"])
        trig.append(info["triggered"])
        rew.append(r)
    A, M, T, R = (np.array(x) for x in (alpha, margin, trig, rew))
    return [_metrics(A[:, b], M[:, b], T[:, b], R[:, b], venv.sample_time) for b in range(B)]


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def measure(n_seeds: int, horizon: float, variant: str) -> dict:
    kwargs = {**RANDOMIZED, "horizon": horizon}
    seeds = list(range(100, 100 + n_seeds))
    base = [single_run(s, kwargs, variant) for s in seeds]
    ulp = [single_run(s, kwargs, variant, perturb=True) for s in seeds]
    batch = batched_run(seeds, kwargs, variant)
    out = {}
    for m in METRICS:
        out[m] = {
            "one_ulp": max(rel(u[m], b[m]) for u, b in zip(ulp, base, strict=True)),
            "batched": max(rel(x[m], b[m]) for x, b in zip(batch, base, strict=True)),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--horizon", type=float, default=5.0)
    ap.add_argument("--json", default="results/closed_loop_tolerance.json")
    args = ap.parse_args(argv)
    doc = {"seeds": args.seeds, "horizon": args.horizon, "scenario": RANDOMIZED, "variants": {}}
    for variant in ("faithful", "practical"):
        res = measure(args.seeds, args.horizon, variant)
        doc["variants"][variant] = res
        print(f"\n{variant}: largest relative change over {args.seeds} seeds, {args.horizon} s")
        print(f"{'metric':<12} {'one ulp':>10} {'batched':>10}")
        for m, v in res.items():
            print(f"{m:<12} {v['one_ulp']:>10.2e} {v['batched']:>10.2e}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
