"""baselines.metrics and baselines.schema: definitions on hand-made data, the validator."""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import re
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from baselines.metrics import aggregate, episode_metrics, settling_time, summarize
from baselines.schema import (  # noqa: E402
    AGENT_FIELDS,
    AGGREGATION,
    METRICS_SCHEMA,
    TABLE1_SCHEMA,
    SchemaError,
    is_valid,
    validate,
)
from flexmas_env import parallel_env  # noqa: E402
from flexmas_env.analysis.rollout import rollout  # noqa: E402
from flexmas_env.analysis.trajectory import inter_event_times

DOCS = Path(__file__).resolve().parents[2] / "docs" / "evaluation.md"


# ---------------------------------------------------------------------------- settling
def test_settling_time_definition():
    t = np.arange(6) * 0.5  # 0, 0.5, ..., 2.5
    e = np.array(
        [
            [1.0, 0.0, 1.0],
            [0.5, 0.0, 0.0],
            [0.01, 0.0, 0.0],
            [0.2, 0.0, 0.0],  # back outside: settling is after this sample
            [0.01, 0.0, 0.0],
            [0.0, 0.0, 1.0],  # column 2: outside at the end -> never
        ]
    )
    st = settling_time(t, e, 0.1)
    assert st[0] == pytest.approx(2.0)  # first sample after the last excursion
    assert st[1] == 0.0  # never outside
    assert np.isnan(st[2])  # outside at the last sample


def test_settling_time_treats_nan_as_outside_and_tolerance_per_column():
    t = np.arange(4, dtype=float)
    e = np.array([[1.0, 1.0], [np.nan, 0.5], [0.0, 0.5], [0.0, 0.5]])
    st = settling_time(t, e, np.array([0.1, 0.6]))
    assert st[0] == 2.0
    assert st[1] == 1.0


def test_inter_event_times():
    trig = np.zeros((10, 2, 2), dtype=bool)
    trig[[0, 3, 4, 9], 0, 0] = True
    trig[5, 1, 1] = True
    iv = inter_event_times(trig, 0.01)
    np.testing.assert_allclose(iv[0][0], [[0.0, 0.03], [0.03, 0.01], [0.04, 0.05]])
    assert iv[0][1].shape == (0, 2)
    assert iv[1][1].shape == (0, 2)  # one event: no interval


# ------------------------------------------------------------------- episode metrics
class EveryK:
    """Transmit input 1 every k steps, input 2 never; command 0.3 of the scale."""

    def __init__(self, env, k):
        self.agents, self.k, self.n = env.possible_agents, k, 0

    def reset(self, seed=None):
        self.n = 0

    def __call__(self, obs):
        flag = 1.0 if self.n % self.k == 0 else -1.0
        self.n += 1
        return {a: np.array([0.3, 0.0, flag, -1.0], np.float32) for a in self.agents}


@pytest.fixture(scope="module")
def traj():
    env = parallel_env(horizon=0.2, frame_skip=2, terminate_on_violation=False)
    return rollout(env, EveryK(env, 5), seed=0, profile_every=5)


def test_episode_metrics_values(traj):
    ep = episode_metrics(traj, seed=3)
    assert ep["seed"] == 3 and ep["n_steps"] == 100 and ep["duration"] == pytest.approx(0.2)
    a1 = ep["agents"]["manipulator_1"]
    assert set(a1) == set(AGENT_FIELDS)
    assert a1["events_input1"] == 20 and a1["events_input2"] == 0
    assert a1["event_rate_input1"] == pytest.approx(0.2)
    assert a1["min_inter_event_time_input1"] == pytest.approx(5 * 0.002)
    assert a1["mean_inter_event_time_input1"] == pytest.approx(5 * 0.002)
    assert a1["min_inter_event_time_input2"] is None
    assert a1["cost_triggers"] == 20
    assert a1["return"] == pytest.approx(float(np.sum(traj.rewards[:, 0])))
    # IAE by the trapezoid rule, final errors, vibration maximum
    iae = np.trapezoid(np.abs(traj.alpha[:, 0, 1]), traj.t)
    assert a1["iae_alpha2"] == pytest.approx(iae)
    assert a1["final_abs_alpha2"] == pytest.approx(abs(traj.alpha[-1, 0, 1]))
    assert a1["max_vibration"] == pytest.approx(traj.max_deflection[:, 0].max())
    # 0.2 s: nothing settles, so the dependent fields are null
    assert a1["settling_time_5pct"] is None and a1["max_vibration_after_settling"] is None
    # beta(0) of agent 1 is -3.5 (docs/model.md section 3): |beta1|/h1 = 3.5 / 25
    assert a1["max_beta_ratio_input1"] >= 3.5 / 25 - 1e-9
    assert a1["constraint_violated"] is False
    assert ep["aggregate"]["events_input1"] == 6 * 20
    json.dumps(ep, allow_nan=False)


