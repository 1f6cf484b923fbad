"""The PettingZoo environment ``flexmas_v0``: the API tests, the defaults, the contract of
its observations, actions, infos and rewards (its episodes: ``test_parallel_episodes.py``)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test
from pettingzoo.test.state_test import state_test

from flexmas_env import flexmas_v0
from flexmas_env.core.engine import INFO_KEYS as ENGINE_INFO_KEYS
from flexmas_env.core.observations import BOUNDARY_NAMES
from flexmas_env.core.reward import REWARD_TERMS, RewardWeights
from flexmas_env.envs.parallel import ENV_ID
from flexmas_env.flexmas_v0 import env, parallel_env, raw_env
from flexmas_env.network.scenario import paper_scenario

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


# ---------------------------------------------------------------- the array interface
def _arrays_of_infos(infos):
    """The per-agent info dicts stacked as the arrays of ``reset_arrays``/``step_arrays``."""
    out = {}
    for key in INFO_KEYS:
        rows = [infos[a][key] for a in AGENTS]
        if key in ("termination_reason", "observation_clipped"):
            assert len(set(rows)) == 1, key  # one value per copy, in every agent's dict
            out[key] = np.array([rows[0]])
        elif key == "termination_agents":
            assert all(r == rows[0] for r in rows)
            out[key] = np.array([rows[0]])
        else:
            out[key] = np.array([rows])
    return out


def assert_infos_equal(dict_infos, arrays):
    expected = _arrays_of_infos(dict_infos)
    assert set(arrays) == set(expected)
    for key, want in expected.items():
        got = arrays[key]
        assert got.shape == want.shape, key
        np.testing.assert_array_equal(got, want.astype(got.dtype), err_msg=key)


def test_the_array_interface_is_the_dict_api_on_arrays():
    """reset_arrays/step_arrays on one env, reset/step on a twin: the same numbers, bit for
    bit, through a termination (tight bounds, pushing actions)."""
    import dataclasses

    sc = dataclasses.replace(paper_scenario(), h_lo=(4.0, 4.0), h_hi=(4.0, 4.0))
    kw = dict(scenario=sc, max_cycles=100, frame_skip=3, init_angle=0.2, param_spread=5.0)
    a_env, d_env = parallel_env(**kw), parallel_env(**kw)
    obs_a, info_a = a_env.reset_arrays(seed=11)
    obs_d, info_d = d_env.reset(seed=11)
    assert obs_a.shape == (1, 6, len(a_env.observation_names)) and obs_a.dtype == np.float32
    np.testing.assert_array_equal(obs_a[0], np.stack([obs_d[a] for a in AGENTS]))
    assert_infos_equal(info_d, info_a)
    assert a_env.agents == d_env.agents == AGENTS
    rng = np.random.default_rng(0)
    for k in range(100):
        A = (1.5 * rng.uniform(-1.0, 1.0, size=(1, 6, 4))).astype(np.float32)
        A[..., :2] = np.abs(A[..., :2])  # pushing one way: beta leaves its bounds
        obs_a, rew_a, term_a, trunc_a, info_a = a_env.step_arrays(A)
        obs_d, rew_d, term_d, trunc_d, info_d = d_env.step(dict(zip(AGENTS, A[0], strict=True)))
        assert rew_a.shape == (1, 6) and term_a.shape == trunc_a.shape == (1,)
        np.testing.assert_array_equal(obs_a[0], np.stack([obs_d[a] for a in AGENTS]))
        np.testing.assert_array_equal(rew_a[0], [rew_d[a] for a in AGENTS])
        assert bool(term_a[0]) == term_d[AGENTS[0]] and bool(trunc_a[0]) == trunc_d[AGENTS[0]]
        assert_infos_equal(info_d, info_a)
        assert a_env.agents == d_env.agents
        if not d_env.agents:
            break
    assert term_a[0] and k < 99  # ended early: a constraint violation
    assert a_env.termination_message == d_env.termination_message is not None
    np.testing.assert_array_equal(a_env.trigger_counts, d_env.trigger_counts)
    with pytest.raises(RuntimeError, match="step_arrays\\(\\) called with no live agents"):
        a_env.step_arrays(A)


def test_the_array_interface_refuses_as_the_dict_api_does():
    e = parallel_env(horizon=0.01)
    e.reset_arrays(seed=0)
    before = e.simulator.z.copy()
    A = np.zeros((1, 6, 4), np.float32)
    A[0, 2, 1] = np.nan
    with pytest.raises(ValueError, match=r"^flexmas_v0: manipulator_3: action must be finite"):
        e.step_arrays(A)
    with pytest.raises(ValueError, match=r"shape \(1, 6, 4\)"):
        e.step_arrays(np.zeros((6, 4)))
    with pytest.raises(ValueError, match="options must be a dict"):
        e.reset_arrays(seed=0, options=3)
    np.testing.assert_array_equal(e.simulator.z, before)  # nothing changed
    assert e.engine.cycles[0] == 0
    _, _, _, _, info = e.step_arrays(np.ones((1, 6, 4)))
    assert info["triggered"].all()
    info["triggered"][...] = False  # the caller's array, not the engine's
    assert e.engine.last_triggered.all()


def test_large_finite_actions_are_clipped_not_refused():
    """Finite float32 actions whose sum overflows are clipped like any finite action."""
    big, one = parallel_env(horizon=0.01), parallel_env(horizon=0.01)
    big.reset(seed=0)
    one.reset(seed=0)
    huge = np.array([3e38, -3e38, 1.0, 1.0], dtype=np.float32)
    _, _, _, _, info = big.step(dict.fromkeys(AGENTS, huge))
    _, _, _, _, ref = one.step(dict.fromkeys(AGENTS, np.array([1, -1, 1, 1], np.float32)))
    for a in AGENTS:
        assert info[a]["command"] == ref[a]["command"]
