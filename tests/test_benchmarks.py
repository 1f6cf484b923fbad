"""The benchmarks' own pieces that a figure rests on (not their timings): the do-nothing
floor of the dict API builds what the env builds, the thread counts measured, the
in-step pass timing leaves the engine as it found it, and the output hash is a function of
the outputs only."""

from __future__ import annotations

import numpy as np

import flexmas_env
from benchmarks.bench_core import pass_costs_in_step
from benchmarks.bench_env import NullParallelEnv
from benchmarks.bench_threads import thread_counts
from benchmarks.output_hash import output_hash


def _shape(x):
    """A value's structure: dict keys, types, array shapes and dtypes."""
    if isinstance(x, dict):
        return {k: _shape(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return ("ndarray", x.shape, x.dtype.str)
    if isinstance(x, list):
        return ("list", [_shape(v) for v in x])
    return type(x).__name__


def test_the_floor_builds_the_same_five_dicts_as_the_env():
    env = flexmas_env.parallel_env(terminate_on_violation=False)
    null = NullParallelEnv(flexmas_env.parallel_env(terminate_on_violation=False))
    env.reset(seed=1)
    null.reset()
    actions = {a: np.full(4, 0.3, dtype=np.float32) for a in env.possible_agents}
    got, want = null.step(actions), env.step(actions)
    assert len(got) == len(want) == 5
    assert [_shape(g) for g in got] == [_shape(w) for w in want]
    assert null.possible_agents == env.possible_agents
    for a in env.possible_agents:
        assert null.observation_space(a) == env.observation_space(a)
        assert null.action_space(a) == env.action_space(a)


def test_the_thread_counts_are_powers_of_two_and_the_cores():
    assert thread_counts(1) == (1,)
    assert thread_counts(2) == (1, 2)
    assert thread_counts(6) == (1, 2, 4, 6)
    assert thread_counts(8) == (1, 2, 4, 8)


def test_the_in_step_timing_puts_the_kernels_back():
    from flexmas_env.core import passes as _k

    names = ("check_actions", "hold_actions", "drive", "finish")
    before = {n: getattr(_k, n) for n in names}
    got = pass_costs_in_step(B=4, steps=3, repeats=1)
    assert {n: getattr(_k, n) for n in names} == before  # the compiled kernels again
    assert set(got) == {*names, "product", "rest", "step"}
    assert all(got[k] > 0 for k in (*names, "product"))
    assert got["step"] > got["finish"] + got["product"]


def test_the_output_hash_repeats_and_sees_one_more_step():
    assert output_hash(steps=2) == output_hash(steps=2)  # fresh envs: the same outputs
    assert output_hash(steps=2) != output_hash(steps=3)
