"""How the events and the deflection answer a step in the co-design's derivative gains.

``send-on-delta-codesign`` runs to ``--switch`` seconds; then, in a twin copy of each seed,
the derivative gains ``k_m`` of (26) are multiplied by ``--factor`` (what mode
``schedule``'s ``b_m`` does: ``k_scale = 0.25 * 2.5**b_m``; 0.63 is ``b_m = -0.5``),
through :meth:`flexmas_env.reference.law.CommandLaw.set_copy_knobs`. The table gives, in
windows after the switch (means over the seeds), the event rate of the unchanged and of
the stepped copies and the largest tip deflection ``max |y(l)|`` over the agents. A
scheduling policy sees the short-term effect of a decision first: this is how long the
long-term one takes to show, and which way it goes (docs/learning.md).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/knob_step_response.py [--factor 0.63] \\
        [--seeds 100000-100003] [--switch 8] [--horizon 16]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from baselines.policy_builtins import codesign_controller  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402

WINDOWS = ((-1.0, 0.0), (0.0, 0.1), (0.1, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0))


def window_means(series: np.ndarray, k_switch: int, dt: float, reduce: str) -> list[tuple]:
    """Per window after the switch: the rate (``reduce="rate"``: sum per second) or the
    maximum (``"max"``) of ``series (T, copies)``, averaged over the copies."""
    out = []
    for a, b in WINDOWS:
        ka = k_switch + round(a / dt)
        kb = min(k_switch + round(b / dt), series.shape[0])
        if kb <= ka:
            continue
        part = series[ka:kb]
        v = part.sum(axis=0) / ((kb - ka) * dt) if reduce == "rate" else part.max(axis=0)
        out.append((a, b, float(v.mean())))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--factor", type=float, default=0.63)
    ap.add_argument("--seeds", default="100000-100003")
    ap.add_argument("--switch", type=float, default=8.0)
    ap.add_argument("--horizon", type=float, default=16.0)
    args = ap.parse_args(argv)
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    S = len(seeds)
    B = 2 * S  # copies 0..S-1 keep the co-design, S..2S-1 get the factor
    venv = flexmas_env.vector_env(B, horizon=args.horizon, **RANDOMIZED)
    ctl = codesign_controller(venv)
    ctl.reset_batch(B)
    obs, _ = venv.reset_arrays(seed=seeds + seeds)
    N = venv.n_agents
    k_in_force = ctl.law.gains.k  # the co-design's gains in force (k_scale applied), (N, 2)
    f = np.where(np.arange(B) < S, 1.0, args.factor)[:, None, None]
    k_step = np.broadcast_to(k_in_force, (B, N, 2)) * f
    dt = venv.sample_time
    k_switch = round(args.switch / dt)
    events = np.zeros((venv.max_cycles, B))
    tip = np.zeros((venv.max_cycles, B))
    iy = venv.layout.names.index("y_tip")
    y_scale = venv.layout.scale[iy]  # scaled = raw / scale
    for k in range(venv.max_cycles):
        if k == k_switch:
            ctl.law.set_copy_knobs(k=k_step)
        obs, _, _, _, info = venv.step_arrays(ctl.act(obs))
        events[k] = info["triggered"].sum(axis=(1, 2))
        tip[k] = np.abs(obs[:, :, iy] * y_scale).max(axis=1)  # y(l) of the worst agent [m]
    base_ev = window_means(events[:, :S], k_switch, dt, "rate")
    step_ev = window_means(events[:, S:], k_switch, dt, "rate")
    base_y = window_means(tip[:, :S], k_switch, dt, "max")
    step_y = window_means(tip[:, S:], k_switch, dt, "max")
    print(f"seeds {args.seeds}; k x {args.factor:g} from t = {args.switch:g} s")
    print("| window after the switch [s] | events/s, co-design | events/s, k stepped | ratio "
          "| max abs(y(l)) [m], co-design | k stepped | ratio |")
    print("|---|---|---|---|---|---|---|")
    for (a, b, e0), (_, _, e1), (_, _, y0), (_, _, y1) in zip(
        base_ev, step_ev, base_y, step_y, strict=True
    ):
        print(f"| {a:g} to {b:g} | {e0:.0f} | {e1:.0f} | {e1 / e0:.3f} | {y0:.4g} | {y1:.4g} "
              f"| {y1 / y0:.3f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
