"""``rollout`` on the env's arrays (a batched policy): the dict path's Trajectory, bit for bit.

Each test runs one episode twice: through a dict-only view of the policy (the dict path,
as every rollout ran before the array path) and with the policy itself, with the env's
dict API patched to fail (so the episode provably ran on ``reset_arrays``/``step_arrays``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexmas_env import paper_scenario, vector_env
from flexmas_env.analysis.rollout import drives_arrays, rollout, rollout_batch
from flexmas_env.analysis.trajectory import Trajectory
from flexmas_env.envs.parallel import FlexMASParallelEnv
from flexmas_env.flexmas_v0 import parallel_env
from flexmas_env.reference import PaperETCController
from tests.analysis.test_rollout import RANDOMIZED, OpenLoop, assert_same_trajectory


class DictOnly:
    """A policy's dict protocol alone (no ``act`` / ``reset_batch``): the dict path."""

    def __init__(self, policy):
        self.policy = policy

    def reset(self, seed=None):
        self.policy.reset(seed)

    def __call__(self, obs):
        return self.policy(obs)

    @property
    def continuous_command(self):
        return self.policy.continuous_command

    @property
    def held_command(self):
        return self.policy.held_command


class Reversed:
    """The reference controller with its commands negated, both protocols: it drives the
    network out of its output constraints (a closed-loop episode that ends early)."""

    SIGN = np.array([-1.0, -1.0, 1.0, 1.0], dtype=np.float32)

    def __init__(self, env):
        self.ctl = PaperETCController(env)

    def reset(self, seed=None):
        self.ctl.reset(seed)

    def reset_batch(self, batch_size):
        self.ctl.reset_batch(batch_size)

    def __call__(self, obs):
        return {a: v * self.SIGN for a, v in self.ctl(obs).items()}

    def act(self, obs):
        return self.ctl.act(obs) * self.SIGN

    @property
    def continuous_command(self):
        return self.ctl.continuous_command

    @property
    def held_command(self):
        return self.ctl.held_command


class BatchOnly:
    """The batch protocol alone (no ``__call__``, no ``reset``): ``OpenLoop(env, 1.2)``'s
    actions."""

    def __init__(self, env):
        self.n = len(env.possible_agents)

    def reset_batch(self, batch_size, seeds=None):
        self.rngs = [np.random.default_rng(s) for s in seeds]

    def act(self, obs):
        return np.stack(
            [(1.2 * r.uniform(-1, 1, (self.n, 4))).astype(np.float32) for r in self.rngs]
        )


def _refuse(*args, **kwargs):
    raise AssertionError("the env's dict API was used")


def both_paths(monkeypatch, make_policy, seed, profile_every=10, **env_kwargs):
    """The episode on the dict path and on the arrays (the dict API patched to fail)."""
    env = parallel_env(**env_kwargs)
    dicts = rollout(env, DictOnly(make_policy(env)), seed=seed, profile_every=profile_every)
    policy = make_policy(env)
    with monkeypatch.context() as m:
        m.setattr(FlexMASParallelEnv, "reset", _refuse)
        m.setattr(FlexMASParallelEnv, "step", _refuse)
        arrays = rollout(env, policy, seed=seed, profile_every=profile_every)
    return dicts, arrays, policy


def assert_recorded(tr: Trajectory) -> None:
    assert tr.continuous_command is not None and tr.policy_held_command is not None
    assert tr.triggered.any() and not tr.triggered.all()


def test_the_paper_run_on_arrays_is_the_dict_path_bit_for_bit(monkeypatch):
    dicts, arrays, ctl = both_paths(monkeypatch, PaperETCController, seed=0, horizon=2.0)
    assert arrays.n_steps == 2000 and arrays.truncated and not arrays.terminated
    assert_recorded(arrays)
    assert_same_trajectory(dicts, arrays)  # every recorded array, exactly
    assert arrays.extras == dicts.extras == {}
    assert ctl.batch_size == 1  # left in its batched state, B = 1
    np.testing.assert_array_equal(ctl.event_counts[0], arrays.event_counts)


