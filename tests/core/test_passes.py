"""The compiled passes of the step (flexmas_env/core/passes.py, observation_pass.py,
score_pass.py, flexmas_env/physics/pointwise.py) against their formulas."""

from __future__ import annotations

import numpy as np
import pytest

import flexmas_env
from flexmas_env.core import observation_pass as KO
from flexmas_env.core import passes as K
from flexmas_env.core import score_pass as KS
from flexmas_env.core.formulas import weighted_reward
from flexmas_env.core.operands import RateBuffers, ScoreConstants
from flexmas_env.network.scenario import paper_scenario
from flexmas_env.physics import pointwise as KM
from flexmas_env.physics.beam import discretize


def test_backlash_is_the_hysteresis_formula_and_keeps_nans():
    rng = np.random.default_rng(0)
    for _ in range(200):
        tau, v = rng.normal(scale=5.0, size=2)
        p, br, bl = 1.2, 0.3, -0.2
        ul, ur = -4.0, 5.0
        t, u = KM.backlash(tau, v, p, br, bl, ul, ur)
        expect_t = min(max(tau, p * (v - br)), p * (v - bl))
        assert t == expect_t
        assert u == min(max(expect_t, ul), ur)
    t, u = KM.backlash(np.nan, 1.0, 1.0, 0.1, -0.1, -1.0, 1.0)
    assert np.isnan(t) and np.isnan(u)  # NaN propagates like np.maximum, never hidden


def test_band_quad_equals_the_dense_quadratic_form_of_beam_stiffness():
    p = paper_scenario().manipulators[0]
    for n in (4, 20, 60):
        Kmat = discretize(p, n).K
        band = KM.to_band(Kmat[None, None])
        rng = np.random.default_rng(n)
        x = rng.normal(size=(1, 1, n + 1))
        got = KM.band_quad(x, 0, 0, n + 1, band, 0)
        want = x[0, 0] @ Kmat @ x[0, 0]
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12 * np.abs(Kmat).max())


def test_band_quad_general_width_and_to_band_checks():
    rng = np.random.default_rng(1)
    m = 9
    A = np.zeros((m, m))
    for k in range(5):  # bandwidth 4: the general loop
        d = rng.normal(size=m - k)
        A += np.diag(d, k) + (np.diag(d, -k) if k else 0)
    band = KM.to_band(A[None, None])
    assert band.shape == (1, 1, m, 5)
    x = rng.normal(size=(1, 1, m))
    assert KM.band_quad(x, 0, 0, m, band, 0) == pytest.approx(x[0, 0] @ A @ x[0, 0], rel=1e-12)
    with pytest.raises(ValueError, match="symmetric"):
        KM.to_band(np.triu(np.ones((3, 3))))


def test_the_check_finds_the_first_non_finite_action_and_the_hold_clips_and_triggers():
    B, N = 3, 3
    held = np.ones((B, N, 2))
    last = np.zeros((B, N, 2))
    counts = np.zeros((B, N, 2), dtype=np.int64)
    trig = np.zeros((B, N, 2), dtype=bool)
    ntrig = np.zeros((B, N), dtype=np.int64)
    A = np.full((B, N, 4), 0.5)
    A[1, 2, 3] = np.inf
    A[2, 0, 0] = np.nan
    assert K.check_actions(A) == 1 * N + 2  # the first one, in (copy, agent) order
    A[1, 2, 3] = 3.0  # finite: a flag > 0
    assert K.check_actions(A) == 2 * N + 0
    A[2, 0, 0] = -7.0  # finite: clipped to -1
    assert K.check_actions(A) == -1
    assert K.check_actions(np.zeros((B, N, 4), dtype=np.int64)) == -1
    A[0, 1, 2] = 0.0  # no trigger of input 1 of copy 0, agent 1
    scale = np.full((N, 2), 10.0)
    steps = np.array([100, 200, 300])
    K.hold_actions(A, scale, steps, 1e-3, held, last, counts, trig, ntrig, 1, 3)
    assert np.all(held[0] == 1.0) and not counts[0].any() and not trig[0].any()  # outside
    assert np.all(held[1] == 5.0) and held[2, 0, 0] == -10.0 and np.all(counts[1:] == 1)
    assert np.all(ntrig[1:] == 2) and np.all(last[2] == 300 * 1e-3)
    K.hold_actions(A, scale, steps, 1e-3, held, last, counts, trig, ntrig, 0, 1)
    assert held[0, 1].tolist() == [1.0, 5.0] and trig[0, 1].tolist() == [False, True]
    assert ntrig[0].tolist() == [2, 1, 2] and last[0, 1].tolist() == [0.0, 0.1]