def test_constraint_violation_and_settling_detected(traj):
    beta = np.array(traj.beta)
    beta[50, 2, 1] = 30.0  # beyond h2 = 26
    theta = np.array(traj.theta)
    theta[:, 0] = traj.references[0, 0]  # agent 1 on its reference throughout
    theta[40:, 1] = traj.references[1, 0] * 1.03  # agent 2 within 5 % from t[40]
    t2 = dataclasses.replace(traj, beta=beta, theta=theta)
    ep = episode_metrics(t2)
    assert ep["agents"]["manipulator_3"]["constraint_violated"] is True
    assert ep["agents"]["manipulator_3"]["max_beta_ratio_input2"] == pytest.approx(30 / 26)
    assert ep["agents"]["manipulator_3"]["min_constraint_margin_input2"] == pytest.approx(-4.0)
    assert ep["aggregate"]["constraint_violated"] is True
    a1, a2 = ep["agents"]["manipulator_1"], ep["agents"]["manipulator_2"]
    assert a1["settling_time_5pct"] == 0.0 and a1["settling_time_2pct"] == 0.0
    assert a2["settling_time_5pct"] == pytest.approx(traj.t[40])
    assert a2["settling_time_2pct"] is None
    assert a2["max_vibration_after_settling"] == pytest.approx(traj.max_deflection[40:, 1].max())
    # the network settles when its last agent does: null while any agent is unsettled
    assert ep["aggregate"]["settling_time_5pct"] is None


def test_aggregation_rules():
    rows = {
        "a": {k: 1.0 for k in AGENT_FIELDS},
        "b": {k: 3.0 for k in AGENT_FIELDS},
    }
    for r in rows.values():
        r["constraint_violated"] = False
    rows["b"]["constraint_violated"] = True
    rows["a"]["settling_time_5pct"] = None
    rows["a"]["min_inter_event_time_input1"] = None
    agg = aggregate(rows)
    assert agg["return"] == 2.0  # mean
    assert agg["events_input1"] == 4.0  # sum
    assert agg["event_rate_input1"] == 3.0  # max (the paper's max rate)
    assert agg["min_constraint_margin_input1"] == 1.0  # min
    assert agg["settling_time_5pct"] is None  # max_or_null
    assert agg["settling_time_2pct"] == 3.0
    assert agg["min_inter_event_time_input1"] == 3.0  # min over non-null
    assert agg["constraint_violated"] is True  # any


def test_summarize_over_episodes():
    eps = [{"aggregate": {k: 0.0 for k in AGGREGATION}} for _ in range(3)]
    for j, ep in enumerate(eps):
        ep["aggregate"]["return"] = float(j)
        ep["aggregate"]["constraint_violated"] = j == 2
        ep["aggregate"]["settling_time_5pct"] = None if j == 0 else 1.0
    s = summarize(eps)
    assert s["return"] == {
        "mean": 1.0,
        "std": pytest.approx(np.std([0, 1, 2])),
        "min": 0.0,
        "max": 2.0,
        "n": 3,
    }
    assert s["constraint_violated"] == {"count_true": 1, "n": 3}
    assert s["settling_time_5pct"]["n"] == 2 and s["settling_time_5pct"]["mean"] == 1.0


# --------------------------------------------------------------------------- schema
def test_schema_tables_agree():
    assert list(AGENT_FIELDS) == list(AGGREGATION)
    agent = METRICS_SCHEMA["$defs"]["agent_metrics"]
    assert agent["required"] == list(AGENT_FIELDS)
    assert agent["additionalProperties"] is False
    assert all(p["description"] for p in agent["properties"].values())


def test_docs_list_every_field_and_the_version():
    text = DOCS.read_text()
    missing = [k for k in AGENT_FIELDS if f"`{k}`" not in text]
    assert not missing, f"docs/evaluation.md lacks {missing}"
    assert METRICS_SCHEMA["$id"] in text and TABLE1_SCHEMA["$id"] in text
    from baselines.schema import METRICS_SCHEMA_VERSION, TABLE1_SCHEMA_VERSION

    assert f"`{METRICS_SCHEMA_VERSION}`" in text and f"`{TABLE1_SCHEMA_VERSION}`" in text


