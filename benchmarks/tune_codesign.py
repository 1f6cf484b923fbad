"""Co-tune the send-on-delta thresholds and the command law's knobs on training seeds.

The policy ``send-on-delta-codesign``: the mixed send-on-delta rule
(:class:`flexmas_env.reference.triggers.SendOnDeltaETC`, input ``m`` transmits when
``|vartheta_{k-1} - v_k| >= c_m S_m + r_m |vartheta_{k-1}|``) with its thresholds
``f * TUNED_SEND_ON_DELTA`` (one factor ``f`` on ``c`` and ``r``), on the practical command
law with the knobs of :data:`flexmas_env.reference.interface.LAW_KNOBS`: ``k_scale`` (the
derivative gains ``k1, k2`` of (26) times it), ``kappa_scale`` (the gains ``kappa1, kappa2``
on ``s`` likewise; the same factor on both inputs here) and ``phi_floor`` (the floor of the
boundary layer ``phi(t)``). Every candidate ``(k_scale, kappa_scale, phi_floor, f)`` (a grid
of 5 x 2 x 3 x 3) runs on the same training seeds; all run together as copies of one vector
env (one controller per command law, acting on its copies; the thresholds set per copy),
beside ``paper-etc-practical`` on the same seeds. The grid holds ``send-on-delta-practical``
itself (both scales 1, ``phi_floor`` 0.01, ``f`` 1).

A candidate is admissible when, summed over its seeds, the integrals of ``|alpha1|`` and
``|alpha2|`` (means over agents) and the largest deflection after 5 s (over agents and
seeds) are at most ``--slack`` (1.1) times those of ``paper-etc-practical`` and no
constraint breaks; the winner is the admissible candidate with the fewest events. A softer
law transmits less but lets the late deflection grow: the deflection limit is what decides.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/tune_codesign.py [--seeds 100000-100015] \\
        [--horizon 20] [--json results/tuning/codesign.json]

The training seeds must be disjoint from the evaluation seeds (1000-1009, callback
2000-2003): only seeds >= 100000 are accepted. The winner is
:data:`flexmas_env.reference.gains.CODESIGN` (docs/reference_controller.md has the table).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `benchmarks` as a package

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from baselines.metrics import DEFLECTION_AFTER  # noqa: E402
from benchmarks.seed_args import seeds_arg  # noqa: E402
from benchmarks.tune_send_on_delta import measure, summary  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.reference.controller import PaperETCController  # noqa: E402
from flexmas_env.reference.gains import TUNED_SEND_ON_DELTA  # noqa: E402
from flexmas_env.reference.interface import (  # noqa: E402
    LAW_KNOBS,
    PRACTICAL_OPTIONS,
    ControllerOptions,
)
from flexmas_env.reference.triggers import SendOnDeltaETC  # noqa: E402

GRID_K_SCALE = (0.25, 0.35, 0.5, 0.7, 1.0)
GRID_KAPPA_SCALE = (1.0, 1.3)
GRID_PHI_FLOOR = (0.01, 0.3, 1.0)
GRID_FACTOR = (0.7, 1.0, 1.4)


@dataclass(frozen=True)
class Group:
    """One command law on its copies: ``paper-etc-practical`` (``factors`` empty) or the
    send-on-delta rule with each threshold factor of ``factors`` on every seed."""

    options: ControllerOptions
    factors: tuple[float, ...]

    @property
    def n_runs(self) -> int:
        """Candidates of the group (1 for the reference)."""
        return max(len(self.factors), 1)


def _controller(venv: Any, group: Group, n_seeds: int) -> PaperETCController:
    """The group's controller, reset to its copies, the thresholds set per copy."""
    trig = "send-on-delta" if group.factors else "paper"
    ctl = PaperETCController(venv, trigger=trig, options=group.options)
    ctl.reset_batch(group.n_runs * n_seeds)
    if group.factors:
        assert isinstance(ctl.trigger, SendOnDeltaETC)
        f = np.repeat(np.asarray(group.factors, dtype=float), n_seeds)[:, None, None]
        c = f * np.asarray(TUNED_SEND_ON_DELTA["c"])  # (B_g, 1, 2): broadcast to (B_g, N, 2)
        r = f * np.asarray(TUNED_SEND_ON_DELTA["r"])
        ctl.trigger.set_thresholds(c, r)
    return ctl


