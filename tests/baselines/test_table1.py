"""``flexmas-eval table1``: the paper's Table 1 beside ours, its ordering with ties, its
figure (the other commands of the CLI: ``test_cli.py``)."""

from __future__ import annotations

import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

from baselines import eval_config  # noqa: E402
from baselines.schema import TABLE1_SCHEMA, validate  # noqa: E402
from baselines.table1 import ranking, ranking_text  # noqa: E402
from tests.baselines.test_cli import pixel_std, run  # noqa: E402


# ------------------------------------------------------------------------ Table 1
def test_table1_command(tmp_path, capsys):
    out = tmp_path / "t1"
    code, stdout, err = run(capsys, "table1", "--horizon", "0.3", "--quiet", "--out", str(out))
    assert code == 0, err
    doc = json.loads((out / "table1.json").read_text())
    validate(doc, TABLE1_SCHEMA)
    assert [r["trigger"] for r in doc["rows"]] == ["etc-39", "etc-43", "paper"]
    assert doc["variants"] == ["faithful", "practical"]
    assert doc["n_samples"] == 300 and doc["paper_n_samples"] == 20000
    md = (out / "table1.md").read_text()
    assert stdout == md
    assert "| [39] (`etc-39`) | 217 | 287 | 1.435 % |" in md
    assert "| this paper (`paper`) | 112 | 200 | 1.000 % |" in md
    row = doc["rows"][2]["ours"]["faithful"]
    assert f"| {row['input1']} | {row['input2']} |" in md
    assert "Fewest events first, input 1" in md
    assert pixel_std(out / "table1.png") > 5.0


def test_table1_states_ties_as_ties(tmp_path, capsys):
    """At 0.1 s the faithful law's three triggers each transmit input 1 twice: a tie is
    printed with ``=`` and is not the paper's strict ordering."""
    out = tmp_path / "t1"
    code, stdout, err = run(capsys, "table1", "--horizon", "0.1", "--quiet", "--out", str(out))
    assert code == 0, err
    doc = json.loads((out / "table1.json").read_text())
    counts = [r["ours"]["faithful"]["input1"] for r in doc["rows"]]
    assert len(set(counts)) == 1, counts  # the premise: a three-way tie
    line = next(ln for ln in stdout.splitlines() if "input 1:" in ln)
    faithful = line.split("faithful: ")[1].split(";")[0]
    assert faithful == "[39] = [43] = this paper (differs from the paper)"
    assert "the paper: this paper < [43] < [39]" in line


def test_a_ranking_groups_equal_counts():
    rows = [
        {"trigger": t, "label": t, "paper": {"input1": p}, "ours": {"v": {"input1": o}}}
        for t, p, o in (("a", 3, 5), ("b", 1, 5), ("c", 2, 4))
    ]
    assert ranking(rows, "paper", "input1") == [{"b"}, {"c"}, {"a"}]
    groups = ranking(rows, "v", "input1")
    assert groups == [{"c"}, {"a", "b"}]
    assert ranking_text(groups, {"a": "A", "b": "B", "c": "C"}) == "C < A = B"


def test_table1_inside_a_run_reuses_the_policy_episode(capsys):
    code, out, err = run(
        capsys,
        "--policy",
        "paper-etc",
        "--policy",
        "etc-43",
        "--horizon",
        "0.3",
        "--table1",
        "--quiet",
        "--format",
        "markdown",
    )
    assert code == 0, err
    assert "## Table 1" in out and "| [43] (`etc-43`) | 143 | 271 |" in out
    cfg = eval_config.configure(["--policy", "paper-etc", "--horizon", "0.3", "--table1"])
    tasks, src = eval_config.plan(cfg)
    assert src[("faithful", "paper")] == ("policy", 0, 0)  # reused, not run twice
    assert len(tasks) == 1 + 5
