"""flexmas_env.validation: one checker per kind, and every part of the project gives a value of
a kind the same answer (an integer field refuses 5.0 everywhere, a number field a string)."""

import re

import numpy as np
import pytest

from flexmas_env.core.env_config import make_config
from flexmas_env.core.options import check_num_envs
from flexmas_env.core.plain_data import env_kwargs_from_data
from flexmas_env.learning.decisions import _positive_float
from flexmas_env.network.generator import random_scenario
from flexmas_env.network.graph import SignedDigraph
from flexmas_env.network.scenario_data import scenario_from_data
from flexmas_env.physics.parameters import ManipulatorParams
from flexmas_env.physics.parameters import check_int as physics_check_int
from flexmas_env.reference.gains import paper_gains, paper_trigger_params
from flexmas_env.reference.interface import ControllerOptions
from flexmas_env.reference.triggers import make_trigger
from flexmas_env.validation import (
    check_bool,
    check_choice,
    check_int,
    check_real,
    check_real_array,
    field_of,
    in_range,
    is_integer,
    is_real,
    range_text,
    readonly,
)

# ================================================================== the checkers


@pytest.mark.parametrize("value", [5, np.int64(5), np.uint8(5), np.int32(5)])
def test_an_integer_is_an_int_or_a_numpy_integer(value):
    assert is_integer(value)
    out = check_int(value, "x", low=1)
    assert out == 5 and type(out) is int


@pytest.mark.parametrize(
    "value", [5.0, np.float64(5.0), True, np.bool_(True), "5", None, np.array(5), 5 + 0j]
)
def test_an_integer_field_refuses_floats_bools_strings(value):
    assert not is_integer(value)
    with pytest.raises(ValueError, match=rf"^x must be an integer, got {re.escape(repr(value))}$"):
        check_int(value, "x")


def test_the_5_0_case():
    with pytest.raises(ValueError) as info:
        check_int(5.0, "frame_skip")
    assert str(info.value) == "frame_skip must be an integer, got 5.0"


def test_integer_ranges_are_named():
    assert check_int(1, "n", low=1, high=3) == 1 and check_int(3, "n", low=1, high=3) == 3
    with pytest.raises(ValueError, match=r"^n must be an integer >= 1, got 0$"):
        check_int(0, "n", low=1)
    with pytest.raises(ValueError, match=r"^n must be an integer in \[1, 3\], got 4$"):
        check_int(4, "n", low=1, high=3)
    with pytest.raises(ValueError, match=r"^c must be an integer in \[0, 2\), got 2$"):
        check_int(2, "c", low=0, high=2, high_open=True)
    assert check_int(None, "seed", low=0, optional=True) is None
    with pytest.raises(ValueError, match=r"^seed must be None or an integer >= 0, got -1$"):
        check_int(-1, "seed", low=0, optional=True)
    with pytest.raises(ValueError, match="must be an integer"):
        check_int(None, "seed", low=0)  # None only when optional


@pytest.mark.parametrize("value", [2, 2.5, np.float32(2.5), np.int64(2), np.float64(-0.0)])
def test_a_real_number_is_an_int_or_a_float(value):
    assert is_real(value)
    out = check_real(value, "x")
    assert out == float(value) and type(out) is float


@pytest.mark.parametrize(
    "value", ["2.5", True, np.bool_(False), None, np.nan, np.inf, -np.inf, [1.0], 1 + 1j]
)
def test_a_number_field_refuses_strings_bools_and_non_finite_values(value):
    with pytest.raises(ValueError, match=r"^x must be a finite number, got "):
        check_real(value, "x")


def test_real_ranges_and_units_are_named():
    with pytest.raises(ValueError, match=r"^dt must be a finite number > 0 \[s\], got 0.0$"):
        check_real(0.0, "dt", low=0.0, low_open=True, unit="s")
    with pytest.raises(ValueError, match=r"^p must be a finite number in \[0, 100\) \[%\]"):
        check_real(100.0, "p", low=0.0, high=100.0, high_open=True, unit="%")
    with pytest.raises(ValueError, match=r"^Bl must be a finite number < 0, got 0.1$"):
        check_real(0.1, "Bl", high=0.0, high_open=True)
    assert check_real(0.0, "m", low=0.0) == 0.0 and check_real(-0.1, "Bl", high=0.0) == -0.1
    assert check_real(None, "g_max", low=0.0, low_open=True, optional=True) is None
    with pytest.raises(ValueError, match=r"^g_max must be None or a finite number > 0, got -1"):
        check_real(-1, "g_max", low=0.0, low_open=True, optional=True)


