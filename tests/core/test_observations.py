"""Observation layout (flexmas_env.core.observations) and the observation formulas
(flexmas_env.core.formulas), the oracles of the compiled observation pass."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from flexmas_env.core import observation_pass
from flexmas_env.core.formulas import protocol_terms, raw_observations, tracking_errors
from flexmas_env.core.observations import (
    BOUNDARY_NAMES,
    BOUNDARY_UNITS,
    N_BOUNDARY,
    N_SIG,
    OBS_LIMIT,
    SL_ALPHA,
    SL_ALPHAD,
    SL_BETA,
    SL_BETAD,
    SL_HBETA,
    ProtocolConstants,
    build_layout,
)
from flexmas_env.core.operands import EpisodeState, ObservationConstants, ObservationOutputs
from flexmas_env.network.scenario import paper_scenario
from flexmas_env.physics.beam import SIGNAL_NAMES

SC = paper_scenario()
CONSTS = ProtocolConstants.from_scenario(SC)
ACTION_SCALE = np.tile([21.0833, 25.25], (6, 1))
IDX = {name: k for k, name in enumerate(BOUNDARY_NAMES)}

finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


def test_names_units_and_order():
    assert BOUNDARY_NAMES[:9] == tuple(SIGNAL_NAMES)
    assert BOUNDARY_NAMES[9:] == (
        "alpha1", "alpha2", "alphad1", "alphad2", "beta1", "beta2", "betad1", "betad2",
        "hbeta1", "hbeta2", "ref_theta", "ref_tip", "cmd1", "cmd2", "since1", "since2", "time",
    )  # fmt: skip
    assert len(BOUNDARY_UNITS) == len(BOUNDARY_NAMES) == 26
    assert BOUNDARY_UNITS[IDX["cmd2"]] == "N m" and BOUNDARY_UNITS[IDX["time"]] == "s"


def test_layout_scales_and_bounds():
    lay = build_layout(SC, 20, ACTION_SCALE, time_scale=20.0)
    assert lay.n_obs == 26 and lay.mode == "boundary" and lay.n_profile == 0
    assert lay.scale.dtype == np.float64 and lay.low.dtype == lay.high.dtype == np.float32
    assert not lay.scale.flags.writeable
    assert lay.scale[IDX["beta1"]] == 25.0 and lay.scale[IDX["beta2"]] == 26.0
    lam = np.linalg.eigvalsh(SC.graph.Hbar).max()
    assert lay.scale[IDX["hbeta1"]] == pytest.approx(25.0 * lam)
    assert lay.scale[IDX["cmd1"]] == pytest.approx(21.0833)
    assert lay.scale[IDX["time"]] == 20.0
    for name in ("cmd1", "cmd2"):
        assert lay.low[IDX[name]] == -1.0 and lay.high[IDX[name]] == 1.0
    for name in ("since1", "since2", "time"):
        assert lay.low[IDX[name]] == 0.0 and lay.high[IDX[name]] == OBS_LIMIT
    others = [k for k, n in enumerate(BOUNDARY_NAMES) if not n.startswith(("cmd", "since", "time"))]
    assert np.all(lay.low[others] == -OBS_LIMIT) and np.all(lay.high[others] == OBS_LIMIT)
    assert "theta" in lay.table() and len(lay.table().splitlines()) == 27


def test_profile_layout():
    lay = build_layout(SC, 8, ACTION_SCALE, time_scale=1.0, mode="profile")
    assert lay.names[26:] == tuple(f"y_{j}" for j in range(1, 9))
    assert np.all(lay.scale[26:] == lay.scale[IDX["y_tip"]])
    with pytest.raises(ValueError, match="observation_mode"):
        build_layout(SC, 8, ACTION_SCALE, time_scale=1.0, mode="image")


def test_unscale_shapes():
    lay = build_layout(SC, 20, ACTION_SCALE, time_scale=20.0)
    x = np.ones((3, 4, 26), dtype=np.float32)
    raw = lay.unscale(x)
    assert raw.dtype == np.float64 and raw.shape == (3, 4, 26)
    np.testing.assert_array_equal(raw[1, 2], lay.scale)
    with pytest.raises(ValueError, match="26"):
        lay.unscale(np.ones(25))
    with pytest.raises(ValueError):
        lay.unscale(np.float32(1.0))


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (6, 9), elements=finite))
def test_tracking_errors_formulas(sig):
    alpha, alphad = tracking_errors(sig, CONSTS)
    a, l = CONSTS.gauge, CONSTS.l
    np.testing.assert_allclose(alpha[:, 1], sig[:, 0] - a * 0.5, atol=1e-12)
    np.testing.assert_allclose(alpha[:, 0], l * (sig[:, 0] - a * 0.5) + sig[:, 2], atol=1e-12)
    np.testing.assert_allclose(alphad[:, 0], l * sig[:, 1] + sig[:, 3], atol=1e-12)
    np.testing.assert_array_equal(alphad[:, 1], sig[:, 1])
    beta, betad, hbeta = protocol_terms(alpha, alphad, CONSTS.Hbar)
    np.testing.assert_allclose(beta, SC.graph.Hbar @ alpha, atol=1e-10)
    np.testing.assert_allclose(hbeta, SC.graph.Hbar @ SC.graph.Hbar @ alpha, atol=1e-9)
    np.testing.assert_allclose(betad, SC.graph.Hbar @ alphad, atol=1e-10)


def test_beta_at_the_zero_state_matches_model_md():
    """docs/model.md section 3: beta(0) = [-3.5, -0.5, -0.5, 0.5, 0.5, 0.5] for both m."""
    raw = raw_observations(np.zeros((6, 9)), np.zeros((6, 2)), np.zeros((6, 2)), 0.0, CONSTS)
    expected = [-3.5, -0.5, -0.5, 0.5, 0.5, 0.5]
    np.testing.assert_allclose(raw[:, IDX["beta1"]], expected, atol=1e-12)
    np.testing.assert_allclose(raw[:, IDX["beta2"]], expected, atol=1e-12)
    np.testing.assert_allclose(raw[:, IDX["ref_theta"]], 0.5 * CONSTS.gauge)


def _compiled(sig, held, since, t, consts):
    """The step's compiled observation pass (flexmas_env.core.observation_pass.observe) on
    one copy whose rows hold only the signals ``sig``, at the time ``t = 1 * dt``."""
    N = sig.shape[0]
    rows = np.ascontiguousarray(sig[:, None, :])  # signals at the row's start, no state
    at = {k: SIGNAL_NAMES.index(k) for k in ("theta", "thetad", "y_tip", "yd_tip")}
    observation = ObservationConstants(
        s_sig=0, i_theta=at["theta"], i_thetad=at["thetad"], i_ytip=at["y_tip"],
        i_ydtip=at["yd_tip"], n_sig=N_SIG, length=np.ascontiguousarray(consts.l, float),
        ref=np.ascontiguousarray(consts.references), Hbar=np.ascontiguousarray(consts.Hbar, float),
        dt=float(t), n_profile=0, inv_scale=np.ones(N_BOUNDARY), limit=OBS_LIMIT,
    )  # fmt: skip
    episode = EpisodeState(
        held=held[None].copy(), last_trigger=(t - since)[None].copy(), steps=np.ones(1, np.int64)
    )
    raw = np.empty((1, N, N_BOUNDARY))
    observed = ObservationOutputs(
        np.empty((1, N, N_BOUNDARY), np.float32), raw, np.empty((1, N, 2)), np.empty((1, N, 2)),
        np.empty(1, bool),
    )  # fmt: skip
    observation_pass.observe(rows, tuple(observation), tuple(episode), tuple(observed))
    return raw[0]


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, (6, 9), elements=finite),
    arrays(np.float64, (6, 2), elements=finite),
    arrays(np.float64, (6, 2), elements=st.floats(0, 20)),
    st.floats(0, 20),
)
def test_the_compiled_pass_agrees_with_the_oracle(sig, held, since, t):
    expected = raw_observations(sig, held, t - (t - since), t, CONSTS)
    got = _compiled(sig, held, since, t, CONSTS)
    scale = np.maximum(np.abs(expected).max(axis=0), 1.0)
    np.testing.assert_allclose(got / scale, expected / scale, rtol=0, atol=1e-13)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (6, 9), elements=finite))
def test_the_compiled_pass_has_the_tracking_errors_and_the_protocol_terms(sig):
    """The pass's alpha, alphad, beta, betad and Hbar beta entries against the oracles
    :func:`tracking_errors` (6) and :func:`protocol_terms` (7)."""
    got = _compiled(sig, np.zeros((6, 2)), np.zeros((6, 2)), 0.0, CONSTS)
    alpha, alphad = tracking_errors(sig, CONSTS)
    beta, betad, hbeta = protocol_terms(alpha, alphad, CONSTS.Hbar)
    for sl, want in (
        (SL_ALPHA, alpha), (SL_ALPHAD, alphad), (SL_BETA, beta), (SL_BETAD, betad),
        (SL_HBETA, hbeta),
    ):  # fmt: skip
        scale = max(float(np.abs(want).max()), 1.0)
        np.testing.assert_allclose(got[:, sl] / scale, want / scale, rtol=0, atol=1e-13)


def test_the_compiled_pass_on_another_graph():
    from flexmas_env.network.graph import SignedDigraph

    g = SignedDigraph.from_edges(3, [(1, 2, -1), (2, 3, 1)], pinned=[1])
    consts = ProtocolConstants(
        np.asarray(g.Hbar), np.asarray(g.gauge), np.array([1.0, 0.8, 1.2]), -0.3
    )
    rng = np.random.default_rng(0)
    sig, held, since = rng.normal(size=(3, 9)), rng.normal(size=(3, 2)), rng.uniform(size=(3, 2))
    np.testing.assert_allclose(
        _compiled(sig, held, since, 1.5, consts),
        raw_observations(sig, held, 1.5 - (1.5 - since), 1.5, consts),
        atol=1e-13,
    )
    np.testing.assert_allclose(consts.references[:, 1], consts.gauge * consts.l * -0.3)
