"""The reports of ``flexmas-eval``: the comparison table, ``summary.md``, ``metrics.csv``
and what is printed on stdout."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Mapping, Sequence
from typing import Any

from baselines.metrics import (
    events_markdown,
)
from baselines.policy_builtins import BUILTIN_POLICIES
from baselines.schema import AGENT_FIELDS
from baselines.settings import (
    PROG,
)
from baselines.table1 import table1_csv


def sample_text(sample_time: float) -> str:
    """``1 ms`` / ``10 ms`` / ``0.5 s``: a sample time for people."""
    if sample_time < 1.0:
        return f"{sample_time * 1e3:g} ms"
    return f"{sample_time:g} s"


#: (field, label, unit, factor, source): the rows of the comparison table. ``source`` is
#: 'summary' (mean over episodes of the aggregate), 'episode' (mean of an episode field),
#: 'sampling' (the policy's sample time) or 'summary_max' (the largest over episodes).
_ROWS: tuple[tuple[str, str, str, float, str], ...] = (
    ("sample_time", "sampling (env step)", "ms", 1e3, "sampling"),
    ("return", "episode return (mean over agents)", "-", 1.0, "summary"),
    ("iae_alpha1", "int |alpha1| dt (mean over agents)", "m s", 1.0, "summary"),
    ("iae_alpha2", "int |alpha2| dt (mean over agents)", "rad s", 1.0, "summary"),
    ("settling_time_5pct", "settling time 5 % (last agent)", "s", 1.0, "summary"),
    ("settling_time_2pct", "settling time 2 % (last agent)", "s", 1.0, "summary"),
    ("tip_settling_time_5pct", "tip settling time 5 % (last agent)", "s", 1.0, "summary"),
    ("final_abs_alpha1", "final |alpha1| (worst agent)", "m", 1.0, "summary"),
    ("final_abs_alpha2", "final |alpha2| (worst agent)", "rad", 1.0, "summary"),
    ("max_vibration", "max |y| (worst agent)", "m", 1.0, "summary"),
    ("max_vibration_after_settling", "max |y| after 5 % settling", "m", 1.0, "summary"),
    ("max_deflection_after_t0", "max |y| after T0 (worst agent and seed)", "m", 1.0, "summary_max"),
    ("vibration_energy_integral", "int E_vib dt (mean over agents)", "J s", 1.0, "summary"),
    ("events_input1", "events, input 1 (all agents)", "count", 1.0, "summary"),
    ("events_input2", "events, input 2 (all agents)", "count", 1.0, "summary"),
    ("event_rate_input1", "max event rate, input 1", "%", 100.0, "summary"),
    ("event_rate_input2", "max event rate, input 2", "%", 100.0, "summary"),
    ("min_inter_event_time_input1", "min inter-event time, input 1", "ms", 1e3, "summary"),
    ("min_inter_event_time_input2", "min inter-event time, input 2", "ms", 1e3, "summary"),
    ("mean_inter_event_time_input1", "mean inter-event time, input 1", "ms", 1e3, "summary"),
    ("mean_inter_event_time_input2", "mean inter-event time, input 2", "ms", 1e3, "summary"),
    ("max_beta_ratio_input1", "max |beta1| / h1", "-", 1.0, "summary"),
    ("max_beta_ratio_input2", "max |beta2| / h2", "-", 1.0, "summary"),
    ("constraint_violated", "constraint (8) broken (episodes)", "-", 1.0, "summary"),
)


def _fmt(v: Any, key: str = "") -> str:
    if v is None:
        return "never" if "settling" in key else "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v == 0:
            return "0"
        if v.is_integer() and abs(v) < 1e12:
            return str(int(v))
        return f"{v:.4g}"
    return str(v)


def _cell(pol: Mapping[str, Any], key: str, fac: float, source: str) -> str:
    if source == "sampling":
        smp = pol["sampling"]
        return f"{_fmt(smp['sample_time'] * fac)} (frame_skip {smp['frame_skip']})"
    if source == "episode":
        vals = [ep[key] for ep in pol["episodes"]]
        return _fmt(sum(vals) / len(vals) * fac, key)
    st = pol["summary"][key]
    n_ep = len(pol["episodes"])
    if source == "summary_max":
        if st["max"] is None:
            return _fmt(None, key)
        txt = _fmt(st["max"] * fac, key)
        return txt + (f" (n={st['n']})" if st["n"] < n_ep else "")
    if "count_true" in st:
        return f"{st['count_true']}/{st['n']}"
    if st["mean"] is None:
        return _fmt(None, key)
    txt = _fmt(st["mean"] * fac if not isinstance(st["mean"], bool) else st["mean"], key)
    if n_ep > 1 and st.get("std"):
        txt += f" ± {_fmt(st['std'] * fac)}"
    if st["n"] < n_ep:
        txt += f" ({n_ep - st['n']} never)" if "settling" in key else f" (n={st['n']})"
    return txt


def comparison_rows(doc: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the policy comparison (metric x policy)."""
    pols = doc["policies"]
    head = ["metric", "unit", *[p["name"] for p in pols]]
    rows = [
        [label, unit, *[_cell(p, key, fac, src) for p in pols]]
        for key, label, unit, fac, src in _ROWS
    ]
    return head, rows