def closed_loop(groups: list[Group], seeds: list[int], horizon: float) -> list[dict[str, Any]]:
    """Run every group's candidates on every seed, all as copies of one vector env.

    Returns one dict per candidate (groups in order, then factors): knobs, thresholds,
    events (sum), iae_alpha1, iae_alpha2 (sums over seeds of the mean over agents of
    ``int |alpha|`` [m s], [rad s]), deflection (largest ``max_s |y|`` after 5 s over
    agents and seeds [m]) and violations (seeds with one).
    """
    S = len(seeds)
    sizes = [g.n_runs * S for g in groups]
    B = sum(sizes)
    scenario: dict[str, Any] = dict(RANDOMIZED)
    venv = flexmas_env.vector_env(B, horizon=horizon, **scenario)
    ctls = [_controller(venv, g, S) for g in groups]
    edges = np.cumsum([0, *sizes])
    rows = [slice(int(a), int(b)) for a, b in itertools.pairwise(edges)]
    obs, infos = venv.reset_arrays(seed=[s for g in groups for _ in range(g.n_runs) for s in seeds])
    act = np.empty((B, venv.n_agents, 4), dtype=np.float32)

    def act_all(obs: np.ndarray) -> np.ndarray:
        for ctl, sl in zip(ctls, rows, strict=True):
            act[sl] = ctl.act(obs[sl])
        return act

    m = measure(venv, act_all, obs, infos)
    out = []
    for g, sl in zip(groups, rows, strict=True):
        for j in range(g.n_runs):
            r = slice(sl.start + j * S, sl.start + (j + 1) * S)
            f = g.factors[j] if g.factors else None
            out.append(
                {
                    "k_scale": list(g.options.k_scale) if f is not None else None,
                    "kappa_scale": list(g.options.kappa_scale) if f is not None else None,
                    "phi_floor": g.options.phi_floor if f is not None else None,
                    "threshold_factor": f,
                    "c": None if f is None else _thresholds(f)[0],
                    "r": None if f is None else _thresholds(f)[1],
                    **summary(m, r),
                }
            )
    return out


def _thresholds(f: float) -> tuple[list[float], list[float]]:
    """``f * TUNED_SEND_ON_DELTA``'s ``c`` and ``r``, rounded to 6 digits (as stored)."""
    c, r = TUNED_SEND_ON_DELTA["c"], TUNED_SEND_ON_DELTA["r"]
    return [round(f * x, 6) for x in c], [round(f * x, 6) for x in r]


def admissible(row: dict[str, Any], ref: dict[str, Any], slack: float) -> bool:
    """The goal's limits against the reference: tracking, deflection, no violation."""
    return bool(
        row["iae_alpha1"] <= slack * ref["iae_alpha1"]
        and row["iae_alpha2"] <= slack * ref["iae_alpha2"]
        and row["deflection"] <= slack * ref["deflection"]
        and row["violations"] == 0
    )


def _is_tuned(row: dict[str, Any]) -> bool:
    """Whether the row is ``send-on-delta-practical`` (the practical law, factor 1)."""
    return bool(
        row["k_scale"] == [1.0, 1.0]
        and row["kappa_scale"] == [1.0, 1.0]
        and row["phi_floor"] == PRACTICAL_OPTIONS.phi_floor
        and row["threshold_factor"] == 1.0
    )


def table(rows: list[dict[str, Any]], ref: dict[str, Any], slack: float) -> str:
    """The candidates, fewest events first, as ratios to ``paper-etc-practical``."""
    tuned = next((r for r in rows if _is_tuned(r)), None)
    head = (
        "| k_scale | kappa_scale | phi_floor | threshold factor | events / paper-etc-practical "
        "| events / send-on-delta-practical | int abs(alpha1) / ref | int abs(alpha2) / ref "
        "| deflection after 5 s / ref | violations | admissible |\n|" + "---|" * 11
    )
    lines = [head]
    for r in sorted(rows, key=lambda r: r["events"]):
        vs_tuned = "-" if tuned is None else f"{r['events'] / tuned['events']:.3f}"
        lines.append(
            f"| {r['k_scale'][0]:g} | {r['kappa_scale'][0]:g} | {r['phi_floor']:g} "
            f"| {r['threshold_factor']:g} "
            f"| {r['events'] / ref['events']:.3f} | {vs_tuned} "
            f"| {r['iae_alpha1'] / ref['iae_alpha1']:.3f} "
            f"| {r['iae_alpha2'] / ref['iae_alpha2']:.3f} "
            f"| {r['deflection'] / ref['deflection']:.3f} | {r['violations']} "
            f"| {'yes' if admissible(r, ref, slack) else 'no'} |"
        )
    return "\n".join(lines)


