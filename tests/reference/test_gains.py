"""Gains, trigger parameter sets, RBF design and the paper's printed numbers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmas_env.reference.gains import (
    RBF_INPUT_NAMES,
    ControllerGains,
    Etc39Params,
    Etc43Params,
    PaperDynamicETCParams,
    default_rbf,
    paper_alt_trigger_params,
    paper_etc39_params,
    paper_etc43_params,
    paper_gains,
    paper_trigger_params,
    rbf_features,
)
from flexmas_env.reference.paper_numbers import (
    PAPER_EVENT_COUNTS,
    PAPER_MAX_RATES,
    PAPER_N_SAMPLES,
    PAPER_TABLE1,
    PAPER_THEOREM_NUMBERS,
)

# --------------------------------------------------------------------------------------
# controller gains: docs/model.md section 5
# --------------------------------------------------------------------------------------


def test_paper_gains_values_and_shapes():
    g = paper_gains()
    assert g.n_agents == 6
    for name in ("k", "kappa", "kappabar", "sigma", "varpi"):
        assert getattr(g, name).shape == (6, 2), name
    for name in ("mu", "nu"):
        assert getattr(g, name).shape == (6,), name
    np.testing.assert_array_equal(g.k1, [25, 100, 100, 100, 100, 100])
    np.testing.assert_array_equal(g.k2, [2, 4, 4, 4, 4, 4])
    np.testing.assert_array_equal(g.kappa[:, 0], [7.5, 30, 30, 30, 30, 30])
    np.testing.assert_array_equal(g.kappa[:, 1], [5, 10, 10, 10, 10, 10])
    np.testing.assert_array_equal(g.kappabar[:, 0], 30.0)
    np.testing.assert_array_equal(g.kappabar[:, 1], 5.0)
    np.testing.assert_array_equal(g.mu, [10, 20, 20, 20, 20, 20])
    np.testing.assert_array_equal(g.nu, 2.0)
    np.testing.assert_array_equal(g.sigma[:, 0], 1.0)
    np.testing.assert_array_equal(g.sigma[:, 1], 2.0)
    np.testing.assert_array_equal(g.varpi[:, 0], 5.0)
    np.testing.assert_array_equal(g.varpi[:, 1], 0.1)
    # the output bounds (8) live in the scenario only, not in the gains
    assert not hasattr(g, "h_lo") and not hasattr(g, "h_hi")
    assert g.decay_rate == 1.0 and g.phi_floor == 0.0 and g.varrho_floor == 0.0


def test_varrho_phi_are_exp_minus_t_and_floor():
    g = paper_gains()
    for t in (0.0, 0.5, 3.0, 40.0):
        assert g.varrho(t) == pytest.approx(np.exp(-t), rel=1e-15)
        assert g.phi(t) == pytest.approx(np.exp(-t), rel=1e-15)
    gp = g.replace(phi_floor=0.01, varrho_floor=0.001)
    assert gp.phi(0.0) == 1.0
    assert gp.phi(10.0) == 0.01
    assert gp.varrho(10.0) == 0.001
    assert gp.phi(1.0) == pytest.approx(np.exp(-1.0))


def test_paper_gains_other_n_requires_generic_rule():
    with pytest.raises(ValueError, match="generic"):
        paper_gains(4)
    with pytest.raises(ValueError):
        paper_gains(0, generic=True)
    g3 = paper_gains(3, generic=True)
    assert g3.n_agents == 3
    np.testing.assert_array_equal(g3.k1, [25, 100, 100])
    np.testing.assert_array_equal(g3.mu, [10, 20, 20])
    g9 = paper_gains(9, generic=True)
    np.testing.assert_array_equal(g9.kappa[1:], np.broadcast_to(g9.kappa[1], (8, 2)))
    g6 = paper_gains(6, generic=True)
    for f in ("k", "kappa", "kappabar", "mu", "nu", "sigma", "varpi"):
        np.testing.assert_array_equal(getattr(g6, f), getattr(paper_gains(), f))
    assert paper_gains(1, generic=True).k.tolist() == [[25.0, 2.0]]


def test_gains_are_immutable():
    g = paper_gains()
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.mu = np.ones(6)  # type: ignore[misc]
    with pytest.raises(ValueError):
        g.k[0, 0] = 1.0
    with pytest.raises(ValueError):
        g.rbf_centres[0][0, 0] = 1.0


def test_gains_validation():
    g = paper_gains()
    with pytest.raises(ValueError, match="mu"):
        g.replace(mu=-1.0)
    with pytest.raises(ValueError, match="kappa"):
        g.replace(kappa=np.ones((5, 2)))
    with pytest.raises(ValueError, match="k must"):
        g.replace(k=np.ones(6))
    with pytest.raises(ValueError, match="decay_rate"):
        g.replace(decay_rate=0.0)
    with pytest.raises(ValueError, match="phi_floor"):
        g.replace(phi_floor=-0.1)
    with pytest.raises(ValueError, match="rbf_widths"):
        g.replace(rbf_widths=(np.ones(3), np.ones(7)))
    # scalars and (2,) broadcast
    g2 = g.replace(kappabar=(1.0, 2.0), nu=3.0)
    assert g2.kappabar.shape == (6, 2) and g2.nu.shape == (6,)


# --------------------------------------------------------------------------------------
# RBF networks
# --------------------------------------------------------------------------------------


def test_default_rbf_design_shapes_and_choice():
    centres, widths, scales = default_rbf()
    g = paper_gains()
    assert g.n_nodes == (7, 7)
    for m in range(2):
        assert centres[m].shape == (7, 5)
        assert widths[m].shape == (7,)
        assert scales[m].shape == (5,)
        np.testing.assert_array_equal(g.rbf_centres[m], centres[m])
        # the centres are on the diagonal of the scaled box [-1, 1]^5, symmetric about 0
        np.testing.assert_allclose(centres[m][::-1], -centres[m], atol=0)
        np.testing.assert_allclose(centres[m][3], 0.0)
        assert np.all(np.abs(centres[m]) <= scales[m] + 1e-15)
    # y''(l) is identically 0 (1b): its centre coordinate is 0 in every node
    assert RBF_INPUT_NAMES[0][3] == "y''(l)"
    np.testing.assert_array_equal(centres[0][:, 3], 0.0)
    # the scaled extreme nodes are at the box corners
    np.testing.assert_allclose(centres[1][-1] / scales[1], 1.0)
    # scales follow the paper scenario's ranges
    np.testing.assert_array_equal(scales[0], [2.0, 0.5, 0.2, 1.0, 200.0])
    np.testing.assert_array_equal(scales[1], [2.0, 0.5, 0.1, 1.0, 200.0])


def test_rbf_features_hand_values():
    C = np.array([[0.0, 0.0], [1.0, 2.0]])
    B = np.array([1.0, 2.0])
    X = np.array([1.0, 0.0])
    # paper (12): exp(-|X - C|^2 / B^2)
    np.testing.assert_allclose(rbf_features(X, C, B), [np.exp(-1.0), np.exp(-4.0 / 4.0)])
    # with scales S: exp(-|(X - C)/S|^2 / B^2)
    S = np.array([2.0, 4.0])
    np.testing.assert_allclose(
        rbf_features(X, C, B, S), [np.exp(-0.25), np.exp(-(0.0 + 0.25) / 4.0)]
    )
    # at a centre the feature is exactly 1
    assert rbf_features(C[1], C, B, S)[1] == 1.0


def test_features_batched_shape():
    g = paper_gains()
    X = np.zeros((3, 6, 5))
    Phi = g.features(1, X)
    assert Phi.shape == (3, 6, 7)
    np.testing.assert_allclose(Phi[..., 3], 1.0)
    with pytest.raises(ValueError):
        g.features(3, X)


_finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(_finite, min_size=5, max_size=5),
    st.sampled_from([1, 2]),
)
def test_rbf_features_finite_in_unit_interval_over_wide_inputs(x, m):
    g = paper_gains()
    Phi = g.features(m, np.asarray(x))
    assert Phi.shape == (7,)
    assert np.all(np.isfinite(Phi))
    assert np.all(Phi <= 1.0)
    assert np.all(Phi >= 0.0)


def test_rbf_features_strictly_positive_and_informative_in_the_scenario_box():
    g = paper_gains()
    rng = np.random.default_rng(0)
    for m in (1, 2):
        S = g.rbf_scales[m - 1]
        X = rng.uniform(-1.0, 1.0, size=(2000, 5)) * S
        if m == 1:
            X[:, 3] = 0.0  # y''(l) = 0
        Phi = g.features(m, X)
        assert np.all(Phi > 0.0) and np.all(Phi <= 1.0)
        # every point of the box sees at least one feature above 1e-3
        assert Phi.max(axis=1).min() > 1e-3
        # the features are not collinear over the box
        sv = np.linalg.svd(Phi - Phi.mean(0), compute_uv=False)
        assert sv[-1] / sv[0] > 1e-4


# --------------------------------------------------------------------------------------
# trigger parameter sets: docs/model.md section 6
# --------------------------------------------------------------------------------------


def test_paper_trigger_params_values():
    p = paper_trigger_params()
    assert p.n_agents is None
    np.testing.assert_array_equal(p.gamma, [5.0, 0.8])
    np.testing.assert_array_equal(p.deltabar, [2.0, 1.0])
    np.testing.assert_array_equal(p.g0, [1.5, 0.5])
    np.testing.assert_array_equal(p.phibar_amplitude, [2.0, 2.0])
    np.testing.assert_array_equal(p.phibar_decay, [0.5, 0.5])
    q = paper_alt_trigger_params()
    np.testing.assert_array_equal(q.gamma, [1.0, 0.6])
    np.testing.assert_array_equal(q.deltabar, [5.0, 1.5])
    np.testing.assert_array_equal(q.g0, p.g0)
    np.testing.assert_array_equal(q.phibar_amplitude, p.phibar_amplitude)
    np.testing.assert_array_equal(q.phibar_decay, p.phibar_decay)


def test_comparison_trigger_params_values():
    r = paper_etc39_params()
    np.testing.assert_array_equal(r.pi, [20.0, 20.0])
    np.testing.assert_array_equal(r.pibar, [20.0, 20.0])
    np.testing.assert_array_equal(r.omega, [0.2, 0.3])
    np.testing.assert_array_equal(r.epsbar, [0.2, 0.3])
    np.testing.assert_array_equal(r.n0, [1.5, 0.5])
    s = paper_etc43_params()
    np.testing.assert_array_equal(s.o, [5.0, 0.8])
    np.testing.assert_array_equal(s.eps, [5.0, 0.8])
    np.testing.assert_array_equal(s.epsdecay, [0.5, 0.5])


def test_trigger_params_broadcast_and_validation():
    p6 = paper_trigger_params(6)
    assert p6.n_agents == 6
    assert p6.gamma.shape == (6, 2)
    np.testing.assert_array_equal(p6.gamma[4], [5.0, 0.8])
    assert p6.broadcast(6).gamma.shape == (6, 2)
    with pytest.raises(ValueError, match="6 agents"):
        p6.broadcast(5)
    for fn in (paper_etc39_params, paper_etc43_params, paper_alt_trigger_params):
        assert fn(3).n_agents == 3
    with pytest.raises(ValueError, match="gamma"):
        PaperDynamicETCParams(gamma=(-1, 1), deltabar=1, g0=1, phibar_amplitude=0, phibar_decay=1)
    with pytest.raises(ValueError, match="inconsistent"):
        Etc43Params(o=np.ones((3, 2)), eps=np.ones((4, 2)), epsdecay=1.0)
    with pytest.raises(ValueError, match="shape"):
        Etc39Params(pi=np.ones(3), pibar=1, omega=1, epsbar=1, n0=1)
    # a zero amplitude of phibar is allowed (>= 0), everything else must be > 0
    PaperDynamicETCParams(gamma=1, deltabar=1, g0=1, phibar_amplitude=0, phibar_decay=1)
    with pytest.raises(ValueError, match="g0"):
        PaperDynamicETCParams(gamma=1, deltabar=1, g0=0, phibar_amplitude=0, phibar_decay=1)
    with pytest.raises(ValueError):
        p6.gamma[0, 0] = 3.0


# --------------------------------------------------------------------------------------
# the paper's printed numbers: docs/model.md section 7, paper section 4
# --------------------------------------------------------------------------------------


def test_paper_printed_numbers():
    assert PAPER_N_SAMPLES == 20000
    assert PAPER_EVENT_COUNTS["input1"] == (112, 209, 138, 132, 110, 183)
    assert PAPER_EVENT_COUNTS["input2"] == (200, 216, 159, 161, 135, 195)
    # the max rates are the max counts over 20000 samples
    for key in ("input1", "input2"):
        assert 100 * max(PAPER_EVENT_COUNTS[key]) / PAPER_N_SAMPLES == pytest.approx(
            PAPER_MAX_RATES[key]
        )
    assert PAPER_TABLE1["etc-39"] == (217, 287, 1.435)
    assert PAPER_TABLE1["etc-43"] == (143, 271, 1.355)
    assert PAPER_TABLE1["paper"] == (112, 200, 1.00)
    # Table 1's rate is agent 1's larger count over 20000 samples
    for row in PAPER_TABLE1.values():
        assert 100 * max(row[:2]) / PAPER_N_SAMPLES == pytest.approx(row[2])
    # and Table 1's "this work" row is agent 1 of the event counts
    assert PAPER_TABLE1["paper"][:2] == (
        PAPER_EVENT_COUNTS["input1"][0],
        PAPER_EVENT_COUNTS["input2"][0],
    )
    t = PAPER_THEOREM_NUMBERS
    assert t["Xi"] == 0.9762
    assert t["54a"] == 18.7550
    assert t["54b"] == 24
    assert t["55a"] == 2.8
    assert t["55b"] == (4.5, 3.7) and t["55b_min"] == 3.7
    assert t["55c"] == (1.5, 0.5) and t["55c_min"] == 0.5
    with pytest.raises(TypeError):
        PAPER_TABLE1["paper"] = (0, 0, 0.0)  # type: ignore[index]


def test_controller_gains_direct_construction():
    g = ControllerGains(
        k=np.ones((2, 2)),
        kappa=1.0,
        kappabar=1.0,
        mu=1.0,
        nu=1.0,
        sigma=1.0,
        varpi=1.0,
    )
    assert g.n_agents == 2
    assert g.n_nodes == (7, 7)
