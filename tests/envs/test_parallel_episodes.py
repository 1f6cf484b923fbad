"""The episodes of ``flexmas_v0``: endings, bad input, determinism, state and beams, and a
PD policy against zero action (the API and the contract: ``test_parallel.py``)."""

from __future__ import annotations

import dataclasses
import pickle
import warnings

import numpy as np
import pytest

from flexmas_env.core.engine import TERMINATION_REASONS
from flexmas_env.core.formulas import raw_observations
from flexmas_env.core.observations import OBS_LIMIT
from flexmas_env.flexmas_v0 import env, parallel_env, raw_env
from flexmas_env.network.scenario import paper_scenario
from flexmas_env.physics.disturbances import FunctionUncertainty
from tests.envs.test_parallel import (
    AGENTS,
    INFO_KEYS,
    assert_same_trajectory,
    pd_policy,
    random_actions,
    run,
    team_return,
)


# ------------------------------------------------------------------- endings
def test_max_cycles_truncates_and_empties_agents():
    e = parallel_env(max_cycles=4)
    e.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(4):
        _, rew, term, trunc, _ = e.step(random_actions(e, rng))
        assert all(type(v) is bool for v in term.values())
        assert all(type(v) is bool for v in trunc.values())
        assert all(type(v) is float for v in rew.values())
        assert not any(term.values())
        assert all(trunc.values()) == (k == 3)
    assert e.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        e.step(random_actions(e, rng))


def test_horizon_in_seconds():
    assert parallel_env(horizon=0.01).max_cycles == 10
    assert parallel_env(horizon=0.01, frame_skip=2).max_cycles == 5
    assert parallel_env(horizon=0.0105, frame_skip=2).max_cycles == 6  # rounded up
    assert parallel_env(dt=2e-3, horizon=1.0).max_cycles == 500


def constrained_scenario(h=4.0):
    return dataclasses.replace(paper_scenario(), h_lo=(h, h), h_hi=(h, h))


def test_constraint_violation_terminates_with_the_reason():
    e = parallel_env(scenario=constrained_scenario())
    e.reset(seed=0)
    zero = {a: np.zeros(4, np.float32) for a in AGENTS}
    k = 0
    while e.agents:
        obs, _, term, trunc, info = e.step(zero)
        k += 1
    assert all(term.values()) and not any(trunc.values()) and k < 20000
    inf = info["manipulator_1"]
    assert TERMINATION_REASONS[inf["termination_reason"]] == "constraint_violation"
    culprits = [a for a, c in zip(AGENTS, inf["termination_agents"], strict=True) if c]
    assert culprits
    for c in culprits:
        assert any(info[c]["violation"])
    msg = e.termination_message
    assert culprits[0] in msg and "beta" in msg
    for a in AGENTS:
        assert e.observation_space(a).contains(obs[a])
    # switched off: the run goes on and infos flag the violation
    e2 = parallel_env(
        scenario=constrained_scenario(), terminate_on_violation=False, max_cycles=k + 20
    )
    e2.reset(seed=0)
    flagged = False
    while e2.agents:
        _, _, term, trunc, info = e2.step(zero)
        assert not any(term.values())
        flagged |= any(any(info[a]["violation"]) for a in AGENTS)
        assert info["manipulator_1"]["termination_reason"] == 0
        assert not any(info["manipulator_1"]["termination_agents"])
    assert flagged and all(trunc.values())


def blowing_up_scenario(value, after=0.003):
    def fn(signals, t):
        out = np.zeros(signals.shape[:-1] + (2,))
        if t >= after:
            out[..., 3, 1] = value  # manipulator_4's hub
        return out

    return dataclasses.replace(paper_scenario(), uncertainty=FunctionUncertainty(fn=fn, n_agents=6))


