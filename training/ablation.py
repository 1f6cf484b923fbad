"""The ablation table of the learned modes: what each design choice is worth.

``python -m training.ablation`` trains one PPO run per row (one training seed, 100000,
a quarter of the main budget: 500,000 agent-decisions) with ``flexmas-train`` from a
committed config plus the row's overrides, copies its ``evaluation.json`` (the final
evaluation on the held-out seeds 1000-1009 of the randomized scenario, 20 s from
``t = 0``), ``config.json`` and ``run_state.json`` to ``results/learning/ablation/<row>/``
and writes the table ``results/learning/ablation/ablation.md`` (and into
``docs/learning.md`` between its ``ablation`` markers): per row the events
(summed over agents, inputs and seeds) over those of the baseline of ``make results``
(``results/learning/goal.json``: the reference that meets the standard with the fewest
events) and over those of the row's action 0 (:data:`ACTION_ZERO`, from
``results/learning/eval/metrics.json``), the tracking integrals and the deflection after
5 s over the baseline's, whether the row meets the standard
(:func:`training.results.meets_standard`, against ``paper-etc-practical`` in the same
``metrics.json``), and the training wall time. The rows of mode ``threshold`` (and the
flag rows) come first, then those of mode ``schedule`` (its decision interval, which knobs
are free, the exploration). ``--table`` rebuilds the table from the committed files;
``--rows a,b`` trains only those rows; ``--jobs 2`` runs two at a time (2 cores, one thread
each).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime
from pathlib import Path
from typing import Any

from training.results import EVAL_DIR, STANDARD_REFERENCE, meets_standard

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "learning" / "ablation"
RUNS = ROOT / "runs" / "ablation"
BUDGET = 500_000
COMMON = [
    f"total_timesteps={BUDGET}",
    "checkpoint.every=0",
    "eval.every=0",
    "output.tensorboard=false",
]

#: (row, what it changes against the main recipe, config, overrides)
ROWS: list[tuple[str, str, str, list[str]]] = [
    ("main", "the main recipe (threshold, staggered starts, 4 s episodes, 10 ms decisions, "
     "gamma 0.999, std 0.14, lr 1e-4, bounded costs with terminate_on_violation)",
     "ppo_threshold", []),
    ("no_stagger", "no staggered starts: 20 s episodes, all copies from t = 0",
     "ppo_threshold", ["mode_options.start_time_max=0.0", "env_kwargs.horizon=20.0"]),
    ("flags", "flags instead of thresholds (mode trigger, 1 ms decisions, gamma 0.9999, "
     "flag bias -2)", "ppo_trigger", []),
    ("flags_bias0", "flags with an initial flag bias of 0 instead of -2", "ppo_trigger",
     ["policy_init.flag_bias=0.0"]),
    ("interval_1ms", "a decision every 1 ms (gamma 0.9999)", "ppo_threshold",
     ["mode_options.decision_interval=0.001", "algo_kwargs.gamma=0.9999"]),
    ("interval_20ms", "a decision every 20 ms (gamma 0.998)", "ppo_threshold",
     ["mode_options.decision_interval=0.02", "algo_kwargs.gamma=0.998"]),
    ("gamma_0.99", "discount 0.99 per 10 ms decision (a 1 s horizon)", "ppo_threshold",
     ["algo_kwargs.gamma=0.99", "algo_kwargs.gae_lambda=0.95"]),
    ("explore", "exploration std 0.37 and learning rate 3e-4 (SB3-like defaults)",
     "ppo_threshold", ["policy_kwargs.log_std_init=-1.0", "algo_kwargs.learning_rate=3e-4"]),
    ("no_terminate", "terminate_on_violation = false in training (the costs alone)",
     "ppo_threshold", ["env_kwargs.terminate_on_violation=false"]),
    ("schedule", "mode schedule, its main recipe (ppo_schedule: the derivative gains k, "
     "phi_floor and the thresholds free around the co-design, 10 ms decisions, gamma 0.999, "
     "std 0.14, lr 1e-4)", "ppo_schedule", []),
    ("schedule_interval_2ms", "schedule, a decision every 2 ms (gamma 0.9998: the same 10 s "
     "horizon)", "ppo_schedule",
     ["mode_options.decision_interval=0.002", "algo_kwargs.gamma=0.9998"]),
    ("schedule_interval_50ms", "schedule, a decision every 50 ms (gamma 0.995: the same 10 s "
     "horizon)", "ppo_schedule",
     ["mode_options.decision_interval=0.05", "algo_kwargs.gamma=0.995"]),
    ("schedule_law_only", "schedule, the law's knobs free (k, phi_floor), the thresholds fixed "
     "at the co-design's", "ppo_schedule", ['mode_options.free_knobs=["k", "phi"]']),
    ("schedule_thresholds_only", "schedule, the thresholds free, the law fixed at the "
     "co-design's", "ppo_schedule", ['mode_options.free_knobs=["thresholds"]']),
    ("schedule_k_only", "schedule, only the derivative gains k free", "ppo_schedule",
     ['mode_options.free_knobs=["k"]']),
    ("schedule_explore", "schedule, exploration std 0.37 and learning rate 3e-4",
     "ppo_schedule", ["policy_kwargs.log_std_init=-1.0", "algo_kwargs.learning_rate=3e-4"]),
]  # fmt: skip
#: Each mode's action 0, the reference it starts from (the flag modes' action 0 never
#: transmits: no reference).
ACTION_ZERO = {
    "threshold": "send-on-delta-practical",
    "residual": "send-on-delta-practical",
    "schedule": "send-on-delta-codesign",
}
KEEP = ("evaluation.json", "config.json", "run_state.json", "progress.csv")
MARK_START, MARK_END = "<!-- ablation:start -->", "<!-- ablation:end -->"


def train_row(row: str, config: str, overrides: list[str]) -> int:
    """Train one row with flexmas-train; copy its outputs to results/learning/ablation/."""
    out = RUNS / row
    cmd = [sys.executable, "-m", "training.train", "--config", f"training/configs/{config}.toml",
           "--out", str(out.relative_to(ROOT)), "--force"]  # fmt: skip
    for ov in COMMON + overrides:
        cmd += ["--set", ov]
    print("+", " ".join(cmd[2:]), flush=True)
    log = (RUNS / f"{row}.log").open("w") if RUNS.is_dir() else None
    rc = subprocess.run(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
    if rc == 0:
        dest = OUT / row
        dest.mkdir(parents=True, exist_ok=True)
        for name in KEEP:
            if (out / name).is_file():
                shutil.copy2(out / name, dest / name)
    return rc


def _stats(doc: dict[str, Any]) -> dict[str, float]:
    """Events (sum), tracking integrals (means), the largest deflection after 5 s and the
    violations of an evaluation's ``episodes`` (a row's ``evaluation.json``, a policy of
    ``metrics.json``): the keys :func:`training.results.meets_standard` reads."""
    agg = [e["aggregate"] for e in doc["episodes"]]
    n = len(agg)
    return {
        "events": float(sum(a["events_input1"] + a["events_input2"] for a in agg)),
        "iae_alpha1": sum(a["iae_alpha1"] for a in agg) / n,
        "iae_alpha2": sum(a["iae_alpha2"] for a in agg) / n,
        "deflection_after_5s": max(a["max_deflection_after_t0"] for a in agg),
        "violations": sum(bool(a["constraint_violated"]) for a in agg),
        "n": n,
    }


def reference_stats() -> dict[str, dict[str, float]]:
    """:func:`_stats` of the references in ``results/learning/eval/metrics.json`` (written by
    ``make results`` on the same seeds), by policy name; empty when it is missing."""
    path = EVAL_DIR / "metrics.json"
    if not path.is_file():
        return {}
    doc = json.loads(path.read_text())
    return {p["name"]: _stats(p) for p in doc["policies"] if not p["name"].startswith("sb3:")}


def table() -> str:
    """The markdown table from the committed rows, results/learning/goal.json and
    results/learning/eval/metrics.json."""
    goal = json.loads((ROOT / "results" / "learning" / "goal.json").read_text())
    ref = goal["baseline_stats"]
    refs = reference_stats()
    head = ("row", "what changes", "events / baseline", "events / action 0",
            "int abs(alpha1) / baseline", "int abs(alpha2) / baseline",
            "max deflection after 5 s / baseline", "violations",
            f"standard (vs {STANDARD_REFERENCE})", "training wall time")  # fmt: skip
    practical = refs.get(ACTION_ZERO["threshold"])
    before = (
        f" (`{ACTION_ZERO['threshold']}`, {practical['events']:.0f} events, "
        f"{practical['events'] / ref['events']:.3f} times the baseline)"
        if practical
        else ""
    )
    lines = [
        f"One training seed (100000) per row, {BUDGET:,} agent-decisions each (a quarter of "
        f"the main budget), evaluated on seeds 1000-1009 (20 s from t = 0). Baseline: "
        f"`{goal['baseline']}`, {ref['events']:.0f} events, the reference of `make results` "
        f"(results/learning/goal.json: the one that meets the standard with the fewest events; "
        f"the goal is a learned policy within the standard at <= 0.9 of its events). The rows "
        f"before `schedule` are of mode `threshold` (the flag rows: `trigger`), trained around "
        f"the tuned rule{before}, so their ratios to this baseline are that much above 1; "
        f"'events / action 0' gives every row against its own mode's action 0 "
        f"({', '.join(f'{m}: `{n}`' for m, n in ACTION_ZERO.items())}; the flag modes' never "
        f"transmits: -).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    std_ref = refs.get(STANDARD_REFERENCE)
    for row, what, _, _ in ROWS:
        folder = OUT / row
        if not (folder / "evaluation.json").is_file():
            lines.append(f"| {row} | {what} |" + " not run |" + " |" * (len(head) - 3))
            continue
        st = _stats(json.loads((folder / "evaluation.json").read_text()))
        state = json.loads((folder / "run_state.json").read_text())
        mode = json.loads((folder / "config.json").read_text()).get("mode")
        zero = refs.get(ACTION_ZERO.get(mode, ""))
        wall = (
            datetime.fromisoformat(state["updated_at"])
            - datetime.fromisoformat(state["started_at"])
        ).total_seconds()
        lines.append(
            f"| {row} | {what} | {st['events'] / ref['events']:.3f} "
            f"| {'-' if zero is None else format(st['events'] / zero['events'], '.3f')} "
            f"| {st['iae_alpha1'] / ref['iae_alpha1']:.3f} "
            f"| {st['iae_alpha2'] / ref['iae_alpha2']:.3f} "
            f"| {st['deflection_after_5s'] / ref['deflection_after_5s']:.3f} "
            f"| {st['violations']}/{st['n']} "
            f"| {'-' if std_ref is None else meets_standard(st, std_ref)[1]} "
            f"| {wall / 60:.1f} min |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", action="store_true", help="only rebuild the table")
    ap.add_argument("--rows", default=None, help="comma-separated rows to train")
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args(argv)
    if not args.table:
        want = None if args.rows is None else set(args.rows.split(","))
        todo = [r for r in ROWS if want is None or r[0] in want]
        unknown = (want or set()) - {r[0] for r in ROWS}
        if unknown:
            print(f"ablation: unknown rows {sorted(unknown)}", file=sys.stderr)
            return 2
        RUNS.mkdir(parents=True, exist_ok=True)
        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            rcs = list(pool.map(lambda r: train_row(r[0], r[2], r[3]), todo))
        if any(rcs):
            print(f"ablation: {sum(1 for rc in rcs if rc)} rows failed", file=sys.stderr)
    text = "Command: `python -m training.ablation` (the table alone: `--table`).\n\n" + table()
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "ablation.md").write_text(text + "\n")
    page = ROOT / "docs" / "learning.md"
    s = page.read_text()
    if MARK_START in s and MARK_END in s:
        i, j = s.index(MARK_START) + len(MARK_START), s.index(MARK_END)
        page.write_text(s[:i] + "\n" + text + "\n" + s[j:])
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