def test_the_end_of_step_pass_equals_its_three_parts():
    """:func:`passes.finish` is :func:`cost_rates` and :func:`observe` fused (the same
    values, bit for bit) with the scores of their formulas (NumPy and flexmas_env.core.reward)."""
    B, N = 5, 6
    env = flexmas_env.vector_env(B, init_angle=0.2, init_deflection=0.01)
    env.reset_arrays(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        env.step_arrays(rng.uniform(-1, 1, (B, N, 4)))
    eng, sim = env.engine, env.engine.sim
    ops = tuple(sim.vibration_operands())
    ntrig = rng.integers(0, 3, size=(B, N))
    D = eng.n_obs
    score = ScoreConstants(*eng._score)

    def outputs():
        return {
            "obs": np.empty((B, N, D), np.float32),
            "alpha": np.empty((B, N, 2)),
            "beta": np.empty((B, N, 2)),
            "costs": np.empty((B, N, 4)),
            "rewards": np.empty((B, N)),
            "margin": np.empty((B, N, 2)),
            "viol": np.empty((B, N, 2), bool),
            "ok": np.empty(B, bool),
            "acc": np.ones((N, B, 3)),
            "rate": np.empty((N, B, 3)),
            "pot": np.empty((N, B)),
            "kin": np.empty((N, B)),
        }

    a, s = outputs(), outputs()
    cycles = np.zeros(B, dtype=np.int64)
    flags = K.finish(
        sim.rows,
        ntrig,
        eng._rate_consts,
        eng._obs_consts,
        ops,
        tuple(RateBuffers(a["acc"], a["rate"], a["pot"], a["kin"])),
        a["acc"],
        eng._episode,
        eng._score,
        (a["obs"], np.empty((0, N, D)), a["alpha"], a["beta"], a["ok"]),
        (a["costs"], a["rewards"], a["margin"], a["viol"]),
        cycles,
        0,
        B,
    )
    work = RateBuffers(s["acc"], s["rate"], s["pot"], s["kin"])
    K.cost_rates(sim.rows, eng._rate_consts, ops, tuple(work), s["acc"], False, 0, B)
    observed = (s["obs"], np.empty((0, N, D)), s["alpha"], s["beta"], s["ok"])
    KO.observe(sim.rows, eng._obs_consts, eng._episode, observed)
    # the scores against their formulas: costs min(integral, bound) with the trigger count,
    # rewards -(costs . weights) (flexmas_env.core.reward), margins (8), the state check
    KS.states_inside(sim.rows, eng._score, s["pot"], s["kin"], s["ok"])
    s["costs"][..., :3] = np.fmin(0.5 * eng.dt * s["acc"].transpose(1, 0, 2), eng.cost_bounds)
    s["costs"][..., 3] = ntrig
    s["rewards"] = weighted_reward(s["costs"], score.weights)
    s["margin"] = np.minimum(eng.h_hi - s["beta"], s["beta"] + eng.h_lo)
    s["viol"] = s["margin"] <= 0.0
    for key in a:
        if key in ("rewards",):  # a sum of four products: to rounding
            np.testing.assert_allclose(a[key], s[key], rtol=1e-15, atol=0, err_msg=key)
        else:
            np.testing.assert_array_equal(a[key], s[key], err_msg=key)
    assert np.all(cycles == 1)
    assert flags == int(not a["ok"].all()) | (2 * int(a["viol"].any()))


def test_a_copys_observations_do_not_depend_on_the_batch():
    """Per copy the passes do the same arithmetic whatever B: the observation of the
    same state is bit-identical in a batch of 1 and of 7 (the physics' BLAS product is
    what may differ between layouts, not the passes)."""
    big = flexmas_env.vector_env(7, init_angle=0.2, init_deflection=0.01)
    one = flexmas_env.vector_env(1, init_angle=0.2, init_deflection=0.01)
    big.reset_arrays(seed=[5, 6, 7, 8, 9, 10, 11])
    one.reset_arrays(seed=[8])
    rng = np.random.default_rng(3)
    for _ in range(20):
        big.step_arrays(rng.uniform(-1, 1, (7, 6, 4)))
    # put copy 3's state and protocol memory into the single env
    one.engine.sim.rows[:, 0] = big.engine.sim.rows[:, 3]
    one.engine.sim._k[0] = big.engine.sim._k[3]
    one.engine.held[0] = big.engine.held[3]
    one.engine.last_trigger[0] = big.engine.last_trigger[3]
    np.testing.assert_array_equal(one.engine._observe()[0], big.engine._observe()[3])
    pb, kb = big.engine.sim.vibration_energy_parts_nb()
    p1, k1 = one.engine.sim.vibration_energy_parts_nb()
    assert p1[:, 0].tolist() == pb[:, 3].tolist() and k1[:, 0].tolist() == kb[:, 3].tolist()