def test_non_finite_state_always_terminates():
    e = parallel_env(scenario=blowing_up_scenario(np.nan), terminate_on_violation=False)
    e.reset(seed=0)
    zero = {a: np.zeros(4, np.float32) for a in AGENTS}
    while e.agents:
        obs, rew, term, _, info = e.step(zero)
    inf = info["manipulator_2"]
    assert all(term.values())
    assert all(type(r) is float and np.isfinite(r) for r in rew.values())
    assert TERMINATION_REASONS[inf["termination_reason"]] == "non_finite_state"
    assert inf["termination_agents"][3]  # manipulator_4
    assert inf["observation_clipped"] is True
    for a in AGENTS:
        assert e.observation_space(a).contains(obs[a])
    assert e.state_space.contains(e.state())


def test_out_of_bounds_state_terminates():
    e = parallel_env(scenario=blowing_up_scenario(1e8), terminate_on_violation=False)
    e.reset(seed=0)
    zero = {a: np.zeros(4, np.float32) for a in AGENTS}
    k = 0
    while e.agents:
        obs, _, term, _, info = e.step(zero)
        k += 1
    inf = info["manipulator_1"]
    assert k < 50 and all(term.values())
    assert TERMINATION_REASONS[inf["termination_reason"]] == "out_of_bounds"
    # manipulator_4 blew up; its neighbours' protocol entries (betad, via Hbar) may follow
    assert inf["termination_agents"][3]
    assert "outside" in e.termination_message
    for a in AGENTS:
        assert e.observation_space(a).contains(obs[a])
    # the previous step was still inside the bounds (nothing was clipped before)
    assert e.state_space.contains(e.state())


def test_random_runs_keep_observations_inside_the_space():
    e = parallel_env(max_cycles=1500, terminate_on_violation=False, observation_mode="profile")
    obs, _ = e.reset(seed=5)
    rng = np.random.default_rng(5)
    while e.agents:
        for a in obs:
            assert e.observation_space(a).contains(obs[a])
        obs, *_ = e.step(random_actions(e, rng))
    assert e.state_space.contains(e.state())
    assert np.abs(e.unscale_observation(obs["manipulator_1"])[0]) < OBS_LIMIT


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "bad, match",
    [
        (np.array([np.nan, 0, 0, 0], np.float32), "finite"),
        (np.array([0, np.inf, 0, 0], np.float32), "finite"),
        (np.array([0, 0, -np.inf, 0]), "finite"),
        (np.zeros(3, np.float32), r"shape \(4,\)"),
        (np.zeros((2, 2), np.float32), r"shape \(4,\)"),
        (np.zeros(5), r"shape \(4,\)"),
        ("abcd", "4 real numbers"),
        (None, "4 real numbers|shape"),
    ],
)
def test_bad_actions_raise_naming_the_agent(bad, match):
    e = parallel_env()
    e.reset(seed=0)
    acts = {a: np.zeros(4, np.float32) for a in AGENTS}
    acts["manipulator_3"] = bad
    before = e.simulator.z.copy()
    with pytest.raises(ValueError, match="manipulator_3") as err:
        e.step(acts)
    assert err.match(match)
    np.testing.assert_array_equal(e.simulator.z, before)  # refused before anything changed
    assert e.engine.cycles[0] == 0 and e.trigger_counts.sum() == 0


