"""Staggered starts (flexmas_env.learning.staggered_starts) and the horizon-free time entries."""

from __future__ import annotations

import numpy as np
import pytest

import flexmas_env
from flexmas_env.learning.modes import make_mode_env
from flexmas_env.learning.staggered_starts import START_SPACING
from flexmas_env.reference import PaperETCController

KW = {
    "horizon": 0.2,
    "init_angle": 0.2,
    "init_deflection": 0.01,
    "param_spread": 10.0,
    "randomize_disturbance_phase": True,
}


def _first_obs(seeds, t0_max=1.0, mode="threshold"):
    env = make_mode_env(mode, len(seeds), "same_step", {"start_time_max": t0_max}, **KW)
    obs, _ = env.reset_arrays(seed=seeds)
    return env, obs


def test_start_times_and_states_come_from_the_seeds_reproducibly():
    env1, obs1 = _first_obs([11, 12, 13, 14])
    env2, obs2 = _first_obs([11, 12, 13, 14])
    np.testing.assert_array_equal(env1.start_steps, env2.start_steps)
    np.testing.assert_array_equal(obs1, obs2)
    np.testing.assert_array_equal(env1.times, env1.start_steps * env1.sample_time)
    assert (env1.start_steps > 0).any()  # some copies do start later (seeds 11-14)
    grid = round(START_SPACING / env1.sample_time)
    assert np.all(env1.start_steps % grid == 0)
    assert np.all(env1.start_steps <= 1.0 / env1.sample_time + 1e-9)
    _, obs3 = _first_obs([21, 22, 23, 24])
    assert not np.array_equal(obs1, obs3)
    # the next episodes too: every episode lasts the horizon from its own start
    a = np.zeros((4, 6, 2), dtype=np.float32)
    for _ in range(20):  # 20 decisions of 10 ms: the 0.2 s horizon
        o1, r1, t1, u1, _ = env1.step_arrays(a)
        o2, r2, _, _, _ = env2.step_arrays(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
    assert u1.all() and not t1.any()
    np.testing.assert_array_equal(env1.start_steps, env2.start_steps)
    np.testing.assert_array_equal(env1.times, env1.start_steps * env1.sample_time)
    assert np.all(env1.trigger_counts == 0)  # a new episode's count starts at 0


def test_a_start_is_the_tuned_rules_closed_loop_state_there():
    """One copy (the pool is its own first episode): the start at t0 is, bit for bit, what
    send-on-delta-practical reaches at t0 from the same seed, the law's state included."""
    for seed in range(30, 60):
        env, obs = _first_obs([seed], t0_max=0.5)
        k0 = int(env.start_steps[0])
        if k0 > 0:
            break
    assert k0 > 0
    venv = flexmas_env.vector_env(1, **{**KW, "horizon": 1.0})
    ctl = PaperETCController(venv, trigger="send-on-delta", variant="practical")
    ctl.reset_batch(1)
    ref, _ = venv.reset_arrays(seed=[seed])
    for _ in range(k0):
        ref, *_ = venv.step_arrays(ctl.act(ref))
    D = len(venv.observation_names)
    np.testing.assert_array_equal(obs[..., :D], ref)
    np.testing.assert_array_equal(env.law.weights, ctl.law._bn(ctl.law._W))
    np.testing.assert_array_equal(env.held_command, ctl.held_command)
    np.testing.assert_array_equal(
        env.venv.engine.sim.actuator.tau, venv.engine.sim.actuator.tau
    )
    # the next decision of the tuned rule (action 0) continues that closed loop
    o, *_ = env.step_arrays(np.zeros((1, 6, 2), dtype=np.float32))
    for _ in range(env.decision_samples):
        ref, *_ = venv.step_arrays(ctl.act(ref))
    np.testing.assert_array_equal(o[..., :D], ref)


def test_without_staggered_starts_every_episode_starts_at_zero():
    env = make_mode_env("threshold", 3, "same_step", **KW)
    obs, _ = env.reset_arrays(seed=[1, 2, 3])
    assert np.all(env.times == 0.0) and np.all(env.start_steps == 0)
    plain = flexmas_env.vector_env(3, autoreset_mode="same_step", **KW)
    ref, _ = plain.reset_arrays(seed=[1, 2, 3])
    np.testing.assert_array_equal(obs[..., : ref.shape[-1]], ref)


def test_full_mode_staggers_the_physics():
    env = make_mode_env("full", 4, "next_step", {"start_time_max": 1.0}, **KW)
    env.reset_arrays(seed=[11, 12, 13, 14])
    assert (env.start_steps > 0).any()
    np.testing.assert_array_equal(env.times, env.start_steps * env.sample_time)


@pytest.mark.parametrize("frame_skip", [1, 10])
def test_the_time_entries_do_not_depend_on_the_horizon(frame_skip):
    short = flexmas_env.parallel_env(horizon=2.0, frame_skip=frame_skip)
    long = flexmas_env.parallel_env(horizon=20.0, frame_skip=frame_skip)
    o1, _ = short.reset(seed=3)
    o2, _ = long.reset(seed=3)
    zero = {a: np.zeros(4, np.float32) for a in short.agents}
    zero |= {a: np.array([0.0, 0.0, 1.0, -1.0], np.float32) for a in short.agents[:2]}
    i = short.observation_names.index("time")
    for _ in range(5):
        o1, *_ = short.step(zero)
        o2, *_ = long.step(zero)
        for a in short.agents:
            np.testing.assert_array_equal(o1[a], o2[a])
    assert o1["manipulator_1"][i] == np.float32(short.time / 20.0)