def _markdown_table(head: Sequence[str], rows: Sequence[Sequence[str]], n_left: int = 1) -> str:
    def esc(s: str) -> str:
        return str(s).replace("|", "\\|")

    lines = ["| " + " | ".join(esc(h) for h in head) + " |"]
    lines.append("|" + "|".join("---" if k < n_left else "---:" for k in range(len(head))) + "|")
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _text_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(r[k])) for r in [head, *rows]) for k in range(len(head))]

    def line(r: Sequence[str]) -> str:
        return "  ".join(
            str(c).ljust(w) if k < 2 else str(c).rjust(w)
            for k, (c, w) in enumerate(zip(r, widths, strict=True))
        )

    return "\n".join([line(head), "  ".join("-" * w for w in widths), *map(line, rows)])


_AGENT_COLS: tuple[tuple[str, str, float], ...] = (
    ("settling_time_5pct", "settle 5 % [s]", 1.0),
    ("settling_time_2pct", "settle 2 % [s]", 1.0),
    ("final_abs_alpha1", "final abs alpha1 [m]", 1.0),
    ("final_abs_alpha2", "final abs alpha2 [rad]", 1.0),
    ("max_vibration_after_settling", "max abs y after settling [m]", 1.0),
    ("max_deflection_after_t0", "max abs y after T0 [m]", 1.0),
    ("events_input1", "events 1", 1.0),
    ("events_input2", "events 2", 1.0),
    ("min_inter_event_time_input1", "min gap 1 [ms]", 1e3),
    ("min_inter_event_time_input2", "min gap 2 [ms]", 1e3),
    ("max_beta_ratio_input1", "max abs beta1 / h1", 1.0),
    ("max_beta_ratio_input2", "max abs beta2 / h2", 1.0),
    ("return", "return", 1.0),
)


def _agent_table(pol: Mapping[str, Any]) -> str:
    ep = pol["episodes"][0]
    head = ["agent", *[c[1] for c in _AGENT_COLS]]
    rows = []
    for name, row in ep["agents"].items():
        cells = [name]
        for key, _, fac in _AGENT_COLS:
            v = row[key]
            cells.append(_fmt(v * fac if isinstance(v, float) else v, key))
        rows.append(cells)
    return _markdown_table(head, rows)


def _sampling_paragraph(doc: Mapping[str, Any]) -> str:
    """Each policy's sampling and batch layout, in one paragraph."""
    ev = doc["evaluation"]
    mode = (
        "each policy at the sampling it was designed or trained for"
        if ev["sampling"] == "native"
        else "one sampling for every policy"
    )
    parts = []
    for p in doc["policies"]:
        smp, ex = p["sampling"], p["execution"]
        how = (
            f"batched in chunks of {ex['chunks'][0]}"
            + (
                f" (last {ex['chunks'][-1]})"
                if len(ex["chunks"]) > 1 and ex["chunks"][-1] != ex["chunks"][0]
                else ""
            )
            if ex["mode"] == "batched"
            else "one episode at a time"
        )
        parts.append(
            f"`{p['name']}` every {sample_text(smp['sample_time'])} (frame_skip "
            f"{smp['frame_skip']}, {smp['n_steps']} steps; {smp['source']}; {how})"
        )
    return (
        f"Sampling: {ev['sampling']} ({mode}), physics dt "
        f"{sample_text(doc['policies'][0]['sampling']['dt'])}: " + "; ".join(parts) + "."
    )


