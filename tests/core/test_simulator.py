"""Exact ZOH stepping: energy, stability, batching, the uncontrolled paper case."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexmas_env import NetworkSimulator, paper_scenario
from flexmas_env.physics.beam import SIGNAL_NAMES
from flexmas_env.physics.disturbances import FunctionUncertainty
from flexmas_env.physics.formulas import zoh_step_matrices

SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


def scenario_with(**manip_changes):
    sc = paper_scenario()
    manips = tuple(dataclasses.replace(p, **manip_changes) for p in sc.manipulators)
    return dataclasses.replace(sc, manipulators=manips)


def deflected_start(sim: NetworkSimulator, amplitude: float = 0.05) -> np.ndarray:
    s = sim.grid / sim.grid[:, -1:]
    shape = 0.5 * (3 * s**2 - s**3)  # static tip-load shape: satisfies (1b)
    theta = 0.1 * np.arange(1, sim.n_agents + 1)
    return sim.state_from_profile(theta, amplitude * shape[None], thetad=0.2, yd=0.3 * shape[None])


def test_energy_is_conserved_without_damping_input_or_uncertainty():
    sim = NetworkSimulator(
        scenario_with(c=0.0),
        n_segments=20,
        actuator_nonlinearity=False,
        disturbances=False,
        uncertainties=False,
    )
    sim.reset(deflected_start(sim))
    e0 = sim.energy()
    v = np.zeros((1, sim.n_agents, 2))
    drift = 0.0
    for _ in range(2000):  # 2 s
        sim.step(v)
        drift = max(drift, float(np.max(np.abs(sim.energy() / e0 - 1))))
    assert drift < 1e-6


def test_energy_balance_with_damping_and_a_time_varying_input():
    """E(t) - E(0) = int input power - int c xd^2, within 1 % of int |power|."""
    sim = NetworkSimulator(
        paper_scenario(),
        n_segments=20,
        actuator_nonlinearity=False,
        disturbances=False,
        uncertainties=False,
    )
    sim.reset(deflected_start(sim))
    dt = sim.dt
    e0 = sim.energy()
    xd0 = sim.signals[..., [SIG["xd_tip"], SIG["thetad"]]].copy()
    diss0 = sim.dissipation_rate()
    work = np.zeros_like(e0)
    abs_work = np.zeros_like(e0)
    dissipated = np.zeros_like(e0)
    for k in range(2000):
        t = k * dt
        F = np.stack([np.sin(7 * t) + 0.5, 0.3 * np.cos(5 * t)], axis=-1) * np.ones((1, 6, 1))
        sim.step(F)
        xd1 = sim.signals[..., [SIG["xd_tip"], SIG["thetad"]]].copy()
        diss1 = sim.dissipation_rate()
        p = np.sum(F * 0.5 * (xd0 + xd1), axis=-1) * dt  # F is held over the step
        work += p
        abs_work += np.abs(p) + 0.5 * (diss0 + diss1) * dt
        dissipated += 0.5 * (diss0 + diss1) * dt
        xd0, diss0 = xd1, diss1
    residual = sim.energy() - e0 - (work - dissipated)
    assert np.all(np.abs(residual) < 0.01 * abs_work), residual / abs_work


def test_angular_momentum_grows_at_the_applied_torque():
    """Hub equation: with c = 0, F1 = 0, d/dt (M qd)_theta = F2 exactly."""
    sim = NetworkSimulator(
        scenario_with(c=0.0), actuator_nonlinearity=False, disturbances=False, uncertainties=False
    )
    v = np.zeros((1, 6, 2))
    v[..., 1] = 0.7
    for _ in range(500):
        sim.step(v)
    nq = sim.n_segments + 1
    qd = sim.z[0, :, nq:]
    momentum = np.einsum("nj,nj->n", sim._M[:, 0, :], qd)
    np.testing.assert_allclose(momentum, 0.7 * 0.5, rtol=1e-9)


def linear_part_only(sc):
    """The scenario with only the linear part (0.1 y'''(l), 0.2 y''(0)) of its uncertainty."""
    gain = sc.uncertainty.linear_gain
    zero = FunctionUncertainty(lambda s, t: np.zeros(s.shape[:-1] + (2,)), 6, linear=gain)
    return dataclasses.replace(sc, uncertainty=zero)


def test_half_steps_equal_one_step():
    """The ZOH step is exact for the linear part: two steps of dt/2 equal one of dt."""
    sc = linear_part_only(paper_scenario())
    kw = dict(actuator_nonlinearity=False, disturbances=False)
    coarse = NetworkSimulator(sc, dt=1e-3, **kw)
    fine = NetworkSimulator(sc, dt=5e-4, **kw)
    z0 = deflected_start(coarse)
    coarse.reset(z0)
    fine.reset(z0)
    v = np.full((1, 6, 2), 0.8)
    for _ in range(50):
        coarse.step(v)
        fine.step(v)
        fine.step(v)
    np.testing.assert_allclose(coarse.z, fine.z, rtol=0, atol=1e-10 * np.abs(fine.z).max())


@pytest.mark.parametrize("n", [10, 20, 40, 80])
def test_zero_input_from_a_deflected_start_stays_bounded(n):
    """Full model (uncertainties on, disturbances off): finite and bounded over 2 s."""
    sim = NetworkSimulator(paper_scenario(), n_segments=n, disturbances=False)
    sim.reset(deflected_start(sim))
    v = np.zeros((1, 6, 2))
    peak = 0.0
    for _ in range(2000):
        sim.step(v)
        peak = max(peak, float(np.abs(sim.z).max()))
    assert np.all(sim.is_finite())
    assert peak < 10.0


@pytest.mark.parametrize("n", [10, 20, 40, 80])
def test_linear_model_is_asymptotically_stable_but_for_free_rotation(n):
    """With the linear uncertainty terms folded in, |eig(Phi)| < 1 except the rigid mode."""
    sc = paper_scenario()
    for i, p in enumerate(sc.manipulators):
        Phi, _ = zoh_step_matrices(p, n, 1e-3, sc.uncertainty.linear_gain[i])
        mods = np.sort(np.abs(np.linalg.eigvals(Phi)))
        assert abs(mods[-1] - 1.0) < 1e-9
        assert mods[-2] < 1.0 - 1e-6
    sim = NetworkSimulator(linear_part_only(sc), n_segments=n, disturbances=False)
    sim.reset(deflected_start(sim))
    e0 = sim.vibration_energy()
    for _ in range(2000):
        sim.step(np.zeros((1, 6, 2)))
    assert np.all(sim.vibration_energy() < 0.1 * e0)  # measured: < 0.03 e0 after 2 s


def test_batched_equals_unbatched():
    B = 3
    rng = np.random.default_rng(1)
    inputs = rng.uniform(-20, 20, size=(200, B, 6, 2))
    batched = NetworkSimulator(paper_scenario(), batch_size=B)
    singles = [NetworkSimulator(paper_scenario()) for _ in range(B)]
    for k in range(200):
        u = batched.step(inputs[k])
        for b, sim in enumerate(singles):
            ub = sim.step(inputs[k, b : b + 1])
            np.testing.assert_array_equal(u[b : b + 1], ub)
    for b, sim in enumerate(singles):
        np.testing.assert_allclose(batched.z[b], sim.z[0], rtol=0, atol=1e-12)
        # the signals apply stencils up to 1/(2 h^3) = 4000 to z: round-off grows with them
        np.testing.assert_allclose(batched.signals[b], sim.signals[0], rtol=0, atol=1e-9)


def test_case_1_without_control_the_tips_do_not_track():
    """The paper's Case 1: 20 s with zero command; no tip reaches a_i l theta_d."""
    sc = paper_scenario()
    sim = NetworkSimulator(sc)
    v = np.zeros((1, 6, 2))
    target = sc.graph.gauge * np.array([p.l for p in sc.manipulators]) * sc.theta_d
    worst_late = np.zeros(6)
    for k in range(20000):
        sim.step(v)
        if k >= 15000:
            err = np.abs(sim.signals[0, :, SIG["x_tip"]] - target)
            worst_late = np.maximum(worst_late, err)
            if k == 15000:
                best_late = err.copy()
            best_late = np.minimum(best_late, err)
    assert np.all(best_late > 0.3), best_late  # over the last 5 s, never within 0.3 m


def test_switches_remove_disturbance_and_uncertainty():
    sim = NetworkSimulator(paper_scenario(), disturbances=False, uncertainties=False)
    for _ in range(100):
        sim.step(np.zeros((1, 6, 2)))
    assert np.abs(sim.z).max() == 0.0


def test_a_user_uncertainty_replaces_the_paper_one():
    calls = []

    def f(signals, t):
        calls.append(t)
        out = np.zeros(signals.shape[:-1] + (2,))
        out[..., 1] = 1.0  # a constant hub torque
        return out

    sc = dataclasses.replace(paper_scenario(), uncertainty=FunctionUncertainty(f, 6))
    sim = NetworkSimulator(sc, disturbances=False, actuator_nonlinearity=False)
    ref = NetworkSimulator(
        paper_scenario(), disturbances=False, uncertainties=False, actuator_nonlinearity=False
    )
    for _ in range(10):
        sim.step(np.zeros((1, 6, 2)))
        ref.step(np.array([[[0.0, 1.0]] * 6]))
    assert len(calls) == 10
    np.testing.assert_allclose(sim.z, ref.z, atol=1e-14)


def test_bad_arguments_are_refused():
    sc = paper_scenario()
    with pytest.raises(ValueError, match="n_segments"):
        NetworkSimulator(sc, n_segments=3)
    with pytest.raises(ValueError, match="dt"):
        NetworkSimulator(sc, dt=0.0)
    with pytest.raises(ValueError, match="dt"):
        NetworkSimulator(sc, dt=float("nan"))
    with pytest.raises(ValueError, match="batch_size"):
        NetworkSimulator(sc, batch_size=0)
    sim = NetworkSimulator(sc)
    with pytest.raises(ValueError, match="z0"):
        sim.reset(np.full(sim.z.shape, np.nan))


def test_a_user_disturbance_function_replaces_the_paper_one():
    """Any callable d(t) -> (N, 2) works; it is evaluated at each step's midpoint."""
    times = []

    def d(t):
        times.append(t)
        return np.tile([0.0, 0.5], (6, 1))

    sc = dataclasses.replace(paper_scenario(), disturbance=d)
    sim = NetworkSimulator(sc, uncertainties=False, actuator_nonlinearity=False)
    ref = NetworkSimulator(
        paper_scenario(), disturbances=False, uncertainties=False, actuator_nonlinearity=False
    )
    for _ in range(5):
        sim.step(np.zeros((1, 6, 2)))
        ref.step(np.tile([0.0, 0.5], (1, 6, 1)))
    np.testing.assert_allclose(times, (np.arange(5) + 0.5) * 1e-3)
    np.testing.assert_allclose(sim.z, ref.z, atol=1e-14)


def _spread(p, rng, s=0.1):
    f = rng.uniform(1 - s, 1 + s, 6)
    return dataclasses.replace(
        p, EI=p.EI * f[0], T=p.T * f[1], Ih=p.Ih * f[2], m=p.m * f[3], rho=p.rho * f[4],
        c=p.c * f[5],
    )  # fmt: skip


@pytest.mark.parametrize("n", [4, 20])
def test_step_blocks_equal_one_at_a_time_expm(n):
    """The batched construction (matrices assembled for all sets, stacked solves, expm of the
    stack) against one scipy expm per set of continuous_system(discretize(p)): 1e-12."""
    from scipy.linalg import expm

    from flexmas_env.physics.beam import discretize
    from flexmas_env.physics.formulas import continuous_system
    from flexmas_env.physics.step_blocks import (
        BLOCK_CHUNK,
        step_block,
        step_blocks,
    )

    sc = paper_scenario()
    rng = np.random.default_rng(7)
    dt = 1e-3
    for i, p0 in enumerate(sc.manipulators):
        gain = sc.uncertainty.linear_gain[i]
        params = [_spread(p0, rng) for _ in range(BLOCK_CHUNK + 3)] + [p0]  # two batches
        G = step_blocks(params, n, dt, gain)
        S = 2 * (n + 1)
        assert G.shape == (len(params), S + 2, S + 2 + len(SIGNAL_NAMES))
        for k, p in enumerate(params):
            model = discretize(p, n)
            A, Bz = continuous_system(model, gain)
            aug = np.zeros((S + 2, S + 2))
            aug[:S, :S], aug[:S, S:] = A * dt, Bz * dt
            step = expm(aug)[:S]
            ref = np.zeros_like(G[k])
            ref[:, :S] = step.T
            ref[:, S + 2 :] = (model.signals @ step).T
            scale = np.abs(ref).max(axis=0)  # per column: the signals' scales differ
            assert np.all(np.abs(G[k] - ref) <= 1e-12 * np.maximum(scale, 1e-300))
        np.testing.assert_array_equal(step_block(p0, n, dt, gain), G[-1])  # the shared block


def test_zoh_step_matrices_are_the_step_blocks():
    from flexmas_env.physics.step_blocks import step_blocks

    sc = paper_scenario()
    p, gain = sc.manipulators[2], sc.uncertainty.linear_gain[2]
    Phi, Gamma = zoh_step_matrices(p, 20, 1e-3, gain)
    G = step_blocks([p], 20, 1e-3, gain)[0]
    np.testing.assert_array_equal(G[:, :42], np.hstack([Phi, Gamma]).T)
