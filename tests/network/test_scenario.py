"""The paper scenario and scenario validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexmas_env import paper_scenario
from flexmas_env.network.graph import SignedDigraph


def test_paper_scenario_numbers():
    sc = paper_scenario()
    assert sc.n_agents == 6
    assert sc.agent_names == tuple(f"manipulator_{i}" for i in range(1, 7))
    i = np.arange(1, 7)
    np.testing.assert_allclose([p.EI for p in sc.manipulators], 2.0 + 0.01 * i)
    np.testing.assert_allclose([p.T for p in sc.manipulators], 10.0 + 0.02 * i)
    np.testing.assert_allclose([p.Ih for p in sc.manipulators], 0.10 + 0.01 * i)
    np.testing.assert_allclose([p.m for p in sc.manipulators], 2.5 + 0.1 * i)
    np.testing.assert_allclose([p.rho for p in sc.manipulators], 0.1 + 0.01 * i)
    assert all(p.l == 1.0 and p.c == 20.0 for p in sc.manipulators)
    assert all(a.p == (0.6, 0.5) and a.uR == (10.0, 10.0) for a in sc.actuators)
    assert sc.theta_d == 0.5 and sc.h_hi == (25.0, 26.0) and sc.h_lo == (25.0, 26.0)
    np.testing.assert_array_equal(sc.graph.gauge, [1, 1, 1, -1, -1, -1])


def test_paper_disturbance_and_uncertainty_formulas():
    sc = paper_scenario()
    t = 0.37
    i = np.arange(1, 7)
    d = sc.disturbance(t)
    np.testing.assert_allclose(d[:, 0], 0.1 * i + np.sin(i * t) + np.sin(0.5 * i * t))
    np.testing.assert_allclose(d[:, 1], 0.1 * i + np.cos(t) + np.cos(0.5 * t))
    np.testing.assert_allclose(sc.disturbance.at_times(np.array([t, 2 * t]))[0], d)
    sig = np.random.default_rng(0).normal(size=(6, 9))
    f = sc.uncertainty.nonlinear(sig, t)
    np.testing.assert_allclose(f[:, 0], 0.2 * np.sin(sig[:, 4]) * sig[:, 5])
    np.testing.assert_allclose(f[:, 1], 0.1 * i * np.sin(sig[:, 0] * sig[:, 1]))
    lin = sc.uncertainty.linear_gain @ sig[..., None]
    np.testing.assert_allclose(lin[:, 0, 0], 0.1 * sig[:, 8])  # 0.1 y'''(l)
    np.testing.assert_allclose(lin[:, 1, 0], 0.2 * sig[:, 7])  # 0.2 y''(0)


def test_replace_gives_variants():
    sc = paper_scenario()
    heavy = tuple(dataclasses.replace(p, m=5.0) for p in sc.manipulators)
    sc2 = dataclasses.replace(sc, manipulators=heavy, theta_d=0.2)
    assert sc2.manipulators[0].m == 5.0 and sc2.theta_d == 0.2
    assert sc.manipulators[0].m != 5.0


def test_scenario_validation():
    sc = paper_scenario()
    with pytest.raises(ValueError, match="one entry per agent"):
        dataclasses.replace(sc, manipulators=sc.manipulators[:5])
    with pytest.raises(ValueError, match="h_hi"):
        dataclasses.replace(sc, h_hi=(25.0, -1.0))
    with pytest.raises(ValueError, match="theta_d"):
        dataclasses.replace(sc, theta_d=float("nan"))
    small = SignedDigraph.from_edges(2, [(1, 2, 1)], pinned=[1])
    with pytest.raises(ValueError, match="one entry per agent"):
        dataclasses.replace(sc, graph=small)


def test_scenarios_compare_by_value():
    assert paper_scenario() == paper_scenario()
    other = dataclasses.replace(paper_scenario(), theta_d=0.3)
    assert other != paper_scenario()


@pytest.mark.parametrize(
    "field, value, match",
    [
        (
            "graph",
            np.eye(6),
            r"field 'graph' must be a flexmas_env\.network\.graph\.SignedDigraph.*ndarray",
        ),
        ("graph", None, r"field 'graph' must be a .*SignedDigraph.*NoneType"),
        ("manipulators", 5, r"field 'manipulators' must be a tuple of ManipulatorParams"),
        ("manipulators", (1,) * 6, r"field 'manipulators' must hold ManipulatorParams.*int"),
        ("actuators", "abcdef", r"field 'actuators' must be a tuple of ActuatorParams"),
        (
            "actuators",
            paper_scenario().manipulators,
            r"field 'actuators' must hold ActuatorParams.*ManipulatorParams",
        ),
        ("theta_d", "0.5", r"field 'theta_d' must be a finite number \[rad\], got '0.5'"),
        ("theta_d", True, r"field 'theta_d' must be a finite number \[rad\], got True"),
        ("h_lo", 25.0, r"field 'h_lo' must be a pair of numbers"),
        ("h_hi", (25.0, "26"), r"field 'h_hi\[1\]' must be a finite number > 0, got '26'"),
        ("disturbance", 3.0, r"field 'disturbance' must be None or a callable"),
        ("uncertainty", lambda s, t: s, r"field 'uncertainty' must be None or an Uncertainty"),
        ("name", 7, r"field 'name' must be a str"),
    ],
)
def test_fields_of_the_wrong_type_raise_naming_the_field(field, value, match):
    # before: a numpy graph raised AttributeError ('ndarray' has no attribute 'n_agents'),
    # a non-iterable manipulators a TypeError, a string theta_d was converted
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(paper_scenario(), **{field: value})


def test_valid_variants_still_pass_the_type_checks():
    sc = paper_scenario()
    v = dataclasses.replace(
        sc,
        manipulators=list(sc.manipulators),  # any sequence, stored as a tuple
        theta_d=np.float32(0.25),
        h_lo=np.array([3.0, 4.0]),
        disturbance=lambda t: np.zeros((6, 2)),
        uncertainty=None,
    )
    assert isinstance(v.manipulators, tuple) and v.manipulators == sc.manipulators
    assert type(v.theta_d) is float and v.theta_d == 0.25
    assert v.h_lo == (3.0, 4.0) and all(type(h) is float for h in v.h_lo)
