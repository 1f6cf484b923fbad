"""``make results``' standard and goal (training/results.py), on hand-made statistics."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from training.results import (  # noqa: E402
    STANDARD_REFERENCE,
    goal_check,
    meets_standard,
)


def stats(events, a1=0.2, a2=0.1, defl=0.01, violations=0, run=None):
    out = {"events": events, "iae_alpha1": a1, "iae_alpha2": a2,
           "deflection_after_5s": defl, "violations": violations, "n": 10}  # fmt: skip
    if run is not None:
        out["run"] = run
    return out


REF = stats(1000)


@pytest.mark.parametrize(
    ("row", "ok", "why"),
    [
        (stats(500, a1=0.22, a2=0.11, defl=0.012), True, "yes"),  # exactly at the limits
        (stats(500, a1=0.2201), False, "int abs(alpha1) 1.100x"),
        (stats(500, a2=0.12), False, "int abs(alpha2) 1.200x"),
        (stats(500, defl=0.0121), False, "deflection 1.210x"),
        (stats(500, violations=1), False, "1 violation(s)"),
        (stats(500, defl=None), False, "deflection after 5 s unknown"),
    ],
)
def test_the_standard_holds_each_row_to_paper_etc_practical(row, ok, why):
    got, text = meets_standard(row, REF)
    assert got is ok and why in text, text


def test_the_goal_baseline_is_the_cheapest_reference_that_meets_the_standard():
    run = {"mode": "threshold", "algo": "ppo", "weights": None}
    st = {
        STANDARD_REFERENCE: stats(1000),
        "send-on-delta-practical": stats(600),
        "send-on-delta-codesign": stats(400, defl=0.013),  # fewest events, breaks the standard
        "etc-43": stats(900),
        "ppo_a": stats(530, run=run),
        "ppo_b": stats(550, run=run),
    }
    for s in st.values():
        s["meets_standard"] = meets_standard(s, st[STANDARD_REFERENCE])[0]
    goal = goal_check(st)
    assert goal["baseline"] == "send-on-delta-practical"
    c = goal["modes"]["threshold"]
    assert c["events_ratio"] == pytest.approx(540 / 600) and c["met"]  # 0.9x: met
    st["ppo_b"]["events"] = 560
    assert not goal_check(st)["modes"]["threshold"]["met"]  # 545 / 600 > 0.9
