"""The PettingZoo environment ``flexmas_v0``: API, contract, endings, errors, determinism."""

from __future__ import annotations

import dataclasses
import pickle
import subprocess
import sys
import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test
from pettingzoo.test.state_test import state_test

from flexmas_env import flexmas_v0
from flexmas_env.core.engine import INFO_KEYS as ENGINE_INFO_KEYS
from flexmas_env.core.engine import TERMINATION_REASONS
from flexmas_env.core.formulas import raw_observations
from flexmas_env.core.observations import BOUNDARY_NAMES, OBS_LIMIT
from flexmas_env.core.reward import REWARD_TERMS, RewardWeights
from flexmas_env.envs.parallel import ENV_ID
from flexmas_env.flexmas_v0 import env, parallel_env, raw_env
from flexmas_env.network.scenario import paper_scenario
from flexmas_env.physics.disturbances import FunctionUncertainty

AGENTS = [f"manipulator_{i}" for i in range(1, 7)]
INFO_KEYS = {
    "u",
    "command",
    "triggered",
    "alpha",
    "beta",
    "margin",
    "violation",
    *REWARD_TERMS,
    "termination_reason",
    "termination_agents",
    "observation_clipped",
}
assert set(ENGINE_INFO_KEYS) == INFO_KEYS


def random_actions(e, rng):
    return {
        a: rng.uniform(-1.0, 1.0, size=4).astype(np.float32)
        for a in (e.agents or e.possible_agents)
    }


def run(e, actions_seq, seed):
    """Reset with ``seed``, step through ``actions_seq``; the trajectory's outputs."""
    out = [e.reset(seed=seed)]
    for acts in actions_seq:
        if not e.agents:
            break
        out.append(e.step(acts))
    return out


def assert_same_trajectory(t1, t2):
    assert len(t1) == len(t2)
    for step1, step2 in zip(t1, t2, strict=True):
        for d1, d2 in zip(step1, step2, strict=True):
            assert d1.keys() == d2.keys()
            for k in d1:
                v1, v2 = d1[k], d2[k]
                if isinstance(v1, dict):
                    assert v1.keys() == v2.keys()
                    for kk in v1:
                        assert np.array_equal(np.asarray(v1[kk]), np.asarray(v2[kk])), (k, kk)
                else:
                    a1, a2 = np.asarray(v1), np.asarray(v2)
                    assert a1.dtype == a2.dtype
                    assert np.array_equal(a1, a2), k  # bit-identical


def pd_policy(e, obs, kp=20.0, kd=10.0):
    """A proportional-derivative policy on each agent's own tracking errors, always transmitting."""
    idx = e.observation_index
    acts = {}
    for a in e.agents:
        raw = e.unscale_observation(obs[a])
        S = e.action_scale[e.agent_index[a]]
        u1 = -kp * raw[idx["alpha1"]] - kd * raw[idx["xd_tip"]]
        u2 = -kp * raw[idx["alpha2"]] - kd * raw[idx["thetad"]]
        acts[a] = np.array([u1 / S[0], u2 / S[1], 1.0, 1.0], dtype=np.float32)
    return acts


def team_return(e, policy, seed=0):
    obs, _ = e.reset(seed=seed)
    total = 0.0
    while e.agents:
        obs, rew, *_ = e.step(policy(e, obs))
        total += sum(rew.values())
    return total


# --------------------------------------------------------------- PettingZoo tests
def test_parallel_api_test_1000_cycles():
    parallel_api_test(parallel_env(), num_cycles=1000)


def test_aec_api_test():
    api_test(env(), num_cycles=1000)


def test_max_cycles_test():
    max_cycles_test(flexmas_v0)


def test_state_test():
    state_test(env(), parallel_env())


def test_parallel_seed_test():
    parallel_seed_test(lambda: parallel_env(max_cycles=50))


