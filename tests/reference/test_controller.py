"""The control law (26)-(28) as pure functions; PaperETCController on flexmas_v0 (short runs)."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from flexmas_env.flexmas_v0 import parallel_env
from flexmas_env.network.scenario import paper_scenario
from flexmas_env.reference import (
    FAITHFUL_OPTIONS,
    OBSERVATION_INPUTS,
    PRACTICAL_OPTIONS,
    ControllerGains,
    ControllerOptions,
    PaperETCController,
    Trigger,
    barrier_gain,
    control_law,
    leaky_step,
    network_inputs,
    paper_gains,
    robust_term,
    sliding_variable,
)
from flexmas_env.reference.gains import rbf_features

SQRT = math.sqrt


# --------------------------------------------------------------------------------------
# pure functions
# --------------------------------------------------------------------------------------


def test_barrier_gain_symmetric_hand_values():
    h = np.array([25.0, 26.0])
    beta = np.array([[12.5, -13.0], [0.0, 0.0], [-12.5, 13.0]])
    blf = barrier_gain(beta, h, h)
    # sec^2(pi beta^2 / (2 h^2)): beta = h/2 gives sec^2(pi/8) on both sides
    sec2 = 1.0 / math.cos(math.pi / 8) ** 2
    np.testing.assert_allclose(blf, [[sec2, sec2], [1.0, 1.0], [sec2, sec2]], rtol=1e-15)


def test_barrier_gain_asymmetric_branch():
    h_lo = np.array([10.0, 4.0])
    h_hi = np.array([25.0, 26.0])
    beta = np.array([[5.0, 2.0], [-5.0, -2.0], [0.0, 0.0]])
    blf = barrier_gain(beta, h_lo, h_hi)
    # beta > 0 uses h_hi (q(beta) = 1), beta <= 0 uses h_lo (q = 0)
    expect = [
        [
            1 / math.cos(math.pi / 2 * (5 / 25) ** 2) ** 2,
            1 / math.cos(math.pi / 2 * (2 / 26) ** 2) ** 2,
        ],
        [1 / math.cos(math.pi / 8) ** 2, 1 / math.cos(math.pi / 8) ** 2],
        [1.0, 1.0],
    ]
    np.testing.assert_allclose(blf, expect, rtol=1e-14)
    # the same |beta| is penalized more on the tighter side
    assert np.all(blf[1] > blf[0])
    # it grows without bound towards each bound and stays finite beyond it (capped)
    near = barrier_gain(np.array([[-9.999, 26.0 * (1 - 1e-7)]]), h_lo, h_hi)
    assert np.all(near > 1e3)
    beyond = barrier_gain(np.array([[-11.0, 30.0]]), h_lo, h_hi)
    assert np.all(np.isfinite(beyond)) and np.all(beyond > 1e10)


def test_sliding_variable_and_robust_term():
    beta = np.array([[1.0, -2.0], [0.5, 0.25]])
    vel = np.array([[0.1, 0.2], [-1.0, 2.0]])
    mu = np.array([10.0, 20.0])
    nu = np.array([2.0, 2.0])
    np.testing.assert_allclose(
        sliding_variable(beta, vel, mu, nu), [[10.2, -19.6], [8.0, 9.0]], rtol=1e-15
    )
    s = np.array([[0.3, -0.3]])
    D = np.array([[2.0, 4.0]])
    np.testing.assert_allclose(robust_term(s, D, 0.1), [[2 * 0.3 / 0.4, -4 * 0.3 / 0.4]])
    # phi -> 0: the term becomes the relay D sign(s)
    np.testing.assert_allclose(robust_term(s, D, 0.0), [[2.0, -4.0]])


def test_control_law_hand_value():
    g = paper_gains(2, generic=True)
    beta = np.array([[1.0, 2.0], [-1.0, 0.0]])
    betad = np.array([[0.1, 0.2], [0.3, 0.4]])
    hbeta = np.array([[3.0, 4.0], [5.0, 6.0]])
    s = np.array([[0.5, -0.5], [1.0, 2.0]])
    blf = np.array([[1.1, 1.2], [1.3, 1.4]])
    nn = np.array([[0.01, 0.02], [0.03, 0.04]])
    rob = np.array([[0.5, 0.6], [0.7, 0.8]])
    v = control_law(beta, betad, hbeta, s, blf, nn, rob, g)
    # agent 1, input 1: k1 = 25, kappa1 = 7.5, kappabar1 = 30, nu = 2
    v11 = -(25 * 0.1 + 7.5 * 0.5 + 30 * 1.0 + 1.1 * 3.0 / 2 + 0.01 + 0.5)
    # agent 2, input 2: k2 = 4, kappa2 = 10, kappabar2 = 5
    v22 = -(4 * 0.4 + 10 * 2.0 + 5 * 0.0 + 1.4 * 6.0 / 2 + 0.04 + 0.8)
    assert v[0, 0] == pytest.approx(v11, rel=1e-15)
    assert v[1, 1] == pytest.approx(v22, rel=1e-15)


def test_leaky_step_is_the_exact_solution_and_stable():
    x0 = np.array([1.0, -2.0, 3.0])
    r = np.array([0.5, 0.0, 1e3])
    f = np.array([2.0, 1.0, 5.0])
    dt = 0.1
    x = leaky_step(x0, r, f, dt)
    exact = [
        math.exp(-0.05) * 1.0 + (1 - math.exp(-0.05)) / 0.5 * 2.0,
        -2.0 + dt * 1.0,  # no leakage: forward Euler is exact
        5.0 / 1e3 + (3.0 - 5.0 / 1e3) * math.exp(-100.0),  # stiff: no overshoot
    ]
    np.testing.assert_allclose(x, exact, rtol=1e-14)
    # tiny rates: no cancellation (E(z) -> 1)
    np.testing.assert_allclose(leaky_step(np.zeros(1), np.array([1e-14]), np.ones(1), 1e-3), 1e-3)


def test_network_inputs_layout():
    obs = {nm: np.full(2, float(k + 1)) for k, nm in enumerate(OBSERVATION_INPUTS)}
    v_prev = np.array([[7.0, 8.0], [9.0, 10.0]])
    X = network_inputs(obs, v_prev)
    assert X.shape == (2, 2, 5)
    idx = {nm: k + 1.0 for k, nm in enumerate(OBSERVATION_INPUTS)}
    np.testing.assert_array_equal(X[0, 0], [idx["xd_tip"], idx["x_tip"], idx["dy_tip"], 0.0, 7.0])
    np.testing.assert_array_equal(
        X[1, 1], [idx["thetad"], idx["theta"], idx["y_tip"], idx["ddy_root"], 10.0]
    )
    assert np.all(network_inputs(obs, v_prev, command_input=False)[:, :, 4] == 0.0)


# --------------------------------------------------------------------------------------
# the controller on the env
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def env():
    return parallel_env(horizon=0.2)


def raw_obs(env, obs):
    return np.stack([env.unscale_observation(obs[a]) for a in env.possible_agents])


def expected_v(env, ctl, obs, W, D, v_prev):
    """The command (26) from the pure functions, given the controller's state before the call."""
    raw = raw_obs(env, obs)
    col = {nm: raw[:, env.observation_names.index(nm)] for nm in OBSERVATION_INPUTS}
    g = ctl.gains
    beta = np.stack([col["beta1"], col["beta2"]], axis=1)
    betad = np.stack([col["betad1"], col["betad2"]], axis=1)
    hbeta = np.stack([col["hbeta1"], col["hbeta2"]], axis=1)
    vel = np.stack([col["xd_tip"], col["thetad"]], axis=1)
    t = float(col["time"][0])
    s = sliding_variable(beta, vel, g.mu, g.nu)
    blf = barrier_gain(beta, np.array(env.scenario.h_lo), np.array(env.scenario.h_hi))
    X = network_inputs(col, v_prev, ctl.options.network_command_input)
    Phi = np.stack([g.features(m + 1, X[:, m]) for m in range(2)], axis=1)
    nn = np.einsum("nmp,nmp->nm", W, Phi)
    rob = robust_term(s, D, g.phi(t))
    return control_law(beta, betad, hbeta, s, blf, nn, rob, g), s, Phi, t


