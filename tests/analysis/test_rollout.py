"""The episode recorder: shapes, consistency with the env, termination, event statistics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexmas_env.analysis.rollout import rollout
from flexmas_env.analysis.trajectory import Trajectory, event_statistics
from flexmas_env.core.reward import REWARD_TERMS
from flexmas_env.flexmas_v0 import parallel_env
from flexmas_env.reference import PaperETCController


@pytest.fixture(scope="module")
def env():
    return parallel_env(horizon=0.3)


@pytest.fixture(scope="module")
def traj(env) -> Trajectory:
    ctl = PaperETCController(env)
    return rollout(env, ctl, seed=0, profile_every=7)


def test_shapes_and_time_axis(env, traj):
    T, N = 300, 6
    n1 = env.n_segments + 1
    assert traj.n_steps == T and traj.n_agents == N
    assert traj.agents == tuple(env.possible_agents)
    np.testing.assert_allclose(traj.t, np.arange(T + 1) * 1e-3)
    np.testing.assert_allclose(traj.t_step, traj.t[:-1])
    for name in ("theta", "thetad", "x_tip", "y_tip", "max_deflection"):
        assert getattr(traj, name).shape == (T + 1, N), name
    for name in ("alpha", "beta"):
        assert getattr(traj, name).shape == (T + 1, N, 2), name
    for name in ("command", "u", "continuous_command", "policy_held_command"):
        assert getattr(traj, name).shape == (T, N, 2), name
    assert traj.triggered.shape == (T, N, 2) and traj.triggered.dtype == bool
    assert traj.rewards.shape == (T, N)
    assert set(traj.reward_terms) == set(REWARD_TERMS)
    for a in traj.reward_terms.values():
        assert a.shape == (T, N)
    # profiles every 7 samples from t = 0
    np.testing.assert_allclose(traj.profile_t, np.arange(0, T + 1, 7) * 1e-3)
    assert traj.profiles.shape == (len(traj.profile_t), N, n1)
    assert traj.s.shape == (N, n1)
    assert traj.truncated and not traj.terminated and traj.termination_reason is None
    assert traj.wall_time > 0


def test_arrays_are_read_only(traj):
    with pytest.raises(ValueError):
        traj.theta[0, 0] = 1.0
    with pytest.raises(ValueError):
        traj.triggered[0, 0, 0] = False
    with pytest.raises(dataclasses.FrozenInstanceError):
        traj.theta = None  # type: ignore[misc]


def test_consistent_with_the_env(env, traj):
    # the paper's initial state is all zero
    assert np.all(traj.theta[0] == 0) and np.all(traj.max_deflection[0] == 0)
    np.testing.assert_allclose(traj.alpha[0, :, 1], -traj.references[:, 0], rtol=1e-6)
    # the last state equals the env's final state (float32 observations)
    bp = env.beam_profiles()
    theta_end = np.array([bp[a]["theta"] for a in env.possible_agents])
    np.testing.assert_allclose(traj.theta[-1], theta_end, rtol=1e-6, atol=1e-7)
    y_end = np.stack([bp[a]["y"] for a in env.possible_agents])
    np.testing.assert_allclose(traj.max_deflection[-1], np.abs(y_end).max(axis=1), rtol=1e-12)
    np.testing.assert_allclose(traj.s, np.stack([bp[a]["s"] for a in env.possible_agents]))
    # alpha (6) from the recorded signals
    l = 1.0
    np.testing.assert_allclose(
        traj.alpha[..., 1], traj.theta - traj.references[:, 0], rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(
        traj.alpha[..., 0], l * traj.alpha[..., 1] + traj.y_tip, rtol=1e-5, atol=1e-6
    )
    # profiles and the max deflection agree at the profile times
    k = np.round(traj.profile_t / traj.sample_time).astype(int)
    np.testing.assert_array_equal(np.abs(traj.profiles).max(axis=2), traj.max_deflection[k])
    assert np.all(traj.profiles[..., 0] == 0)  # clamp node
    # events and rewards
    np.testing.assert_array_equal(traj.event_counts, env.trigger_counts)
    w = env.reward_weights.as_array()
    terms = np.stack([traj.reward_terms[n] for n in REWARD_TERMS], axis=-1)
    np.testing.assert_allclose(traj.rewards, -(terms @ w), rtol=1e-12)
    np.testing.assert_array_equal(traj.reward_terms["cost_triggers"], traj.triggered.sum(axis=2))
    # the env's held command is the clipped policy command where it transmitted
    first = traj.command[0]
    np.testing.assert_allclose(
        first,
        np.clip(traj.policy_held_command[0] / env.action_scale, -1, 1) * env.action_scale,
        rtol=1e-6,
    )
    # references and bounds from the scenario
    sc = env.scenario
    np.testing.assert_array_equal(traj.references[:, 0], np.asarray(sc.graph.gauge) * 0.5)
    np.testing.assert_array_equal(traj.h_lo, sc.h_lo)
    np.testing.assert_array_equal(traj.h_hi, sc.h_hi)
    assert np.all(traj.constraint_margin() > 0)


def test_policy_without_extras_and_the_fallback_path(env):
    zero = {a: np.array([0.1, -0.1, 1.0, 1.0], dtype=np.float32) for a in env.possible_agents}

    class Plain:
        def __call__(self, obs):
            return zero

    tr = rollout(env, Plain(), seed=1)
    assert tr.continuous_command is None and tr.policy_held_command is None
    assert tr.triggered.all()
    np.testing.assert_allclose(
        tr.command,
        np.broadcast_to(np.array([0.1, -0.1]) * env.action_scale, tr.command.shape),
        rtol=1e-6,
    )

    class NoSimulator:
        """The env without its ``simulator`` attribute: the recorder uses beam_profiles()."""

        def __init__(self, inner):
            self._inner = inner

        def __getattr__(self, name):
            if name == "simulator":
                raise AttributeError(name)
            return getattr(self._inner, name)

    tr2 = rollout(NoSimulator(env), Plain(), seed=1, profile_every=50)
    np.testing.assert_array_equal(tr2.max_deflection, tr.max_deflection)
    np.testing.assert_array_equal(tr2.profiles, tr.profiles[::5])
    with pytest.raises(ValueError, match="profile_every"):
        rollout(env, Plain(), profile_every=0)


def test_termination_trims_the_arrays():
    e = parallel_env(horizon=2.0)  # terminate_on_violation=True
    push = {a: np.array([1.0, 1.0, 1.0, 1.0], dtype=np.float32) for a in e.possible_agents}
    tr = rollout(e, lambda obs: push, seed=0)
    assert tr.terminated and not tr.truncated
    assert tr.termination_reason == "constraint_violation"
    assert tr.termination_detail and tr.termination_agents
    T = tr.n_steps
    assert T < 2000
    assert tr.t.shape == (T + 1,) and tr.theta.shape[0] == T + 1 and tr.u.shape[0] == T
    assert tr.profile_t[-1] <= tr.t[-1]
    assert np.any(tr.constraint_margin()[-1] <= 0)


def test_event_statistics_by_hand():
    trig = np.zeros((30, 2, 2), dtype=bool)
    trig[[0, 1, 2, 10, 29], 0, 0] = True  # gaps 1, 1, 8, 19
    trig[[0, 25], 1, 1] = True  # gap 25 (>= 20: last bin)
    trig[0, 0, 1] = True  # one event: no gap
    st = event_statistics(trig, 0.001)
    np.testing.assert_array_equal(st["counts"], [[5, 1], [0, 2]])
    np.testing.assert_allclose(st["rate"], np.array([[5, 1], [0, 2]]) / 30)
    np.testing.assert_allclose(st["max_rate"], [5 / 30, 2 / 30])
    assert st["min_interval"][0, 0] == pytest.approx(0.001)
    assert st["mean_interval"][0, 0] == pytest.approx(0.001 * 29 / 4)
    assert st["min_interval"][1, 1] == pytest.approx(0.025)
    assert np.isinf(st["min_interval"][0, 1]) and np.isnan(st["mean_interval"][0, 1])
    h = st["histogram"]
    assert h.shape == (2, 2, 20)
    assert h[0, 0, 0] == 2 and h[0, 0, 7] == 1 and h[0, 0, 18] == 1 and h[0, 0].sum() == 4
    assert h[1, 1, 19] == 1
    assert st["one_sample_share"][0, 0] == pytest.approx(0.5)
    assert np.isnan(st["one_sample_share"][0, 1])
    np.testing.assert_allclose(st["one_sample_share_total"], [0.5, 0.0])
    assert st["n_samples"] == 30
    with pytest.raises(ValueError):
        event_statistics(np.zeros((3, 2)), 0.001)


def test_settling_time_by_hand(traj):
    x = np.zeros((traj.t.size, traj.n_agents, 2))
    x[:100, 0, 0] = 1.0  # outside until sample 99: settles at t[100]
    x[-1, 1, 1] = 1.0  # outside at the last sample: never settles
    st = traj.settling_time(0.5, signal=x)
    assert st[0, 0] == pytest.approx(traj.t[100])
    assert np.isinf(st[1, 1])
    assert st[2, 0] == 0.0  # never outside


# ------------------------------------------------------------------ batched recorder
RANDOMIZED = dict(
    init_angle=0.2,
    init_deflection=0.01,
    param_spread=10.0,
    randomize_disturbance_phase=True,
)


def assert_same_trajectory(a: Trajectory, b: Trajectory, exact: bool = True) -> None:
    """Every field of two trajectories equal (bit for bit unless ``exact`` is False)."""
    for f in dataclasses.fields(Trajectory):
        if f.name in ("wall_time", "extras"):
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert x.shape == y.shape and x.dtype == y.dtype, f.name
            if exact or x.dtype == bool:
                np.testing.assert_array_equal(x, y, err_msg=f.name)
            else:
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12, err_msg=f.name)
        elif isinstance(x, dict) or f.name == "reward_terms":
            assert set(x) == set(y)
            for k in x:
                np.testing.assert_array_equal(x[k], y[k], err_msg=k)
        else:
            assert x == y, (f.name, x, y)


class OpenLoop:
    """Seeded random actions for one env (dict API) or a batch (act / reset_batch(seeds))."""

    def __init__(self, env, push: float = 1.0):
        self.agents = tuple(env.possible_agents)
        self.push = push

    def reset(self, seed=None):
        self._rng = np.random.default_rng(seed)

    def reset_batch(self, batch_size, seeds=None):
        self._rngs = [np.random.default_rng(s) for s in seeds]

    def _draw(self, rng):
        return (self.push * rng.uniform(-1, 1, size=(len(self.agents), 4))).astype(np.float32)

    def __call__(self, obs):
        return dict(zip(self.agents, self._draw(self._rng), strict=True))

    def act(self, obs):
        return np.stack([self._draw(r) for r in self._rngs])


def test_batched_recorder_equals_the_single_recorder_open_loop():
    """Episodes of different lengths in one batch (terminations), bit for bit per copy."""
    from flexmas_env import paper_scenario, vector_env
    from flexmas_env.analysis.rollout import rollout_batch

    kw = dict(
        RANDOMIZED,
        scenario=dataclasses.replace(paper_scenario(), h_lo=(4.0, 4.0), h_hi=(4.0, 4.0)),
        max_cycles=40,
        frame_skip=5,
    )  # terminate_on_violation (the env's default) with tight bounds: early endings
    seeds = [40, 41, 42, 43, 44]
    venv = vector_env(len(seeds), **kw)
    batch = rollout_batch(venv, OpenLoop(venv, 1.2), seeds, profile_every=3)
    lengths = set()
    for seed, tb in zip(seeds, batch, strict=True):
        env = parallel_env(**kw)
        ts = rollout(env, OpenLoop(env, 1.2), seed=seed, profile_every=3)
        assert_same_trajectory(ts, tb)
        lengths.add(tb.n_steps)
        if tb.terminated:
            assert tb.termination_reason == "constraint_violation" and tb.termination_agents
    assert len(lengths) >= 2 and 40 in lengths  # mixed endings: some copies ended early
    assert batch[2].extras == {"batch_size": 5, "copy": 2}


def test_batched_recorder_reference_controller():
    """The closed loop: each copy as its single-env episode (bit for bit here; the
    documented tolerance is 1e-9 relative on the tracking integrals and equal events)."""
    from flexmas_env import vector_env
    from flexmas_env.analysis.rollout import rollout_batch

    kw = dict(RANDOMIZED, horizon=0.2, terminate_on_violation=False)
    seeds = [7, 8, 9]
    venv = vector_env(len(seeds), **kw)
    batch = rollout_batch(venv, PaperETCController(venv, variant="practical"), seeds)
    for seed, tb in zip(seeds, batch, strict=True):
        env = parallel_env(**kw)
        ts = rollout(env, PaperETCController(env, variant="practical"), seed=seed)
        np.testing.assert_array_equal(ts.event_counts, tb.event_counts)
        assert_same_trajectory(ts, tb, exact=False)
        assert tb.continuous_command is not None and tb.policy_held_command is not None


def test_batched_recorder_refuses_what_it_cannot_record():
    from flexmas_env import vector_env
    from flexmas_env.analysis.rollout import rollout_batch

    venv = vector_env(2, horizon=0.01)
    with pytest.raises(ValueError, match="2 seeds"):
        rollout_batch(venv, PaperETCController(venv), [0])
    with pytest.raises(TypeError, match="act"):
        rollout_batch(venv, lambda obs: obs, [0, 1])
    with pytest.raises(ValueError, match="next_step"):
        rollout_batch(vector_env(2, horizon=0.01, autoreset_mode="same_step"), None, [0, 1])
    with pytest.raises(ValueError, match="profile_every"):
        rollout_batch(venv, PaperETCController(venv), [0, 1], profile_every=0)
