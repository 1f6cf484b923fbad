"""The never-transmit floor of mode ``safe-trigger``: the events its bound forces alone.

A ``safe-trigger`` policy decides transmissions, and an input transmits anyway when
``|vartheta_{k-1} - v_k| >= c_s S + r_s |vartheta_{k-1}|`` (default twice the tuned
send-on-delta values; ``--e-max-fraction`` for the old absolute bound
``e_max = fraction x action_scale``). A policy that never transmits gets exactly the
forced events: no policy of the mode can transmit less. This prints that floor beside
``send-on-delta-practical`` and ``paper-etc-practical`` on the same seeds (docs/learning.md's
randomized scenario, 20 s at 1 ms, one batched vector env per policy).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/safe_trigger_floor.py [--seeds 1000-1009] [--horizon 20]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.learning.decisions import DEFAULT_E_MAX_FRACTION  # noqa: E402
from flexmas_env.learning.modes import ModeVectorEnv  # noqa: E402
from flexmas_env.reference import PaperETCController  # noqa: E402


def reference_events(trigger: str, seeds: list[int], horizon: float) -> tuple[int, np.ndarray]:
    """Events of the practical controller with ``trigger`` (sum, and per agent and input)."""
    venv = flexmas_env.vector_env(len(seeds), horizon=horizon, **RANDOMIZED)
    ctl = PaperETCController(venv, trigger=trigger, variant="practical")
    ctl.reset_batch(len(seeds))
    obs, _ = venv.reset_arrays(seed=seeds)
    for _ in range(venv.max_cycles):
        obs, *_ = venv.step_arrays(ctl.act(obs))
    counts = venv.trigger_counts
    return int(counts.sum()), counts.sum(axis=0)


def floor_events(seeds: list[int], horizon: float, e_max_fraction: float | None) -> int:
    """Events of ``safe-trigger`` with a policy that never transmits."""
    venv = flexmas_env.vector_env(len(seeds), horizon=horizon, **RANDOMIZED)
    opts = {}
    if e_max_fraction is not None:
        opts = {"e_max": (e_max_fraction * np.asarray(venv.action_scale)).tolist()}
    env = ModeVectorEnv(venv, "safe-trigger", **opts)
    env.reset_arrays(seed=seeds)
    never = -np.ones((len(seeds), env.n_agents, 2), dtype=np.float32)
    for _ in range(env.venv.max_cycles):
        env.step_arrays(never)
    return int(env.trigger_counts.sum())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1000-1009")
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument(
        "--e-max-fraction",
        type=float,
        default=None,
        help=f"the old absolute bound (e.g. {DEFAULT_E_MAX_FRACTION}) instead of the mixed one",
    )
    args = ap.parse_args(argv)
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    floor = floor_events(seeds, args.horizon, args.e_max_fraction)
    sod, _ = reference_events("send-on-delta", seeds, args.horizon)
    paper, _ = reference_events("paper", seeds, args.horizon)
    bound = (
        "c_s S + r_s |vartheta| (twice the tuned send-on-delta values)"
        if args.e_max_fraction is None
        else f"e_max = {args.e_max_fraction:g} x action_scale"
    )
    print(f"seeds {args.seeds}, {args.horizon:g} s; safe-trigger bound {bound}")
    print("| policy | events | / send-on-delta-practical | / paper-etc-practical |")
    print("|---|---|---|---|")
    for name, ev in (
        ("safe-trigger, never transmits (the floor)", floor),
        ("send-on-delta-practical", sod),
        ("paper-etc-practical", paper),
    ):
        print(f"| {name} | {ev} | {ev / sod:.3f} | {ev / paper:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
