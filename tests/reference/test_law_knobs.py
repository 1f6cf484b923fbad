"""The command law's knobs (``k_scale``, ``kappa_scale``, ``phi_floor``): bounds, bit for bit
at their defaults, the formula they change, the plain-data round trip, and the stored
co-design (:data:`flexmas_env.reference.gains.CODESIGN`) inside the declared bounds."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from flexmas_env.flexmas_v0 import parallel_env
from flexmas_env.reference.controller import PaperETCController
from flexmas_env.reference.formulas import (
    barrier_gain,
    control_law,
    network_inputs,
    robust_term,
    sliding_variable,
)
from flexmas_env.reference.gains import (
    CODESIGN,
    TUNED_SEND_ON_DELTA,
    codesign_send_on_delta_params,
    paper_gains,
)
from flexmas_env.reference.interface import (
    CODESIGN_OPTIONS,
    FAITHFUL_OPTIONS,
    LAW_KNOBS,
    OBSERVATION_INPUTS,
    PRACTICAL_OPTIONS,
    ControllerOptions,
)
from flexmas_env.reference.law import CommandLaw, _linear_maps

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def env():
    return parallel_env(horizon=0.5)


# ------------------------------------------------------------------ bounds
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("k_scale", 0.05),
        ("k_scale", (1.0, 4.5)),
        ("k_scale", np.full((6, 2), 0.0)),
        ("k_scale", (np.nan, 1.0)),
        ("kappa_scale", (0.09, 1.0)),
        ("kappa_scale", np.full((6, 2), 5.0)),
        ("phi_floor", -0.1),
        ("phi_floor", 10.5),
    ],
)
def test_a_knob_out_of_its_bounds_is_refused_in_one_line(field, value):
    knob = LAW_KNOBS[field]
    with pytest.raises(ValueError) as info:
        ControllerOptions(**{field: value})
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{field} must be")
    assert knob.allowed in msg and re.search(r"\[[0-9.]+, [0-9.]+\]", knob.allowed)


def test_the_bounds_are_inclusive_and_the_knobs_documented():
    for name, knob in LAW_KNOBS.items():
        for v in (knob.low, knob.high):
            assert getattr(ControllerOptions(**{name: v}), name) in (v, (v, v))
        assert "not from the paper" in knob.source and "tune_codesign.py" in knob.source
    assert set(LAW_KNOBS) == {"k_scale", "kappa_scale", "phi_floor"}


def test_gain_scale_shapes():
    assert ControllerOptions(k_scale=0.5).k_scale == (0.5, 0.5)
    assert ControllerOptions(k_scale=[0.5, 2]).k_scale == (0.5, 2.0)
    assert ControllerOptions(k_scale=np.ones((6, 2))) == FAITHFUL_OPTIONS  # equal rows: a pair
    per = np.linspace(0.5, 1.6, 12).reshape(6, 2)
    assert ControllerOptions(k_scale=per).k_scale == tuple(map(tuple, per.tolist()))
    with pytest.raises(ValueError, match=r"k_scale must be a scalar or have shape"):
        ControllerOptions(k_scale=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="kappa_scale must be an array of real numbers"):
        ControllerOptions(kappa_scale="1")
    hash(ControllerOptions(k_scale=per))  # hashable: a frozen value


def test_a_per_agent_scale_for_another_n_is_refused(env):
    with pytest.raises(ValueError, match=r"k_scale is for 3 agents, the gains for 6"):
        CommandLaw(env, k_scale=np.linspace(0.5, 1.0, 6).reshape(3, 2))


# ------------------------------------------------------------- bit for bit
def test_scale_one_is_the_paper_law_bit_for_bit(env):
    """Scales of 1 leave every gain, the law's linear map and the actions unchanged."""
    g = paper_gains(6)
    for opts in (FAITHFUL_OPTIONS, PRACTICAL_OPTIONS):
        law = CommandLaw(env, options=opts)
        np.testing.assert_array_equal(law.gains.k, g.k)
        np.testing.assert_array_equal(law.gains.kappa, g.kappa)
        p = {nm: env.observation_names.index(nm) for nm in OBSERVATION_INPUTS}
        ref = _linear_maps(g, p, 6, len(env.observation_names))
        assert np.array_equal(law._Mlin, ref)  # every float of the map the kernels use
    obs, _ = env.reset(seed=3)
    a = PaperETCController(env, variant="practical")
    b = PaperETCController(
        env, trigger="paper", options=ControllerOptions(phi_floor=0.01, k_scale=np.ones((6, 2)))
    )
    for _ in range(200):
        act_a, act_b = a(obs), b(obs)
        for agent in env.possible_agents:
            assert np.array_equal(act_a[agent], act_b[agent])
        obs, *_ = env.step(act_a)
    np.testing.assert_array_equal(a.continuous_command, b.continuous_command)