def test_missing_and_unknown_agents_raise():
    e = parallel_env()
    e.reset(seed=0)
    acts = {a: np.zeros(4, np.float32) for a in AGENTS}
    del acts["manipulator_5"]
    with pytest.raises(ValueError, match="missing.*manipulator_5"):
        e.step(acts)
    acts["manipulator_5"] = np.zeros(4, np.float32)
    acts["manipulator_9"] = np.zeros(4, np.float32)
    with pytest.raises(ValueError, match="unknown.*manipulator_9"):
        e.step(acts)
    with pytest.raises(ValueError, match="dict"):
        e.step([np.zeros(4)] * 6)
    # a failed step changes nothing
    assert e.simulator.step_count == 0 and e.trigger_counts.sum() == 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"scenario": 5}, "scenario"),
        ({"n_segments": 3}, "n_segments"),
        ({"n_segments": 20.5}, "n_segments"),
        ({"dt": 0.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"horizon": -1.0}, "horizon"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"horizon": 1.0, "max_cycles": 10}, "not both"),
        ({"actuator_nonlinearity": 1}, "actuator_nonlinearity"),
        ({"disturbances": "yes"}, "disturbances"),
        ({"uncertainties": None}, "uncertainties"),
        ({"shared_reward": 0}, "shared_reward"),
        ({"terminate_on_violation": "no"}, "terminate_on_violation"),
        ({"reward_weights": {"alpha1": -1.0}}, "alpha1"),
        ({"reward_weights": {"speed": 1.0}}, "speed"),
        ({"reward_weights": 3.0}, "reward_weights"),
        ({"init_angle": -0.1}, "init_angle"),
        ({"init_deflection": float("inf")}, "init_deflection"),
        ({"param_spread": 100.0}, "param_spread"),
        ({"param_spread": -5.0}, "param_spread"),
        ({"randomize_disturbance_phase": 1}, "randomize_disturbance_phase"),
        ({"observation_mode": "pixels"}, "observation_mode"),
        ({"render_mode": "ansi"}, "render_mode"),
    ],
)
def test_bad_keyword_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        parallel_env(**kwargs)


def test_phase_randomization_needs_a_sinusoidal_disturbance():
    sc = dataclasses.replace(paper_scenario(), disturbance=lambda t: np.zeros((6, 2)))
    with pytest.raises(ValueError, match="SinusoidalDisturbance"):
        parallel_env(scenario=sc, randomize_disturbance_phase=True)
    parallel_env(scenario=sc)  # fine without phase randomization


# -------------------------------------------------------------- determinism
RANDOMIZED = {
    "init_angle": 0.3,
    "init_deflection": 0.05,
    "param_spread": 10.0,
    "randomize_disturbance_phase": True,
    "terminate_on_violation": False,
}


def test_multi_step_determinism_bit_identical():
    rng = np.random.default_rng(7)
    e1, e2 = parallel_env(**RANDOMIZED), parallel_env(**RANDOMIZED)
    seq = [random_actions(e1, rng) for _ in range(300)]
    t1 = run(e1, seq, seed=11)
    t2 = run(e2, seq, seed=11)
    assert len(t1) == 301
    assert_same_trajectory(t1, t2)
    # the same env again, after other episodes
    run(e1, seq[:10], seed=5)
    assert_same_trajectory(run(e1, seq, seed=11), t2)
    # another seed gives another trajectory
    t3 = run(e1, seq[:3], seed=12)
    assert not np.array_equal(t3[0][0]["manipulator_1"], t1[0][0]["manipulator_1"])


def test_randomization_draws_are_in_range_and_off_by_default():
    e = parallel_env(**RANDOMIZED)
    e.reset(seed=0)
    prof = e.beam_profiles()
    thetas = np.array([prof[a]["theta"] for a in AGENTS])
    tips = np.array([prof[a]["y"][-1] for a in AGENTS])
    assert np.all(np.abs(thetas) <= 0.3) and np.any(thetas != 0)
    assert np.all(np.abs(tips) <= 0.05) and np.any(tips != 0)
    for a in AGENTS:
        s, y = prof[a]["s"], prof[a]["y"]
        xi = s / s[-1]
        np.testing.assert_allclose(y, y[-1] * 0.5 * (3 * xi**2 - xi**3), atol=1e-15)
        assert np.all(prof[a]["yd"] == 0) and prof[a]["thetad"] == 0
    nominal = paper_scenario().manipulators
    for p, q in zip(e.simulator.copy_parameters(0), nominal, strict=True):
        for f in ("EI", "T", "Ih", "m", "rho", "c"):
            assert 0.9 * getattr(q, f) <= getattr(p, f) <= 1.1 * getattr(q, f)
        assert p.l == q.l
    assert e.scenario.manipulators == nominal  # the nominal scenario is untouched
    phase = e.simulator._phase[0]
    assert np.all((phase >= 0) & (phase < 2 * np.pi))
    assert not np.array_equal(phase, paper_scenario().disturbance.phase)
    # off by default: all-zero start whatever the seed
    d = parallel_env()
    d.reset(seed=123)
    assert np.all(d.simulator.z == 0)