# --------------------------------------------------------------------- defaults
def test_defaults_reproduce_the_paper_scenario():
    e = parallel_env()
    obs, infos = e.reset(seed=0)
    assert e.possible_agents == AGENTS and e.agents == AGENTS
    assert e.agent_index == {a: i for i, a in enumerate(AGENTS)}
    assert e.dt == 1e-3 and e.frame_skip == 1 and e.sample_time == 1e-3
    assert e.max_cycles == 20000 and e.horizon == pytest.approx(20.0)
    nominal = paper_scenario()
    assert e.scenario.name == "paper" and e.scenario.manipulators == nominal.manipulators
    assert e.scenario.graph == nominal.graph and e.scenario.theta_d == 0.5
    sim = e.simulator
    assert sim.disturbance is not None and sim.uncertainty is not None
    assert sim.actuator.nonlinear
    assert sim.n_segments == 20
    assert np.all(sim.z == 0.0)
    assert e.trigger_counts.shape == (6, 2) and e.trigger_counts.sum() == 0
    assert set(obs) == set(AGENTS) and set(infos) == set(AGENTS)
    for a in AGENTS:
        assert INFO_KEYS <= set(infos[a])
    md = e.metadata
    assert md["name"] == "flexmas_v0"
    assert set(md["render_modes"]) == {"rgb_array", "human"}
    assert md["render_fps"] > 0 and md["is_parallelizable"] is True


def test_registered_in_the_pettingzoo_registry():
    import pettingzoo

    par = pettingzoo.make("parallel", ENV_ID, max_cycles=3)
    assert isinstance(par, raw_env) and par.max_cycles == 3
    aec = pettingzoo.make("aec", ENV_ID, max_cycles=3)
    assert isinstance(aec, pettingzoo.AECEnv)
    assert isinstance(aec.unwrapped, raw_env)


def test_aec_env_is_order_enforced():
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    aec = env()
    assert isinstance(aec, OrderEnforcingWrapper)
    with pytest.raises(Exception):  # noqa: B017 - PettingZoo's own error type
        aec.step(np.zeros(4, np.float32))  # before reset


def test_spaces_are_cached_and_sized():
    e = parallel_env()
    for a in AGENTS:
        assert e.observation_space(a) is e.observation_space(a)
        assert e.action_space(a) is e.action_space(a)
        asp = e.action_space(a)
        assert asp.shape == (4,) and asp.dtype == np.float32
        assert np.all(asp.low == -1.0) and np.all(asp.high == 1.0)
        osp = e.observation_space(a)
        assert osp.shape == (26,) and osp.dtype == np.float32
        assert np.all(np.isfinite(osp.low)) and np.all(np.isfinite(osp.high))
    with pytest.raises(ValueError, match="manipulator_7"):
        e.observation_space("manipulator_7")
    with pytest.raises(ValueError, match="nobody"):
        e.action_space("nobody")