def summary_markdown(
    doc: Mapping[str, Any], table1_md: str | None, figures: Sequence[str], notes: Sequence[str]
) -> str:
    """The markdown summary (summary.md, and ``--format markdown`` on stdout)."""
    sc = doc["scenario"]
    names = ", ".join(f"`{p['name']}`" for p in doc["policies"])
    kw = ", ".join(f"{k}={v!r}" for k, v in sorted(sc["env_kwargs"].items())) or "defaults"
    n_ep = len(doc["seeds"])
    out = [
        f"# {PROG}: {names}",
        "",
        f"Scenario: {sc['n_agents']} agents, horizon {sc['horizon']:g} s, "
        f"theta_d = {sc['theta_d']:g} rad; env kwargs: {kw}. "
        f"Seeds: {doc['seeds']} ({n_ep} episode{'s' if n_ep > 1 else ''} per policy).",
        "",
        f"Command: `{' '.join(doc['generator']['argv'])}`.",
        "",
        _sampling_paragraph(doc),
        "",
    ]
    for note in notes:
        out += [f"> Note: {note}", ""]
    head, rows = comparison_rows(doc)
    out += [
        "## Policies side by side",
        "",
        "Aggregate over the agents (the rule is in the metric's name), mean"
        + (" ± std over the episodes" if n_ep > 1 else "")
        + " (max |y| after T0: the largest over the agents and episodes). Settling: the "
        "first time after which |theta_i - a_i theta_d| stays within 5 % (2 %) of "
        "|theta_d| to the end of the episode; 'never' if it is outside at the end. "
        f"T0 = {doc['evaluation']['deflection_after']:g} s (--deflection-after).",
        "",
        _markdown_table(head, rows, n_left=2),
        "",
        "## Events per agent and input",
        "",
        "Summed over the episodes; a silent input is an (agent, input, episode) with at "
        "most one event (the first sample's): an input the policy switched off.",
        "",
        events_markdown(doc["policies"]),
        "",
    ]
    for pol in doc["policies"]:
        seed = pol["episodes"][0]["seed"]
        ep = pol["episodes"][0]
        end = "truncated at the horizon" if ep["truncated"] else "ended early"
        if ep["terminated"]:
            end = f"terminated: {ep['termination_reason']} ({ep['termination_detail']})"
        out += [
            f"## `{pol['name']}` per agent (seed {seed})",
            "",
            f"{pol['description']}; sampled every "
            f"{sample_text(pol['sampling']['sample_time'])}. Episode {end}.",
            "",
            _agent_table(pol),
            "",
        ]
    if table1_md:
        out += ["## Table 1", "", table1_md.replace("### Table 1", "Table 1", 1), ""]
    if figures:
        out += ["## Figures", ""]
        out += [f"- [{f}]({f})" for f in figures]
        out.append("")
    out.append(
        "Metric definitions, units and the JSON schema: `docs/evaluation.md`; "
        "`metrics.json` carries them in its `definitions` block."
    )
    return "\n".join(out) + "\n"


def metrics_csv(doc: Mapping[str, Any]) -> str:
    """One row per policy, episode and agent (``agent = aggregate`` for the aggregate)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["policy", "seed", "agent", "sample_time", "n_steps", "terminated", *AGENT_FIELDS])
    for pol in doc["policies"]:
        st = pol["sampling"]["sample_time"]
        for ep in pol["episodes"]:
            rows = [*ep["agents"].items(), ("aggregate", ep["aggregate"])]
            for agent, row in rows:
                w.writerow(
                    [pol["name"], ep["seed"], agent, st, ep["n_steps"], ep["terminated"]]
                    + ["" if row[k] is None else row[k] for k in AGENT_FIELDS]
                )
    return buf.getvalue()


def stdout_text(cfg: Any, res: Mapping[str, Any]) -> str:
    """What is printed on stdout (``cfg.fmt``) of the documents of a run."""
    doc, t1 = res["metrics"], res["table1"]
    if doc is None and t1 is None:  # every policy failed but Table 1 was not asked for
        return ""
    if doc is None:  # table1 alone
        if cfg.fmt == "json":
            return json.dumps(t1, indent=2, allow_nan=False) + "\n"
        if cfg.fmt == "csv":
            return table1_csv(t1)
        return res["table1_md"]
    if cfg.fmt == "json":
        return json.dumps(doc, indent=2, allow_nan=False) + "\n"
    if cfg.fmt == "csv":
        return metrics_csv(doc)
    if cfg.fmt == "markdown":
        return res["summary_md"] or summary_markdown(doc, res["table1_md"], [], cfg.notes)
    head, rows = comparison_rows(doc)
    text = _text_table(head, rows) + "\n"
    if res["table1_md"]:
        text += "\n" + res["table1_md"]
    return text


def list_policies() -> str:
    w = max(len(n) for n in BUILTIN_POLICIES)
    lines = [f"{n.ljust(w)}  {d}" for n, (d, _) in BUILTIN_POLICIES.items()]
    lines.append(f"{'sb3:PATH'.ljust(w)}  a saved stable-baselines3 PPO or SAC model (.zip)")
    lines.append(
        f"{'rllib:DIR'.ljust(w)}  an RLlib PPO run (flexmas-train --backend rllib) or its "
        "checkpoint"
    )
    lines.append(
        f"{'module:callable'.ljust(w)}  callable(env) -> policy, e.g. "
        "flexmas_env.reference.controller:PaperETCController"
    )
    return "\n".join(lines) + "\n"