def _small_doc(traj):
    from baselines.metrics import metrics_document, scenario_info

    env = parallel_env(horizon=0.2, frame_skip=2, terminate_on_violation=False)
    ep = episode_metrics(traj, seed=0)
    pol = {
        "name": "x",
        "label": "x",
        "kind": "builtin",
        "description": "d",
        "model": None,
        "sampling": {
            "frame_skip": 2,
            "dt": 0.001,
            "sample_time": 0.002,
            "n_steps": 100,
            "horizon": 0.2,
            "native_frame_skip": None,
            "source": "test",
            "env_kwargs": {"horizon": 0.2, "frame_skip": 2},
        },
        "execution": {"mode": "single", "batch_size": 1, "chunks": [1]},
        "episodes": [ep],
        "summary": summarize([ep]),
        "figures": [],
    }
    return metrics_document(
        scenario=scenario_info(env, {"horizon": 0.2}),
        seeds=[0],
        policies=[pol],
        generator={"name": "flexmas-eval", "package_version": "0", "python": "3", "argv": []},
        evaluation={"sampling": "native", "batch_size": 32, "deflection_after": 5.0},
    )


def test_validator_accepts_a_document_and_rejects_each_kind_of_error(traj):
    doc = _small_doc(traj)
    validate(doc)
    assert is_valid(json.loads(json.dumps(doc)))

    def broken(edit):
        d = copy.deepcopy(doc)
        edit(d)
        return d

    ep = ("policies", 0, "episodes", 0)

    def at(d, path):
        for k in path:
            d = d[k]
        return d

    cases = {
        "missing required field 'evaluation'": lambda d: d.pop("evaluation"),
        "unexpected field 'generated_at'": lambda d: d.__setitem__("generated_at", "now"),
        "unexpected field 'extra'": lambda d: d.__setitem__("extra", 1),
        "expected": lambda d: at(d, ep)["agents"]["manipulator_1"].__setitem__("return", "x"),
        "non-finite": lambda d: at(d, ep)["aggregate"].__setitem__("return", float("nan")),
        "expected 'flexmas-eval/metrics'": lambda d: d.__setitem__("schema", "other"),
        "does not match": lambda d: d.__setitem__("schema_version", "1.0"),
        "minimum": lambda d: at(d, ep).__setitem__("n_steps", -1),
        "fewer than": lambda d: d.__setitem__("policies", []),
        "is not one of": lambda d: d["policies"][0].__setitem__("kind", "alien"),
        "unexpected field 'bogus'": lambda d: at(d, ep)["agents"]["manipulator_2"].__setitem__(
            "bogus", 1
        ),
    }
    for msg, edit in cases.items():
        with pytest.raises(SchemaError, match=re.escape(msg)):
            validate(broken(edit))
    # booleans are not numbers, integers are numbers
    d = broken(lambda d: at(d, ep)["agents"]["manipulator_1"].__setitem__("return", True))
    assert not is_valid(d)
    d = broken(lambda d: at(d, ep)["agents"]["manipulator_1"].__setitem__("return", 3))
    assert is_valid(d)


def test_table1_schema_rejects_a_missing_cell():
    doc = {"schema": "flexmas-eval/table1"}
    with pytest.raises(SchemaError, match="missing required field"):
        validate(doc, TABLE1_SCHEMA)


def test_events_by_input_and_the_silent_inputs():
    from baselines.metrics import events_by_input, events_markdown

    def ep(a1, a2):
        return {"agents": {"m1": {"events_input1": a1[0], "events_input2": a1[1]},
                           "m2": {"events_input1": a2[0], "events_input2": a2[1]}}}  # fmt: skip

    episodes = [ep((5, 1), (0, 7)), ep((3, 0), (1, 2))]
    by, silent = events_by_input(episodes)
    assert by == {"m1": [8, 1], "m2": [1, 9]}
    assert silent == 4  # m1 input 2 twice (1 and 0 events), m2 input 1 twice (0 and 1)
    md = events_markdown([{"name": "p", "episodes": episodes}])
    assert md.splitlines()[2] == "| `p` | 8 / 1 | 1 / 9 | 4 of 8 |"