def test_first_sample_hand_computed(env):
    ctl = PaperETCController(env)
    obs, _ = env.reset(seed=0)
    ctl.reset()
    act = ctl(obs)
    assert list(act) == env.possible_agents
    for a in act.values():
        assert a.dtype == np.float32 and a.shape == (4,)
        assert env.action_space("manipulator_1").contains(a)
    # the first sample transmits everything (t_1 = 0)
    assert np.all(np.array([a[2:] for a in act.values()]) == 1.0)
    np.testing.assert_array_equal(ctl.event_counts, 1)
    # all-zero state: beta1(0) = beta2(0) = Hbar alpha(0), alpha(0) = -a theta_d (l = 1)
    sc = paper_scenario()
    Hbar = np.asarray(sc.graph.Hbar)
    alpha = -0.5 * np.asarray(sc.graph.gauge)
    beta = Hbar @ alpha
    np.testing.assert_allclose(beta, [-3.5, -0.5, -0.5, 0.5, 0.5, 0.5], atol=1e-12)
    hb = Hbar @ beta
    g = paper_gains()
    v1 = np.empty(6)
    v2 = np.empty(6)
    for i in range(6):  # W = 0, Dhat = 0, betad = 0 at t = 0
        for m, (h, out) in enumerate(((25.0, v1), (26.0, v2))):
            s = g.mu[i] * beta[i]
            sec2 = 1.0 / math.cos(math.pi * beta[i] ** 2 / (2 * h * h)) ** 2
            out[i] = -(g.kappa[i, m] * s + g.kappabar[i, m] * beta[i] + sec2 * hb[i] / g.nu[i])
    v = ctl.continuous_command
    np.testing.assert_allclose(v[:, 0], v1, rtol=1e-6)  # float32 observations
    np.testing.assert_allclose(v[:, 1], v2, rtol=1e-6)
    assert v[0, 0] > 300  # several hundred: far beyond the command scale
    # the held command is the raw v; only the transmitted command is clipped
    np.testing.assert_array_equal(ctl.held_command, v)
    cmds = np.array([a[:2] for a in act.values()])
    np.testing.assert_allclose(cmds, np.clip(v / env.action_scale, -1, 1), rtol=1e-6)
    assert cmds[0, 0] == 1.0


