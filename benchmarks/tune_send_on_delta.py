"""Tune the mixed send-on-delta trigger on training seeds: the fewest events at the tracking.

The rule (:class:`flexmas_env.reference.triggers.SendOnDeltaETC`, practical command law):
input ``m`` transmits when ``|vartheta_{k-1} - v_k| >= c_m S_m + r_m |vartheta_{k-1}|``.
Every candidate ``(c1, c2, r1, r2)`` runs on the same training seeds in one batched vector
env (one copy per candidate and seed, the thresholds set per copy), beside
``paper-etc-practical`` on the same seeds. A candidate is admissible when, summed over
its seeds, the integrals of ``|alpha1|`` and ``|alpha2|`` (means over agents) and the
largest deflection after 5 s (over agents and seeds) are at most ``--slack`` (1.1) times
the reference's and no constraint breaks; the tuned rule is the admissible candidate
with the fewest events. Two stages: a grid of shared values for both inputs, then a
grid of per-input factors around the stage-1 winner.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/tune_send_on_delta.py [--seeds 100000-100015] \\
        [--horizon 20] [--json results/tuning/send_on_delta.json]

The training seeds must be disjoint from the evaluation seeds (1000-1009, callback
2000-2003); the table it prints is in docs/reference_controller.md and its winner is
:data:`flexmas_env.reference.gains.TUNED_SEND_ON_DELTA`.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `benchmarks` as a package

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from baselines.metrics import DEFLECTION_AFTER  # noqa: E402
from benchmarks.seed_args import seeds_arg  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.reference import PaperETCController  # noqa: E402

STAGE1_C = (0.01, 0.02, 0.03, 0.05, 0.08)
STAGE1_R = (0.05, 0.1, 0.15, 0.2, 0.3)
STAGE2_FACTORS = (0.5, 0.7, 1.0, 1.4, 2.0)


def closed_loop(
    candidates: list[tuple[float, float, float, float]] | None,
    seeds: list[int],
    horizon: float,
) -> list[dict]:
    """Run every candidate (or, with ``None``, paper-etc-practical) on every seed, batched.

    Returns one dict per candidate: events (sum), iae_alpha1, iae_alpha2 (sums over seeds of
    the mean over agents of ``int |alpha|`` [m s], [rad s]), deflection (largest
    ``max_s |y|`` after 5 s over agents and seeds [m]) and violations (seeds with one).
    """
    G = 1 if candidates is None else len(candidates)
    S = len(seeds)
    B = G * S
    venv = flexmas_env.vector_env(B, horizon=horizon, **RANDOMIZED)
    trig = "paper" if candidates is None else "send-on-delta"
    ctl = PaperETCController(venv, trigger=trig, variant="practical")
    ctl.reset_batch(B)
    obs, infos = venv.reset_arrays(seed=[s for _ in range(G) for s in seeds])
    if candidates is not None:
        cand = np.repeat(np.asarray(candidates, dtype=float), S, axis=0)  # (B, 4)
        c = np.broadcast_to(cand[:, None, 0:2], (B, venv.n_agents, 2))
        r = np.broadcast_to(cand[:, None, 2:4], (B, venv.n_agents, 2))
        ctl.trigger.set_thresholds(c, r)
    m = measure(venv, ctl.act, obs, infos)
    out = []
    for g in range(G):
        rows = slice(g * S, (g + 1) * S)
        out.append(
            {
                "candidate": None if candidates is None else list(candidates[g]),
                **summary(m, rows),
            }
        )
    return out


def measure(
    venv: Any, act: Callable[[np.ndarray], np.ndarray], obs: np.ndarray, infos: dict
) -> dict[str, np.ndarray]:
    """Step ``venv`` (just reset: ``obs``, ``infos``) to its horizon with ``act(obs)``.

    Returns per copy: ``events`` (sum over agents and inputs), ``iae`` ``(B, N, 2)``
    (``int |alpha|`` by the trapezoid [m s], [rad s]), ``violations`` (bool) and
    ``deflection`` (largest ``max_s |y|`` after :data:`DEFLECTION_AFTER` [m]).
    """
    B = venv.num_envs
    dt = venv.sample_time
    k0 = math.ceil(DEFLECTION_AFTER / dt - 1e-9)
    prev = np.abs(infos["alpha"])
    iae = np.zeros((B, venv.n_agents, 2))
    events = np.zeros(B)
    viol = np.zeros(B, dtype=bool)
    maxdef = np.zeros(B)
    for k in range(1, venv.max_cycles + 1):
        obs, _, term, _, infos = venv.step_arrays(act(obs))
        cur = np.abs(infos["alpha"])
        iae += 0.5 * dt * (prev + cur)
        prev = cur
        events += infos["triggered"].sum(axis=(1, 2))
        viol |= infos["violation"].any(axis=(1, 2))
        if k >= k0:
            y = venv.engine.sim.profiles()[0]  # (B, N, n + 1) deflections
            np.maximum(maxdef, np.abs(y).max(axis=(1, 2)), out=maxdef)
        if term.any():
            raise RuntimeError("a copy terminated although terminate_on_violation is off")
    return {"events": events, "iae": iae, "violations": viol, "deflection": maxdef}


def summary(m: dict[str, np.ndarray], rows: slice) -> dict[str, float | int]:
    """One candidate's row of :func:`measure`'s arrays, over its copies ``rows`` (its
    seeds): events (sum), iae_alpha1/2 (sums over seeds of the mean over agents),
    deflection (largest), violations (seeds with one)."""
    return {
        "events": float(m["events"][rows].sum()),
        "iae_alpha1": float(m["iae"][rows, :, 0].mean(axis=1).sum()),
        "iae_alpha2": float(m["iae"][rows, :, 1].mean(axis=1).sum()),
        "deflection": float(m["deflection"][rows].max()),
        "violations": int(m["violations"][rows].sum()),
    }


def admissible(row: dict, ref: dict, slack: float) -> bool:
    """The goal's limits against the reference: tracking, deflection, no violation."""
    return (
        row["iae_alpha1"] <= slack * ref["iae_alpha1"]
        and row["iae_alpha2"] <= slack * ref["iae_alpha2"]
        and row["deflection"] <= slack * ref["deflection"]
        and row["violations"] == 0
    )


