"""Validation of the parameter dataclasses: errors name the agent and the field."""

from __future__ import annotations

import dataclasses

import pytest

from flexmas_env.physics.parameters import ActuatorParams, ManipulatorParams

GOOD = dict(l=1.0, EI=2.0, T=10.0, Ih=0.1, m=2.5, rho=0.1, c=20.0, name="manipulator_3")
ACT = dict(
    p=(0.6, 0.5), Br=(0.2, 0.2), Bl=(-0.1, -0.1), uL=(-10, -10), uR=(10, 10), name="manipulator_2"
)


@pytest.mark.parametrize(
    "field,value",
    [
        ("l", 0.0),
        ("l", -1.0),
        ("EI", 0.0),
        ("rho", 0.0),
        ("Ih", 0.0),
        ("m", -0.1),
        ("T", -1.0),
        ("c", -1.0),
        ("EI", float("nan")),
        ("T", float("inf")),
        ("m", "heavy"),
    ],
)
def test_bad_manipulator_values_are_refused(field, value):
    with pytest.raises(ValueError, match=rf"manipulator_3: field '{field}'"):
        ManipulatorParams(**{**GOOD, field: value})


def test_zero_tip_mass_tension_and_damping_are_allowed():
    p = ManipulatorParams(**{**GOOD, "m": 0.0, "T": 0.0, "c": 0.0})
    assert p.m == 0.0


def test_replace_revalidates():
    p = ManipulatorParams(**GOOD)
    with pytest.raises(ValueError, match="field 'EI'"):
        dataclasses.replace(p, EI=-2.0)
    assert dataclasses.replace(p, EI=3.0).EI == 3.0


@pytest.mark.parametrize(
    "field,value",
    [
        ("Br", (0.0, 0.2)),
        ("Bl", (0.0, -0.1)),
        ("uL", (0.0, -10)),
        ("uR", (10, 0.0)),
        ("p", (0.0, 0.5)),
        ("p", (0.6, float("nan"))),
        ("uR", (1.0, 2.0, 3.0)),
    ],
)
def test_bad_actuator_values_are_refused(field, value):
    with pytest.raises(ValueError, match=rf"manipulator_2: field '{field}"):
        ActuatorParams(**{**ACT, field: value})


def test_actuator_scalar_applies_to_both_inputs():
    a = ActuatorParams(**{**ACT, "p": 0.7})
    assert a.p == (0.7, 0.7)
