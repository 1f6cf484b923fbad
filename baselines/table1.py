"""The paper's Table 1 beside ours: events of agent 1 per trigger and controller variant.

The paper's Table 1 (section 4) lists, for agent 1, the events of both inputs
and the maximum event rate (agent 1's larger count over the 20000 samples)
under three triggers: [39], [43] and its own dynamic ETC. We run the reference
controller (faithful and practical variants) with each trigger on the same
scenario and seed and print both as markdown (``flexmas-eval table1 --out DIR``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from baselines.metrics import json_safe
from baselines.policy_builtins import reference_policy_name
from baselines.schema import TABLE1_SCHEMA, TABLE1_SCHEMA_ID, TABLE1_SCHEMA_VERSION, validate
from flexmas_env.reference.paper_numbers import PAPER_N_SAMPLES, PAPER_TABLE1

__all__ = [
    "TABLE1_TRIGGERS",
    "TABLE1_VARIANTS",
    "TABLE1_LABELS",
    "table1_tasks",
    "table1_cell",
    "table1_document",
    "table1_markdown",
    "table1_csv",
    "policy_for",
]

#: Triggers of Table 1, in the paper's row order.
TABLE1_TRIGGERS: tuple[str, ...] = ("etc-39", "etc-43", "paper")
#: Controller variants we report.
TABLE1_VARIANTS: tuple[str, ...] = ("faithful", "practical")
#: Row labels.
TABLE1_LABELS: Mapping[str, str] = {"etc-39": "[39]", "etc-43": "[43]", "paper": "this paper"}


def policy_for(variant: str, trigger: str) -> str | None:
    """The built-in policy name running ``variant`` with ``trigger`` (its episode is reused)."""
    try:
        return reference_policy_name(trigger, variant)
    except ValueError:
        return None


def table1_tasks() -> list[tuple[str, str]]:
    """The (variant, trigger) pairs of the table, in order."""
    return [(v, t) for v in TABLE1_VARIANTS for t in TABLE1_TRIGGERS]


def table1_cell(traj: Any) -> dict[str, Any]:
    """Our numbers of one run: agent 1's events, its max rate, the network's max rate.

    Parameters
    ----------
    traj : flexmas_env.analysis.rollout.Trajectory

    Returns
    -------
    dict
        ``input1``, ``input2`` (agent 1's events), ``max_rate_percent`` (the larger
        of the two over the samples, in %), ``network_max_rate_percent``,
        ``final_max_abs_alpha2`` [rad], ``constraint_violated``.
    """
    counts = np.asarray(traj.triggered).sum(axis=0)  # (N, 2)
    T = max(int(traj.n_steps), 1)
    beta = np.asarray(traj.beta)
    margin = np.minimum(np.asarray(traj.h_hi) - beta, beta + np.asarray(traj.h_lo))
    return json_safe(
        {
            "input1": int(counts[0, 0]),
            "input2": int(counts[0, 1]),
            "max_rate_percent": 100.0 * counts[0].max() / T,
            "network_max_rate_percent": 100.0 * counts.max() / T,
            "final_max_abs_alpha2": float(np.abs(np.asarray(traj.alpha)[-1, :, 1]).max()),
            "constraint_violated": bool((margin <= 0).any()),
        }
    )


def _ordering(rows: Sequence[Mapping[str, Any]], variants: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for src in ("paper", *variants):
        per = {}
        for m in (1, 2):
            key = f"input{m}"
            cells = [(r["paper"] if src == "paper" else r["ours"][src])[key] for r in rows]
            order = sorted(range(len(rows)), key=lambda k, c=cells: (c[k], k))
            per[key] = [rows[k]["trigger"] for k in order]
        out[src] = per
    return out


def ranking(
    rows: Sequence[Mapping[str, Any]], source: str, key: str
) -> list[frozenset[str]]:
    """The triggers from fewest events up, ties grouped: ``[{a}, {b, c}]`` is a < b = c.

    ``source`` is ``"paper"`` or a command-law variant; ``key`` ``"input1"`` or ``"input2"``.
    """
    counts: dict[int, set[str]] = {}
    for r in rows:
        c = (r["paper"] if source == "paper" else r["ours"][source])[key]
        counts.setdefault(int(c), set()).add(r["trigger"])
    return [frozenset(counts[c]) for c in sorted(counts)]


def ranking_text(groups: Sequence[frozenset[str]], labels: Mapping[str, str]) -> str:
    """``[39] < [43] = this paper``: ``<`` between counts, ``=`` inside a tie (row order)."""
    order = list(labels)
    return " < ".join(
        " = ".join(labels[t] for t in sorted(g, key=order.index)) for g in groups
    )


def table1_document(
    cells: Mapping[tuple[str, str], Mapping[str, Any]],
    *,
    scenario: Mapping[str, Any],
    seed: int | None,
) -> dict[str, Any]:
    """The versioned table1.json document (validated; no timestamp, no wall time).

    Parameters
    ----------
    cells : mapping (variant, trigger) -> :func:`table1_cell`
    scenario : dict
        :func:`baselines.metrics.scenario_info`.
    """
    variants = [v for v in TABLE1_VARIANTS if any((v, t) in cells for t in TABLE1_TRIGGERS)]
    rows = []
    for trig in TABLE1_TRIGGERS:
        p1, p2, prate = PAPER_TABLE1[trig]
        rows.append(
            {
                "trigger": trig,
                "label": TABLE1_LABELS[trig],
                "paper": {"input1": int(p1), "input2": int(p2), "max_rate_percent": float(prate)},
                "ours": {v: dict(cells[(v, trig)]) for v in variants},
            }
        )
    doc = json_safe(
        {
            "schema": TABLE1_SCHEMA_ID,
            "schema_version": TABLE1_SCHEMA_VERSION,
            "scenario": dict(scenario),
            "seed": seed,
            "agent": scenario["agents"][0],
            "n_samples": int(scenario["n_steps"]),
            "paper_n_samples": int(PAPER_N_SAMPLES),
            "variants": variants,
            "rows": rows,
            "ordering": _ordering(rows, variants),
        }
    )
    validate(doc, TABLE1_SCHEMA)
    return doc


def table1_markdown(doc: Mapping[str, Any]) -> str:
    """Table 1 as markdown: the paper's numbers beside ours, then the trigger ordering."""
    variants = list(doc["variants"])
    head = ["trigger", "paper: input 1", "paper: input 2", "paper: max rate"]
    for v in variants:
        head += [f"{v}: input 1", f"{v}: input 2", f"{v}: max rate"]
    lines = [
        f"### Table 1: events of agent 1 ({doc['agent']})",
        "",
        f"Paper: {doc['paper_n_samples']} samples; ours: {doc['n_samples']} samples "
        f"(sample time {doc['scenario']['sample_time']:g} s, horizon "
        f"{doc['scenario']['horizon']:g} s, seed {doc['seed']}). Max rate: agent 1's larger "
        "count over the samples.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|",
    ]
    for r in doc["rows"]:
        p = r["paper"]
        cells = [
            f"{r['label']} (`{r['trigger']}`)",
            str(p["input1"]),
            str(p["input2"]),
            f"{p['max_rate_percent']:.3f} %",
        ]
        for v in variants:
            c = r["ours"][v]
            cells += [str(c["input1"]), str(c["input2"]), f"{c['max_rate_percent']:.3f} %"]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    labels = {r["trigger"]: r["label"] for r in doc["rows"]}
    for m in (1, 2):
        key = f"input{m}"
        paper = ranking(doc["rows"], "paper", key)
        parts = [f"the paper: {ranking_text(paper, labels)}"]
        for v in variants:
            mine = ranking(doc["rows"], v, key)
            same = "same as the paper" if mine == paper else "differs from the paper"
            parts.append(f"{v}: {ranking_text(mine, labels)} ({same})")
        lines.append(f"- Fewest events first, input {m}: " + "; ".join(parts) + ".")
    worst = [
        (v, r["trigger"])
        for r in doc["rows"]
        for v in variants
        if r["ours"][v].get("constraint_violated")
    ]
    if worst:
        lines.append(f"- Output constraint (8) broken in: {worst}.")
    return "\n".join(lines) + "\n"


def table1_csv(doc: Mapping[str, Any]) -> str:
    """Table 1 as CSV: one row per trigger and source (paper or a variant)."""
    lines = ["trigger,source,input1,input2,max_rate_percent"]
    for r in doc["rows"]:
        p = r["paper"]
        lines.append(f"{r['trigger']},paper,{p['input1']},{p['input2']},{p['max_rate_percent']}")
        for v, c in r["ours"].items():
            lines.append(f"{r['trigger']},{v},{c['input1']},{c['input2']},{c['max_rate_percent']}")
    return "\n".join(lines) + "\n"
