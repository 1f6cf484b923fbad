"""How the event rate answers a step in the send-on-delta thresholds: slowly.

The tuned rule (``send-on-delta-practical``) runs to ``--switch`` seconds; then, in a
twin copy of each seed, every threshold is multiplied by ``--factor`` (the
``threshold`` mode's ``10**a``). The table gives the event rate (events per second,
all agents and inputs, mean over the seeds) in windows after the switch, for the
unchanged rule and the scaled one. A learned trigger sees the short-term effect of a
decision first: this is how long the long-term one takes to show (docs/learning.md).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/threshold_step_response.py [--factor 2] \\
        [--seeds 2000-2001] [--switch 8] [--horizon 16]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.reference import PaperETCController  # noqa: E402
from flexmas_env.reference.gains import TUNED_SEND_ON_DELTA  # noqa: E402

WINDOWS = ((-1.0, 0.0), (0.0, 0.1), (0.1, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--factor", type=float, default=2.0)
    ap.add_argument("--seeds", default="2000-2001")
    ap.add_argument("--switch", type=float, default=8.0)
    ap.add_argument("--horizon", type=float, default=16.0)
    args = ap.parse_args(argv)
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    S = len(seeds)
    B = 2 * S  # copies 0..S-1 keep the rule, S..2S-1 get the factor
    venv = flexmas_env.vector_env(B, horizon=args.horizon, **RANDOMIZED)
    ctl = PaperETCController(venv, trigger="send-on-delta", variant="practical")
    ctl.reset_batch(B)
    obs, _ = venv.reset_arrays(seed=seeds + seeds)
    f = np.where(np.arange(B) < S, 1.0, args.factor)[:, None, None]
    c = np.array(TUNED_SEND_ON_DELTA["c"]) * f
    r = np.array(TUNED_SEND_ON_DELTA["r"]) * f
    dt = venv.sample_time
    k_switch = round(args.switch / dt)
    events = np.zeros((venv.max_cycles, B))
    for k in range(venv.max_cycles):
        if k == k_switch:
            ctl.trigger.set_thresholds(np.broadcast_to(c, (B, 6, 2)), np.broadcast_to(r, (B, 6, 2)))
        obs, _, _, _, info = venv.step_arrays(ctl.act(obs))
        events[k] = info["triggered"].sum(axis=(1, 2))
    print(f"seeds {args.seeds}; thresholds x {args.factor:g} from t = {args.switch:g} s")
    print("| window after the switch [s] | events/s, the tuned rule | events/s, thresholds "
          f"x {args.factor:g} | ratio |")
    print("|---|---|---|---|")
    for a, b in WINDOWS:
        ka, kb = k_switch + round(a / dt), min(k_switch + round(b / dt), venv.max_cycles)
        if kb <= ka:
            continue
        base = events[ka:kb, :S].sum() / S / ((kb - ka) * dt)
        scaled = events[ka:kb, S:].sum() / S / ((kb - ka) * dt)
        print(f"| {a:g} to {b:g} | {base:.0f} | {scaled:.0f} | {scaled / base:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
