"""The compiled physics pieces against the readable oracles of flexmas_env.physics.formulas
(the uncertainty's nonlinear part, the vibration energy); the actuator's are checked in
test_actuator.py, the step blocks' in tests/core/test_simulator.py."""

from __future__ import annotations

import dataclasses

import numpy as np

from flexmas_env.core.simulator import NetworkSimulator
from flexmas_env.network.scenario import paper_scenario
from flexmas_env.physics.beam import SIGNAL_NAMES, discretize
from flexmas_env.physics.disturbances import PaperUncertainty
from flexmas_env.physics.formulas import paper_nonlinear, vibration_energy


def test_the_compiled_nonlinear_uncertainty_is_its_formula():
    """:meth:`PaperUncertainty.nonlinear` (the compiled
    :func:`~flexmas_env.physics.pointwise.paper_nonlinear` of every row) against the oracle."""
    unc = PaperUncertainty(n_agents=6)
    rng = np.random.default_rng(0)
    sig = rng.normal(scale=2.0, size=(4, 3, 6, len(SIGNAL_NAMES)))
    want = paper_nonlinear(sig, unc.kernel_coef)
    assert want.shape == (4, 3, 6, 2)
    np.testing.assert_allclose(unc.nonlinear(sig, 0.0), want, rtol=1e-15, atol=1e-15)
    # the coefficients: 0.2 on the tip, 0.1 i on the hub
    np.testing.assert_array_equal(unc.kernel_coef[:, 0], 0.2)
    np.testing.assert_allclose(unc.kernel_coef[:, 1], 0.1 * np.arange(1, 7))


def test_the_compiled_vibration_energy_is_the_quadratic_form():
    """The simulator's vibration energy (the compiled pass on banded stiffness matrices,
    shared and per-copy parameters) against ``1/2 q' K q + 1/2 qd' Kv qd`` of the
    discretization of each copy's parameters."""
    sc = paper_scenario()
    n, B = 12, 3
    sim = NetworkSimulator(sc, n_segments=n, batch_size=B)
    ps = sc.manipulators
    own = [[dataclasses.replace(p, EI=1.3 * p.EI, T=0.7 * p.T, rho=1.1 * p.rho) for p in ps]]
    sim.set_parameters(np.array([False, True, False]), own)
    rng = np.random.default_rng(1)
    z = rng.normal(scale=0.05, size=(B, 6, sim.n_state))
    sim.reset(z)
    got = sim.vibration_energy()  # (B, N)
    for b in range(B):
        params = own[0] if b == 1 else ps
        for i, p in enumerate(params):
            want = vibration_energy(discretize(p, n), z[b, i])
            assert abs(got[b, i] - want) <= 1e-12 * abs(want), (b, i)