def test_pickle_round_trip():
    e = parallel_env(frame_skip=2, horizon=0.5, shared_reward=True, **RANDOMIZED)
    e.reset(seed=1)
    e.step(random_actions(e, np.random.default_rng(0)))
    e2 = pickle.loads(pickle.dumps(e))
    assert isinstance(e2, raw_env)
    assert e2.frame_skip == 2 and e2.max_cycles == 250 and e2.shared_reward
    rng = np.random.default_rng(3)
    seq = [random_actions(e, rng) for _ in range(20)]
    assert_same_trajectory(run(e, seq, seed=4), run(e2, seq, seed=4))
    aec = pickle.loads(pickle.dumps(env(max_cycles=7)))
    aec.reset(seed=0)
    assert aec.unwrapped.max_cycles == 7


# -------------------------------------------------------------- state and beams
def test_state_and_state_space():
    e = parallel_env()
    e.reset(seed=0)
    st = e.state()
    n = e.n_segments
    per = 26 + 2 * n + 2
    assert st.shape == (6 * per,) == e.state_space.shape and st.dtype == np.float32
    assert len(e.state_names) == st.size
    assert e.state_names[0] == "manipulator_1.theta" and e.state_names[per] == "manipulator_2.theta"
    assert e.state_space.contains(st)
    rng = np.random.default_rng(0)
    for _ in range(10):
        obs, *_ = e.step(random_actions(e, rng))
    st = e.state().reshape(6, per)
    for i, a in enumerate(AGENTS):
        np.testing.assert_array_equal(st[i, :26], obs[a])
    y, yd = e.simulator.profiles()
    np.testing.assert_allclose(st[:, 26 : 26 + n], y[0][:, 1:] / 0.1, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(st[:, 26 + n : 26 + 2 * n], yd[0][:, 1:], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(
        st[:, -2:], e.simulator.actuator.tau[0] / e.action_scale.max(0), rtol=1e-6
    )


def test_beam_profiles():
    e = parallel_env(n_segments=12, init_deflection=0.03)
    obs, _ = e.reset(seed=0)
    prof = e.beam_profiles()
    assert list(prof) == AGENTS
    for a in AGENTS:
        p = prof[a]
        assert set(p) == {"s", "y", "yd", "theta", "thetad"}
        assert p["s"].shape == p["y"].shape == p["yd"].shape == (13,)
        assert p["s"][0] == 0 and p["s"][-1] == pytest.approx(1.0)
        assert p["y"][0] == 0 and p["yd"][0] == 0
        raw = e.unscale_observation(obs[a])
        assert raw[2] == pytest.approx(p["y"][-1], rel=1e-6)


def test_profile_observation_mode():
    e = parallel_env(observation_mode="profile", n_segments=10, init_deflection=0.04)
    obs, _ = e.reset(seed=0)
    assert e.observation_names[26:] == tuple(f"y_{j}" for j in range(1, 11))
    assert e.observation_space("manipulator_1").shape == (36,)
    prof = e.beam_profiles()
    for a in AGENTS:
        raw = e.unscale_observation(obs[a])
        np.testing.assert_allclose(raw[26:], prof[a]["y"][1:], rtol=1e-6, atol=1e-12)
        assert e.observation_space(a).contains(obs[a])
    b = parallel_env(n_segments=10, init_deflection=0.04)
    ob, _ = b.reset(seed=0)
    np.testing.assert_array_equal(ob["manipulator_1"], obs["manipulator_1"][:26])


def test_frame_skip_holds_the_action_over_the_physics_steps():
    e2 = parallel_env(frame_skip=2)
    e1 = parallel_env()
    e2.reset(seed=0)
    e1.reset(seed=0)
    rng = np.random.default_rng(0)
    tot1 = np.zeros(6)
    tot2 = np.zeros(6)
    for _ in range(10):
        acts = random_actions(e2, rng)
        o2, r2, _, _, i2 = e2.step(acts)
        tot2 += [r2[a] for a in AGENTS]
        # the same command held over two single steps (re-sending it changes nothing physical)
        for _ in range(2):
            o1, r1, _, _, i1 = e1.step(acts)
            tot1 += [r1[a] - (-1e-4 * i1[a]["cost_triggers"]) for a in AGENTS]
        tot2 -= [-1e-4 * i2[a]["cost_triggers"] for a in AGENTS]
    assert e2.simulator.step_count == 20 and e2.sample_time == 2e-3
    np.testing.assert_array_equal(e1.simulator.z, e2.simulator.z)
    # physical costs agree (trapezoid over the same physics steps)
    np.testing.assert_allclose(tot1, tot2, rtol=1e-9)
    idx = e2.observation_index
    assert e2.unscale_observation(o2["manipulator_1"])[idx["time"]] == pytest.approx(0.02)


def test_the_step_observes_what_raw_observations_specifies():
    """The step's compiled observation pass against the pure formula
    (:func:`flexmas_env.core.formulas.raw_observations`), agent by agent, through a run."""
    rng = np.random.default_rng(0)
    env = parallel_env(init_angle=0.2, init_deflection=0.03)
    env.reset(seed=1)
    eng = env.engine
    for _ in range(30):
        env.step(random_actions(env, rng))
    t = float(eng.sim.times[0])
    expected = raw_observations(
        eng.sim.signals[0], eng.held[0], t - eng.last_trigger[0], t, eng.consts
    )
    np.testing.assert_allclose(eng._observe()[0], expected, rtol=1e-14, atol=1e-15)


def test_switches_reach_the_simulator():
    e = parallel_env(actuator_nonlinearity=False, disturbances=False, uncertainties=False)
    e.reset(seed=0)
    assert e.simulator.disturbance is None and e.simulator.uncertainty is None
    assert not e.simulator.actuator.nonlinear
    # the ideal actuator passes the command: u = v
    act = {a: np.array([0.5, -0.25, 1.0, 1.0], np.float32) for a in AGENTS}
    _, _, _, _, info = e.step(act)
    np.testing.assert_allclose(info["manipulator_1"]["u"], info["manipulator_1"]["command"])
    # action_scale is still finite (from the actuator parameters)
    assert np.all(np.isfinite(e.action_scale))


def test_options_and_reset_infos():
    e = parallel_env()
    obs, infos = e.reset(seed=0, options={"anything": 1})
    for a in AGENTS:
        assert INFO_KEYS <= set(infos[a])
        assert infos[a]["cost_triggers"] == 0
        np.testing.assert_allclose(
            infos[a]["alpha"], [-0.5 * e.scenario.graph.gauge[e.agent_index[a]]] * 2
        )
    with pytest.raises(ValueError, match="options"):
        e.reset(options=3)


# --------------------------------------------------------------- sanity ordering
def test_pd_policy_beats_zero_action():
    def zero(e, obs):
        return {a: np.zeros(4, np.float32) for a in e.agents}

    pd = team_return(parallel_env(horizon=1.0), pd_policy)
    still = team_return(parallel_env(horizon=1.0), zero)
    assert np.isfinite(pd) and np.isfinite(still)
    assert pd > still


def test_render_with_no_mode_warns():
    e = parallel_env()
    e.reset(seed=0)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        assert e.render() is None
    assert any("render_mode" in str(w.message) for w in rec)