def test_range_text_and_in_range():
    assert range_text() == ""
    assert range_text(0.0, low_open=True) == "> 0"
    assert range_text(1) == ">= 1"
    assert range_text(high=0.0, high_open=True) == "< 0"
    assert range_text(high=0.0) == "<= 0"
    assert range_text(4, 500) == "in [4, 500]"
    assert range_text(0.0, 100.0, high_open=True) == "in [0, 100)"
    assert range_text(0.0, 1.0, low_open=True) == "in (0, 1]"
    assert range_text(1e-3, 1.0) == "in [0.001, 1]"
    assert not in_range(float("nan"))
    assert in_range(1.0, 1.0) and not in_range(1.0, 1.0, low_open=True)
    assert in_range(2.0, 1.0, 2.0) and not in_range(2.0, 1.0, 2.0, high_open=True)


def test_field_of_names_the_agent_and_the_field():
    assert field_of("manipulator_3", "EI") == "manipulator_3: field 'EI'"


def test_check_bool():
    assert check_bool(True, "b") is True and check_bool(np.bool_(False), "b") is False
    for bad in (1, 0, "True", None, 1.0):
        with pytest.raises(ValueError, match=r"^b must be a bool \(True or False\), got "):
            check_bool(bad, "b")


def test_check_choice():
    choices = ("boundary", "profile")
    assert check_choice("profile", "mode", choices) == "profile"
    out = check_choice(np.str_("boundary"), "mode", choices)
    assert out == "boundary" and type(out) is str  # the declared entry itself
    assert check_choice(None, "mode", choices, optional=True) is None
    one_of = r"one of \('boundary', 'profile'\)"
    with pytest.raises(ValueError, match=rf"^mode must be {one_of}, got 'x'$"):
        check_choice("x", "mode", choices)
    with pytest.raises(ValueError, match=rf"^mode must be None or {one_of}, got 'x'$"):
        check_choice("x", "mode", choices, optional=True)
    with pytest.raises(ValueError, match="must be one of"):
        check_choice(None, "mode", choices)
    with pytest.raises(ValueError, match="must be one of"):
        check_choice(np.array(["boundary"]), "mode", choices)  # no ambiguous truth value


def test_check_real_array_shapes_and_broadcast():
    a = check_real_array([1, 2], "k", shapes=[(2,)])
    assert a.dtype == np.float64 and a.tolist() == [1.0, 2.0]
    assert check_real_array(3.0, "k", shapes=[(2,), (4, 2)], broadcast=(4, 2)).shape == (4, 2)
    assert check_real_array(np.ones((7, 2)), "k", shapes=[(2,), ("N", 2)]).shape == (7, 2)
    with pytest.raises(ValueError, match=r"^k must have shape \(N, 2\), got shape \(3,\)$"):
        check_real_array(np.ones(3), "k", shapes=[("N", 2)])
    with pytest.raises(ValueError, match=r"^k must have shape \(N, 2\), got shape \(0, 2\)$"):
        check_real_array(np.ones((0, 2)), "k", shapes=[("N", 2)])
    with pytest.raises(
        ValueError, match=r"^k must be a scalar or have shape \(2,\) or \(6, 2\), got shape"
    ):
        check_real_array(np.ones(3), "k", shapes=[(2,), (6, 2)], broadcast=(6, 2))


def test_check_real_array_values():
    for bad in (["1", 2], [True, False], np.array([1.0, None], dtype=object), [1j, 2]):
        with pytest.raises(ValueError, match=r"^k must be an array of real numbers, got "):
            check_real_array(bad, "k")
    with pytest.raises(ValueError, match=r"^k must be finite, got "):
        check_real_array([1.0, np.nan], "k")
    with pytest.raises(
        ValueError, match=r"^W must be an array of real numbers, got \[\[0, 1\], \[1\]\]"
    ):
        check_real_array([[0, 1], [1]], "W")  # ragged
    assert np.isnan(check_real_array([np.nan, 1.0], "W", finite=False)[0])  # the caller's
    with pytest.raises(ValueError, match=r"^k must be > 0 everywhere, got "):
        check_real_array([1.0, 0.0], "k", low=0.0, low_open=True)
    assert check_real_array([1.0, 0.0], "k", low=0.0).tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match=r"^k must be in \[0, 1\] everywhere"):
        check_real_array([0.5, 1.5], "k", low=0.0, high=1.0)


