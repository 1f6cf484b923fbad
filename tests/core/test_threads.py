"""The engine's threads (flexmas_env.core.threads): spans, the thread count, and outputs
that are bit-identical for any number of threads."""

from __future__ import annotations

import pickle
import threading
import warnings

import numpy as np
import pytest

import flexmas_env
from flexmas_env.core.threads import SPAN, CopySpans, resolve_threads, spans_of

# ------------------------------------------------------------------ the thread count


def test_the_thread_count_is_the_option_then_the_variable_then_one():
    assert resolve_threads(3, {"FLEXMAS_NUM_THREADS": "2"}) == 3
    assert resolve_threads(None, {"FLEXMAS_NUM_THREADS": "2"}) == 2
    assert resolve_threads(None, {"FLEXMAS_NUM_THREADS": " "}) == 1
    assert resolve_threads(None, {}) == 1
    # OMP_NUM_THREADS sets BLAS's threads, not the engine's
    assert resolve_threads(None, {"OMP_NUM_THREADS": "8"}) == 1


@pytest.mark.parametrize("text", ["0", "-1", "2.0", "two", "1e3", "٣", "2000"])
def test_a_bad_variable_is_refused_with_its_name_and_range(text):
    with pytest.raises(ValueError, match=r"FLEXMAS_NUM_THREADS must be a whole number in \[1, "):
        resolve_threads(None, {"FLEXMAS_NUM_THREADS": text})


@pytest.mark.parametrize("bad", [0, -2, True, 2.0, "2"])
def test_the_option_is_checked(bad):
    with pytest.raises(ValueError, match="num_threads"):
        flexmas_env.vector_env(2, num_threads=bad)


def test_the_environment_variable_reaches_the_engine(monkeypatch):
    monkeypatch.setenv("FLEXMAS_NUM_THREADS", "3")
    env = flexmas_env.vector_env(3 * SPAN)
    assert env.engine.sim.spans.threads == 3
    assert flexmas_env.vector_env(3 * SPAN, num_threads=1).engine.sim.spans.threads == 1


# ------------------------------------------------------------------------ the spans


def test_the_spans_cover_the_copies_in_order_and_do_not_depend_on_the_threads():
    assert spans_of(5, 2) == ((0, 2), (2, 4), (4, 5))
    assert spans_of(4, 4) == ((0, 4),)
    for T in (1, 2, 3, 7):
        s = CopySpans(11, T, span=3)
        assert s.spans == spans_of(11, 3)
        assert s.threads == min(T, 4)
        seen: list[tuple[int, int, str]] = []
        flags = s.run(lambda b0, b1: seen.append((b0, b1, threading.current_thread().name)) or b0)
        assert sorted((a, b) for a, b, _ in seen) == list(spans_of(11, 3))
        assert flags == 0 | 3 | 6 | 9  # the or of what the spans return
        assert len({name for *_, name in seen}) == s.threads
        s.close()


def test_an_error_on_a_worker_is_raised_after_every_thread_finished():
    s = CopySpans(8, 4, span=2)
    done = []

    def fn(b0, b1):
        if b0 == 6:
            raise RuntimeError(f"span {b0}")
        done.append(b0)

    with pytest.raises(RuntimeError, match="span 6"):
        s.run(fn)
    assert sorted(done) == [0, 2, 4]
    assert s.run(lambda b0, b1: 1) == 1  # the threads still work


def test_the_workers_take_the_callers_floating_point_settings():
    """The overflow happens on the worker's span only (the caller runs span 0): it raises
    under the caller's ``over="raise"`` and is silent under its ``over="ignore"`` (NumPy's
    settings are per thread: a worker left at the default would warn instead)."""
    s = CopySpans(4, 2, span=2)
    ran_on = []

    def overflow_on_the_worker(b0, b1):
        if b0 == 2:
            ran_on.append(threading.current_thread().name)
            np.float64(1e308) * np.float64(10.0)

    with np.errstate(over="raise"), pytest.raises(FloatingPointError):
        s.run(overflow_on_the_worker)
    assert ran_on and ran_on[0] != threading.main_thread().name
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning on the worker would raise
        with np.errstate(over="ignore"):
            s.run(overflow_on_the_worker)


def test_spans_pickle_without_their_threads():
    s = CopySpans(10, 2, span=4)
    s.run(lambda b0, b1: None)
    t = pickle.loads(pickle.dumps(s))
    assert (t.spans, t.threads, t.span) == (s.spans, s.threads, s.span)
    assert t.run(lambda b0, b1: b1) == 4 | 8 | 10


# --------------------------------------------- the outputs, bit for bit, for any count


def _run(num_threads: int, B: int, steps: int, **kw) -> tuple[list, np.ndarray]:
    env = flexmas_env.vector_env(B, num_threads=num_threads, **kw)
    out = [env.reset_arrays(seed=7)]
    rng = np.random.default_rng(11)
    for _ in range(steps):
        out.append(env.step_arrays(rng.uniform(-1.2, 1.2, (B, env.n_agents, 4))))
    return out, env.engine.sim.z.copy()


@pytest.mark.parametrize(
    "kw",
    [
        dict(init_angle=0.2, init_deflection=0.01, frame_skip=3, max_cycles=6),
        dict(param_spread=10.0, randomize_disturbance_phase=True, terminate_on_violation=False),
    ],
    ids=["autoreset-frame-skip", "per-copy-blocks-and-phases"],
)
def test_every_output_is_the_same_for_one_two_and_three_threads(kw):
    """Three spans of 128 copies (the last one shorter) on 1, 2 and 3 threads: the steps'
    observations, rewards, endings and infos, and the final states, are equal to the bit
    (the first config ends episodes every 6 steps: the autoresets happen inside the run)."""
    B = 2 * SPAN + 40
    one, z1 = _run(1, B, 14, **kw)
    for T in (2, 3):
        other, zT = _run(T, B, 14, **kw)
        assert pickle.dumps(other) == pickle.dumps(one), f"{T} threads differ from one"
        assert zT.tobytes() == z1.tobytes()
