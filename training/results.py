"""The learned-policy results table: every row from ``flexmas-eval``, one command.

``python -m training.results`` (``make results``) evaluates, on the 10 held-out
seeds 1000-1009 of the randomized scenario (:data:`flexmas_env.core.env_config.RANDOMIZED`;
20 s at 1 ms from ``t = 0``; each policy at its own sampling on the same physics), the
reference policies (``zero``, time-triggered, every trigger ``paper``,
``paper-alt``, ``etc-39``, ``etc-43``, ``send-on-delta`` with the ``faithful`` and
``practical`` command laws, and the co-tuned ``send-on-delta-codesign``) and every
trained model committed under ``results/learning/<run>/`` (``model.zip``,
``vecnormalize.npz``, ``config.json``, ``run_state.json``; trained by ``flexmas-train``
from ``training/configs/``). It writes
``results/learning/eval/`` (``metrics.json``, the summary, and ``sampled.json``: every
learned run again with sampled actions, torch seeded 0), ``results/learning/results.md``
(the table, the events per agent and input with the silent inputs, the goal), the same
between the ``results`` markers of ``docs/learning.md``, and the headline (the first table
and the goal, without the events per agent) between those of the README. ``--no-eval``
rebuilds the tables from the existing files.

The standard (the law-scheduling issue), one for every row, reference or learned, on the
seeds it is evaluated on: integrals of |alpha1| and |alpha2| (means over agents and seeds)
within 1.1x and the largest deflection after 5 s (over agents and seeds) within 1.2x of
``paper-etc-practical``'s, and no broken output constraint (:func:`meets_standard`; the
table's column "standard"). The goal: the reference that meets the standard with the
fewest events summed over agents, inputs and seeds is the baseline (the co-tuned
``send-on-delta-codesign`` when it meets it); a learned policy (PPO; modes
:data:`GOAL_MODES`) meets the standard with at most 0.9x the baseline's events. The goal
lines state each criterion for the mean over the training seeds of each learned mode (the
deflection: the largest over them), each seed's events ratio, the sampled actions' ratio
and the event rate beside the paper's claimed 1 %.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

from baselines.metrics import events_by_input, events_markdown
from flexmas_env.core.env_config import RANDOMIZED
from training.evaluation import final_evaluation
from training.policy import load_trained

ROOT = Path(__file__).resolve().parents[1]
LEARNED = ROOT / "results" / "learning"
EVAL_DIR = LEARNED / "eval"
SEEDS = "1000-1009"
SCENARIO = [
    "--horizon", "20", "--init-angle", "0.2", "--init-deflection", "0.01",
    "--param-spread", "10", "--randomize-disturbance-phase", "--no-terminate-on-violation",
    # the env's default weights for every row (a model trained with other weights would
    # otherwise bring its own into the evaluation env): returns stay comparable
    "--reward-weights", "alpha1=1,alpha2=1,vibration=1,trigger=1e-4",
]  # fmt: skip
#: (policy name, trigger, command law) of the reference combinations, and the co-tuned
#: reference (thresholds and command-law knobs chosen jointly: the law "codesign").
REFERENCE = [
    *(
        (f"{trig}{'-practical' if law == 'practical' else ''}", trig, law)
        for trig in ("paper-etc", "paper-etc-alt", "etc-39", "etc-43", "send-on-delta")
        for law in ("faithful", "practical")
    ),
    ("send-on-delta-codesign", "send-on-delta", "codesign"),
]
#: The env options of SCENARIO, for the sampled evaluation through the Python API.
SCENARIO_KWARGS = {
    "horizon": 20.0,
    **RANDOMIZED,
    "reward_weights": {"alpha1": 1.0, "alpha2": 1.0, "vibration": 1.0, "trigger": 1e-4},
}
#: The learned modes the goal is checked for (the learned triggers, and residual).
GOAL_MODES = ("threshold", "trigger", "safe-trigger", "residual", "schedule")
OTHERS = [("zero", "-", "-"), ("time-triggered", "time", "faithful"),
          ("time-triggered-practical", "time", "practical")]  # fmt: skip
#: The standard every row is held to, against :data:`STANDARD_REFERENCE` on the same seeds:
#: the tracking integrals within this factor, the largest deflection after 5 s within this
#: factor, no broken constraint (the law-scheduling issue).
STANDARD_REFERENCE = "paper-etc-practical"
STANDARD_TRACKING, STANDARD_DEFLECTION = 1.1, 1.2
#: The goal: a learned policy that meets the standard with at most this fraction of the
#: events of the best reference that meets it.
GOAL_EVENTS = 0.9
MARK_START, MARK_END = "<!-- results:start -->", "<!-- results:end -->"
#: The page that holds the whole text between the markers, and the README (the headline).
DOCS_PAGE, README = ROOT / "docs" / "learning.md", ROOT / "README.md"


def learned_runs() -> list[Path]:
    """The committed run folders (each with a model.zip and its config.json)."""
    return sorted(p.parent for p in LEARNED.glob("*/model.zip"))


def evaluate(runs: list[Path]) -> Path:
    """Run flexmas-eval on every policy; returns the metrics.json path."""
    cmd = [sys.executable, "-m", "baselines.evaluate"]
    for name, _, _ in OTHERS + REFERENCE:
        cmd += ["--policy", name]
    for run in runs:
        cmd += ["--policy", f"sb3:{run.relative_to(ROOT)}"]
    cmd += ["--seeds", SEEDS, *SCENARIO, "--batch", "10", "--no-figures", "--quiet",
            "--format", "markdown", "--out", str(EVAL_DIR.relative_to(ROOT))]  # fmt: skip
    print("+", " ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)
    return EVAL_DIR / "metrics.json"


def sampled_evaluation(runs: list[Path]) -> dict[str, Any]:
    """Each learned run with sampled actions (the policy's distribution, torch seeded 0) on
    the same seeds and env: ``{"sb3:<run>": {"episodes": [...]}}``, the episodes of
    :func:`training.evaluation.final_evaluation` (the fields of ``metrics.json``)."""
    import torch

    torch.set_num_threads(1)
    lo, hi = (int(x) for x in SEEDS.split("-"))
    out = {}
    for run in runs:
        torch.manual_seed(0)
        pol = load_trained(run, deterministic=False)
        doc = final_evaluation(
            pol, pol.config, list(range(lo, hi + 1)), dict(SCENARIO_KWARGS), batch=10
        )
        out[f"sb3:{run.relative_to(ROOT)}"] = {"episodes": doc["episodes"]}
        print(f"sampled: {run.name} done", flush=True)
    return out


def _episodes_stats(pol: dict[str, Any]) -> dict[str, float]:
    eps = pol["episodes"]
    agg = [e["aggregate"] for e in eps]
    n = len(agg)

    def mean(key: str) -> float:
        return sum(a[key] for a in agg) / n

    defl = [a["max_deflection_after_t0"] for a in agg]
    settle = [a["settling_time_5pct"] for a in agg]
    return {
        "return": mean("return"),
        "iae_alpha1": mean("iae_alpha1"),
        "iae_alpha2": mean("iae_alpha2"),
        "settling": None if any(s is None for s in settle) else max(settle),
        "deflection_after_5s": None if any(d is None for d in defl) else max(defl),
        "events": float(sum(a["events_input1"] + a["events_input2"] for a in agg)),
        "violations": sum(bool(a["constraint_violated"]) for a in agg),
        "n": n,
        "silent_inputs": events_by_input(pol["episodes"])[1],
    }


def _run_info(label: str) -> dict[str, Any]:
    """Mode, command law, seed, steps and wall time of a learned run, from its folder."""
    run = ROOT / label.removeprefix("sb3:")
    if run.suffix == ".zip":
        run = run.parent
    cfg = json.loads((run / "config.json").read_text())
    state = json.loads((run / "run_state.json").read_text())
    return {
        "mode": cfg.get("mode", "full"),
        # the schedule mode runs the co-design's law (its knobs are the policy's)
        "law": "codesign"
        if cfg.get("mode") == "schedule"
        else (cfg.get("mode_options") or {}).get("command_law", "practical"),
        "algo": cfg.get("algo", "ppo"),
        "seed": cfg.get("seed"),
        "weights": (cfg.get("env_kwargs") or {}).get("reward_weights"),
        "steps": state.get("num_timesteps"),
        "wall": (
            datetime.fromisoformat(state["updated_at"])
            - datetime.fromisoformat(state["started_at"])
        ).total_seconds(),
    }


def _fmt(v: Any, spec: str = ".4g") -> str:
    if v is None:
        return "never" if spec == "settle" else "-"
    if spec == "settle":
        return f"{v:.2f}"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def table(doc: dict[str, Any], sampled: dict[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    """The markdown tables (the results, events per agent and input) and the goal check.

    Learned rows are the deterministic policy (the distribution's mean); with
    ``sampled`` (:func:`sampled_evaluation`) the sampled policy's events and tracking
    are beside them.
    """
    rows = []
    stats = {}
    for pol in doc["policies"]:
        name = pol["label"]
        st = _episodes_stats(pol)
        stats[name] = st
        if sampled and pol["name"] in sampled:
            st["sampled"] = _episodes_stats(sampled[pol["name"]])
        if pol["name"].startswith("sb3:"):
            info = _run_info(pol["name"])
            kind = (
                f"{info['algo'].upper()}",
                info["mode"],
                info["law"] if info["mode"] != "full" else "-",
                _fmt(info["steps"]),
                "-" if info["wall"] is None else f"{info['wall'] / 60:.1f} min",
            )
            stats[name]["run"] = info
        else:
            ref = {n: (t, law) for n, t, law in REFERENCE + OTHERS}
            trig, law = ref.get(pol["name"], ("-", "-"))
            kind = ("reference" if trig not in ("-",) else "-", trig, law, "-", "-")
        rows.append(
            (
                name,
                *kind,
                _fmt(st["return"]),
                _fmt(st["iae_alpha1"]),
                _fmt(st["iae_alpha2"]),
                _fmt(st["settling"], "settle"),
                _fmt(st["deflection_after_5s"]),
                f"{st['events']:.0f}",
                f"{st['silent_inputs']}",
                f"{st['violations']}/{st['n']}",
                "{standard}",
                _sampled_text(st.get("sampled")),
            )  # fmt: skip
        )
    head = ("policy", "kind", "mode / trigger", "command law", "training agent-steps",
            "training wall time", "return (mean over agents)", "int abs(alpha1) [m s]",
            "int abs(alpha2) [rad s]", "settling 5 % [s] (worst)",
            "max deflection after 5 s [m]", "events (sum)", "silent inputs",
            "seeds with a violation", f"standard (vs {STANDARD_REFERENCE})",
            "sampled: events, int abs(alpha1), int abs(alpha2), "
            "deflection after 5 s")  # fmt: skip
    ref_st = stats[STANDARD_REFERENCE]
    for st in stats.values():
        st["meets_standard"], st["standard"] = meets_standard(st, ref_st)
    rows = [
        tuple(stats[r[0]]["standard"] if c == "{standard}" else c for c in r) for r in rows
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    ev_lines = [
        "Events per agent and input, summed over the seeds (a silent input: an (agent, "
        "input, seed) with at most one event, the first sample's):",
        "",
        events_markdown(doc["policies"], label="label"),
    ]
    goal = goal_check(stats)
    return "\n".join(lines) + "\n\n" + "\n".join(ev_lines), goal


def meets_standard(st: dict[str, Any], ref: dict[str, Any]) -> tuple[bool, str]:
    """Whether a row's statistics ``st`` meet the standard against ``ref`` (those of
    :data:`STANDARD_REFERENCE`), and why not: ``(True, "yes")`` or ``(False, "no: ...")``."""
    misses = []
    for key, sym in (("iae_alpha1", "alpha1"), ("iae_alpha2", "alpha2")):
        if st[key] > STANDARD_TRACKING * ref[key]:
            misses.append(f"int abs({sym}) {st[key] / ref[key]:.3f}x")
    d, d_ref = st["deflection_after_5s"], ref["deflection_after_5s"]
    if d is None or d_ref is None:
        misses.append("deflection after 5 s unknown")
    elif d > STANDARD_DEFLECTION * d_ref:
        misses.append(f"deflection {d / d_ref:.3f}x")
    if st["violations"]:
        misses.append(f"{st['violations']} violation(s)")
    return (not misses, "yes" if not misses else "no: " + ", ".join(misses))


def _sampled_text(st: dict[str, Any] | None) -> str:
    if st is None:
        return "-"
    d = "-" if st["deflection_after_5s"] is None else f"{st['deflection_after_5s']:.4g}"
    return f"{st['events']:.0f}, {st['iae_alpha1']:.4g}, {st['iae_alpha2']:.4g}, {d}"


def goal_check(stats: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The goal against the reference that meets the standard with the fewest events
    (``stats``: :func:`table`'s, with their ``meets_standard``)."""
    ref_st = stats[STANDARD_REFERENCE]
    refs = {
        n: s for n, s in stats.items() if n in {r[0] for r in REFERENCE} and s["meets_standard"]
    }
    best_name = min(refs, key=lambda n: refs[n]["events"])
    best = refs[best_name]
    by_mode: dict[str, list[dict[str, Any]]] = {}
    for name, s in stats.items():
        run = s.get("run")
        if run and run["mode"] in GOAL_MODES and run["algo"] == "ppo":
            key = run["mode"] + (
                "" if run["weights"] is None else f" (reward weights {run['weights']})"
            )
            by_mode.setdefault(key, []).append({"name": name, **s})
    out: dict[str, Any] = {"baseline": best_name, "baseline_stats": best, "modes": {}}
    for mode, runs in by_mode.items():
        n = len(runs)

        def mean(key: str, runs: list = runs, n: int = n) -> float:
            return sum(r[key] for r in runs) / n

        def spread(key: str, runs: list = runs) -> float:
            vals = [r[key] for r in runs]
            return max(vals) - min(vals)

        defl = [r["deflection_after_5s"] for r in runs]
        crit = {
            "events_ratio": mean("events") / best["events"],
            "iae_alpha1_ratio": mean("iae_alpha1") / ref_st["iae_alpha1"],
            "iae_alpha2_ratio": mean("iae_alpha2") / ref_st["iae_alpha2"],
            "deflection_ratio": (
                None
                if None in defl or ref_st["deflection_after_5s"] is None
                else max(defl) / ref_st["deflection_after_5s"]
            ),
            "violations": sum(r["violations"] for r in runs),
            "events_spread": spread("events"),
            "events_ratios": [r["events"] / best["events"] for r in runs],
            "n_training_seeds": n,
            "beyond_event_rate": mean("events") / (2 * 6 * 20000 * best["n"]),
        }
        if all("sampled" in r for r in runs):
            crit["sampled_events_ratio"] = (
                sum(r["sampled"]["events"] for r in runs) / n / best["events"]
            )
        crit["met"] = bool(
            crit["events_ratio"] <= GOAL_EVENTS
            and crit["iae_alpha1_ratio"] <= STANDARD_TRACKING
            and crit["iae_alpha2_ratio"] <= STANDARD_TRACKING
            and crit["deflection_ratio"] is not None
            and crit["deflection_ratio"] <= STANDARD_DEFLECTION
            and crit["violations"] == 0
        )
        out["modes"][mode] = crit
    return out


def goal_text(goal: dict[str, Any]) -> str:
    b = goal["baseline"]
    lines = [f"Baseline (the fewest events of the references that meet the standard): `{b}`, "
             f"{goal['baseline_stats']['events']:.0f} events. The standard: tracking "
             f"within {STANDARD_TRACKING}x and the deflection after 5 s within "
             f"{STANDARD_DEFLECTION}x of `{STANDARD_REFERENCE}`'s, no violation."]  # fmt: skip
    for mode, c in goal["modes"].items():
        d = "-" if c["deflection_ratio"] is None else f"{c['deflection_ratio']:.3f}"
        lines.append(
            f"- `{mode}` (PPO, mean of {c['n_training_seeds']} training seeds): events "
            f"{c['events_ratio']:.3f} x the baseline (goal <= {GOAL_EVENTS}; spread over seeds "
            f"{c['events_spread']:.0f} events); against `{STANDARD_REFERENCE}`: int |alpha1| "
            f"{c['iae_alpha1_ratio']:.3f} x, int |alpha2| {c['iae_alpha2_ratio']:.3f} x "
            f"(standard <= {STANDARD_TRACKING}), max deflection after 5 s {d} x (standard <= "
            f"{STANDARD_DEFLECTION}), violations {c['violations']} (standard 0): "
            f"**{'met' if c['met'] else 'not met'}**; per training seed "
            f"{', '.join(f'{x:.3f}' for x in c['events_ratios'])} x; sampled actions: "
            + (
                f"{c['sampled_events_ratio']:.3f} x"
                if "sampled_events_ratio" in c
                else "not evaluated"
            )
            + f"; event rate {100 * c['beyond_event_rate']:.2f} % of the samples (the "
            "paper's claim: 1 %)."
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-eval", action="store_true", help="reuse results/learning/eval")
    args = ap.parse_args(argv)
    runs = learned_runs()
    path = EVAL_DIR / "metrics.json" if args.no_eval else evaluate(runs)
    spath = EVAL_DIR / "sampled.json"
    if not args.no_eval:
        spath.write_text(json.dumps(sampled_evaluation(runs)) + "\n")
    sampled = json.loads(spath.read_text()) if spath.is_file() else None
    doc = json.loads(path.read_text())
    md, goal = table(doc, sampled)
    command = (
        f"Command: `python -m training.results` (seeds {SEEDS}; "
        f"{len(runs)} trained models under `results/learning/`)."
    )
    text = f"{command}\n\n{md}\n\n{goal_text(goal)}\n"
    (LEARNED / "results.md").write_text(text)
    (LEARNED / "goal.json").write_text(json.dumps(goal, indent=2) + "\n")
    put_between_marks(DOCS_PAGE, text)
    # the README's headline: the first table (one row per policy) and the goal, without the
    # events per agent and input (``table`` puts them after a blank line)
    first_table = md.split("\n\n", 1)[0]
    put_between_marks(README, f"{command}\n\n{first_table}\n\n{goal_text(goal)}\n")
    print(text)
    return 0


def put_between_marks(path: Path, text: str) -> None:
    """Replace what lies between :data:`MARK_START` and :data:`MARK_END` in ``path``."""
    s = path.read_text()
    if MARK_START in s and MARK_END in s:
        i, j = s.index(MARK_START) + len(MARK_START), s.index(MARK_END)
        path.write_text(s[:i] + "\n" + text + s[j:])


if __name__ == "__main__":
    raise SystemExit(main())
