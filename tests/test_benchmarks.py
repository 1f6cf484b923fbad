"""The benchmarks' own pieces that a figure rests on (not their timings): the do-nothing
floor of the dict API builds what the env builds, the thread counts measured, the
in-step pass timing leaves the engine as it found it, and the output hash is a function of
the outputs only."""

from __future__ import annotations

import numpy as np

import flexmas_env
from benchmarks.bench_calls import (
    KERNELS,
    _copied,
    _types,
    capture_sample,
    entry_point,
    product_check,
)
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


def _same(a, b) -> bool:
    """Equal values, arrays bit for bit (NaN equal to NaN), tuples and lists walked."""
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_a_replayed_call_is_the_call_the_sample_made():
    calls = capture_sample(steps=5).calls
    assert set(calls) == {n for names in KERNELS.values() for n in names}
    for name, c in calls.items():
        fn, args = c["fn"], _copied(c["before"])
        assert _types(fn, args) == c["types"], name  # the same overload
        assert entry_point(fn, args) is not None, name
        fn(*args)
        assert _same(args, c["after"]), name  # what the call wrote in the run, bit for bit
    from flexmas_env.core import passes

    assert passes.finish is calls["finish"]["fn"]  # the kernels are put back


def test_a_strided_operand_is_copied_with_its_strides():
    x = np.arange(60.0).reshape(3, 4, 5)[:, ::2, 1]
    y = _copied(x)
    assert y.strides == x.strides and np.array_equal(x, y)
    assert not np.shares_memory(x, y)


def test_the_record_probe_reads_the_same_arrays_from_the_record_and_the_tuple():
    from benchmarks.record_probe import FIELDS, Constants, read_flat, read_record, read_tuple

    arrays = [np.full((6, 1, 3), float(i)) for i in range(FIELDS)]
    x = np.array([0.5, 0.0, 0.0])
    assert read_record(Constants(*arrays), x) == read_tuple(tuple(arrays), x) == FIELDS - 1 + 0.5
    flat = np.concatenate([a.ravel() for a in arrays])
    table = np.array([[18 * k, 6, 3] for k in range(FIELDS)])
    assert read_flat(flat, table, x) == sum(range(FIELDS)) + 0.5  # every view's first entry


def test_the_product_check_computes_the_physics_product_three_ways():
    r = product_check(n=1, repeats=1, steps=3)
    assert r["shapes"] == [[6, 1, 44], [6, 44, 53]] and r["entries"] == 6 * 53
    # the same sums in another order: equal to rounding (bit-equality is the machine's)
    assert r["blas_max_rel"] < 1e-12 and r["loop_max_rel"] < 1e-12
