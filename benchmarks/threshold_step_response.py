"""How the event rate answers a step in the send-on-delta thresholds: slowly.

The tuned rule (``send-on-delta-practical``) runs to ``--switch`` seconds; then, in a
twin copy of each seed, every threshold is multiplied by ``--factor`` (the
``threshold`` mode's ``10**a``). The table gives the event rate (events per second,
all agents and inputs, mean over the seeds) in windows after the switch, for the
unchanged rule and the scaled one. A learned trigger sees the short-term effect of a
decision first: this is how long the long-term one takes to show (docs/learning.md).
The arguments and the windows are ``benchmarks/knob_step_response.py``'s.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/threshold_step_response.py [--factor 2] \\
        [--seeds 2000-2001] [--switch 8] [--horizon 16]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `benchmarks` as a package

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from benchmarks.knob_step_response import (  # noqa: E402
    add_step_arguments,
    parse_seeds,
    window_means,
)
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.reference import PaperETCController  # noqa: E402
from flexmas_env.reference.gains import TUNED_SEND_ON_DELTA  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_step_arguments(ap, factor=2.0, seeds="2000-2001", switch="8", horizon=16.0)
    args = ap.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    switch = float(args.switch)
    S = len(seeds)
    B = 2 * S  # copies 0..S-1 keep the rule, S..2S-1 get the factor
    venv = flexmas_env.vector_env(B, horizon=args.horizon, **RANDOMIZED)
    ctl = PaperETCController(venv, trigger="send-on-delta", variant="practical")
    ctl.reset_batch(B)
    obs, _ = venv.reset_arrays(seed=seeds + seeds)
    N = venv.n_agents
    f = np.where(np.arange(B) < S, 1.0, args.factor)[:, None, None]
    c = np.array(TUNED_SEND_ON_DELTA["c"]) * f
    r = np.array(TUNED_SEND_ON_DELTA["r"]) * f
    dt = venv.sample_time
    k_switch = round(switch / dt)
    events = np.zeros((venv.max_cycles, B))
    for k in range(venv.max_cycles):
        if k == k_switch:
            ctl.trigger.set_thresholds(np.broadcast_to(c, (B, N, 2)), np.broadcast_to(r, (B, N, 2)))
        obs, _, _, _, info = venv.step_arrays(ctl.act(obs))
        events[k] = info["triggered"].sum(axis=(1, 2))
    print(f"seeds {args.seeds}; thresholds x {args.factor:g} from t = {switch:g} s")
    print("| window after the switch [s] | events/s, the tuned rule | events/s, thresholds "
          f"x {args.factor:g} | ratio |")  # fmt: skip
    print("|---|---|---|---|")
    base = window_means(events[:, :S], k_switch, dt, "rate")
    scaled = window_means(events[:, S:], k_switch, dt, "rate")
    for (a, b, e0), (_, _, e1) in zip(base, scaled, strict=True):
        print(f"| {a:g} to {b:g} | {e0:.0f} | {e1:.0f} | {e1 / e0:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
