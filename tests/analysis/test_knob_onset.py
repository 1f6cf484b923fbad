"""The onset statistics of ``benchmarks/knob_step_response.py`` (shared with
``benchmarks/threshold_step_response.py``) on hand-made series, its arguments, and its onset
measurement on a short run."""

import argparse
import math

import numpy as np
import pytest

from benchmarks.knob_step_response import (
    Paired,
    add_step_arguments,
    onset,
    paired_onset,
    parse_seeds,
    run_onset,
)
from flexmas_env.learning.schedule import SCHEDULE_KNOBS

DT = 0.001
WINDOWS = (0.001, 0.005, 0.01, 0.05)


def test_the_arguments_and_the_seeds():
    ap = argparse.ArgumentParser()
    add_step_arguments(ap, factor=2.0, seeds="7-9", switch="8", horizon=16.0)
    args = ap.parse_args([])
    assert (args.factor, args.seeds, args.switch, args.horizon) == (2.0, "7-9", "8", 16.0)
    assert parse_seeds(args.seeds) == [7, 8, 9] and parse_seeds("100000") == [100000]


def test_a_step_shows_where_the_pairs_move_more_than_they_scatter():
    T, ks = 100, np.array([10, 20, 30])
    unchanged = np.zeros((T, 3))
    stepped = np.zeros((T, 3))
    stepped[ks + 3, [0, 1, 2]] = 1.0  # every pair: one more event 3 ms after its switch
    unchanged[15, 0] = stepped[15, 0] = 5.0  # in both twins of pair 0, from its 10 ms window
    rows = paired_onset(stepped, unchanged, ks, DT, "sum", WINDOWS)
    assert [r.window for r in rows] == list(WINDOWS)  # 30 + 50 samples fit in 100
    assert rows[0] == Paired(0.001, 0.0, 0.0, 0.0, 3) and not rows[0].shown
    assert math.isnan(rows[0].ratio)
    five = rows[1]  # pair 0's [10, 15) holds no 5 yet; [10, 20) does, in both twins
    assert (five.diff, five.spread, five.shown, five.ratio) == (1.0, 0.0, True, math.inf)
    ten = rows[2]
    assert ten.unchanged == pytest.approx(5.0 / 3) and ten.diff == 1.0 and ten.shown
    assert onset(rows) == 0.005


def test_a_step_that_moves_the_pairs_both_ways_does_not_show():
    T, ks = 60, np.array([0, 5, 10])
    unchanged = np.zeros((T, 3))
    stepped = np.zeros((T, 3))
    stepped[ks, [0, 1, 2]] = [1.0, -1.0, 1.0]
    rows = paired_onset(stepped, unchanged, ks, DT, "sum", WINDOWS)
    assert rows[-1].window == 0.05  # 10 + 50 samples: the last one fits exactly
    assert rows[0].diff == pytest.approx(1 / 3) and rows[0].spread == pytest.approx(2 / 3**0.5)
    assert not any(r.shown for r in rows) and onset(rows) is None
    assert rows[0].ratio == pytest.approx((1 / 3) / (2 / 3**0.5))


def test_the_maximum_and_the_windows_past_the_end():
    T, ks = 40, np.array([10, 30])
    unchanged = np.ones((T, 2))
    stepped = np.ones((T, 2))
    stepped[ks + 1, [0, 1]] = [3.0, 2.0]  # a peak 1 ms after each switch
    rows = paired_onset(stepped, unchanged, ks, DT, "max", WINDOWS)
    assert [r.window for r in rows] == [0.001, 0.005, 0.01]  # 30 + 50 > 40: left out
    assert rows[0].diff == 0.0 and rows[1].diff == 1.5 and rows[1].spread == pytest.approx(0.5**0.5)
    assert rows[1].unchanged == 1.0 and onset(rows) == 0.005


@pytest.mark.parametrize(
    ("stepped", "unchanged", "ks", "reduce", "match"),
    [
        ((10, 2), (10, 2), [0, 1], "mean", "reduce must be 'sum' or 'max'"),
        ((10, 2), (10, 3), [0, 1], "sum", "one shape"),
        ((10, 2), (10, 2), [0], "sum", "one shape"),
        ((10, 1), (10, 1), [0], "sum", "P >= 2"),
    ],
)
def test_bad_inputs_are_refused(stepped, unchanged, ks, reduce, match):
    with pytest.raises(ValueError, match=match):
        paired_onset(np.zeros(stepped), np.zeros(unchanged), np.array(ks), DT, reduce)


def test_the_onset_run_steps_each_knob_both_ways_against_action_0():
    """A short run (two seeds, a switch at 20 ms, 40 ms): every knob stepped both ways; the
    thresholds divided by 10 transmit at once, beyond the pairs' spread."""
    res, B = run_onset([100000, 100001], [0.02], 1.0, 0.04)
    assert B == 2 * (1 + 2 * len(SCHEDULE_KNOBS))
    assert list(res) == [(k, s) for k in SCHEDULE_KNOBS for s in (1.0, -1.0)]
    for out in res.values():
        assert [r.window for r in out["events"]] == [0.001, 0.002, 0.005, 0.01, 0.02]
        assert all(r.n == 2 for r in out["events"] + out["deflection"])
    down = res[("thresholds", -1.0)]["events"][0]
    assert down.diff > 0.0 and down.shown
