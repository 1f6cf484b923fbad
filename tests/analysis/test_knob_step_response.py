"""The window statistics of ``benchmarks/knob_step_response.py``, on hand-made series."""

import numpy as np

from benchmarks.knob_step_response import WINDOWS, window_means


def test_rates_and_maxima_per_window_after_the_switch():
    dt, k_switch, T = 0.1, 20, 200  # the switch at 2 s, 20 s of samples
    series = np.zeros((T, 2))
    series[k_switch:, 0] = 1.0  # one event a sample after the switch in copy 0: 10/s
    series[k_switch + 5, 1] = 7.0  # a peak 0.5 s after the switch in copy 1
    rates = window_means(series, k_switch, dt, "rate")
    assert [(a, b) for a, b, _ in rates] == list(WINDOWS)
    before = rates[0][2]
    assert before == 0.0
    assert rates[1][2] == 5.0  # 0 to 0.1 s: copy 0 at 10/s, copy 1 at 0: mean 5
    maxima = dict(((a, b), v) for a, b, v in window_means(series, k_switch, dt, "max"))
    assert maxima[(0.5, 1.0)] == (1.0 + 7.0) / 2  # the peak at exactly 0.5 s: that window
    assert maxima[(0.1, 0.5)] == 0.5


def test_windows_past_the_end_are_cut_or_left_out():
    out = window_means(np.ones((25, 1)), 20, 0.1, "rate")  # 0.5 s after the switch
    assert [(a, b) for a, b, _ in out] == [(-1.0, 0.0), (0.0, 0.1), (0.1, 0.5)]
    assert all(v == 10.0 for _, _, v in out)