# ------------------------------------------------------------- the formula
def _raw(env, obs):
    return np.stack([env.unscale_observation(obs[a]) for a in env.possible_agents])


def _formula_v(env, gains, opts, obs, W, D, v_prev):
    """(26) from :mod:`flexmas_env.reference.formulas` with ``gains`` (built by hand)."""
    raw = _raw(env, obs)
    col = {nm: raw[:, env.observation_names.index(nm)] for nm in OBSERVATION_INPUTS}
    beta = np.stack([col["beta1"], col["beta2"]], axis=1)
    betad = np.stack([col["betad1"], col["betad2"]], axis=1)
    hbeta = np.stack([col["hbeta1"], col["hbeta2"]], axis=1)
    vel = np.stack([col["xd_tip"], col["thetad"]], axis=1)
    s = sliding_variable(beta, vel, gains.mu, gains.nu)
    blf = barrier_gain(beta, np.array(env.scenario.h_lo), np.array(env.scenario.h_hi))
    X = network_inputs(col, v_prev, opts.network_command_input)
    Phi = np.stack([gains.features(m + 1, X[:, m]) for m in range(2)], axis=1)
    nn = np.einsum("nmp,nmp->nm", W, Phi)
    rob = robust_term(s, D, gains.phi(float(col["time"][0])))
    return control_law(beta, betad, hbeta, s, blf, nn, rob, gains)


@pytest.mark.parametrize(
    ("k_scale", "kappa_scale"),
    [((0.35, 0.5), (1.0, 1.0)), ((1.0, 1.0), (1.3, 0.8)), ("per agent", (0.7, 1.2))],
)
def test_a_scale_changes_the_command_as_the_formula_says(env, k_scale, kappa_scale):
    if k_scale == "per agent":
        k_scale = np.linspace(0.3, 1.4, 12).reshape(6, 2)
    opts = ControllerOptions(phi_floor=0.3, k_scale=k_scale, kappa_scale=kappa_scale)
    ctl = PaperETCController(env, trigger="send-on-delta", options=opts)
    base = PaperETCController(env, trigger="send-on-delta", variant="practical", phi_floor=0.3)
    g0 = paper_gains(6)
    by_hand = g0.replace(
        k=g0.k * np.asarray(k_scale), kappa=g0.kappa * np.asarray(kappa_scale), phi_floor=0.3
    )
    np.testing.assert_array_equal(ctl.gains.k, by_hand.k)
    np.testing.assert_array_equal(ctl.gains.kappa, by_hand.kappa)
    obs, _ = env.reset(seed=1)
    differs = 0
    for _ in range(120):
        W, D, v_prev = ctl.weights, ctl.dhat, ctl.continuous_command
        v = _formula_v(env, by_hand, opts, obs, W, D, v_prev)
        act = ctl(obs)
        base(obs)  # the unscaled law on the same observation
        np.testing.assert_allclose(ctl.continuous_command, v, rtol=1e-10, atol=1e-10)
        differs += int(not np.allclose(ctl.continuous_command, base.continuous_command))
        obs, *_ = env.step(act)
    assert differs > 100  # the scale is in force on (nearly) every sample


# ------------------------------------------------------------- reachability
def test_options_reach_the_law_from_the_controller(env):
    ctl = PaperETCController(env, trigger="send-on-delta", options=CODESIGN_OPTIONS)
    assert ctl.options == ctl.law.options == CODESIGN_OPTIONS
    np.testing.assert_array_equal(ctl.gains.k, paper_gains(6).k * np.array(CODESIGN.k_scale))
    over = PaperETCController(env, options=CODESIGN_OPTIONS, k_scale=0.5)
    assert over.options.k_scale == (0.5, 0.5) and over.options.phi_floor == CODESIGN.phi_floor
    with pytest.raises(TypeError, match="ControllerOptions"):
        PaperETCController(env, options={"k_scale": 0.5})


def test_options_round_trip_through_plain_data():
    per = np.linspace(0.5, 1.6, 12).reshape(6, 2)
    for opts in (
        FAITHFUL_OPTIONS,
        PRACTICAL_OPTIONS,
        CODESIGN_OPTIONS,
        ControllerOptions(k_scale=per, kappa_scale=(0.8, 1.2), g_max=2.0),
    ):
        data = json.loads(json.dumps(opts.to_dict()))
        assert ControllerOptions.from_dict(data) == opts
    assert ControllerOptions.from_dict({"k_scale": [0.35, 0.35]}).changes() == {
        "k_scale": (0.35, 0.35)
    }
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['k_scal'\]"):
        ControllerOptions.from_dict({"k_scal": 1.0})