def laws(
    k_scales: tuple[float, ...], kappa_scales: tuple[float, ...], phi_floors: tuple[float, ...]
) -> list[ControllerOptions]:
    """The command laws of the grid: the practical law with each ``(k_scale, kappa_scale,
    phi_floor)`` (checked against :data:`LAW_KNOBS` by :class:`ControllerOptions`)."""
    return [
        ControllerOptions(phi_floor=p, k_scale=(k, k), kappa_scale=(q, q))
        for k, q, p in itertools.product(k_scales, kappa_scales, phi_floors)
    ]


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(","))


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seeds", type=seeds_arg(100000), default="100000-100015")
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--slack", type=float, default=1.1)
    ap.add_argument("--k-scale", type=_floats, default=GRID_K_SCALE, help="comma-separated")
    ap.add_argument("--kappa-scale", type=_floats, default=GRID_KAPPA_SCALE, help="likewise")
    ap.add_argument("--phi-floor", type=_floats, default=GRID_PHI_FLOOR, help="comma-separated")
    ap.add_argument("--factor", type=_floats, default=GRID_FACTOR, help="comma-separated")
    ap.add_argument("--chunk", type=int, default=6, help="command laws per batched run")
    ap.add_argument("--json", type=Path, default=None)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    if args.horizon <= DEFLECTION_AFTER:
        ap.error(f"--horizon must exceed {DEFLECTION_AFTER:g} s (the deflection after it)")
    t0 = time.perf_counter()
    grid = laws(args.k_scale, args.kappa_scale, args.phi_floor)
    ref_group = Group(PRACTICAL_OPTIONS, ())
    rows: list[dict[str, Any]] = []
    ref: dict[str, Any] | None = None
    for i in range(0, len(grid), args.chunk):
        groups = [Group(o, args.factor) for o in grid[i : i + args.chunk]]
        out = closed_loop(([ref_group] if ref is None else []) + groups, args.seeds, args.horizon)
        if ref is None:
            ref, out = out[0], out[1:]
        rows += out
        print(f"{len(rows)} of {len(grid) * len(args.factor)} candidates "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)  # fmt: skip
    assert ref is not None
    ok = [r for r in rows if admissible(r, ref, args.slack)]
    print(f"seeds {args.seeds[0]}-{args.seeds[-1]}, {args.horizon:g} s; reference "
          f"paper-etc-practical: {ref['events']:.0f} events")  # fmt: skip
    print(table(rows, ref, args.slack))
    best = min(ok, key=lambda r: r["events"]) if ok else None
    if best is None:
        print("no admissible candidate", file=sys.stderr)
    else:
        tuned = next((r for r in rows if _is_tuned(r)), None)
        vs = "" if tuned is None else f", {best['events'] / tuned['events']:.3f} x the tuned rule's"
        print(f"\nco-design: k_scale {best['k_scale']}, kappa_scale {best['kappa_scale']}, "
              f"phi_floor {best['phi_floor']:g}, "
              f"threshold factor {best['threshold_factor']:g} (c = {best['c']}, r = {best['r']}): "
              f"{best['events'] / ref['events']:.3f} x the reference's events{vs} "
              f"({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        grid_doc = {
            "k_scale": list(args.k_scale),
            "kappa_scale": list(args.kappa_scale),
            "phi_floor": list(args.phi_floor),
            "threshold_factor": list(args.factor),
        }
        doc = {"command": "OMP_NUM_THREADS=1 python benchmarks/tune_codesign.py "
               + " ".join(argv if argv is not None else sys.argv[1:]),
               "seeds": [args.seeds[0], args.seeds[-1]], "horizon": args.horizon,
               "slack": args.slack, "knob_bounds": {n: [k.low, k.high] for n, k in
               LAW_KNOBS.items()}, "grid": grid_doc, "reference": ref, "candidates": rows,
               "codesign": best, "wall_time_s": round(time.perf_counter() - t0)}  # fmt: skip
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0 if best is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())