def _table(rows: list[dict], ref: dict, slack: float) -> str:
    head = (
        "| c1 | c2 | r1 | r2 | events / ref | int abs(alpha1) / ref | int abs(alpha2) / ref "
        "| deflection after 5 s / ref | violations | admissible |\n|" + "---|" * 10
    )
    lines = [head]
    for r in sorted(rows, key=lambda r: r["events"]):
        c1, c2, r1, r2 = r["candidate"]
        lines.append(
            f"| {c1:g} | {c2:g} | {r1:g} | {r2:g} | {r['events'] / ref['events']:.3f} "
            f"| {r['iae_alpha1'] / ref['iae_alpha1']:.3f} "
            f"| {r['iae_alpha2'] / ref['iae_alpha2']:.3f} "
            f"| {r['deflection'] / ref['deflection']:.3f} | {r['violations']} "
            f"| {'yes' if admissible(r, ref, slack) else 'no'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=seeds_arg(100000), default="100000-100015")
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--slack", type=float, default=1.1)
    ap.add_argument("--chunk", type=int, default=13, help="candidates per batched run")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    ref = closed_loop(None, args.seeds, args.horizon)[0]

    def run(cands: list[tuple[float, float, float, float]]) -> list[dict]:
        rows: list[dict] = []
        for i in range(0, len(cands), args.chunk):
            rows += closed_loop(cands[i : i + args.chunk], args.seeds, args.horizon)
        return rows

    stage1 = run([(c, c, r, r) for c, r in itertools.product(STAGE1_C, STAGE1_R)])
    ok1 = [r for r in stage1 if admissible(r, ref, args.slack)]
    if not ok1:
        print("no admissible candidate in stage 1", file=sys.stderr)
        return 1
    best1 = min(ok1, key=lambda r: r["events"])["candidate"]
    cands2 = sorted(
        {
            (best1[0] * f1, best1[1] * f2, best1[2] * f1, best1[3] * f2)
            for f1, f2 in itertools.product(STAGE2_FACTORS, STAGE2_FACTORS)
        }
        - {tuple(best1)}
    )
    stage2 = run([tuple(round(x, 6) for x in c) for c in cands2])
    rows = stage1 + stage2
    ok = [r for r in rows if admissible(r, ref, args.slack)]
    best = min(ok, key=lambda r: r["events"])
    print(f"seeds {args.seeds[0]}-{args.seeds[-1]}, {args.horizon:g} s; reference "
          f"paper-etc-practical: {ref['events']:.0f} events")
    print(_table(rows, ref, args.slack))
    c1, c2, r1, r2 = best["candidate"]
    print(f"\ntuned: c = ({c1:g}, {c2:g}), r = ({r1:g}, {r2:g}): "
          f"{best['events'] / ref['events']:.3f} x the reference's events "
          f"({time.perf_counter() - t0:.0f} s)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc = {"seeds": [args.seeds[0], args.seeds[-1]], "horizon": args.horizon,
               "slack": args.slack, "reference": ref, "candidates": rows, "tuned": best}
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
