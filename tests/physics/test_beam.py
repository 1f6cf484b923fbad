"""The finite-difference beam: textbook frequencies, statics, stencils, convergence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eigh

from flexmas_env.physics.beam import (
    SIGNAL_NAMES,
    cantilever_beta_l,
    clamped_frequencies,
    discretize,
    static_tip_deflection,
    static_tip_solution,
)
from flexmas_env.physics.parameters import ManipulatorParams

SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


def beam(**kw) -> ManipulatorParams:
    base = dict(l=1.0, EI=2.01, T=0.0, Ih=0.11, m=0.0, rho=0.11, c=0.0, name="manipulator_1")
    base.update(kw)
    return ManipulatorParams(**base)


def exact_frequencies(p: ManipulatorParams, k: int = 3) -> np.ndarray:
    bl = cantilever_beta_l(k, p.m / (p.rho * p.l))
    return bl**2 * np.sqrt(p.EI / (p.rho * p.l**4))


def test_cantilever_roots_are_the_textbook_values():
    np.testing.assert_allclose(cantilever_beta_l(3), [1.8751, 4.6941, 7.8548], atol=1e-4)


@pytest.mark.parametrize("m", [0.0, 0.3, 2.6])
def test_locked_hub_frequencies_match_the_clamped_free_beam(m):
    """T = 0, hub locked: first three modes within 0.5 % at n = 50 (with and without tip mass)."""
    p = beam(m=m)
    rel = clamped_frequencies(p, 50) / exact_frequencies(p) - 1
    assert np.all(np.abs(rel) < 5e-3), rel


def test_a_very_large_hub_inertia_locks_the_hub():
    """Full (theta, y) system, Ih -> infinity: the cantilever modes plus the rigid mode."""
    p = beam(m=0.5, Ih=1e9)
    model = discretize(p, 50)
    lam = eigh(model.K, model.M, eigvals_only=True)
    w = np.sqrt(np.clip(lam, 0, None))
    assert w[0] < 1e-3  # free rotation: the zero mode
    rel = w[1:4] / exact_frequencies(p) - 1
    assert np.all(np.abs(rel) < 5e-3), rel


def test_frequencies_converge_at_second_order():
    p = beam(m=0.5)
    exact = exact_frequencies(p)
    errors = np.array([np.abs(clamped_frequencies(p, n) / exact - 1) for n in (10, 20, 40, 80)])
    order = np.log2(errors[:-1] / errors[1:])
    assert np.all((order > 1.8) & (order < 2.2)), order


@pytest.mark.parametrize("T", [0.0, 10.02])
def test_static_tip_deflection_matches_the_closed_form(T):
    p = beam(T=T)
    F = 1.5
    exact = static_tip_deflection(p, F)
    y = static_tip_solution(p, 40, F)
    assert abs(y[-1] / exact["y_tip"] - 1) < 5e-3
    if T == 0.0:
        assert exact["y_tip"] == pytest.approx(F * p.l**3 / (3 * p.EI))


def test_closed_form_tends_to_the_tensionless_one():
    small = static_tip_deflection(beam(T=1e-6), 1.0)
    zero = static_tip_deflection(beam(T=0.0), 1.0)
    for key in zero:
        assert small[key] == pytest.approx(zero[key], rel=1e-5)


@pytest.mark.parametrize("T", [0.0, 10.02])
@pytest.mark.parametrize("name", ["y_tip", "dy_tip", "ddy_root", "dddy_tip"])
def test_boundary_signals_converge_at_second_order(T, name):
    """y(l), y'(l), y''(0) and y'''(l) from the stated stencils, on the static solution."""
    p = beam(T=T)
    exact = static_tip_deflection(p, 1.0)[name]
    errs = []
    for n in (10, 20, 40, 80):
        model = discretize(p, n)
        y = static_tip_solution(p, n, 1.0)
        z = np.concatenate([[0.0], y[1:], np.zeros(n + 1)])
        errs.append(abs((model.signals @ z)[SIG[name]] - exact))
    errs = np.array(errs)
    if errs.max() < 1e-8 * abs(exact):  # exact for T = 0 (cubic solution) up to round-off
        return
    order = np.log2(errs[:-1] / errs[1:])
    assert np.all(order > 1.8), (name, errs, order)
    assert errs[-1] / abs(exact) < 1e-3


def test_hub_row_is_equation_1d():
    """s' K y = T y(l) + EI y''(0) for any deflection: the discrete hub equation is (1d)."""
    p = beam(T=10.02)
    n = 20
    model = discretize(p, n)
    rng = np.random.default_rng(0)
    q = np.concatenate([[0.3], rng.normal(size=n)])
    z = np.concatenate([q, np.zeros(n + 1)])
    sig = model.signals @ z
    moment = model.s[1:] @ (model.K[1:, 1:] @ q[1:])
    assert moment == pytest.approx(p.T * sig[SIG["y_tip"]] + p.EI * sig[SIG["ddy_root"]])


def test_matrices_are_symmetric_and_definite():
    model = discretize(beam(T=10.0, c=20.0, m=2.6), 20)
    for mat in (model.M, model.K, model.C):
        np.testing.assert_allclose(mat, mat.T, atol=1e-12)
    assert np.linalg.eigvalsh(model.M).min() > 0
    kev = np.linalg.eigvalsh(model.K)
    assert kev.min() > -1e-9 and np.sum(kev < 1e-9 * kev.max()) == 1  # one zero mode


def test_zero_tip_mass_works():
    model = discretize(beam(m=0.0), 10)
    assert np.linalg.eigvalsh(model.M).min() > 0


def test_too_few_segments_is_refused():
    with pytest.raises(ValueError, match="manipulator_1.*n_segments"):
        discretize(beam(), 3)


def test_assemble_is_discretize_for_many_parameter_sets_at_once():
    """One implementation: the stacked assembly gives discretize's matrices, bit for bit."""
    from flexmas_env.physics.beam import assemble, beam_geometry

    rng = np.random.default_rng(2)
    f = rng.uniform(0.5, 1.5, (9, 6))
    sets = [
        beam(rho=0.11 * a, m=0.2 * b, Ih=0.11 * c, EI=2.01 * d, T=1.5 * e, c=0.03 * g)
        for a, b, c, d, e, g in f
    ]
    cols = np.array([[p.rho, p.m, p.Ih, p.EI, p.T, p.c] for p in sets]).T
    M, C, K = assemble(beam_geometry(1.0, 20), *cols)
    for k, p in enumerate(sets):
        model = discretize(p, 20)
        np.testing.assert_array_equal(M[k], model.M)
        np.testing.assert_array_equal(C[k], model.C)
        np.testing.assert_array_equal(K[k], model.K)
