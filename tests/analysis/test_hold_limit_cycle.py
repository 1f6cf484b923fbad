"""The arithmetic of benchmarks/hold_limit_cycle.py on hand-made arrays with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.hold_limit_cycle import (
    jump_over_threshold,
    replay_send_on_delta,
    sign_alternation,
    windowed_rates,
)
from flexmas_env.reference.gains import SendOnDeltaParams
from flexmas_env.reference.triggers import SendOnDeltaETC


# ------------------------------------------------------------------ replay_send_on_delta
def test_replay_sends_the_first_sample_and_then_each_crossing_of_an_absolute_threshold():
    # r = 0: transmit when |held - v| >= 1; held follows v only at the events
    v = np.array([0.0, 0.5, 0.99, 1.0, 1.5, 1.9, 2.0, 0.9])[:, None]
    got = replay_send_on_delta(v, np.array([1.0]), np.array([0.0]))
    # held: 0 (k=0), 0, 0, 1.0 (|0-1| >= 1, equality transmits), 1, 1, 2.0, 0.9 (|2-0.9| >= 1)
    want = np.array([1, 0, 0, 1, 0, 0, 1, 1], dtype=bool)[:, None]
    np.testing.assert_array_equal(got, want)


def test_replay_relative_threshold_uses_the_held_value_before_the_decision():
    # c_abs = 0.1, r = 0.5: threshold 0.1 + 0.5 |held|. held 10 -> threshold 5.1
    v = np.array([10.0, 14.0, 15.0, 15.2, 4.0])[:, None]
    got = replay_send_on_delta(v, np.array([0.1]), np.array([0.5]))
    # k=1: |10-14| = 4 < 5.1 hold; k=2: |10-15| = 5 < 5.1 hold; k=3: 5.2 >= 5.1 send (held 15.2)
    # k=4: |15.2-4| = 11.2 >= 0.1 + 7.6 send
    np.testing.assert_array_equal(got[:, 0], [True, False, False, True, True])


def test_replay_keeps_the_channels_apart_and_broadcasts_the_thresholds():
    # (T, N=2, 2): four channels, per-input thresholds (2,) broadcast over the agents
    T = 6
    v = np.zeros((T, 2, 2))
    v[:, 0, 0] = np.arange(T) * 1.0  # ramp of slope 1, threshold 2: events every 2 samples
    v[:, 1, 1] = np.arange(T) * 0.1  # slope 0.1, threshold 1: none after the first
    got = replay_send_on_delta(v, np.array([2.0, 1.0]), np.zeros(2))
    np.testing.assert_array_equal(got[:, 0, 0], [True, False, True, False, True, False])
    np.testing.assert_array_equal(got[:, 1, 1], [True] + [False] * (T - 1))
    # constant channels transmit only at the first sample
    np.testing.assert_array_equal(got[:, 0, 1], [True] + [False] * (T - 1))
    np.testing.assert_array_equal(got[:, 1, 0], [True] + [False] * (T - 1))


def test_replay_matches_the_controllers_trigger_on_the_same_commands():
    # the SendOnDeltaETC object fed the same commands (e = held - v, held after its flags)
    rng = np.random.default_rng(3)
    T, B, N = 200, 3, 2
    v = np.cumsum(rng.normal(size=(T, B, N, 2)), axis=0)
    scale = np.array([[2.0, 3.0], [1.0, 4.0]])
    trig = SendOnDeltaETC(SendOnDeltaParams(c=np.array([0.3, 0.2]), r=np.array([0.1, 0.05])), scale)
    trig.reset(B, N)
    held = np.zeros((B, N, 2))
    want = np.empty((T, B, N, 2), dtype=bool)
    for k in range(T):
        f = trig.should_trigger(held - v[k], np.zeros((B, N, 2)), held, k * 1e-3, 1e-3)
        want[k] = f
        held = np.where(f, v[k], held)
    got = replay_send_on_delta(v, trig.c_abs, trig.r)
    assert 0 < want[1:].sum() < want[1:].size  # a real mixture of events and holds
    np.testing.assert_array_equal(got, want)


# ---------------------------------------------------------------------- sign_alternation
def test_alternation_counts_sign_changes_of_consecutive_jumps_after_the_first_sample():
    # held after each decision, events at k = 0 (left out), 1, 3, 4, 6
    held = np.array([5.0, 6.0, 6.0, 4.0, 7.0, 7.0, 9.0])[:, None]
    trig = np.array([1, 1, 0, 1, 1, 0, 1], dtype=bool)[:, None]
    # jumps: +1 (k=1), -2 (k=3), +3 (k=4), +2 (k=6): pairs (+,-) (-,+) (+,+): 2 of 3
    alt, pairs = sign_alternation(held, trig)
    assert alt.shape == (1,) and alt[0] == 2 and pairs[0] == 3


def test_alternation_per_channel_and_the_degenerate_cases():
    T = 5
    held = np.zeros((T, 2, 2))
    trig = np.zeros((T, 2, 2), dtype=bool)
    trig[0] = True
    # channel (0, 0): a limit cycle +1, -1, +1, -1: 3 of 3 alternate
    held[:, 0, 0] = [0.0, 1.0, 0.0, 1.0, 0.0]
    trig[1:, 0, 0] = True
    # channel (0, 1): a monotone staircase: 0 of 3
    held[:, 0, 1] = [0.0, 1.0, 2.0, 3.0, 4.0]
    trig[1:, 0, 1] = True
    # channel (1, 0): a single jump: no pair
    held[2:, 1, 0] = 1.0
    trig[2, 1, 0] = True
    # channel (1, 1): a zero jump between two opposite ones alternates with neither
    held[:, 1, 1] = [0.0, 1.0, 1.0, 0.0, 0.0]
    trig[1:4, 1, 1] = True
    alt, pairs = sign_alternation(held, trig)
    np.testing.assert_array_equal(alt, [[3, 0], [0, 0]])
    np.testing.assert_array_equal(pairs, [[3, 3], [0, 2]])


def test_alternation_of_no_samples_is_no_pair():
    alt, pairs = sign_alternation(np.zeros((0, 3, 2)), np.zeros((0, 3, 2), dtype=bool))
    assert alt.shape == pairs.shape == (3, 2)
    assert not alt.any() and not pairs.any()


# -------------------------------------------------------------------- jump_over_threshold
def test_jump_over_threshold_sums_the_jumps_and_the_thresholds_at_the_events():
    held = np.array([2.0, 2.0, 4.0, 1.0, 1.0])[:, None]
    trig = np.array([1, 0, 1, 1, 0], dtype=bool)[:, None]
    # events k=2 (jump +2, held before 2), k=3 (jump -3, held before 4)
    sj, st, n = jump_over_threshold(held, trig, np.array([0.5]), np.array([0.25]))
    assert n[0] == 2
    assert sj[0] == pytest.approx(5.0)
    assert st[0] == pytest.approx((0.5 + 0.25 * 2.0) + (0.5 + 0.25 * 4.0))


def test_jump_over_threshold_broadcasts_per_input_thresholds():
    held = np.zeros((3, 2, 2))
    trig = np.zeros((3, 2, 2), dtype=bool)
    held[1:, 1, 1] = 3.0
    trig[1, 1, 1] = True
    sj, st, n = jump_over_threshold(held, trig, np.array([1.0, 2.0]), np.array([0.0, 0.0]))
    np.testing.assert_array_equal(n, [[0, 0], [0, 1]])
    np.testing.assert_allclose(sj, [[0.0, 0.0], [0.0, 3.0]])
    np.testing.assert_allclose(st, [[0.0, 0.0], [0.0, 2.0]])  # input 2's threshold, not input 1's


# ------------------------------------------------------------------------ windowed_rates
def test_windowed_rates_counts_each_sample_in_its_window_and_divides_by_its_length():
    dt = 0.1
    ev = np.zeros(20)  # samples at 0.0, 0.1, ..., 1.9 s
    ev[[0, 4, 9]] = 1  # window [0, 1): 3 events over 1 s
    ev[10] = 2  # window [1, 1.5): sample 10 (1.0 s): 2 events over 0.5 s
    ev[19] = 1  # window [1.5, 2): sample 19 (1.9 s): 1 event over 0.5 s
    got = windowed_rates(ev, dt, [(0.0, 1.0), (1.0, 1.5), (1.5, 2.0), (1.0, 2.0)])
    np.testing.assert_allclose(got, [3.0, 4.0, 2.0, 3.0])


def test_windowed_rates_cuts_at_the_horizon_and_keeps_trailing_axes():
    dt = 0.5
    ev = np.ones((4, 2)) * np.array([1.0, 3.0])  # 2 s of samples, two series
    got = windowed_rates(ev, dt, [(1.0, 5.0), (2.0, 3.0)])
    # [1, 5) holds the samples at 1.0 and 1.5 s only: 2 and 6 events over 1 s
    np.testing.assert_allclose(got[0], [2.0, 6.0])
    assert np.isnan(got[1]).all()  # beyond the horizon
    assert got.shape == (2, 2)


def test_windowed_rates_sample_on_a_boundary_belongs_to_the_later_window():
    dt = 1e-3
    ev = np.zeros(2000)
    ev[1000] = 1  # t = 1.000 s exactly
    got = windowed_rates(ev, dt, [(0.0, 1.0), (1.0, 2.0)])
    assert got[0] == 0.0
    assert math.isclose(got[1], 1.0)