# ------------------------------------------------------------- the co-design
def test_the_stored_codesign_is_inside_the_declared_bounds():
    for name in LAW_KNOBS:
        value = np.asarray(getattr(CODESIGN, name))
        assert LAW_KNOBS[name].inside(value), (name, value)
    assert CODESIGN_OPTIONS.k_scale == CODESIGN.k_scale
    assert CODESIGN_OPTIONS.kappa_scale == CODESIGN.kappa_scale
    assert CODESIGN_OPTIONS.phi_floor == CODESIGN.phi_floor
    f = CODESIGN.threshold_factor
    np.testing.assert_allclose(CODESIGN.c, np.multiply(f, TUNED_SEND_ON_DELTA["c"]), rtol=1e-6)
    np.testing.assert_allclose(CODESIGN.r, np.multiply(f, TUNED_SEND_ON_DELTA["r"]), rtol=1e-6)
    p = codesign_send_on_delta_params(6)
    np.testing.assert_array_equal(p.c, np.broadcast_to(CODESIGN.c, (6, 2)))


def test_the_stored_codesign_is_the_sweeps_winner():
    doc = json.loads((ROOT / "results" / "tuning" / "codesign.json").read_text())
    win = doc["codesign"]
    assert doc["seeds"][0] >= 100000  # training seeds only
    assert tuple(win["k_scale"]) == CODESIGN.k_scale
    assert tuple(win["kappa_scale"]) == CODESIGN.kappa_scale
    assert win["phi_floor"] == CODESIGN.phi_floor
    assert win["threshold_factor"] == CODESIGN.threshold_factor
    assert tuple(win["c"]) == CODESIGN.c and tuple(win["r"]) == CODESIGN.r
    ref = doc["reference"]
    for key in ("iae_alpha1", "iae_alpha2", "deflection"):
        assert win[key] <= doc["slack"] * ref[key]
    assert win["violations"] == 0
    ok = [
        r
        for r in doc["candidates"]
        if r["violations"] == 0
        and all(r[k] <= doc["slack"] * ref[k] for k in ("iae_alpha1", "iae_alpha2", "deflection"))
    ]
    assert win["events"] == min(r["events"] for r in ok)


# --------------------------------------------------------------------------------------
# per-copy knobs (CommandLaw.set_copy_knobs, the schedule mode's)
# --------------------------------------------------------------------------------------


def _law_run(law: CommandLaw, seed: int = 4, steps: int = 30) -> np.ndarray:
    """The law's v on the zero-command closed loop of a 2-copy vector env."""
    import flexmas_env

    venv = flexmas_env.vector_env(2, init_angle=0.2, param_spread=10.0, max_cycles=200)
    obs, _ = venv.reset_arrays(seed=seed)
    out = []
    act = np.zeros((2, venv.n_agents, 4), dtype=np.float32)
    act[..., 2:] = 1.0
    for _ in range(steps):
        v, _ = law(obs)
        law.advance()
        out.append(v)
        act[..., :2] = np.clip(v / np.asarray(venv.action_scale), -1, 1)
        obs, *_ = venv.step_arrays(act)
    return np.array(out)


def test_per_copy_knobs_equal_laws_with_those_knobs_bit_for_bit():
    """A copy with k = gains.k * s and its own phi_floor computes what a law with
    k_scale = s and that phi_floor computes; a copy at the law's own values, the law's."""
    import flexmas_env
    from flexmas_env.reference.interface import InterfaceSpec

    spec = InterfaceSpec.from_env(flexmas_env.vector_env(1))
    base = CommandLaw(spec, options=CODESIGN_OPTIONS)
    other = CommandLaw(spec, options=ControllerOptions(k_scale=(0.6, 0.15), phi_floor=0.2))
    ref_law = CommandLaw(spec, options=CODESIGN_OPTIONS)
    ref_law.reset(2)
    other.reset(2)
    ref0 = _law_run(ref_law)
    ref1 = _law_run(other)
    law = CommandLaw(spec, options=CODESIGN_OPTIONS)
    law.reset(2)
    kp = paper_gains(law.n_agents, generic=True).k
    k = np.stack([base.gains.k, kp * np.array([0.6, 0.15])])
    law.set_copy_knobs(k, np.array([[CODESIGN.phi_floor] * 6, [0.2] * 6]))
    got = _law_run(law)
    np.testing.assert_array_equal(got[:, 0], ref0[:, 0])
    np.testing.assert_array_equal(got[:, 1], ref1[:, 1])
    assert np.any(ref0[:, 1] != ref1[:, 1])
    with pytest.raises(ValueError, match="k must be"):
        law.set_copy_knobs(k=np.zeros((2, 6, 2)))
    with pytest.raises(ValueError, match="phi_floor must be"):
        law.set_copy_knobs(phi_floor=np.full((2, 6), 11.0))
    law.reset(2)  # a new batch: the law's own knobs again
    np.testing.assert_array_equal(_law_run(law), ref0)
