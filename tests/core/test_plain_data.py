"""flexmas_env.core.plain_data: every option of parallel_env / vector_env as plain data."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import flexmas_env
from flexmas_env import paper_scenario, random_scenario
from flexmas_env.core.plain_data import env_kwargs_from_data, env_kwargs_to_data
from flexmas_env.network.generator import CycledUncertainty
from flexmas_env.network.scenario_data import (
    callable_name,
    resolve_callable,
    scenario_from_data,
    scenario_to_data,
)
from flexmas_env.physics.disturbances import (
    FunctionUncertainty,
    PaperUncertainty,
    SinusoidalDisturbance,
)

ME = __name__  # "tests.core.test_plain_data": the user callables below are named from here


# ------------------------------------------------------------ user callables
def small_disturbance(t: float) -> np.ndarray:
    return np.full((6, 2), 0.05 * np.sin(t))


def damping_uncertainty(signals: np.ndarray, t: float) -> np.ndarray:
    return -0.01 * signals[..., :2]


def make_disturbance(scale: float = 1.0, n: int = 6) -> SinusoidalDisturbance:
    return SinusoidalDisturbance(
        np.zeros((n, 2)), np.full((n, 2, 1), scale), np.ones((n, 2, 1)), np.zeros((n, 2, 1))
    )


def make_small_scenario(n_agents: int = 4) -> flexmas_env.NetworkScenario:
    return random_scenario(n_agents, seed=1, name="small")


PAPER_SC = paper_scenario()


def roundtrip(sc):
    data = scenario_to_data(sc)
    data = json.loads(json.dumps(data))  # plain: survives JSON
    back = scenario_from_data(data)
    assert back == sc
    return data


# ================================================================ round trips
def test_paper_is_a_name():
    assert roundtrip(paper_scenario()) == "paper"
    assert scenario_from_data(None) == paper_scenario()
    assert scenario_from_data("paper") == paper_scenario()
    sc = paper_scenario()
    assert scenario_from_data(sc) is sc


@pytest.mark.parametrize("extra", [{}, {"disturbance_indices": "cycle"}])
def test_generated_by_name_and_seed(extra):
    sc = random_scenario(12, seed=3, **extra)
    assert roundtrip(sc) == {"generator": "random", "n_agents": 12, "seed": 3, **extra}
    assert scenario_from_data({"generator": "random", "n_agents": 12, "seed": 3, **extra}) == sc


def test_generated_with_other_options_falls_back_to_fields():
    sc = random_scenario(8, seed=1, edge_probability=0.3, antagonistic_fraction=0.25)
    data = roundtrip(sc)
    assert isinstance(data, dict) and "graph" in data and "generator" not in data
    assert (
        scenario_from_data(
            {
                "generator": "random",
                "n_agents": 8,
                "seed": 1,
                "edge_probability": 0.3,
                "antagonistic_fraction": 0.25,
            }
        )
        == sc
    )


def test_field_dict_round_trips():
    variants = [
        dataclasses.replace(PAPER_SC, h_lo=(4.0, 4.0), h_hi=(5.0, 6.0), name="tight"),
        dataclasses.replace(PAPER_SC, disturbance=None, uncertainty=None),
        dataclasses.replace(PAPER_SC, theta_d=-0.3),
        dataclasses.replace(PAPER_SC, disturbance=make_disturbance(0.5)),
        dataclasses.replace(PAPER_SC, uncertainty=PaperUncertainty(6, coef_tip=0.5)),
        dataclasses.replace(
            random_scenario(9, seed=2, disturbance_indices="cycle"), name="cycled9"
        ),
        dataclasses.replace(
            PAPER_SC,
            manipulators=tuple(
                dataclasses.replace(m, name=f"arm{i}") for i, m in enumerate(PAPER_SC.manipulators)
            ),
        ),
    ]
    for sc in variants:
        data = roundtrip(sc)
        assert isinstance(data, dict)
    cyc = scenario_to_data(variants[5])
    assert cyc["uncertainty"] == {"type": "cycled", "base": "paper", "n_agents": 9}
    assert cyc["disturbance"]["type"] == "sinusoidal"
    assert scenario_to_data(variants[0])["disturbance"] == "paper"
    assert scenario_to_data(variants[0])["graph"] == "paper"


def test_user_callables_round_trip():
    sc = dataclasses.replace(
        PAPER_SC,
        disturbance=small_disturbance,
        uncertainty=FunctionUncertainty(damping_uncertainty, 6),
    )
    data = roundtrip(sc)
    assert data["disturbance"] == f"{ME}:small_disturbance"
    assert data["uncertainty"] == {
        "type": "function",
        "fn": f"{ME}:damping_uncertainty",
        "n_agents": 6,
    }
    # a bare function as uncertainty is wrapped in FunctionUncertainty
    data["uncertainty"] = f"{ME}:damping_uncertainty"
    back = scenario_from_data(data)
    assert isinstance(back.uncertainty, FunctionUncertainty)
    assert back.uncertainty.fn is damping_uncertainty


def test_factories():
    data = scenario_to_data(dataclasses.replace(PAPER_SC, name="f"))
    data["disturbance"] = {"factory": f"{ME}:make_disturbance", "kwargs": {"scale": 0.2}}
    sc = scenario_from_data(data)
    assert sc.disturbance == make_disturbance(0.2)
    assert scenario_from_data(
        {"factory": f"{ME}:make_small_scenario", "kwargs": {"n_agents": 5}}
    ) == make_small_scenario(5)
    assert scenario_from_data(f"{ME}:make_small_scenario") == make_small_scenario()
    assert scenario_from_data(f"{ME}:PAPER_SC") is PAPER_SC
    assert scenario_from_data(
        {"generator": f"{ME}:make_small_scenario", "n_agents": 3}
    ) == make_small_scenario(3)


def test_shorthands():
    one_arm = dataclasses.asdict(PAPER_SC.manipulators[0])
    one_arm.pop("name")
    one_act = {"p": [0.6, 0.5], "Br": 0.2, "Bl": -0.1, "uL": -10, "uR": 10}
    sc = scenario_from_data(
        {
            "manipulators": one_arm,
            "actuators": one_act,
            "graph": {"W": PAPER_SC.graph.W.tolist(), "pinned": [1, 0, 0, 0, 0, 0]},
            "disturbance": "paper",
            "uncertainty": {"type": "paper"},
        }
    )
    assert sc.n_agents == 6 and sc.graph == PAPER_SC.graph
    assert sc.manipulators[5].name == "manipulator_6" and sc.manipulators[5].EI == one_arm["EI"]
    assert sc.actuators[0].Br == (0.2, 0.2)
    assert sc.uncertainty == PaperUncertainty(6)
    assert sc.disturbance == flexmas_env.physics.disturbances.paper_disturbance(6)
    assert sc.name == "custom"
    cyc = scenario_from_data(
        {
            **scenario_to_data(dataclasses.replace(PAPER_SC, name="c")),
            "uncertainty": {"type": "cycled", "base": {"type": "paper", "n_agents": 3}},
        }
    )
    assert cyc.uncertainty == CycledUncertainty(PaperUncertainty(3), 6)


def test_callable_names():
    assert callable_name(small_disturbance) == f"{ME}:small_disturbance"
    assert callable_name(lambda t: t) is None
    assert resolve_callable("flexmas_env.network.scenario:paper_scenario") is paper_scenario
    assert (
        resolve_callable("flexmas_env.network.generator:CycledUncertainty.nonlinear")
        is CycledUncertainty.nonlinear
    )


# ===================================================================== errors
PAPER_FIELDS = scenario_to_data(dataclasses.replace(PAPER_SC, name="fields"))


def fields(**change):
    out = json.loads(json.dumps(PAPER_FIELDS))
    out.update(change)
    return out


@pytest.mark.parametrize(
    "data, match",
    [
        (5, r"^scenario: must be a NetworkScenario"),
        ("nope", r"^scenario: make_scenario: unknown scenario name 'nope'"),
        ({"generator": "nope"}, r"^scenario.generator: unknown generator 'nope'"),
        (
            {"generator": "random", "n_agents": 4},
            r"^scenario: .*needs the argument\(s\) \['seed'\]",
        ),
        ({"generator": "random", "n_agents": 4, "seed": 0, "colour": 1}, r"colour"),
        ({"generator": "random", "n_agents": 0, "seed": 0}, r"^scenario: .*'n_agents'"),
        ({"manipulators": []}, r"^scenario: missing field\(s\) \['actuators', 'graph'\]"),
        (fields(speed=3), r"^scenario: unknown field\(s\) \['speed'\]"),
        (fields(graph=7), r"^scenario.graph: must be 'paper'"),
        (
            fields(graph={"n_agents": 6, "edges": [[1, 2, 1]]}),
            r"^scenario.graph: missing field\(s\) \['pinned'\]",
        ),
        (
            fields(graph={"n_agents": 2, "edges": [[1, 2, 3]], "pinned": [1]}),
            r"^scenario.graph: .*sign must be \+1 or -1",
        ),
        (
            fields(graph={"n_agents": 2, "edges": [[1, 2, 1]], "pinned": [2]}),
            r"^scenario.graph: no directed path from the leader to manipulator_1",
        ),
        (fields(graph={"W": [[0, 1], [1, 0]]}), r"^scenario.graph: 'W' needs 'pinned'"),
        (fields(graph={"W": "x", "pinned": [1]}), r"^scenario.graph.W: must be a"),
        (fields(manipulators="abc"), r"^scenario.manipulators: must be a list of dicts"),
        (
            fields(manipulators=PAPER_FIELDS["manipulators"][:5]),
            r"^scenario: scenario: field 'manipulators' needs one entry per agent",
        ),
        (
            fields(manipulators=[{**m, "EI": -1.0} for m in PAPER_FIELDS["manipulators"]]),
            r"^scenario.manipulators\[0\]: manipulator_1: field 'EI' must be a finite number > 0",
        ),
        (fields(manipulators=[{"l": 1.0}] * 6), r"^scenario.manipulators\[0\]: .*missing"),
        (
            fields(manipulators=[{**m, "mass": 1} for m in PAPER_FIELDS["manipulators"]]),
            r"^scenario.manipulators\[0\]: unknown field\(s\) \['mass'\]",
        ),
        (
            fields(manipulators={"l": 1.0, "name": "x"}),
            r"^scenario.manipulators.name: a single entry for all agents takes no 'name'",
        ),
        (
            fields(actuators=[{**a, "uR": [1, 2, 3]} for a in PAPER_FIELDS["actuators"]]),
            r"^scenario.actuators\[0\]: manipulator_1: field 'uR' needs one value per input",
        ),
        (fields(h_lo=[1.0]), r"^scenario: scenario: field 'h_lo' needs 2 values"),
        (fields(theta_d="0.5"), r"^scenario: scenario: field 'theta_d' must be a finite number"),
        (fields(disturbance=3), r"^scenario.disturbance: must be None, 'paper'"),
        (fields(disturbance={"type": "square"}), r"^scenario.disturbance: a dict needs 'type'"),
        (
            fields(disturbance={"type": "sinusoidal", "offset": [0]}),
            r"^scenario.disturbance: missing field\(s\) \['amplitude', 'omega', 'phase'\]",
        ),
        (
            fields(
                disturbance={
                    "type": "sinusoidal",
                    "offset": [[0, 0]],
                    "amplitude": [1],
                    "omega": [1],
                    "phase": [0],
                }
            ),
            r"^scenario.disturbance: disturbance: fields 'amplitude' and 'omega' must share",
        ),
        (fields(disturbance="no_colon"), r"^scenario.disturbance: a user callable must be"),
        (
            fields(disturbance="no_such_module_xyz:f"),
            r"^scenario.disturbance: cannot import module 'no_such_module_xyz'",
        ),
        (
            fields(disturbance=f"{ME}:nothing_here"),
            r"^scenario.disturbance: module "
            r"'tests.core.test_plain_data' has no attribute 'nothing_here'",
        ),
        (fields(disturbance=f"{ME}:ME"), r"^scenario.disturbance: "
            r"'tests.core.test_plain_data:ME' is not"),
        (
            fields(disturbance={"factory": f"{ME}:make_disturbance", "kwargs": {"bad": 1}}),
            r"^scenario.disturbance: "
            r"tests.core.test_plain_data:make_disturbance\(\*\*kwargs\) failed",
        ),
        (
            fields(disturbance={"factory": f"{ME}:make_disturbance", "kw": {}}),
            r"^scenario.disturbance: a factory takes the keys",
        ),
        (fields(uncertainty={"type": "linear"}), r"^scenario.uncertainty: a dict needs 'type'"),
        (
            fields(uncertainty={"type": "paper", "coef": 1}),
            r"^scenario.uncertainty: unknown field\(s\) \['coef'\]",
        ),
        (fields(uncertainty={"type": "cycled"}), r"^scenario.uncertainty: missing field 'base'"),
        (fields(uncertainty={"type": "function"}), r"^scenario.uncertainty: missing field 'fn'"),
        (
            fields(uncertainty=f"{ME}:ME"),
            r"^scenario.uncertainty: must be an Uncertainty or a function",
        ),
        (fields(uncertainty=1.5), r"^scenario.uncertainty: must be None, 'paper'"),
        (f"{ME}:ME", r"^scenario: 'tests.core.test_plain_data:ME' gave "
            r"a str, not a NetworkScenario"),
    ],
)
def test_errors_name_the_field(data, match):
    with pytest.raises(ValueError, match=match):
        scenario_from_data(data)


def test_to_data_errors():
    with pytest.raises(ValueError, match=r"^scenario: must be a NetworkScenario"):
        scenario_to_data("paper")
    sc = dataclasses.replace(PAPER_SC, disturbance=lambda t: np.zeros((6, 2)))
    with pytest.raises(ValueError, match=r"^scenario.disturbance: a function has no plain form"):
        scenario_to_data(sc)
    sc = dataclasses.replace(PAPER_SC, uncertainty=FunctionUncertainty(lambda s, t: s, 6))
    with pytest.raises(ValueError, match=r"^scenario.uncertainty.fn: the function has no"):
        scenario_to_data(sc)


@pytest.mark.parametrize(
    "cfg, vector, match",
    [
        ("paper", False, r"^env_config: must be a dict"),
        ({"horizon": 1.0, "num_envs": 2}, False, r"^env_config: unknown field\(s\) \['num_envs'\]"),
        ({"horizn": 1.0}, True, r"^env_config: unknown field\(s\) \['horizn'\]"),
        ({"dt": -1.0}, False, r"^env_config: flexmas_v0: dt must be a finite number > 0"),
        ({"horizon": float("inf")}, False, r"^env_config.horizon: must be a finite number"),
        ({"reward_weights": {"alpha3": 1}}, False, r"^env_config: flexmas_v0: .*alpha3"),
        ({"scenario": {"generator": "x"}}, False, r"^env_config.scenario.generator: unknown"),
    ],
)
def test_env_kwargs_errors(cfg, vector, match):
    with pytest.raises(ValueError, match=match):
        env_kwargs_from_data(cfg, vector=vector)


# ============================================================ envs from data
def _rollout(env, steps: int, seed: int = 4):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out = [np.stack([obs[a] for a in env.possible_agents])]
    for _ in range(steps):
        act = {a: rng.uniform(-1, 1, 4).astype(np.float32) for a in env.possible_agents}
        obs, rew, term, trunc, _ = env.step(act)
        out.append(np.stack([obs[a] for a in env.possible_agents]))
        out.append(
            np.array([rew[a] for a in env.possible_agents])[:, None].repeat(
                obs[env.possible_agents[0]].shape[-1], axis=1
            )
        )
        if any(term.values()) or any(trunc.values()):
            break
    return np.stack(out)


CASES = [
    (
        {
            "scenario": "paper",
            "horizon": 0.05,
            "frame_skip": 5,
            "init_angle": 0.2,
            "reward_weights": {"trigger": 0.01},
        },
        dict(
            scenario=paper_scenario(),
            horizon=0.05,
            frame_skip=5,
            init_angle=0.2,
            reward_weights=flexmas_env.RewardWeights(trigger=0.01),
        ),
    ),
    (
        {
            "scenario": {"generator": "random", "n_agents": 9, "seed": 3},
            "horizon": 0.05,
            "param_spread": 5.0,
            "randomize_disturbance_phase": True,
            "n_segments": 6,
        },
        dict(
            scenario=random_scenario(9, seed=3),
            horizon=0.05,
            param_spread=5.0,
            randomize_disturbance_phase=True,
            n_segments=6,
        ),
    ),
    (
        {
            "scenario": {
                **PAPER_FIELDS,
                "disturbance": f"{ME}:small_disturbance",
                "uncertainty": f"{ME}:damping_uncertainty",
            },
            "max_cycles": 30,
            "observation_mode": "boundary",
        },
        dict(
            scenario=dataclasses.replace(
                PAPER_SC,
                name="fields",
                disturbance=small_disturbance,
                uncertainty=FunctionUncertainty(damping_uncertainty, 6),
            ),
            max_cycles=30,
            observation_mode="boundary",
        ),
    ),
]


@pytest.mark.parametrize("data, objects", CASES)
def test_parallel_env_from_data_equals_from_objects(data, objects):
    kw = env_kwargs_from_data(json.loads(json.dumps(data)))
    a = flexmas_env.parallel_env(**kw)
    b = flexmas_env.parallel_env(**objects)
    assert a.possible_agents == b.possible_agents
    ra, rb = _rollout(a, 40), _rollout(b, 40)
    assert ra.shape == rb.shape and ra.shape[0] > 20
    np.testing.assert_array_equal(ra, rb)
    # and back: the plain form of the objects builds the same env again
    again = env_kwargs_from_data(json.loads(json.dumps(env_kwargs_to_data(objects))))
    np.testing.assert_array_equal(_rollout(flexmas_env.parallel_env(**again), 40), rb)


def test_vector_env_from_data():
    data = {
        "scenario": {"generator": "random", "n_agents": 7, "seed": 0},
        "horizon": 0.02,
        "num_envs": 3,
        "autoreset_mode": "same_step",
    }
    kw = env_kwargs_from_data(data, vector=True)
    venv = flexmas_env.vector_env(**kw)
    assert venv.num_envs == 3 and venv.n_agents == 7 and venv.autoreset_mode == "same_step"
    obs, _ = venv.reset_arrays(seed=2)
    single = flexmas_env.parallel_env(scenario=random_scenario(7, seed=0), horizon=0.02)
    o1, _ = single.reset(seed=3)
    np.testing.assert_array_equal(obs[1], np.stack([o1[a] for a in single.possible_agents]))


def test_numpy_scalars_from_a_search_space():
    kw = env_kwargs_from_data(
        {"horizon": np.float64(0.5), "frame_skip": np.int64(2), "disturbances": np.bool_(False)}
    )
    assert type(kw["horizon"]) is float and type(kw["frame_skip"]) is int
    assert kw["disturbances"] is False
    assert flexmas_env.parallel_env(**kw).max_cycles == 250


def test_kwargs_to_data_is_json():
    kw = dict(
        scenario=random_scenario(5, seed=1),
        reward_weights=flexmas_env.RewardWeights(),
        horizon=np.float32(1.0),
    )
    data = env_kwargs_to_data(kw)
    assert json.loads(json.dumps(data)) == data
    assert data["scenario"] == {"generator": "random", "n_agents": 5, "seed": 1}


# ============================================= issue 15: no lenient conversion, factories
def broken_factory(**kwargs):
    raise RuntimeError("the database is down\nsecond line")


def key_error_factory():
    return {}["missing"]


def _manips(**change):
    return [{**m, **change} for m in PAPER_FIELDS["manipulators"]]


def _acts(**change):
    return [{**a, **change} for a in PAPER_FIELDS["actuators"]]


ONE_ARM = {k: v for k, v in PAPER_FIELDS["manipulators"][0].items() if k != "name"}
SIN = {"type": "sinusoidal", "offset": [[0, 0]] * 6, "amplitude": [[[1]] * 2] * 6}
SIN |= {"omega": [[[1]] * 2] * 6, "phase": [[[0]] * 2] * 6}
NUMBER = r"must be a finite number, got "
INTEGER = r"must be an integer, got "


@pytest.mark.parametrize(
    "data, match",
    [
        (fields(manipulators=_manips(EI="5")), r"^scenario.manipulators\[0\].EI: " + NUMBER),
        (fields(manipulators=_manips(EI=True)), r"^scenario.manipulators\[0\].EI: " + NUMBER),
        (fields(manipulators={**ONE_ARM, "m": "0.1"}), r"^scenario.manipulators.m: " + NUMBER),
        (fields(actuators=_acts(p=["0.5", 0.5])), r"^scenario.actuators\[0\].p\[0\]: " + NUMBER),
        (fields(actuators=_acts(Br=True)), r"^scenario.actuators\[0\].Br: " + NUMBER),
        (
            fields(graph={"W": [[0, "1"], [1, 0]], "pinned": [1, 0]}),
            r"^scenario.graph.W\[0\]\[1\]: " + NUMBER,
        ),
        (
            fields(graph={"W": [[0, 1], [1, 0]], "pinned": [True, 0]}),
            r"^scenario.graph.pinned\[0\]: " + NUMBER,
        ),
        (
            fields(graph={"n_agents": "2", "edges": [[1, 2, 1]], "pinned": [1]}),
            r"^scenario.graph.n_agents: " + INTEGER,
        ),
        (
            fields(graph={"n_agents": 2.0, "edges": [[1, 2, 1]], "pinned": [1]}),
            r"^scenario.graph.n_agents: " + INTEGER,
        ),
        (
            fields(graph={"n_agents": 2, "edges": [[1, 2, True]], "pinned": [1]}),
            r"^scenario.graph.edges\[0\]\[2\]: " + INTEGER,
        ),
        (
            fields(graph={"n_agents": 2, "edges": [[1, 2, 1]], "pinned": ["1"]}),
            r"^scenario.graph.pinned\[0\]: " + INTEGER,
        ),
        (
            fields(graph={"n_agents": 2, "edges": [[1, 2, 1]], "pinned": True}),
            r"^scenario.graph.pinned: " + INTEGER,
        ),
        (
            fields(disturbance={**SIN, "offset": [["0", 0]] * 6}),
            r"^scenario.disturbance.offset\[0\]\[0\]: " + NUMBER,
        ),
        (
            fields(disturbance={**SIN, "omega": [[[True]] * 2] * 6}),
            r"^scenario.disturbance.omega\[0\]\[0\]\[0\]: " + NUMBER,
        ),
        (
            fields(uncertainty={"type": "paper", "coef_tip": "0.2"}),
            r"^scenario.uncertainty.coef_tip: " + NUMBER,
        ),
        (
            fields(uncertainty={"type": "paper", "n_agents": True}),
            r"^scenario.uncertainty.n_agents: must be an integer >= 1, got True",
        ),
        (
            fields(uncertainty={"type": "cycled", "base": "paper", "n_agents": "6"}),
            r"^scenario.uncertainty.n_agents: " + INTEGER,
        ),
        (
            fields(
                uncertainty={"type": "function", "fn": f"{ME}:damping_uncertainty", "n_agents": 6.0}
            ),
            r"^scenario.uncertainty.n_agents: " + INTEGER,
        ),
        (
            fields(
                uncertainty={
                    "type": "function",
                    "fn": f"{ME}:damping_uncertainty",
                    "linear": [["0"]],
                }
            ),
            r"^scenario.uncertainty.linear\[0\]\[0\]: " + NUMBER,
        ),
        (fields(theta_d=True), r"field 'theta_d' must be a finite number \[rad\], got True"),
        (fields(h_lo=["4", 4]), r"field 'h_lo\[0\]' must be a finite number > 0, got '4'"),
        (
            {"generator": "random", "n_agents": "6", "seed": 0},
            r"^scenario: random_scenario: field 'n_agents' must be an integer",
        ),
        (
            {"generator": "random", "n_agents": 6, "seed": 0, "edge_probability": "0.2"},
            r"^scenario: random_scenario: field 'edge_probability' must be a finite number",
        ),
        (
            {"generator": "random", "n_agents": 6.0, "seed": 0},
            r"^scenario: random_scenario: field 'n_agents' must be an integer",
        ),
    ],
)
def test_strings_and_bools_are_not_numbers_in_plain_data(data, match):
    with pytest.raises(ValueError, match=match) as info:
        scenario_from_data(data)
    assert "\n" not in str(info.value)


def test_ints_stay_valid_for_number_fields():
    ints = fields(
        manipulators=[
            {k: (round(v) if k == "l" else v) for k, v in m.items()}
            for m in PAPER_FIELDS["manipulators"]
        ],
        actuators=_acts(uL=[-10, -10], uR=10),
        theta_d=1,
        h_lo=[25, 26],
    )
    sc = scenario_from_data(ints)
    assert sc.manipulators[0].l == 1.0 and sc.actuators[0].uR == (10.0, 10.0)
    assert sc.theta_d == 1.0 and sc.h_lo == (25.0, 26.0)
    np_scalars = fields(manipulators=_manips(EI=np.float64(5.0), m=np.int64(0)))
    assert scenario_from_data(np_scalars).manipulators[0].EI == 5.0


@pytest.mark.parametrize(
    "data, match",
    [
        (
            {"factory": f"{ME}:broken_factory", "kwargs": {"n": 1}},
            r"^scenario: "
            r"tests.core.test_plain_data:broken_factory\(\*\*kwargs\) failed: RuntimeError: "
            r"the database is down second line$",
        ),
        (
            {"generator": f"{ME}:broken_factory", "n_agents": 3},
            r"^scenario: "
            r"tests.core.test_plain_data:broken_factory\(\*\*kwargs\) failed: RuntimeError",
        ),
        (
            f"{ME}:key_error_factory",
            r"^scenario: tests.core.test_plain_data:key_error_factory\(\) failed: "
            r"KeyError: 'missing'$",
        ),
        (
            fields(disturbance={"factory": f"{ME}:broken_factory"}),
            r"^scenario.disturbance: "
            r"tests.core.test_plain_data:broken_factory\(\*\*kwargs\) failed: "
            r"RuntimeError",
        ),
    ],
)
def test_a_user_factory_that_raises_is_reported_in_one_line(data, match):
    with pytest.raises(ValueError, match=match) as info:
        scenario_from_data(data)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=r"^env_config\.scenario"):
        env_kwargs_from_data({"scenario": data})


@pytest.mark.parametrize(
    "cfg, match",
    [
        ({"num_envs": 0}, r"^env_config: vector_env: num_envs must be an integer >= 1, got 0"),
        ({"num_envs": "2"}, r"^env_config: vector_env: num_envs must be an integer >= 1"),
        ({"num_envs": 2.0}, r"^env_config: vector_env: num_envs must be an integer >= 1"),
        ({"autoreset_mode": "x"}, r"^env_config: vector_env: autoreset_mode must be"),
        ({"autoreset_mode": "Disabled"}, r"^env_config: vector_env: autoreset_mode must be"),
        ({"num_envs": 2, "render_copy": 2}, r"^env_config: vector_env: render_copy must be"),
        ({"render_copy": "0"}, r"^env_config: vector_env: render_copy must be"),
    ],
)
def test_vector_options_are_checked_in_plain_data(cfg, match):
    with pytest.raises(ValueError, match=match):
        env_kwargs_from_data(cfg, vector=True)


def test_vector_options_from_plain_data_build_the_env():
    kw = env_kwargs_from_data(
        {"num_envs": 3, "autoreset_mode": "SameStep", "render_copy": 2, "horizon": 0.01},
        vector=True,
    )
    assert kw["autoreset_mode"] == "same_step"
    v = flexmas_env.vector_env(**kw)
    assert v.num_envs == 3 and v.autoreset_mode == "same_step" and v.render_copy == 2
