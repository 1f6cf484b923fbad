# ruff: noqa: E501  (markdown table rows are long strings)
"""Every number of ``docs/reference_controller.md``: the reference controller on the paper scenario.

Usage (from the repository root; about 5 minutes on 2 cores)::

    OMP_NUM_THREADS=1 python benchmarks/reference_report.py            # all sections
    OMP_NUM_THREADS=1 python benchmarks/reference_report.py table1 counts
    OMP_NUM_THREADS=1 python benchmarks/reference_report.py --jobs 1 --json results/reference_report.json

Sections: ``table1`` (Table 1 equivalent), ``counts`` (per-agent event counts and
Zeno statistics), ``tracking`` (settling, tracking, vibration, constraints,
Case 1, time- vs event-triggered), ``variants`` (the practical variant's
candidate changes one at a time), ``theorem`` (Theorem 1), ``robustness``
(20 seeded randomized scenarios), ``speed`` (:func:`bench_reference`).

Every run is the default paper scenario (6 agents, 20 s at 1 ms, backlash,
saturation, disturbances and uncertainties on) with
``terminate_on_violation=False`` (so that every run goes the full horizon;
a violation would show as a margin <= 0), unless the section says otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flexmas_env.analysis.rollout import rollout  # noqa: E402
from flexmas_env.analysis.trajectory import Trajectory  # noqa: E402
from flexmas_env.flexmas_v0 import parallel_env  # noqa: E402
from flexmas_env.reference import (  # noqa: E402
    PAPER_EVENT_COUNTS,
    PAPER_MAX_RATES,
    PAPER_TABLE1,
    PRACTICAL_OPTIONS,
    PaperETCController,
    check_theorem1,
    paper_alt_trigger_params,
    paper_gains,
    paper_trigger_params,
    per_agent_varsigma,
)

SECTIONS = ("table1", "counts", "tracking", "variants", "theorem", "robustness", "speed")

#: Tolerance of the settling times: |theta - a theta_d| and |x(l) - a l theta_d| below 0.02.
SETTLE_TOL = 0.02

#: The randomization of the robustness runs (env keyword arguments).
ROBUST_ENV = {
    "init_angle": 0.5,
    "init_deflection": 0.05,
    "param_spread": 10.0,
    "randomize_disturbance_phase": True,
}


class _Recorder:
    """Wraps the controller to record its network self-feedback gain (diagnostics only)."""

    def __init__(self, ctl: PaperETCController) -> None:
        self.ctl = ctl
        self.max_gain = np.zeros((ctl.n_agents, 2))
        self.internal: list[np.ndarray] = []

    def reset(self, seed=None) -> None:
        self.ctl.reset(seed)
        self.max_gain[:] = 0.0
        self.internal = []

    def __call__(self, obs):
        act = self.ctl(obs)
        np.maximum(self.max_gain, self.ctl.network_command_gain(), out=self.max_gain)
        g = self.ctl.trigger_internal
        if g is not None:
            self.internal.append(g)
        return act

    @property
    def continuous_command(self):
        return self.ctl.continuous_command

    @property
    def held_command(self):
        return self.ctl.held_command


def _nanmean0(a: np.ndarray) -> np.ndarray:
    """Mean over axis 0 ignoring NaN (NaN where a column is all NaN), without a warning."""
    ok = ~np.isnan(a)
    n = ok.sum(axis=0)
    return np.where(n > 0, np.where(ok, a, 0.0).sum(axis=0) / np.maximum(n, 1), np.nan)


def summarize(tr: Trajectory) -> dict[str, Any]:
    """The numbers the report prints, from one trajectory (JSON-friendly)."""
    ev = tr.events()
    t = tr.t
    te = tr.tracking_error()
    hs = np.maximum(tr.h_lo, tr.h_hi)

    def window(a, lo, hi=np.inf):
        m = (t >= lo) & (t <= hi)
        return a[m]

    hist = ev["histogram"].sum(axis=0)  # (2, G) over agents
    iae = np.abs(tr.alpha).sum(axis=1)  # (T + 1, 2)
    iae = (0.5 * (iae[1:] + iae[:-1])).sum(axis=0) * tr.sample_time
    out = {
        "n_steps": tr.n_steps,
        "terminated": tr.terminated,
        "termination_reason": tr.termination_reason,
        "counts": ev["counts"].tolist(),
        "max_rate_pct": (100 * ev["max_rate"]).tolist(),
        "one_sample_share": ev["one_sample_share_total"].tolist(),
        "min_interval_ms": (1e3 * ev["min_interval"].min(axis=0)).tolist(),
        "mean_interval_ms": (1e3 * _nanmean0(ev["mean_interval"])).tolist(),
        "gap_hist": hist.tolist(),
        "settle_s": tr.settling_time(SETTLE_TOL).tolist(),
        "err_max_after": {
            str(a): window(te, a).max(axis=(0, 1)).tolist() for a in (2.0, 5.0, 10.0, 15.0)
        },
        "err_mean_5_10": window(te, 5.0, 10.0).mean(axis=(0, 1)).tolist(),
        "err_mean_15_20": window(te, 15.0).mean(axis=(0, 1)).tolist(),
        "alpha_max_after_15": np.abs(window(tr.alpha, 15.0)).max(axis=(0, 1)).tolist(),
        "iae_alpha": iae.tolist(),
        "defl_max": tr.max_deflection.max(axis=0).tolist(),
        "defl_max_after": {
            str(a): float(window(tr.max_deflection, a).max()) for a in (2.0, 5.0, 10.0, 15.0)
        },
        "defl_mean_5_10": float(window(tr.max_deflection, 5.0, 10.0).mean()),
        "defl_mean_15_20": float(window(tr.max_deflection, 15.0).mean()),
        "beta_over_h": (np.abs(tr.beta) / hs).max(axis=(0, 1)).tolist(),
        "min_margin": tr.constraint_margin().min(axis=(0, 1)).tolist(),
        "wall_s": tr.wall_time,
    }
    if tr.continuous_command is not None and tr.policy_held_command is not None:
        err = np.abs(tr.policy_held_command - tr.continuous_command)  # |vartheta - v|
        ts = tr.t_step
        out["hold_error_max"] = {
            f"{a}-{b}": err[(ts >= a) & (ts < b)].max(axis=(0, 1)).tolist()
            for a, b in ((0.5, 1), (1, 5), (5, 10), (10, 20))
        }
    if tr.continuous_command is not None:
        v = tr.continuous_command
        out["v_max_abs"] = np.abs(v).max(axis=(0, 1)).tolist()
        dv = np.diff(v, axis=0)
        out["v_flip_share"] = (np.sign(dv[1:]) * np.sign(dv[:-1]) < 0).mean(axis=(0, 1)).tolist()
    return out


def run(spec: dict[str, Any]) -> dict[str, Any]:
    """One episode described by ``spec`` -> its summary (runs in a worker process)."""
    env = parallel_env(
        terminate_on_violation=spec.get("terminate_on_violation", False),
        horizon=spec.get("horizon", 20.0),
        **spec.get("env", {}),
    )
    if spec.get("policy") == "zero":
        zero = {a: np.array([0, 0, -1, -1], dtype=np.float32) for a in env.possible_agents}

        def policy(obs):
            return zero

        tr = rollout(env, policy, seed=spec.get("seed", 0))
        out = summarize(tr)
    else:
        ctl = PaperETCController(
            env,
            trigger=spec.get("trigger", "paper"),
            variant=spec.get("variant", "faithful"),
            **spec.get("options", {}),
        )
        pol = _Recorder(ctl) if spec.get("diagnostics") else ctl
        tr = rollout(env, pol, seed=spec.get("seed", 0))
        out = summarize(tr)
        if spec.get("diagnostics"):
            out["network_command_gain_max"] = pol.max_gain.max(axis=0).tolist()
            if pol.internal:
                g = np.array(pol.internal)  # (T, N, 2), the value for the next sample
                tt = tr.t[: g.shape[0]]
                out["internal_max"] = {
                    f"{a}-{b}": g[(tt >= a) & (tt < b)].max(axis=(0, 1)).tolist()
                    for a, b in ((0, 1), (1, 5), (5, 10), (10, 20))
                }
    out["spec"] = spec
    return out


def _specs(sections: list[str]) -> dict[str, dict[str, Any]]:
    specs: dict[str, dict[str, Any]] = {}
    if {"table1", "counts", "tracking"} & set(sections):
        for trig in ("etc-39", "etc-43", "paper", "paper-alt"):
            for var in ("faithful", "practical"):
                specs[f"{trig}/{var}"] = {
                    "trigger": trig,
                    "variant": var,
                    "diagnostics": trig == "paper",
                }
    if "tracking" in sections:
        specs["time/faithful"] = {"trigger": "time", "variant": "faithful"}
        specs["time/practical"] = {"trigger": "time", "variant": "practical"}
        specs["no-control"] = {"policy": "zero"}
    if "variants" in sections:
        specs.setdefault("paper/faithful", {"trigger": "paper", "diagnostics": True})
        specs.setdefault("paper/practical", {"trigger": "paper", "variant": "practical"})
        for name, opts in _CANDIDATES.items():
            specs[f"cand/{name}"] = {"trigger": "paper", "options": opts, "diagnostics": True}
        specs["time/no-v"] = {"trigger": "time", "options": {"network_command_input": False}}
        specs.setdefault("time/practical", {"trigger": "time", "variant": "practical"})
        # the mechanism of the remaining events: the same practical run without the actuator
        # nonlinearity (u = v, loop gain 1 instead of p) and without the disturbances
        specs["mech/ideal actuator"] = {
            "trigger": "paper",
            "variant": "practical",
            "env": {"actuator_nonlinearity": False},
        }
        specs["mech/no disturbances"] = {
            "trigger": "paper",
            "variant": "practical",
            "env": {"disturbances": False},
        }
        specs.setdefault("time/faithful", {"trigger": "time"})
    if "robustness" in sections:
        for seed in range(20):
            specs[f"robust/{seed}"] = {
                "trigger": "paper",
                "seed": seed,
                "env": ROBUST_ENV,
                "terminate_on_violation": True,
            }
            specs[f"robust-practical/{seed}"] = {
                "trigger": "paper",
                "variant": "practical",
                "seed": seed,
                "env": ROBUST_ENV,
                "terminate_on_violation": True,
            }
    return specs


#: The practical variant's candidate changes, each on its own, then with the chosen floor.
_CANDIDATES: dict[str, dict[str, Any]] = {
    "a: phi_floor=0.001": {"phi_floor": 0.001},
    "a: phi_floor=0.003": {"phi_floor": 0.003},
    "a: phi_floor=0.01": {"phi_floor": 0.01},
    "a: phi_floor=0.05": {"phi_floor": 0.05},
    "a: phi_floor=0.2": {"phi_floor": 0.2},
    "b: no v in the network input": {"network_command_input": False},
    "c: g_max=1.5": {"g_max": 1.5},
    "c: g_max=10": {"g_max": 10.0},
    "d: varrho_floor=0.05": {"varrho_floor": 0.05},
    "a+b": {"phi_floor": 0.01, "network_command_input": False},
    "a+c": {"phi_floor": 0.01, "g_max": 1.5},
    "a+d": {"phi_floor": 0.01, "varrho_floor": 0.05},
}


# ----------------------------------------------------------------------------- printing


def _f(x: float, nd: int = 3) -> str:
    return "inf" if x == float("inf") else f"{x:.{nd}f}"


def print_table1(R: dict[str, dict]) -> None:
    print("\n## Table 1: events of agent 1 (20000 samples)\n")
    print(
        "| trigger | variant | input 1 | input 2 | max rate agent 1 (%) | paper: input 1 / input 2 / rate |"
    )
    print("|---|---|---|---|---|---|")
    for trig in ("etc-39", "etc-43", "paper", "paper-alt"):
        for var in ("faithful", "practical"):
            r = R[f"{trig}/{var}"]
            c1, c2 = r["counts"][0]
            rate = 100 * max(c1, c2) / r["n_steps"]
            p = PAPER_TABLE1.get(trig)
            ptxt = f"{p[0]} / {p[1]} / {p[2]:.3f}" if p and var == "faithful" else ""
            print(f"| {trig} | {var} | {c1} | {c2} | {rate:.3f} | {ptxt} |")


def print_counts(R: dict[str, dict]) -> None:
    print("\n## Event counts per agent, paper trigger (20000 samples)\n")
    print(
        "| run | input | agents 1..6 | max rate (%) | one-sample gaps | min / mean inter-event (ms) |"
    )
    print("|---|---|---|---|---|---|")
    for m, key in enumerate(("input1", "input2")):
        pc = PAPER_EVENT_COUNTS[key]
        print(
            f"| paper (section 4) | {m + 1} | {', '.join(map(str, pc))} | {PAPER_MAX_RATES[key]:.3f} | | |"
        )
    for name in ("paper/faithful", "paper/practical", "paper-alt/faithful", "paper-alt/practical"):
        r = R[name]
        for m in range(2):
            c = [row[m] for row in r["counts"]]
            print(
                f"| {name} | {m + 1} | {', '.join(map(str, c))} | {r['max_rate_pct'][m]:.3f} | "
                f"{100 * r['one_sample_share'][m]:.1f} % | {_f(r['min_interval_ms'][m], 0)} / "
                f"{_f(r['mean_interval_ms'][m], 1)} |"
            )
    print("\nInter-event gaps in samples (all agents), counts for 1, 2, 3, 4, 5, 6-19, >= 20:\n")
    print("| run | input | 1 | 2 | 3 | 4 | 5 | 6-19 | >= 20 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in ("paper/faithful", "paper/practical", "etc-39/faithful", "etc-43/faithful"):
        for m in range(2):
            h = R[name]["gap_hist"][m]
            cells = [*h[:5], sum(h[5:19]), h[19]]
            print(f"| {name} | {m + 1} | " + " | ".join(map(str, cells)) + " |")


def print_tracking(R: dict[str, dict]) -> None:
    print("\n## Tracking, vibration, constraints (20 s)\n")
    print(
        "| run | settling (tol 0.02), max over agents: theta / x(l) (s) | max tracking error "
        "after 2 s / 5 s / 15 s: theta (rad), x(l) (m) | max_s abs(y) after 5 s / 15 s (mm) | "
        "max abs(beta)/h: 1 / 2 | IAE abs(alpha): 1 / 2 |"
    )
    print("|---|---|---|---|---|---|")
    for name in (
        "paper/faithful",
        "paper/practical",
        "time/faithful",
        "time/practical",
        "etc-39/faithful",
        "etc-43/faithful",
        "no-control",
    ):
        r = R[name]
        st = np.max(np.array(r["settle_s"]), axis=0)
        e = r["err_max_after"]
        err = " / ".join(f"{e[k][0]:.4f}, {e[k][1]:.4f}" for k in ("2.0", "5.0", "15.0"))
        d = r["defl_max_after"]
        b = r["beta_over_h"]
        print(
            f"| {name} | {_f(st[0])} / {_f(st[1])} | {err} | {1e3 * d['5.0']:.2f} / "
            f"{1e3 * d['15.0']:.2f} | {b[0]:.3f} / {b[1]:.3f} | "
            f"{r['iae_alpha'][0]:.4f} / {r['iae_alpha'][1]:.4f} |"
        )
    f, tt = R["paper/faithful"], R["time/faithful"]
    ratio = [tt["iae_alpha"][m] / f["iae_alpha"][m] for m in range(2)]
    print(f"\nIAE time-triggered / event-triggered (faithful): {ratio[0]:.4f}, {ratio[1]:.4f}")
    for name in ("paper/faithful", "paper/practical"):
        r = R[name]
        print(
            f"{name}: mean tracking error 5-10 s {r['err_mean_5_10']}, 15-20 s {r['err_mean_15_20']}; "
            f"mean max_s|y| 5-10 s {1e3 * r['defl_mean_5_10']:.2f} mm, 15-20 s "
            f"{1e3 * r['defl_mean_15_20']:.2f} mm; min margin {r['min_margin']}; "
            f"max |v| {r.get('v_max_abs')}"
        )
    print(
        "settling times per agent (paper/faithful), theta:",
        np.round(np.array(R["paper/faithful"]["settle_s"])[:, 0], 3).tolist(),
    )
    print(
        "settling times per agent (paper/faithful), x(l): ",
        np.round(np.array(R["paper/faithful"]["settle_s"])[:, 1], 3).tolist(),
    )
    print(
        "transient peak of max_s|y| per agent (paper/faithful, mm):",
        [round(1e3 * x, 1) for x in R["paper/faithful"]["defl_max"]],
    )


def print_variants(R: dict[str, dict]) -> None:
    print("\n## Practical variant: candidate changes one at a time (paper trigger)\n")
    print(
        "| change | events input 1 (sum) / max rate (%) | events input 2 (sum) / max rate (%) | "
        "one-sample gaps 1 / 2 | max error after 15 s: theta, x(l) | max_s abs(y) after 15 s (mm) | "
        "max abs(beta)/h |"
    )
    print("|---|---|---|---|---|---|---|")
    rows = [("faithful (none)", R["paper/faithful"])]
    rows += [(name, R[f"cand/{name}"]) for name in _CANDIDATES]
    rows += [(f"**practical** {PRACTICAL_OPTIONS.changes()}", R["paper/practical"])]
    for name, r in rows:
        c = np.array(r["counts"])
        e = r["err_max_after"]["15.0"]
        print(
            f"| {name} | {c[:, 0].sum()} / {r['max_rate_pct'][0]:.2f} | {c[:, 1].sum()} / "
            f"{r['max_rate_pct'][1]:.2f} | {100 * r['one_sample_share'][0]:.1f} % / "
            f"{100 * r['one_sample_share'][1]:.1f} % | {e[0]:.4f}, {e[1]:.4f} | "
            f"{1e3 * r['defl_max_after']['15.0']:.2f} | {max(r['beta_over_h']):.3f} |"
        )
    for name in ("time/faithful", "time/no-v", "time/practical"):
        print(
            f"{name}: share of samples where the continuous v reverses direction: "
            f"{R[name]['v_flip_share']}"
        )
    for name in ("paper/practical", "mech/ideal actuator", "mech/no disturbances"):
        r = R[name]
        print(
            f"{name}: max rate (%) {np.round(r['max_rate_pct'], 2).tolist()}, mean inter-event "
            f"(ms) {np.round(r['mean_interval_ms'], 1).tolist()}, one-sample gaps "
            f"{np.round(r['one_sample_share'], 3).tolist()}"
        )
    print(
        "network self-feedback gain |d(What Phi)/d v_prev|, max over the faithful run, per input:",
        R["paper/faithful"].get("network_command_gain_max"),
    )
    for name in ("paper/faithful", "cand/c: g_max=1.5", "paper/practical"):
        r = R[name]
        g = r.get("internal_max")
        if g:
            print(f"{name}: max g per input in windows (s) {g}")
        print(f"{name}: max |vartheta - v| per input in windows (s) {r.get('hold_error_max')}")


def print_theorem() -> None:
    from flexmas_env import paper_scenario

    sc = paper_scenario()
    Hbar = np.asarray(sc.graph.Hbar)
    g = paper_gains()
    print("\n## Theorem 1 (varsigma = 12.5), first trigger set\n")
    print(check_theorem1(sc.manipulators, Hbar, g, paper_trigger_params()).to_markdown())
    print("\n## Theorem 1 (varsigma = 12.5), second trigger set (paper-alt)\n")
    print(check_theorem1(sc.manipulators, Hbar, g, paper_alt_trigger_params()).to_markdown())
    best = per_agent_varsigma(sc.manipulators, Hbar, g)
    chk = check_theorem1(
        sc.manipulators, Hbar, g, paper_alt_trigger_params(), varsigma=best.varsigma
    )
    print(
        f"\nper-agent varsigma: Xi = {chk.xi:.4f} ({chk.xi_argmax}); "
        f"all conditions hold with the second set: {chk.all_hold}"
    )


def print_robustness(R: dict[str, dict]) -> None:
    print(f"\n## Robustness: 20 seeded randomized scenarios {ROBUST_ENV}, 20 s\n")
    for var in ("robust", "robust-practical"):
        rs = [R[f"{var}/{s}"] for s in range(20)]
        held = sum((not r["terminated"]) and min(r["min_margin"]) > 0 for r in rs)
        settled = sum(float(np.max(r["settle_s"])) <= 2.0 for r in rs)
        worst_b = max(max(r["beta_over_h"]) for r in rs)
        worst_settle = max(float(np.max(r["settle_s"])) for r in rs)
        worst_err = np.max([r["err_max_after"]["15.0"] for r in rs], axis=0)
        rates = np.array([r["max_rate_pct"] for r in rs])
        print(
            f"{var}: constraints held in {held}/20; settled (tol {SETTLE_TOL}) within 2 s in "
            f"{settled}/20 (worst {worst_settle:.3f} s); worst max|beta|/h {worst_b:.3f}; worst "
            f"tracking error after 15 s {np.round(worst_err, 4).tolist()}; max event rate (%) "
            f"input 1 {rates[:, 0].min():.2f}-{rates[:, 0].max():.2f}, input 2 "
            f"{rates[:, 1].min():.2f}-{rates[:, 1].max():.2f}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sections", nargs="*", help=f"any of {', '.join(SECTIONS)} (default: all)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--json", type=Path, default=None, help="write every summary to this file")
    args = ap.parse_args(argv)
    sections = args.sections or list(SECTIONS)
    bad = sorted(set(sections) - set(SECTIONS))
    if bad:
        ap.error(f"unknown section(s) {bad}; choose from {', '.join(SECTIONS)}")
    specs = _specs(sections)
    R: dict[str, dict] = {}
    if specs:
        if args.jobs > 1:
            with ProcessPoolExecutor(args.jobs) as pool:
                R = dict(zip(specs, pool.map(run, specs.values()), strict=True))
        else:
            R = {k: run(v) for k, v in specs.items()}
    if "table1" in sections:
        print_table1(R)
    if "counts" in sections:
        print_counts(R)
    if "tracking" in sections:
        print_tracking(R)
    if "variants" in sections:
        print_variants(R)
    if "theorem" in sections:
        print_theorem()
    if "robustness" in sections:
        print_robustness(R)
    if "speed" in sections:
        from benchmarks.bench_reference import bench_reference

        print("\n## Speed (best of 3, one thread)\n")
        for key, value in bench_reference().items():
            print(f"{key}: {value}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(R, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
