"""Sampled event triggers against hand-computed cases (docs/model.md section 6)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmas_env.reference.gains import (
    Etc39Params,
    Etc43Params,
    PaperDynamicETCParams,
    paper_trigger_params,
)
from flexmas_env.reference.trigger_base import Trigger
from flexmas_env.reference.triggers import (
    TRIGGER_NAMES,
    PaperDynamicETC,
    RelativeThresholdETC,
    SendOnDeltaETC,
    StaticDecayingETC,
    TimeTriggered,
    make_trigger,
)

DT = 1e-3


def arr(x1: float, x2: float, b: int = 1, n: int = 1) -> np.ndarray:
    """A (B, N, 2) array with x1 in input 1 and x2 in input 2."""
    a = np.empty((b, n, 2))
    a[..., 0] = x1
    a[..., 1] = x2
    return a


ZERO = arr(0.0, 0.0)


# --------------------------------------------------------------------------------------
# common behaviour
# --------------------------------------------------------------------------------------


def _make(name: str, n_agents: int):
    """make_trigger, with an action scale for the send-on-delta rule."""
    if name == "send-on-delta":
        return make_trigger(name, n_agents, scale=np.full((n_agents, 2), 10.0))
    return make_trigger(name, n_agents)


@pytest.mark.parametrize("name", TRIGGER_NAMES)
def test_first_sample_triggers_everything_and_reset(name):
    trig = _make(name, n_agents=3)
    assert isinstance(trig, Trigger)
    trig.reset(4, 3)
    z = np.zeros((4, 3, 2))
    first = trig.should_trigger(z, z, z, 0.0, DT)
    assert first.dtype == bool and first.shape == (4, 3, 2) and first.all()
    # with zero error, nothing but the time trigger fires afterwards
    second = trig.should_trigger(z, z, z, DT, DT)
    assert second.all() == (name == "time")
    trig.reset(4, 3)
    assert trig.should_trigger(z, z, z, 0.0, DT).all()


@pytest.mark.parametrize("name", TRIGGER_NAMES)
def test_shape_checks_and_reset_required(name):
    trig = _make(name, n_agents=2)
    z = np.zeros((1, 2, 2))
    with pytest.raises(RuntimeError, match="reset"):
        trig.should_trigger(z, z, z, 0.0, DT)
    trig.reset(1, 2)
    with pytest.raises(ValueError, match="shape"):
        trig.should_trigger(np.zeros((1, 3, 2)), np.zeros((1, 3, 2)), z, 0.0, DT)
    with pytest.raises(ValueError, match="dt"):
        trig.should_trigger(z, z, z, 0.0, 0.0)
    with pytest.raises(ValueError, match="batch_size"):
        trig.reset(0, 2)
    if name != "time":
        with pytest.raises(ValueError, match="agents"):
            trig.reset(1, 5)  # parameters are for 2 agents


def test_send_on_delta_decides_on_hand_computed_cases():
    """|e| >= c S + r |vartheta| per input, the equality included; the tuned values."""
    S = np.array([[10.0, 20.0]])
    trig = make_trigger("send-on-delta", 1, scale=S)
    assert type(trig) is SendOnDeltaETC
    np.testing.assert_array_equal(trig.params.broadcast(1).c, [[0.028, 0.02]])
    np.testing.assert_array_equal(trig.params.broadcast(1).r, [[0.28, 0.2]])
    trig.reset(4, 1)
    z = np.zeros((4, 1, 2))
    trig.should_trigger(z, z, z, 0.0, DT)  # the first sample transmits everything
    vartheta = np.tile([[[1.0, -2.0]]], (4, 1, 1))
    # thresholds: 0.028 * 10 + 0.28 * 1 = 0.56 and 0.02 * 20 + 0.2 * 2 = 0.8
    e = np.array([[[0.56, 0.8]], [[-0.56, -0.8]], [[0.5599, 0.7999]], [[0.0, -5.0]]])
    got = trig.should_trigger(e, z, vartheta, DT, DT)
    want = [[[True, True]], [[True, True]], [[False, False]], [[False, True]]]
    np.testing.assert_array_equal(got, want)
    # per-copy thresholds (a sweep), then reset restores the tuned ones
    trig.set_thresholds(np.array([1.0, 1.0, 0.001, 0.001])[:, None, None], 0.0)
    got = trig.should_trigger(np.full((4, 1, 2), 0.5), z, vartheta, DT, DT)
    np.testing.assert_array_equal(got[:, 0, 0], [False, False, True, True])
    trig.reset(4, 1)
    np.testing.assert_array_equal(trig.c_abs, [[0.28, 0.4]])
    with pytest.raises(ValueError, match="c must be finite and > 0"):
        trig.set_thresholds(0.0, 0.1)
    with pytest.raises(ValueError, match="scale"):
        make_trigger("send-on-delta", 2)
    with pytest.raises(ValueError, match="scale"):
        make_trigger("send-on-delta", 2, scale=np.full((2, 2), -1.0))


def test_make_trigger_names():
    assert TRIGGER_NAMES == ("paper", "paper-alt", "etc-39", "etc-43", "time", "send-on-delta")
    kinds = {
        "paper": PaperDynamicETC,
        "paper-alt": PaperDynamicETC,
        "etc-39": RelativeThresholdETC,
        "etc-43": StaticDecayingETC,
        "time": TimeTriggered,
    }
    for name, cls in kinds.items():
        trig = make_trigger(name, 6)
        assert type(trig) is cls and trig.name == name
    with pytest.raises(ValueError) as info:
        make_trigger("nope", 6)
    for name in TRIGGER_NAMES:
        assert repr(name) in str(info.value)
    assert type(_make("send-on-delta", 6)) is SendOnDeltaETC
    # paper-alt really uses the second parameter set
    alt = make_trigger("paper-alt", 6)
    np.testing.assert_array_equal(alt.params.deltabar[0], [5.0, 1.5])
    assert make_trigger("paper", 6, g_max=10.0).g_max == 10.0


# --------------------------------------------------------------------------------------
# the paper's dynamic ETC (29)-(32)
# --------------------------------------------------------------------------------------


def test_paper_first_sample_and_g_update_by_hand():
    trig = PaperDynamicETC(paper_trigger_params())
    trig.reset(1, 1)
    np.testing.assert_array_equal(trig.g, arr(1.5, 0.5))  # g(0)
    e = arr(3.0, -7.0)
    s = arr(0.2, 1.0)
    flags = trig.should_trigger(e, s, ZERO, 0.0, DT)
    assert flags.all()
    # post-decision error is 0: g1 = g0 + dt*deltabar*(gamma s^2 - 0 + phibar(0)), phibar(0) = 2
    g1 = (1.5 + DT * 2.0 * (5.0 * 0.04 + 2.0), 0.5 + DT * 1.0 * (0.8 * 1.0 + 2.0))
    np.testing.assert_allclose(trig.g, arr(*g1), rtol=1e-15)

    # a hold at t = 1 ms: input 1 below threshold, input 2 too
    t = DT
    phibar = 2.0 * math.exp(-0.5 * t)
    e = arr(0.5, 0.1)
    s = arr(0.1, 0.3)
    flags = trig.should_trigger(e, s, ZERO, t, DT)
    assert not flags.any()
    g2 = (
        g1[0] + DT * 2.0 * (5.0 * 0.01 - 0.25 + phibar),
        g1[1] + DT * 1.0 * (0.8 * 0.09 - 0.01 + phibar),
    )
    np.testing.assert_allclose(trig.g, arr(*g2), rtol=1e-14)

    # above threshold in input 1 only: e^2 > gamma s^2 + g + phibar
    t = 2 * DT
    phibar = 2.0 * math.exp(-0.5 * t)
    thr1 = 5.0 * 0.01 + g2[0] + phibar
    e = arr(math.sqrt(thr1) + 1e-6, 0.1)
    flags = trig.should_trigger(e, arr(0.1, 0.3), ZERO, t, DT)
    assert flags[0, 0].tolist() == [True, False]
    g3 = (
        g2[0] + DT * 2.0 * (5.0 * 0.01 - 0.0 + phibar),  # triggered: e_post = 0
        g2[1] + DT * 1.0 * (0.8 * 0.09 - 0.01 + phibar),  # held: e_post = e
    )
    np.testing.assert_allclose(trig.g, arr(*g3), rtol=1e-14)


def test_paper_just_below_at_and_above_threshold_exact():
    # phibar = 0 and s = 0 keep g constant, so the threshold is exactly g0 = 4 (e = 2)
    p = PaperDynamicETCParams(
        gamma=5.0, deltabar=1.0, g0=4.0, phibar_amplitude=0.0, phibar_decay=1.0
    )
    trig = PaperDynamicETC(p)
    trig.reset(1, 3)
    z = np.zeros((1, 3, 2))
    trig.should_trigger(z, z, z, 0.0, DT)
    np.testing.assert_array_equal(trig.g, 4.0)
    e = np.array([[[1.999, -1.999], [2.0, -2.0], [2.001, -2.001]]])  # below, at, above
    flags = trig.should_trigger(e, z, z, DT, DT)
    np.testing.assert_array_equal(flags[0], [[False, False], [True, True], [True, True]])
    # the relative part: with s = 0.2, gamma s^2 = 0.2 adds to the threshold
    trig.reset(1, 3)
    trig.should_trigger(z, z, z, 0.0, DT)  # g advances by dt*1*(5*0) = 0 with s = 0
    s = np.full((1, 3, 2), 0.2)
    e = np.full((1, 3, 2), 2.0)
    assert not trig.should_trigger(e, s, z, DT, DT).any()


def test_paper_phibar_at_given_time():
    trig = make_trigger("paper", 2)
    trig.reset(1, 2)
    np.testing.assert_allclose(trig.phibar(0.0), 2.0)
    np.testing.assert_allclose(trig.phibar(2.0), 2.0 * math.exp(-1.0))
    np.testing.assert_allclose(trig.phibar(10.0), 2.0 * math.exp(-5.0))
    assert trig.phibar(1.0).shape == (2, 2)


def test_paper_g_max_bounds_g_and_faithful_is_unbounded():
    z = np.zeros((1, 1, 2))
    s = np.full((1, 1, 2), 100.0)
    faithful = make_trigger("paper", 1)
    bounded = make_trigger("paper", 1, g_max=2.0)
    for trig in (faithful, bounded):
        trig.reset(1, 1)
        for k in range(50):
            trig.should_trigger(z, s, z, k * DT, DT)
    assert faithful.g.max() > 50.0
    np.testing.assert_array_equal(bounded.g, 2.0)
    with pytest.raises(ValueError):
        make_trigger("paper", 1, g_max=-1.0)


def test_paper_refuses_dt_where_euler_loses_positivity():
    trig = make_trigger("paper-alt", 1)  # deltabar1 = 5
    trig.reset(1, 1)
    z = np.zeros((1, 1, 2))
    trig.should_trigger(z, z, z, 0.0, 0.1)  # dt * deltabar = 0.5 is fine
    with pytest.raises(ValueError, match="deltabar"):
        trig.should_trigger(z, z, z, 0.1, 0.2)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(-50, 50, allow_nan=False),
            st.floats(-50, 50, allow_nan=False),
        ),
        min_size=1,
        max_size=60,
    ),
    st.sampled_from(["paper", "paper-alt"]),
    st.sampled_from([1e-3, 1e-2, 0.1]),
)
def test_paper_g_stays_positive_without_clamp(steps, name, dt):
    """dt*deltabar < 1 keeps g > 0 by construction: g_{k+1} > (1 - dt*deltabar) g_k."""
    trig = make_trigger(name, 1)
    trig.reset(1, 1)
    deltabar = trig.params.deltabar[0]
    z = np.zeros((1, 1, 2))
    g_prev = trig.g.copy()
    for k, (e, s) in enumerate(steps):
        ee = np.full((1, 1, 2), e)
        ss = np.full((1, 1, 2), s)
        trig.should_trigger(ee, ss, z, k * dt, dt)
        g = trig.g
        assert np.all(g > 0)
        assert np.all(g > (1 - dt * deltabar) * g_prev * (1 - 1e-12))
        g_prev = g.copy()


def test_paper_internal_is_readonly_view():
    trig = make_trigger("paper", 2)
    trig.reset(3, 2)
    g = trig.internal
    assert g is not None and g.shape == (3, 2, 2)
    with pytest.raises(ValueError):
        g[0, 0, 0] = 1.0


# --------------------------------------------------------------------------------------
# [39]: relative threshold with a dynamic variable
# --------------------------------------------------------------------------------------


def test_etc39_by_hand():
    trig = make_trigger("etc-39", 1)
    trig.reset(1, 1)
    np.testing.assert_array_equal(trig.n, arr(1.5, 0.5))
    a = math.exp(-20.0 * DT)  # pibar = 20
    # first sample: vartheta_{k-1} = 0, v = 10 / 4 -> e = -10 / -4; it triggers,
    # so post-decision e = 0 and vartheta = v
    vartheta = ZERO
    e = arr(-10.0, -4.0)
    assert trig.should_trigger(e, ZERO, vartheta, 0.0, DT).all()
    n1 = (
        a * 1.5 + (1 - a) / 20.0 * 0.2 * (0.2 * 10.0 - 0.0),
        a * 0.5 + (1 - a) / 20.0 * 0.3 * (0.3 * 4.0 - 0.0),
    )
    np.testing.assert_allclose(trig.n, arr(*n1), rtol=1e-14)

    # hold: |e| = 0.5 / 0.2 against omega |vartheta| = 2 / 1.2
    vartheta = arr(10.0, 4.0)
    e = arr(0.5, 0.2)
    assert not trig.should_trigger(e, ZERO, vartheta, DT, DT).any()
    n2 = (
        a * n1[0] + (1 - a) / 20.0 * 0.2 * (0.2 * 10.0 - 0.5),
        a * n1[1] + (1 - a) / 20.0 * 0.3 * (0.3 * 4.0 - 0.2),
    )
    np.testing.assert_allclose(trig.n, arr(*n2), rtol=1e-14)

    # input 1 just above threshold pi(|e| - omega|vartheta|) >= n, input 2 just below
    e1 = 0.2 * 10.0 + n2[0] / 20.0 + 1e-9
    e2 = 0.3 * 4.0 + n2[1] / 20.0 - 1e-9
    e = arr(-e1, e2)
    flags = trig.should_trigger(e, ZERO, vartheta, 2 * DT, DT)
    assert flags[0, 0].tolist() == [True, False]
    # post-decision: input 1 vartheta = v = vartheta - e = 10 + e1, e = 0; input 2 holds
    n3 = (
        a * n2[0] + (1 - a) / 20.0 * 0.2 * (0.2 * (10.0 + e1) - 0.0),
        a * n2[1] + (1 - a) / 20.0 * 0.3 * (0.3 * 4.0 - e2),
    )
    np.testing.assert_allclose(trig.n, arr(*n3), rtol=1e-13)


def test_etc39_exact_update_matches_ode_and_euler_to_first_order():
    p = Etc39Params(pi=20.0, pibar=20.0, omega=0.2, epsbar=0.2, n0=1.5)
    trig = RelativeThresholdETC(p)
    trig.reset(1, 1)
    vartheta = arr(10.0, 10.0)
    z = ZERO
    trig.should_trigger(z, z, vartheta, 0.0, DT)  # first: triggered, vartheta_post = 10
    # forcing held at f = epsbar*omega*|vartheta| = 0.4:
    # n(t) = f/pibar + (n0 - f/pibar) e^{-pibar t}
    f = 0.2 * 0.2 * 10.0
    exact = f / 20.0 + (1.5 - f / 20.0) * math.exp(-20.0 * DT)
    euler = 1.5 + DT * (-20.0 * 1.5 + f)
    np.testing.assert_allclose(trig.n[0, 0, 0], exact, rtol=1e-14)
    assert 0 < abs(exact - euler) < (20.0 * DT) ** 2 * 1.5  # O((pibar dt)^2 n0 / 2)
    # a long hold with zero error converges to epsbar*omega*|vartheta|/pibar
    for k in range(1, 2000):
        trig.should_trigger(z, z, vartheta, k * DT, DT)
    np.testing.assert_allclose(trig.n, f / 20.0, rtol=1e-12)


def test_etc39_n_stays_positive():
    trig = make_trigger("etc-39", 1)
    trig.reset(1, 1)
    rng = np.random.default_rng(1)
    vartheta = np.zeros((1, 1, 2))
    for k in range(3000):
        v = rng.normal(0.0, 5.0, size=(1, 1, 2))
        e = vartheta - v
        flags = trig.should_trigger(e, ZERO, vartheta, k * DT, DT)
        vartheta = np.where(flags, v, vartheta)
        assert np.all(trig.n > 0)


# --------------------------------------------------------------------------------------
# [43]: static, decaying threshold
# --------------------------------------------------------------------------------------


def test_etc43_by_hand_and_decaying_threshold():
    trig = make_trigger("etc-43", 1)
    trig.reset(1, 1)
    assert trig.internal is None
    trig.should_trigger(ZERO, ZERO, ZERO, 0.0, DT)
    t = 2.0
    np.testing.assert_allclose(
        trig.threshold_offset(t)[0], [5.0 * math.exp(-1.0), 0.8 * math.exp(-1.0)]
    )
    s = arr(0.1, 0.5)
    thr = (5.0 * 0.01 + 5.0 * math.exp(-1.0), 0.8 * 0.25 + 0.8 * math.exp(-1.0))
    below = arr(math.sqrt(thr[0]) * (1 - 1e-9), -math.sqrt(thr[1]) * (1 - 1e-9))
    above = arr(math.sqrt(thr[0]) * (1 + 1e-9), -math.sqrt(thr[1]) * (1 + 1e-9))
    assert not trig.should_trigger(below, s, ZERO, t, DT).any()
    assert trig.should_trigger(above, s, ZERO, t, DT).all()
    # exactly at the threshold (exactly representable case)
    q = StaticDecayingETC(Etc43Params(o=1.0, eps=4.0, epsdecay=1.0))
    q.reset(1, 1)
    q.should_trigger(ZERO, ZERO, ZERO, 0.0, DT)
    assert q.should_trigger(arr(2.0, 2.0), ZERO, ZERO, 0.0, DT).all()  # e^2 = 4 = eps e^0
    assert not q.should_trigger(arr(1.999, 1.999), ZERO, ZERO, 0.0, DT).any()
    # the same error triggers later, when the threshold has decayed
    assert q.should_trigger(arr(1.0, 1.0), ZERO, ZERO, 2.0, DT).all()  # 1 >= 4 e^{-2}


def test_time_triggered_every_sample():
    trig = TimeTriggered()
    trig.reset(2, 3)
    z = np.zeros((2, 3, 2))
    for k in range(5):
        assert trig.should_trigger(z, z, z, k * DT, DT).all()
    assert trig.internal is None


# --------------------------------------------------------------------------------------
# vectorization: (B, N, 2) with per-agent parameters, against a scalar reference
# --------------------------------------------------------------------------------------


def _scalar_paper(gamma, deltabar, g0, amp, decay, es, ss, ts, dt):
    g = g0
    out = []
    for k, (e, s, t) in enumerate(zip(es, ss, ts, strict=True)):
        phib = amp * math.exp(-decay * t)
        trig = True if k == 0 else e * e - gamma * s * s - g - phib >= 0
        ep = 0.0 if trig else e
        g = g + dt * deltabar * (gamma * s * s - ep * ep + phib)
        out.append((trig, g))
    return out


def _scalar_etc39(pi, pibar, omega, epsbar, n0, es, vs, ts, dt):
    n = n0
    a = math.exp(-pibar * dt)
    out = []
    for k, (e, v) in enumerate(zip(es, vs, strict=True)):
        trig = True if k == 0 else pi * (abs(e) - omega * abs(v)) - n >= 0
        vp, ep = (v - e, 0.0) if trig else (v, e)
        n = a * n + (1 - a) / pibar * epsbar * (omega * abs(vp) - abs(ep))
        out.append((trig, n))
    return out


def test_vectorized_paper_matches_scalar_reference_with_per_agent_params():
    B, N, K = 3, 4, 40
    rng = np.random.default_rng(7)
    p = PaperDynamicETCParams(
        gamma=rng.uniform(0.5, 5.0, (N, 2)),
        deltabar=rng.uniform(0.5, 5.0, (N, 2)),
        g0=rng.uniform(0.1, 2.0, (N, 2)),
        phibar_amplitude=rng.uniform(0.0, 2.0, (N, 2)),
        phibar_decay=rng.uniform(0.1, 1.0, (N, 2)),
    )
    trig = PaperDynamicETC(p)
    trig.reset(B, N)
    es = rng.normal(0.0, 2.0, (K, B, N, 2))
    ss = rng.normal(0.0, 0.5, (K, B, N, 2))
    ts = np.arange(K) * DT
    flags = np.empty((K, B, N, 2), dtype=bool)
    gs = np.empty((K, B, N, 2))
    for k in range(K):
        flags[k] = trig.should_trigger(es[k], ss[k], np.zeros((B, N, 2)), ts[k], DT)
        gs[k] = trig.g
    assert 0 < flags[1:].mean() < 1  # a mix of holds and triggers
    for b in range(B):
        for i in range(N):
            for m in range(2):
                ref = _scalar_paper(
                    p.gamma[i, m],
                    p.deltabar[i, m],
                    p.g0[i, m],
                    p.phibar_amplitude[i, m],
                    p.phibar_decay[i, m],
                    es[:, b, i, m],
                    ss[:, b, i, m],
                    ts,
                    DT,
                )
                assert flags[:, b, i, m].tolist() == [r[0] for r in ref]
                np.testing.assert_allclose(gs[:, b, i, m], [r[1] for r in ref], rtol=1e-13)


def test_vectorized_etc39_matches_scalar_reference_with_per_agent_params():
    B, N, K = 2, 3, 60
    rng = np.random.default_rng(3)
    p = Etc39Params(
        pi=rng.uniform(5, 30, (N, 2)),
        pibar=rng.uniform(5, 30, (N, 2)),
        omega=rng.uniform(0.1, 0.4, (N, 2)),
        epsbar=rng.uniform(0.1, 0.4, (N, 2)),
        n0=rng.uniform(0.1, 2.0, (N, 2)),
    )
    trig = RelativeThresholdETC(p)
    trig.reset(B, N)
    es = rng.normal(0.0, 2.0, (K, B, N, 2))
    vs = rng.normal(0.0, 5.0, (K, B, N, 2))
    ts = np.arange(K) * DT
    flags = np.empty((K, B, N, 2), dtype=bool)
    ns = np.empty((K, B, N, 2))
    for k in range(K):
        flags[k] = trig.should_trigger(es[k], np.zeros((B, N, 2)), vs[k], ts[k], DT)
        ns[k] = trig.n
    assert 0 < flags[1:].mean() < 1
    for b in range(B):
        for i in range(N):
            for m in range(2):
                ref = _scalar_etc39(
                    p.pi[i, m],
                    p.pibar[i, m],
                    p.omega[i, m],
                    p.epsbar[i, m],
                    p.n0[i, m],
                    es[:, b, i, m],
                    vs[:, b, i, m],
                    ts,
                    DT,
                )
                assert flags[:, b, i, m].tolist() == [r[0] for r in ref]
                np.testing.assert_allclose(ns[:, b, i, m], [r[1] for r in ref], rtol=1e-12)


def test_params_of_shape_two_broadcast_over_any_n():
    trig = PaperDynamicETC(paper_trigger_params())  # (2,) arrays
    trig.reset(2, 5)
    assert trig.g.shape == (2, 5, 2)
    np.testing.assert_array_equal(trig.g[1, 4], [1.5, 0.5])


# --------------------------------------------------------------------------------------
# batch copies with their own clocks: per-copy t (B,) and masked resets
# --------------------------------------------------------------------------------------


def _random_params(name, n, rng, uniform):
    """Per-agent (or uniform) parameters of the trigger kind ``name``."""

    def u(lo, hi):
        return float(rng.uniform(lo, hi)) if uniform else rng.uniform(lo, hi, (n, 2))

    if name == "paper":
        return PaperDynamicETC(
            PaperDynamicETCParams(
                gamma=u(0.5, 5.0),
                deltabar=u(0.5, 5.0),
                g0=u(0.1, 2.0),
                phibar_amplitude=u(0.5, 2.0),
                phibar_decay=u(0.5, 3.0),
            )
        )
    if name == "etc-39":
        return RelativeThresholdETC(
            Etc39Params(
                pi=u(5, 30), pibar=u(5, 30), omega=u(0.1, 0.4), epsbar=u(0.1, 0.4), n0=u(0.1, 2)
            )
        )
    if name == "etc-43":
        return StaticDecayingETC(Etc43Params(o=u(0.5, 5.0), eps=u(0.5, 5.0), epsdecay=u(0.5, 3.0)))
    return TimeTriggered()


def _drive(trig, es, ss, vs, ts, resets=None):
    """Feed a trigger K samples; ``resets[k]`` (B,) bool restarts copies before sample k."""
    flags, internal = [], []
    for k in range(len(es)):
        if resets is not None and resets[k].any():
            trig.reset_copies(resets[k])
        flags.append(trig.should_trigger(es[k], ss[k], vs[k], ts[k], DT))
        x = trig.internal
        internal.append(None if x is None else x.copy())
    return np.array(flags), internal


@pytest.mark.parametrize("uniform", [True, False], ids=["uniform", "per-agent"])
@pytest.mark.parametrize("name", ["paper", "etc-39", "etc-43", "time"])
def test_per_copy_times_and_masked_reset_match_single_copies_bitwise(name, uniform):
    """B copies with their own clocks and restarts == B triggers run alone (exactly)."""
    B, N, K = 4, 3, 80
    rng = np.random.default_rng(11)
    make = lambda: _random_params(name, N, np.random.default_rng(5), uniform)  # noqa: E731
    es = rng.normal(0.0, 2.0, (K, B, N, 2))
    ss = rng.normal(0.0, 0.5, (K, B, N, 2))
    vs = rng.normal(0.0, 5.0, (K, B, N, 2))
    # copy b restarts at the samples in starts[b]; its clock is the time since its last start
    starts = [(0,), (0, 30), (0, 17, 50), (0, 5, 6, 70)]
    resets = np.zeros((K, B), dtype=bool)
    ts = np.empty((K, B))
    for b, begins in enumerate(starts):
        for k0, k1 in zip(begins, (*begins[1:], K), strict=True):
            resets[k0, b] = k0 > 0
            ts[k0:k1, b] = np.arange(k1 - k0) * DT
    assert len({tuple(row) for row in ts}) > 1  # the clocks really differ

    batched = make()
    batched.reset(B, N)
    flags, internal = _drive(batched, es, ss, vs, ts, resets)
    assert 0 < flags.mean() < 1 or name == "time"
    for b, begins in enumerate(starts):
        single = make()
        single.reset(1, N)
        for k in range(K):
            if k in begins:
                single.reset(1, N)
            f = single.should_trigger(
                es[k, b : b + 1], ss[k, b : b + 1], vs[k, b : b + 1], float(ts[k, b]), DT
            )
            np.testing.assert_array_equal(flags[k, b], f[0])
            if k in begins:
                assert f.all()  # a restart is a first sample
            if internal[k] is not None:
                np.testing.assert_array_equal(internal[k][b], single.internal[0])


def test_per_copy_times_all_equal_take_the_scalar_path():
    trig = make_trigger("paper", 2)
    ref = make_trigger("paper", 2)
    trig.reset(3, 2)
    ref.reset(3, 2)
    rng = np.random.default_rng(0)
    for k in range(20):
        e, s = rng.normal(size=(2, 3, 2, 2))
        t = k * DT
        a = trig.should_trigger(e, s, ZERO.repeat(3, 0).repeat(2, 1), np.full(3, t), DT)
        b = ref.should_trigger(e, s, ZERO.repeat(3, 0).repeat(2, 1), t, DT)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(trig.g, ref.g)
    assert trig._phibar_t == ref._phibar_t  # the scalar cache was used


def test_masked_reset_api_and_errors():
    trig = make_trigger("paper", 2)
    z = np.zeros((3, 2, 2))
    with pytest.raises(RuntimeError, match="reset"):
        trig.reset_copies(np.array([True, False, False]))
    trig.reset(3, 2)
    trig.should_trigger(z, z, z, 0.0, DT)
    s = np.full((3, 2, 2), 3.0)
    trig.should_trigger(z, s, z, DT, DT)
    g_before = trig.g.copy()
    trig.reset(3, 2, mask=np.array([False, True, False]))  # the same as reset_copies
    np.testing.assert_array_equal(trig.g[1], trig.params.g0)
    np.testing.assert_array_equal(trig.g[[0, 2]], g_before[[0, 2]])
    flags = trig.should_trigger(z, z, z, 2 * DT, DT)
    assert flags[1].all() and not flags[[0, 2]].any()
    assert not trig.should_trigger(z, z, z, 3 * DT, DT).any()  # only the next call is first
    trig.reset_copies(np.zeros(3, dtype=bool))  # nothing to do
    assert not trig.should_trigger(z, z, z, 4 * DT, DT).any()
    trig.reset_copies(np.ones(3, dtype=bool))  # every copy: a full first sample
    assert trig.should_trigger(z, z, z, 5 * DT, DT).all()
    with pytest.raises(ValueError, match="mask"):
        trig.reset_copies(np.array([1, 0, 0]))  # not bool
    with pytest.raises(ValueError, match="mask"):
        trig.reset_copies(np.array([True, False]))
    with pytest.raises(ValueError, match="masked reset"):
        trig.reset(4, 2, mask=np.ones(4, dtype=bool))
    with pytest.raises(ValueError, match="shape"):
        trig.should_trigger(z, z, z, np.zeros(2), DT)  # t of the wrong length
    assert trig.should_trigger(z, z, z, np.float64(0.1), DT).shape == (3, 2, 2)  # 0-d t


def test_masked_reset_of_a_subclass_without_support_refuses():
    class Counting(Trigger):
        name = "counting"

        def _reset_internal(self, batch_size, n_agents):
            self._k = np.zeros((batch_size, n_agents, 2))

        def _step(self, e, s, vartheta, t, dt):
            self._k += 1
            return self._k % 3 == 0

        @property
        def internal(self):
            return self._k

    trig = Counting()
    trig.reset(2, 1)
    with pytest.raises(NotImplementedError, match="_reset_internal_copies"):
        trig.reset_copies(np.array([True, False]))
    # a stateless subclass restarts copies with the default hooks
    spy = TimeTriggered()
    spy.reset(2, 1)
    z = np.zeros((2, 1, 2))
    spy.should_trigger(z, z, z, 0.0, DT)
    spy.reset_copies(np.array([False, True]))
    assert spy.should_trigger(z, z, z, DT, DT).all()


@pytest.mark.parametrize("uniform", [True, False], ids=["uniform", "per-agent"])
def test_time_terms_per_copy_are_the_scalar_code(uniform):
    """phibar(t_b) and the [43] offset per copy are the scalar values bit for bit.

    (np.exp and math.exp differ in the last bit for a few percent of arguments;
    the trigger decisions above rarely show it, this checks the terms themselves.)
    """
    rng = np.random.default_rng(2)
    t = np.round(rng.uniform(0.0, 20.0, 64), 3)
    paper = _random_params("paper", 3, rng, uniform)
    static = _random_params("etc-43", 3, rng, uniform)
    for trig in (paper, static):
        trig.reset(len(t), 3)
    ph = np.broadcast_to(paper._phibar_at(t), (len(t), 3, 2))
    off = np.stack([static._offset(tb) for tb in t.tolist()])
    for b, tb in enumerate(t.tolist()):
        np.testing.assert_array_equal(ph[b], np.broadcast_to(paper._phibar_at(tb), (3, 2)))
        np.testing.assert_array_equal(off[b], static._offset(tb))
    # what the per-copy step uses for [43] (the same list of scalar offsets)
    e = np.zeros((len(t), 3, 2))
    static.should_trigger(e, e, e, 0.0, DT)
    e2 = np.sqrt(off) * np.where(np.arange(len(t)) % 2 == 0, 1.0, 1.0 - 1e-15)[:, None, None]
    flags = static.should_trigger(e2, e, e, t, DT)
    single = StaticDecayingETC(static.params)
    single.reset(1, 3)
    single.should_trigger(e[:1], e[:1], e[:1], 0.0, DT)
    for b, tb in enumerate(t.tolist()):
        np.testing.assert_array_equal(
            flags[b], single.should_trigger(e2[b : b + 1], e[:1], e[:1], tb, DT)[0]
        )