def test_a_randomized_send_on_delta_episode_on_arrays_is_the_dict_path(monkeypatch):
    def make(env):
        return PaperETCController(env, trigger="send-on-delta", variant="practical")

    dicts, arrays, _ = both_paths(monkeypatch, make, seed=5, horizon=1.0, **RANDOMIZED)
    assert arrays.n_steps == 1000 and np.abs(arrays.theta[0]).max() > 0  # randomized start
    assert_recorded(arrays)
    assert_same_trajectory(dicts, arrays)


def test_an_episode_ending_on_a_violation_on_arrays_is_the_dict_path(monkeypatch):
    dicts, arrays, _ = both_paths(monkeypatch, Reversed, seed=0, profile_every=7, horizon=2.0)
    assert arrays.terminated and not arrays.truncated and arrays.n_steps < 2000
    assert arrays.termination_reason == "constraint_violation"
    assert arrays.termination_agents and arrays.termination_detail
    assert_same_trajectory(dicts, arrays)


def test_open_loop_batched_policies_on_one_env_are_rollout_batch(monkeypatch):
    """Endings at different steps (tight bounds): the single env's arrays, its dicts and a
    vector env of one copy record the same episodes; the batch protocol alone runs too."""
    kw = dict(
        RANDOMIZED,
        scenario=dataclasses.replace(paper_scenario(), h_lo=(4.0, 4.0), h_hi=(4.0, 4.0)),
        max_cycles=40,
        frame_skip=5,
    )
    lengths = set()
    for seed in (40, 41, 42):
        dicts, arrays, _ = both_paths(
            monkeypatch, lambda e: OpenLoop(e, 1.2), seed=seed, profile_every=3, **kw
        )
        assert_same_trajectory(dicts, arrays)
        venv = vector_env(1, **kw)
        (batch,) = rollout_batch(venv, OpenLoop(venv, 1.2), [seed], profile_every=3)
        assert_same_trajectory(arrays, batch)
        env = parallel_env(**kw)
        assert_same_trajectory(arrays, rollout(env, BatchOnly(env), seed=seed, profile_every=3))
        lengths.add(arrays.n_steps)
    assert len(lengths) >= 2  # some episodes ended early


def test_which_envs_are_driven_on_their_arrays(monkeypatch):
    env = parallel_env(horizon=0.05)
    assert drives_arrays(env)
    assert not drives_arrays(vector_env(1, horizon=0.05))  # batched: rollout_batch

    class Wrapper:  # reaches the env's arrays through __getattr__ only
        def __init__(self, inner):
            self._inner = inner

        def __getattr__(self, name):
            return getattr(self._inner, name)

    class OwnStep(FlexMASParallelEnv):  # changes what step() does, not step_arrays()
        def step(self, actions):
            return super().step(actions)

    class Both(FlexMASParallelEnv):
        def reset(self, seed=None, options=None):
            return super().reset(seed, options)

        def reset_arrays(self, seed=None, options=None):
            return super().reset_arrays(seed, options)

    patched = parallel_env(horizon=0.05)
    patched.step = patched.step  # an instance attribute replaces the class's step
    assert not drives_arrays(Wrapper(env))
    assert not drives_arrays(OwnStep(horizon=0.05))
    assert not drives_arrays(patched)
    assert drives_arrays(Both(horizon=0.05))
    # what is not driven on its arrays runs on the dicts, with the same result
    ref = rollout(env, PaperETCController(env), seed=0)
    wrapped = rollout(Wrapper(env), PaperETCController(env), seed=0)
    assert_same_trajectory(ref, wrapped)
    monkeypatch.setattr(FlexMASParallelEnv, "step", _refuse)
    with pytest.raises(AssertionError, match="dict API was used"):
        rollout(Wrapper(env), PaperETCController(env), seed=0)