def test_readonly_is_a_frozen_view_that_leaves_the_array_alone():
    a = np.arange(4.0)
    v = readonly(a)
    assert np.shares_memory(a, v) and not v.flags.writeable and a.flags.writeable
    with pytest.raises(ValueError):
        v[0] = 1.0
    a[0] = 7.0  # the owner still updates it in place: the view follows
    assert v[0] == 7.0


# ========================================================= the same answer everywhere
#: Every surface that takes an integer, given 5.0 (or 6.0): the same refusal, naming the
#: field and the allowed range.
INTEGER_FIELDS = {
    "options": lambda v: make_config(frame_skip=v),
    "options max_cycles": lambda v: make_config(max_cycles=v),
    "vector options": lambda v: check_num_envs(v),
    "plain data options": lambda v: env_kwargs_from_data({"frame_skip": v}),
    "plain data graph": lambda v: scenario_from_data(
        {"manipulators": "x", "actuators": "x", "graph": {"n_agents": v, "edges": [], "pinned": 1}}
    ),
    "plain data generator": lambda v: scenario_from_data(
        {"generator": "random", "n_agents": v, "seed": 0}
    ),
    "generator": lambda v: random_scenario(v, 0),
    "generator leader_links": lambda v: random_scenario(6, 0, leader_links=v),
    "graph": lambda v: SignedDigraph.from_edges(v, [], [1]),
    "gains": lambda v: paper_gains(v),
    "trigger parameters": lambda v: paper_trigger_params(v),
    "triggers": lambda v: make_trigger("paper", 6).reset(v, 6),
    "physics": lambda v: physics_check_int("manipulator_1", "n_segments", v, 4),
}


@pytest.mark.parametrize("where", sorted(INTEGER_FIELDS))
def test_an_integer_field_given_5_0_gets_the_same_answer_everywhere(where):
    with pytest.raises(ValueError, match=r"must be (None or )?an integer( .*)?, got 5\.0$"):
        INTEGER_FIELDS[where](5.0)
    with pytest.raises(ValueError, match=r"must be (None or )?an integer( .*)?, got True$"):
        INTEGER_FIELDS[where](True)


def test_numpy_integers_are_integers_everywhere():
    assert make_config(frame_skip=np.int64(5)).frame_skip == 5
    assert check_num_envs(np.int32(2)) == 2
    assert random_scenario(np.int64(6), np.int64(0)) == random_scenario(6, 0)
    assert paper_gains(np.int64(6)).n_agents == 6
    assert paper_trigger_params(np.int64(3)).n_agents == 3
    assert SignedDigraph.from_edges(np.int64(1), [], [np.int64(1)]).n_agents == 1


#: Every surface that takes a real number, given the string "0.5" (or True): the same
#: refusal, "must be a finite number ...".
REAL_FIELDS = {
    "options": lambda v: make_config(dt=v),
    "plain data": lambda v: scenario_from_data(
        {"generator": "random", "n_agents": 6, "seed": 0, "edge_probability": v}
    ),
    "generator": lambda v: random_scenario(6, 0, antagonistic_fraction=v),
    "modes": lambda v: _positive_float("residual_fraction", v, 1.0),
    "gains": lambda v: paper_gains().replace(decay_rate=v),
    "controller options": lambda v: ControllerOptions(phi_floor=v),
    "parameters": lambda v: ManipulatorParams(
        l=v, EI=2.0, T=10.0, Ih=0.1, m=2.5, rho=0.1, c=20.0, name="manipulator_3"
    ),
}


@pytest.mark.parametrize("where", sorted(REAL_FIELDS))
@pytest.mark.parametrize("value", ["0.5", True, float("nan")])
def test_a_number_field_gets_the_same_answer_everywhere(where, value):
    got = re.escape(repr(value))
    with pytest.raises(ValueError, match=rf"must be a finite number( .*)?, got {got}$"):
        REAL_FIELDS[where](value)