def test_no_matplotlib_at_import_time():
    code = (
        "import sys, flexmas_env.flexmas_v0 as m; e = m.parallel_env(); e.reset(seed=0); "
        "e.step({a: e.action_space(a).sample() for a in e.agents}); "
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------- the contract
def test_observation_contract_names_and_scales():
    e = parallel_env()
    expected = (
        "theta thetad y_tip yd_tip x_tip xd_tip dy_tip ddy_root dddy_tip alpha1 alpha2 "
        "alphad1 alphad2 beta1 beta2 betad1 betad2 hbeta1 hbeta2 ref_theta ref_tip cmd1 cmd2 "
        "since1 since2 time"
    ).split()
    assert e.observation_names == tuple(expected) == BOUNDARY_NAMES
    assert isinstance(e.observation_scale, np.ndarray)
    assert e.observation_scale.dtype == np.float64 and e.observation_scale.shape == (26,)
    assert np.all(e.observation_scale > 0)
    obs, _ = e.reset(seed=0)
    o = obs["manipulator_1"]
    assert np.array_equal(e.unscale_observation(o), o.astype(np.float64) * e.observation_scale)
    stacked = np.stack([obs[a] for a in AGENTS])
    assert e.unscale_observation(stacked).shape == (6, 26)
    with pytest.raises(ValueError, match="26"):
        e.unscale_observation(np.zeros(5))


def test_action_scale_covers_the_unsaturated_range_with_margin():
    e = parallel_env()
    lo, hi = e.simulator.actuator.unsaturated_command_range
    expected = 1.25 * np.maximum(np.abs(lo), np.abs(hi))
    assert e.action_scale.shape == (6, 2)
    np.testing.assert_allclose(e.action_scale, expected)
    np.testing.assert_allclose(e.action_scale[0], [1.25 * (10 / 0.6 + 0.2), 1.25 * 20.2])


def test_observations_match_an_independent_computation():
    """Raw observations against the simulator's signals and the graph, for a few steps."""
    e = parallel_env(init_angle=0.2, init_deflection=0.02)
    obs, _ = e.reset(seed=3)
    rng = np.random.default_rng(1)
    sc = e.scenario
    g = sc.graph
    a = np.asarray(g.gauge)
    l = np.array([p.l for p in sc.manipulators])
    held = np.zeros((6, 2))
    last = np.zeros((6, 2))
    idx = e.observation_index
    for k in range(25):
        t0 = e.simulator.t
        acts = random_actions(e, rng)
        A = np.clip(np.stack([acts[n] for n in AGENTS]).astype(np.float64), -1, 1)
        trig = A[:, 2:] > 0
        held = np.where(trig, A[:, :2] * e.action_scale, held)
        last = np.where(trig, t0, last)
        obs, *_ = e.step(acts)
        sig = e.simulator.signals[0]
        t = e.simulator.t
        raw = e.unscale_observation(np.stack([obs[n] for n in AGENTS]))
        alpha2 = sig[:, 0] - a * sc.theta_d
        alpha1 = l * alpha2 + sig[:, 2]
        alphad = np.stack([l * sig[:, 1] + sig[:, 3], sig[:, 1]], axis=1)
        alpha = np.stack([alpha1, alpha2], axis=1)
        beta = g.Hbar @ alpha
        expected = {
            "theta": sig[:, 0],
            "dddy_tip": sig[:, 8],
            "alpha1": alpha1,
            "alpha2": alpha2,
            "alphad1": alphad[:, 0],
            "alphad2": alphad[:, 1],
            "beta1": beta[:, 0],
            "beta2": beta[:, 1],
            "betad1": (g.Hbar @ alphad)[:, 0],
            "betad2": (g.Hbar @ alphad)[:, 1],
            "hbeta1": (g.Hbar @ beta)[:, 0],
            "hbeta2": (g.Hbar @ beta)[:, 1],
            "ref_theta": a * sc.theta_d,
            "ref_tip": a * l * sc.theta_d,
            "cmd1": held[:, 0],
            "cmd2": held[:, 1],
            "since1": t - last[:, 0],
            "since2": t - last[:, 1],
            "time": np.full(6, t),
        }
        for name, value in expected.items():
            s = e.observation_scale[idx[name]]
            # float32 observations: relative 1e-7 of the scale
            np.testing.assert_allclose(raw[:, idx[name]], value, rtol=1e-6, atol=2e-7 * s)
        for i in range(9):
            s = e.observation_scale[i]
            np.testing.assert_allclose(raw[:, i], sig[:, i], rtol=1e-6, atol=2e-7 * s)


def test_since_is_elapsed_time_before_the_first_trigger():
    e = parallel_env()
    e.reset(seed=0)
    quiet = {a: np.zeros(4, np.float32) for a in AGENTS}
    for _ in range(5):
        obs, *_ = e.step(quiet)
    idx = e.observation_index
    raw = e.unscale_observation(obs["manipulator_2"])
    assert raw[idx["since1"]] == pytest.approx(0.005, rel=1e-6)
    assert raw[idx["time"]] == pytest.approx(0.005, rel=1e-6)
    fire = {a: np.array([0.5, -0.5, 1.0, 0.0], np.float32) for a in AGENTS}
    obs, *_ = e.step(fire)
    raw = e.unscale_observation(obs["manipulator_2"])
    assert raw[idx["since1"]] == pytest.approx(0.001, rel=1e-5)  # one sample held
    assert raw[idx["since2"]] == pytest.approx(0.006, rel=1e-6)
    assert raw[idx["cmd1"]] == pytest.approx(0.5 * e.action_scale[1, 0], rel=1e-6)
    assert raw[idx["cmd2"]] == 0.0


def test_transmit_flags_hold_commands_and_count_triggers():
    e = parallel_env()
    e.reset(seed=0)
    a1 = {a: np.array([0.4, 0.2, 1.0, 1.0], np.float32) for a in AGENTS}
    _, _, _, _, info = e.step(a1)
    i0 = info["manipulator_1"]
    np.testing.assert_allclose(
        i0["command"], [0.4 * e.action_scale[0, 0], 0.2 * e.action_scale[0, 1]], rtol=1e-6
    )
    assert i0["triggered"] == [True, True] and i0["cost_triggers"] == 2
    # no transmission: the actuator keeps the last command
    a2 = {a: np.array([-0.9, -0.9, 0.0, -0.3], np.float32) for a in AGENTS}
    _, _, _, _, info = e.step(a2)
    np.testing.assert_array_equal(info["manipulator_1"]["command"], i0["command"])
    assert list(info["manipulator_1"]["triggered"]) == [False, False]
    # only input 2
    a3 = {a: np.array([-0.9, -0.9, -1.0, 0.5], np.float32) for a in AGENTS}
    a3["manipulator_3"] = np.array([-0.9, -0.9, 1.0, -1.0], np.float32)
    _, _, _, _, info = e.step(a3)
    assert info["manipulator_1"]["command"][0] == i0["command"][0]
    assert info["manipulator_1"]["command"][1] == pytest.approx(
        -0.9 * e.action_scale[0, 1], rel=1e-6
    )
    counts = e.trigger_counts
    assert counts.dtype.kind == "i" and counts.shape == (6, 2)
    assert counts[0].tolist() == [1, 2] and counts[2].tolist() == [2, 1]
    counts[:] = 99  # a copy
    assert e.trigger_counts[0].tolist() == [1, 2]


def test_actions_outside_the_box_are_clipped():
    e1, e2 = parallel_env(), parallel_env()
    e1.reset(seed=0)
    e2.reset(seed=0)
    big = {a: np.array([7.0, -3.0, 5.0, 2.0], np.float32) for a in AGENTS}
    unit = {a: np.array([1.0, -1.0, 1.0, 1.0], np.float32) for a in AGENTS}
    o1, r1, _, _, i1 = e1.step(big)
    o2, r2, _, _, i2 = e2.step(unit)
    for a in AGENTS:
        assert np.array_equal(o1[a], o2[a]) and r1[a] == r2[a]
        np.testing.assert_array_equal(
            i1[a]["command"], e1.action_scale[e1.agent_index[a]] * [1, -1]
        )


def test_infos_carry_actuator_outputs_and_margins():
    e = parallel_env(terminate_on_violation=False)
    e.reset(seed=0)
    full = {a: np.array([1.0, 1.0, 1.0, 1.0], np.float32) for a in AGENTS}
    for _ in range(3):
        _, _, _, _, info = e.step(full)
    sc = e.scenario
    for a in AGENTS:
        inf = info[a]
        assert INFO_KEYS <= set(inf)
        # saturated at uR = 10 (command 21.08 N / 25.25 N m is beyond the unsaturated range)
        np.testing.assert_allclose(inf["u"], [10.0, 10.0])
        beta = np.asarray(inf["beta"])
        expected = np.minimum(np.array(sc.h_hi) - beta, beta + np.array(sc.h_lo))
        np.testing.assert_allclose(inf["margin"], expected)
        assert list(inf["violation"]) == [False, False]
        for key in ("u", "command", "alpha", "beta", "margin"):
            assert type(inf[key]) is list and len(inf[key]) == 2
            assert all(type(x) is float for x in inf[key])
        for key in ("triggered", "violation"):
            assert all(type(x) is bool for x in inf[key]) and len(inf[key]) == 2
        for term in REWARD_TERMS:
            assert isinstance(inf[term], (float, int))
    # a small command passes the backlash dead band unchanged: u = p (v - Br) on the rising branch
    e.reset(seed=0)
    v = 0.2
    act = {a: np.array([v, v, 1.0, 1.0], np.float32) for a in AGENTS}
    _, _, _, _, info = e.step(act)
    S = e.action_scale[0]
    cmd = np.float32(v) * S
    np.testing.assert_allclose(
        info["manipulator_1"]["u"], [0.6 * (cmd[0] - 0.2), 0.5 * (cmd[1] - 0.2)]
    )


def test_rewards_are_minus_the_weighted_terms():
    w = {"alpha1": 2.0, "alpha2": 0.5, "vibration": 3.0, "trigger": 0.01}
    e = parallel_env(reward_weights=w)
    e.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        _, rew, _, _, info = e.step(random_actions(e, rng))
    for a in AGENTS:
        inf = info[a]
        expected = -(
            2.0 * inf["cost_alpha1"]
            + 0.5 * inf["cost_alpha2"]
            + 3.0 * inf["cost_vibration"]
            + 0.01 * inf["cost_triggers"]
        )
        assert isinstance(rew[a], float)
        assert rew[a] == pytest.approx(expected, rel=1e-12)
    assert e.reward_weights == RewardWeights(**w)


def test_shared_reward_is_the_team_mean():
    e1, e2 = parallel_env(), parallel_env(shared_reward=True)
    rng = np.random.default_rng(0)
    seq = [random_actions(e1, rng) for _ in range(4)]
    t1, t2 = run(e1, seq, 0), run(e2, seq, 0)
    r1, r2 = t1[-1][1], t2[-1][1]
    mean = np.mean(list(r1.values()))
    for a in AGENTS:
        assert r2[a] == pytest.approx(mean, rel=1e-12)


def test_cost_terms_integrate_the_physical_rates():
    """Trapezoid of alpha^2 and of the simulator's vibration energy over the physics steps."""
    from flexmas_env.core.simulator import NetworkSimulator

    e = parallel_env(frame_skip=3, init_deflection=0.05, init_angle=0.1)
    e.reset(seed=2)
    sc = e.scenario
    a = np.asarray(sc.graph.gauge)

    def rates(sim):
        sig = sim.signals[0]
        alpha2 = sig[:, 0] - a * sc.theta_d
        alpha1 = sig[:, 2] + alpha2  # l = 1
        return np.stack([alpha1**2, alpha2**2, sim.vibration_energy()[0]], axis=1)

    np.testing.assert_allclose(e.vibration_energy(), e.simulator.vibration_energy()[0], rtol=1e-9)
    # replay the same physics by hand on a twin simulator
    twin = NetworkSimulator(sc, e.n_segments, e.dt)
    twin.reset(np.array(e.simulator.z))
    prev = rates(twin)
    act = {n: np.array([0.3, -0.2, 1.0, 1.0], np.float32) for n in AGENTS}
    _, _, _, _, info = e.step(act)
    held = np.zeros((1, 6, 2))
    held[0, :, 0] = np.float64(np.float32(0.3)) * e.action_scale[:, 0]
    held[0, :, 1] = np.float64(np.float32(-0.2)) * e.action_scale[:, 1]
    expected = np.zeros((6, 3))
    for _ in range(3):
        twin.step(held)
        cur = rates(twin)
        expected += 0.5 * e.dt * (prev + cur)
        prev = cur
    np.testing.assert_array_equal(twin.z, e.simulator.z)
    for i, n in enumerate(AGENTS):
        got = [info[n]["cost_alpha1"], info[n]["cost_alpha2"], info[n]["cost_vibration"]]
        np.testing.assert_allclose(got, expected[i], rtol=1e-9)
        assert info[n]["cost_triggers"] == 2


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
    with pytest.raises(ValueError, match="manipulator_3") as err:
        e.step(acts)
    assert err.match(match)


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