def test_command_and_adaptive_laws_match_the_pure_functions(env):
    ctl = PaperETCController(env)
    obs, _ = env.reset(seed=0)
    ctl.reset()
    for _ in range(60):
        obs, *_ = env.step(ctl(obs))
    W, D, v_prev, held = ctl.weights, ctl.dhat, ctl.continuous_command, ctl.held_command
    v, s, Phi, t = expected_v(env, ctl, obs, W, D, v_prev)
    act = ctl(obs)
    np.testing.assert_allclose(ctl.continuous_command, v, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(ctl.last_s, s, rtol=1e-12, atol=1e-13)
    # held command: v where transmitted, the previous one elsewhere
    trig = np.array([a[2:] > 0 for a in act.values()])
    np.testing.assert_allclose(ctl.held_command, np.where(trig, v, held), rtol=1e-11, atol=1e-11)
    np.testing.assert_array_equal(ctl.held_command[~trig], held[~trig])
    # (27)-(28) over one sample with the forcing held
    g = ctl.gains
    T = env.sample_time
    varrho, phi = g.varrho(t), g.phi(t)
    W_exp = leaky_step(W, (g.sigma * varrho)[..., None], g.sigma[..., None] * s[..., None] * Phi, T)
    D_exp = leaky_step(D, g.varpi * varrho, g.varpi * s * s / (np.abs(s) + phi), T)
    np.testing.assert_allclose(ctl.weights, W_exp, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ctl.dhat, D_exp, rtol=1e-12, atol=1e-15)
    assert np.all(ctl.dhat >= 0)


class SpyTrigger(Trigger):
    """Transmits on odd samples only and records what it is given."""

    name = "spy"

    def __init__(self):
        super().__init__()
        self.calls = []

    def _step(self, e, s, vartheta, t, dt):
        self.calls.append((e.copy(), s.copy(), vartheta.copy(), t, dt))
        return np.full(e.shape, len(self.calls) % 2 == 1)

    def _advance(self, trig, e, s, vartheta, t, dt):
        self.calls.append((e.copy(), s.copy(), vartheta.copy(), t, dt))


def test_order_of_operations_with_a_spy_trigger(env):
    spy = SpyTrigger()
    ctl = PaperETCController(env, trigger=spy)
    obs, _ = env.reset(seed=0)
    ctl.reset()
    helds, vs = [], []
    for _ in range(6):
        held_before = ctl.held_command
        obs, *_ = env.step(ctl(obs))
        helds.append((held_before, ctl.held_command))
        vs.append(ctl.continuous_command)
    assert len(spy.calls) == 6
    for k, (e, s, vartheta, t, dt) in enumerate(spy.calls):
        before, after = helds[k]
        assert e.shape == (1, 6, 2)
        # e_k = vartheta_{k-1} - v_k with the pre-decision held command
        np.testing.assert_array_equal(vartheta[0], before)
        np.testing.assert_allclose(e[0], before - vs[k], rtol=0, atol=1e-12)
        assert t == pytest.approx(k * 1e-3, abs=1e-6) and dt == env.sample_time
        transmitted = k == 0 or (k % 2 == 0)  # first sample, then the spy's odd calls
        np.testing.assert_array_equal(after, vs[k] if transmitted else before)
    assert ctl.event_counts[0, 0] == 3


def test_reset_and_determinism(env):
    ctl = PaperETCController(env)

    def run():
        obs, _ = env.reset(seed=0)
        ctl.reset(seed=123)
        out = []
        for _ in range(40):
            act = ctl(obs)
            out.append(np.array(list(act.values())))
            obs, *_ = env.step(act)
        return np.array(out), ctl.event_counts.copy()

    a1, c1 = run()
    a2, c2 = run()
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(c1, c2)
    ctl.reset()
    np.testing.assert_array_equal(ctl.event_counts, 0)
    assert np.all(ctl.weights == 0) and np.all(ctl.dhat == 0) and np.all(ctl.held_command == 0)


def test_reads_only_the_observation_and_static_knowledge(env):
    """A stub with the env's static attributes (no simulator) gives the same actions."""
    stub = SimpleNamespace(
        possible_agents=list(env.possible_agents),
        observation_names=env.observation_names,
        observation_scale=env.observation_scale,
        action_scale=env.action_scale,
        sample_time=env.sample_time,
        scenario=SimpleNamespace(h_lo=env.scenario.h_lo, h_hi=env.scenario.h_hi),
    )
    a = PaperETCController(env)
    b = PaperETCController(stub)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        act_a, act_b = a(obs), b(obs)
        for name in act_a:
            np.testing.assert_array_equal(act_a[name], act_b[name])
        obs, *_ = env.step(act_a)


def test_output_bounds_come_from_the_scenario():
    assert not any(f.name in ("h_lo", "h_hi") for f in dataclasses.fields(ControllerGains))
    sc = dataclasses.replace(paper_scenario(), h_lo=(5.0, 4.0))
    e = parallel_env(scenario=sc, horizon=0.05, terminate_on_violation=False)
    ctl = PaperETCController(e)
    np.testing.assert_array_equal(ctl.h_lo, [5.0, 4.0])
    np.testing.assert_array_equal(ctl.h_hi, [25.0, 26.0])
    obs, _ = e.reset(seed=0)
    ctl(obs)
    W0 = np.zeros((6, 2, 7))
    v, *_ = expected_v(e, ctl, obs, W0, np.zeros((6, 2)), np.zeros((6, 2)))
    np.testing.assert_allclose(ctl.continuous_command, v, rtol=1e-12)
    # agent 1 has beta < 0 at t = 0: the tighter lower bound makes its barrier term larger
    e_sym = parallel_env(horizon=0.05)
    sym = PaperETCController(e_sym)
    obs_sym, _ = e_sym.reset(seed=0)
    sym(obs_sym)
    assert ctl.continuous_command[0, 0] > sym.continuous_command[0, 0]


def test_variants_and_options():
    e = parallel_env(horizon=0.05)
    assert PaperETCController(e).options == FAITHFUL_OPTIONS
    p = PaperETCController(e, variant="practical")
    assert p.options == PRACTICAL_OPTIONS and p.options.phi_floor > 0
    assert p.gains.phi(50.0) == p.options.phi_floor
    one = PaperETCController(e, network_command_input=False)
    assert one.options.changes() == {"network_command_input": False}
    assert PaperETCController(e, g_max=3.0).trigger.g_max == 3.0
    over = PaperETCController(e, variant="practical", phi_floor=0.0)
    assert over.options == FAITHFUL_OPTIONS
    with pytest.raises(ValueError, match="variant"):
        PaperETCController(e, variant="nope")
    with pytest.raises(ValueError, match="unknown option"):
        PaperETCController(e, phi_flor=0.1)
    with pytest.raises(ValueError, match="g_max"):
        PaperETCController(e, trigger="etc-43", g_max=3.0)
    with pytest.raises(ValueError, match="trigger"):
        PaperETCController(e, trigger="nope")
    with pytest.raises(ValueError):
        ControllerOptions(phi_floor=-1.0)
    for name in ("paper", "paper-alt", "etc-39", "etc-43", "time"):
        ctl = PaperETCController(e, trigger=name)
        assert ctl.trigger.name == name
        assert (ctl.trigger_internal is None) == (name in ("etc-43", "time"))


def test_network_command_input_option_and_feedback_gain(env):
    obs, _ = env.reset(seed=0)
    on = PaperETCController(env)
    off = PaperETCController(env, network_command_input=False)
    for _ in range(50):
        a_on = on(obs)
        off(obs)
        obs, *_ = env.step(a_on)
    assert np.all(off.network_command_gain() == 0)
    gain = on.network_command_gain()
    assert gain.shape == (6, 2) and np.all(np.isfinite(gain))
    # finite-difference check of the gain at the last network input
    g = on.gains
    X = on._Xs[:, :, None, :] * 1.0  # scaled inputs of the last call
    S = np.stack(g.rbf_scales)
    Xp = np.array(X[:, :, 0, :] * S)
    h = 1e-4
    num = np.zeros((6, 2))
    for sign in (1, -1):
        Xq = Xp.copy()
        Xq[:, :, 4] += sign * h
        Phi = np.stack(
            [
                rbf_features(Xq[:, m], g.rbf_centres[m], g.rbf_widths[m], g.rbf_scales[m])
                for m in range(2)
            ],
            axis=1,
        )
        num += sign * np.einsum("nmp,nmp->nm", on.weights, Phi)
    np.testing.assert_allclose(gain, np.abs(num / (2 * h)), rtol=1e-5, atol=1e-12)


def test_commands_beyond_the_scale_are_clipped_only_on_transmission(env):
    ctl = PaperETCController(env)
    obs, _ = env.reset(seed=0)
    act = ctl(obs)
    raw = ctl.held_command
    assert np.any(np.abs(raw) > env.action_scale)
    cmd = np.array([a[:2] for a in act.values()])
    assert np.all(np.abs(cmd) <= 1.0)
    big = np.abs(raw) > env.action_scale
    np.testing.assert_array_equal(np.abs(cmd[big]), 1.0)
