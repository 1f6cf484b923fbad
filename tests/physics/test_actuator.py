"""Tests of flexmas_env.physics.actuator (docs/model.md section 2) against the readable oracles
of flexmas_env.physics.formulas (backlash, saturate)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from flexmas_env.physics.actuator import Actuator
from flexmas_env.physics.formulas import backlash, saturate
from flexmas_env.physics.parameters import ActuatorParams


def paper_params(n: int = 6) -> list[ActuatorParams]:
    return [
        ActuatorParams(
            p=(0.6, 0.5),
            Br=(0.2, 0.2),
            Bl=(-0.1, -0.1),
            uL=(-10.0, -10.0),
            uR=(10.0, 10.0),
            name=f"manipulator_{i}",
        )
        for i in range(1, n + 1)
    ]


def scalar_actuator(p=0.6, Br=0.2, Bl=-0.1, uL=-10.0, uR=10.0, **kw) -> Actuator:
    return Actuator(p, Br, Bl, uL, uR, n_agents=1, **kw)


def drive(act: Actuator, vs) -> tuple[np.ndarray, np.ndarray]:
    """Feed a sequence of scalar commands to every channel; return (tau, u) of channel 0."""
    taus, us = [], []
    for v in vs:
        u = act(np.full(act.shape, v))
        taus.append(act.tau[0, 0, 0])
        us.append(u[0, 0, 0])
    return np.array(taus), np.array(us)


# ------------------------------------------------- the oracles (physics.formulas)
def test_backlash_function_is_the_play_operator():
    p, Br, Bl = 0.6, 0.2, -0.1
    # inside the band [p(v-Br), p(v-Bl)] the output holds
    assert backlash(0.0, 0.1, p, Br, Bl) == 0.0
    # pushed by a rising v: right line
    assert backlash(0.0, 1.0, p, Br, Bl) == pytest.approx(0.6 * 0.8)
    # pushed by a falling v: left line
    assert backlash(0.0, -1.0, p, Br, Bl) == pytest.approx(0.6 * -0.9)
    # in place
    tau = np.array([0.0, 5.0, -5.0])
    res = backlash(tau, np.array([0.0, 0.0, 0.0]), p, Br, Bl, out=tau)
    assert res is tau
    np.testing.assert_allclose(tau, [0.0, 0.06, -0.12])


def test_saturate_function():
    x = np.array([-20.0, -10.0, -3.0, 0.0, 7.5, 10.0, 1e9])
    np.testing.assert_array_equal(saturate(x, -10.0, 10.0), [-10, -10, -3, 0, 7.5, 10, 10])
    out = np.empty_like(x)
    assert saturate(x, -10.0, 10.0, out=out) is out
    np.testing.assert_array_equal(saturate(x, -1.0, 2.0), np.clip(x, -1.0, 2.0))


# -------------------------------------------------------- hysteresis loop
def test_hysteresis_loop_triangle_wave():
    p, Br, Bl = 0.6, 0.2, -0.1
    act = scalar_actuator(p, Br, Bl, uL=-100.0, uR=100.0)
    dv = 0.01
    up = np.arange(0.0, 2.0 + dv / 2, dv)  # 0 -> 2
    down = np.arange(2.0, -2.0 - dv / 2, -dv)[1:]  # 2 -> -2
    up2 = np.arange(-2.0, 2.0 + dv / 2, dv)[1:]  # -2 -> 2
    v = np.concatenate([up, down, up2])
    tau, u = drive(act, v)
    np.testing.assert_array_equal(tau, u)  # far from saturation

    # first rise: holds at 0 until v reaches Br, then follows p (v - Br)
    rise = slice(0, len(up))
    expected = np.maximum(0.0, p * (up - Br))
    np.testing.assert_allclose(tau[rise], expected, atol=1e-12)
    on_branch = up > Br + 1e-9
    slopes = np.diff(tau[rise][on_branch]) / dv
    np.testing.assert_allclose(slopes, p, rtol=1e-9)

    # falling: holds at p (2 - Br) over a dead band of width Br - Bl in v,
    # then follows the left line p (v - Bl) with slope p
    top = p * (2.0 - Br)
    fall = tau[len(up) : len(up) + len(down)]
    held = np.isclose(fall, top, atol=1e-12)
    v_held = down[held]
    assert v_held.min() == pytest.approx(2.0 - (Br - Bl), abs=dv + 1e-9)
    np.testing.assert_allclose(fall[~held], p * (down[~held] - Bl), atol=1e-12)
    slopes = np.diff(fall[~held]) / -dv
    np.testing.assert_allclose(slopes, p, rtol=1e-9)

    # second rise: holds at p (-2 - Bl) over the band, then the right line again
    bottom = p * (-2.0 - Bl)
    rise2 = tau[len(up) + len(down) :]
    held2 = np.isclose(rise2, bottom, atol=1e-12)
    assert up2[held2].max() == pytest.approx(-2.0 + (Br - Bl), abs=dv + 1e-9)
    np.testing.assert_allclose(rise2[~held2], p * (up2[~held2] - Br), atol=1e-12)
    # strictly inside the band the output is exactly constant (no drift)
    inside = up2 < -2.0 + (Br - Bl) - 1e-9
    assert inside.sum() >= 25
    assert (rise2[inside] == rise2[0]).all()
    inside = down > 2.0 - (Br - Bl) + 1e-9
    assert inside.sum() >= 25
    assert (fall[inside] == tau[len(up) - 1]).all()


def test_holds_inside_the_band():
    act = scalar_actuator(0.5, 0.2, -0.1, -10.0, 10.0)
    act.reset(1.0)  # band for tau = 1: v in [1/0.5 + Bl, 1/0.5 + Br] = [1.9, 2.2]
    tau, _ = drive(act, [1.9, 2.0, 2.2, 2.05, 1.95, 2.1])
    np.testing.assert_array_equal(tau, 1.0)
    tau, _ = drive(act, [2.3])
    assert tau[0] == pytest.approx(0.5 * (2.3 - 0.2))


def test_saturation_bounds():
    act = scalar_actuator(0.6, 0.2, -0.1, uL=-10.0, uR=8.0)
    _, u = drive(act, np.linspace(0, 50, 200))
    assert u.max() == 8.0
    _, u = drive(act, np.linspace(50, -50, 400))
    assert u.min() == -10.0
    assert act.tau[0, 0, 0] == pytest.approx(0.6 * (-50 + 0.1))  # tau itself is not clipped


def test_unsaturated_command_range():
    act = Actuator.from_params(paper_params())
    lo, hi = act.unsaturated_command_range
    assert lo.shape == hi.shape == (6, 2)
    np.testing.assert_allclose(lo[0], [-10 / 0.6 - 0.1, -10 / 0.5 - 0.1])
    np.testing.assert_allclose(hi[0], [10 / 0.6 + 0.2, 10 / 0.5 + 0.2])
    # the rising branch reaches uR exactly at hi; the falling branch uL at lo
    np.testing.assert_allclose(act.p * (hi - act.Br), act.uR)
    np.testing.assert_allclose(act.p * (lo - act.Bl), act.uL)
    # beyond the range the output is saturated whatever the state
    for tau0 in (-30.0, 0.0, 30.0):
        act.reset(tau0)
        np.testing.assert_array_equal(act(np.broadcast_to(hi + 1e-6, act.shape)), act.uR[None])
        act.reset(tau0)
        np.testing.assert_array_equal(act(np.broadcast_to(lo - 1e-6, act.shape)), act.uL[None])
    glo, ghi = act.always_unsaturated_command_range
    np.testing.assert_allclose(glo[0], [-10 / 0.6 + 0.2, -10 / 0.5 + 0.2])
    np.testing.assert_allclose(ghi[0], [10 / 0.6 - 0.1, 10 / 0.5 - 0.1])
    for tau0 in (-30.0, 0.0, 30.0):
        act.reset(tau0)
        u = act(np.broadcast_to(ghi - 1e-6, act.shape))
        assert (u < act.uR).all()
        act.reset(tau0)
        u = act(np.broadcast_to(glo + 1e-6, act.shape))
        assert (u > act.uL).all()
    ideal = Actuator.from_params(paper_params(), nonlinear=False)
    assert np.isinf(ideal.unsaturated_command_range[1]).all()


# -------------------------------------------------------------- properties
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
param = st.tuples(
    st.floats(1e-3, 1e3),  # p
    st.floats(1e-6, 1e2),  # Br
    st.floats(-1e2, -1e-6),  # Bl
    st.floats(-1e4, -1e-6),  # uL
    st.floats(1e-6, 1e4),  # uR
)


@settings(max_examples=200, deadline=None)
@given(param, st.lists(finite, min_size=1, max_size=60))
def test_output_never_leaves_saturation_bounds(prm, vs):
    p, Br, Bl, uL, uR = prm
    act = scalar_actuator(p, Br, Bl, uL, uR)
    for v in vs:
        u = act(np.full(act.shape, v))
        assert (u >= uL).all() and (u <= uR).all()


@settings(max_examples=200, deadline=None)
@given(param, finite, st.lists(finite, min_size=1, max_size=60))
def test_backlash_output_between_the_two_lines(prm, tau0, vs):
    p, Br, Bl, uL, uR = prm
    act = scalar_actuator(p, Br, Bl, uL, uR)
    act.reset(tau0)
    tau = tau0
    for v in vs:
        prev = tau
        act(np.full(act.shape, v))
        tau = act.tau[0, 0, 0]
        lo, hi = p * (v - Br), p * (v - Bl)
        assert lo <= tau <= hi
        # it moves only when pushed, and then onto the pushing line
        if lo <= prev <= hi:
            assert tau == prev
        else:
            assert tau in (lo, hi)
        assert tau == backlash(prev, v, p, Br, Bl)


@settings(max_examples=100, deadline=None)
@given(
    st.integers(1, 4),
    st.integers(1, 5),
    st.data(),
)
def test_batched_equals_elementwise(B, N, data):
    shape = (N, 2)
    pos = hnp.arrays(np.float64, shape, elements=st.floats(0.05, 5.0))
    neg = hnp.arrays(np.float64, shape, elements=st.floats(-5.0, -0.05))
    p, Br, uR = data.draw(pos), data.draw(pos), data.draw(pos) * 4
    Bl, uL = data.draw(neg), data.draw(neg) * 4
    steps = data.draw(st.integers(1, 20))
    vs = data.draw(hnp.arrays(np.float64, (steps, B, N, 2), elements=st.floats(-30.0, 30.0)))
    act = Actuator(p, Br, Bl, uL, uR, batch_size=B)
    us = np.stack([act(v).copy() for v in vs])
    for b in range(B):
        for i in range(N):
            for m in range(2):
                single = scalar_actuator(p[i, m], Br[i, m], Bl[i, m], uL[i, m], uR[i, m])
                ref = [single(np.full(single.shape, v))[0, 0, 0] for v in vs[:, b, i, m]]
                np.testing.assert_array_equal(us[:, b, i, m], ref)
    # and equals the oracles (the compiled step against physics.formulas)
    tau = np.zeros((B, N, 2))
    for k, v in enumerate(vs):
        tau = backlash(tau, v, p, Br, Bl)
        np.testing.assert_array_equal(us[k], saturate(tau, uL, uR))


# ------------------------------------------------------------------- state
def test_reset_and_tau():
    act = Actuator.from_params(paper_params(3), batch_size=2)
    assert act.shape == (2, 3, 2)
    np.testing.assert_array_equal(act.tau, 0.0)
    act(np.full(act.shape, 5.0))
    assert (act.tau > 0).all()
    with pytest.raises(ValueError):
        act.tau[0, 0, 0] = 1.0  # read-only view
    act.reset()
    np.testing.assert_array_equal(act.tau, 0.0)
    tau0 = np.arange(12.0).reshape(2, 3, 2)
    act.reset(tau0)
    np.testing.assert_array_equal(act.tau, tau0)
    tau0[:] = 0.0  # copied
    assert act.tau[1, 2, 1] == 11.0
    act.reset(np.array([1.0, -1.0]))  # broadcast per input
    np.testing.assert_array_equal(act.tau[..., 0], 1.0)
    np.testing.assert_array_equal(act.tau[..., 1], -1.0)
    with pytest.raises(ValueError, match="broadcastable"):
        act.reset(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        act.reset(np.nan)


def test_same_sequence_after_reset_gives_same_outputs():
    act = Actuator.from_params(paper_params(), batch_size=3)
    rng = np.random.default_rng(0)
    vs = rng.normal(scale=10.0, size=(50, *act.shape))
    first = np.stack([act(v) for v in vs])
    act.reset()
    second = np.stack([act(v) for v in vs])
    np.testing.assert_array_equal(first, second)


def test_initial_state_zero_holds_for_small_commands():
    act = Actuator.from_params(paper_params())
    u = act(np.full(act.shape, 0.15))  # 0.15 < Br: inside the dead band
    np.testing.assert_array_equal(u, 0.0)
    u = act(np.full(act.shape, -0.05))  # > Bl
    np.testing.assert_array_equal(u, 0.0)


def test_call_out_and_broadcast():
    act = Actuator.from_params(paper_params(2), batch_size=2)
    out = np.empty(act.shape)
    res = act(np.full(act.shape, 3.0), out=out)
    assert res is out
    u2 = act([[3.0, 3.0], [3.0, 3.0]])  # broadcast from (N, 2), list input
    np.testing.assert_array_equal(u2, out)
    assert u2.shape == act.shape
    with pytest.raises(ValueError, match="does not broadcast"):
        act(np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match="does not broadcast"):
        act(np.zeros((2, 2, 2, 2)))


def test_nonlinear_false_passes_through():
    act = Actuator.from_params(paper_params(), batch_size=2, nonlinear=False)
    rng = np.random.default_rng(1)
    for _ in range(5):
        v = rng.normal(scale=100.0, size=act.shape)
        u = act(v)
        np.testing.assert_array_equal(u, v)
        assert u is not v
        np.testing.assert_array_equal(act.tau, v)


def test_from_params_matches_arrays():
    prm = paper_params(2)
    act = Actuator.from_params(prm, batch_size=4)
    np.testing.assert_array_equal(act.p, [[0.6, 0.5], [0.6, 0.5]])
    np.testing.assert_array_equal(act.Bl, -0.1)
    assert act.n_agents == 2 and act.batch_size == 4 and act.nonlinear
    assert not act.p.flags.writeable
    same = Actuator([[0.6, 0.5]] * 2, 0.2, -0.1, -10.0, 10.0, batch_size=4)
    v = np.linspace(-20, 20, 16).reshape(act.shape)
    np.testing.assert_array_equal(act(v), same(v))
    assert "n_agents=2" in repr(act)


# -------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"p": -0.6}, "'p' must be finite and > 0"),
        ({"p": 0.0}, "'p' must be finite and > 0"),
        ({"Br": -0.2}, "'Br' must be finite and > 0"),
        ({"Bl": 0.1}, "'Bl' must be finite and < 0"),
        ({"uL": 1.0}, "'uL' must be finite and < 0"),
        ({"uR": -1.0}, "'uR' must be finite and > 0"),
        ({"uR": np.inf}, "'uR' must be finite"),
        ({"p": np.nan}, "'p' must be finite"),
        ({"p": [[0.6, 0.5], [0.6, -1.0]]}, "manipulator_2, input 2"),
        ({"p": [0.6, 0.5, 0.4]}, "'p' of shape \\(3,\\) does not broadcast"),
        ({"p": "x"}, "'p' must be an array of real numbers"),
        ({"batch_size": 0}, "batch_size must be >= 1"),
        ({"batch_size": 1.5}, "batch_size must be an integer"),
        ({"n_agents": 0}, "n_agents must be >= 1"),
    ],
)
def test_bad_parameters_are_refused(kwargs, match):
    base = {"p": 0.6, "Br": 0.2, "Bl": -0.1, "uL": -10.0, "uR": 10.0, "n_agents": 2}
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        Actuator(**base)


def test_shape_must_be_n_by_2_without_n_agents():
    with pytest.raises(ValueError, match="must broadcast to shape \\(N, 2\\)"):
        Actuator(0.6, 0.2, -0.1, -10.0, 10.0)
    with pytest.raises(ValueError, match="must broadcast to shape \\(N, 2\\)"):
        Actuator(np.ones((3, 3)), 0.2, -0.1, -10.0, 10.0)
    with pytest.raises(ValueError, match="not broadcastable"):
        Actuator(np.ones((3, 2)), np.ones((4, 2)), -0.1, -10.0, 10.0)
    act = Actuator(np.ones((3, 2)), 0.2, -0.1, -10.0, 10.0)
    assert act.shape == (1, 3, 2)


def test_from_params_validation():
    with pytest.raises(ValueError, match="at least one"):
        Actuator.from_params([])
    with pytest.raises(ValueError, match="entry 1 must be an ActuatorParams"):
        Actuator.from_params([paper_params(1)[0], {"p": 1}])
