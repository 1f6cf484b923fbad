"""``flexmas-eval`` on batches: batched sweeps against one-at-a-time sweeps, chunking,
reproducibility, sampling (native / common), the deflection-after-T0 metric, every
reference controller combination as a policy.

Tolerances (docs/evaluation.md, *Batches*): open-loop policies (zero, random) give the
same metrics bit for bit whatever the batch layout; the reference controller within
1e-9 relative on the tracking integrals and with equal event counts (the batched
matrix products may differ from a single env's in the last bits, which the closed loop
carries on; benchmarks/closed_loop_tolerance.py measured about 1e-16 on 3-5 s runs).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from baselines import eval_config, settings  # noqa: E402
from baselines.eval_config import chunks  # noqa: E402
from baselines.evaluate import main  # noqa: E402
from baselines.metrics import episode_metrics, max_deflection_after, summarize  # noqa: E402
from baselines.policies import make_policy
from baselines.policy_builtins import (
    BUILTIN_POLICIES,
    REFERENCE_POLICIES,
    RandomPolicy,
    ZeroPolicy,
    reference_policy_name,
)
from baselines.policy_specs import parse_policy
from baselines.schema import METRICS_SCHEMA, validate  # noqa: E402
from flexmas_env import parallel_env, vector_env  # noqa: E402
from flexmas_env.analysis.rollout import rollout, rollout_batch  # noqa: E402

#: The randomized scenario: every seed is a different episode.
RANDOMIZED = [
    "--init-angle", "0.2", "--init-deflection", "0.01", "--param-spread", "10",
    "--randomize-disturbance-phase",
]  # fmt: skip
#: Closed loop: relative tolerance on the tracking integrals (docs/evaluation.md).
CLOSED_LOOP_RTOL = 1e-9
INTEGRALS = ("iae_alpha1", "iae_alpha2", "cost_alpha1", "cost_alpha2", "cost_vibration", "return")
EVENTS = ("events_input1", "events_input2", "cost_triggers")


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def metrics_of(capsys, *args) -> dict:
    code, out, err = run(capsys, *args, "--quiet", "--format", "json")
    assert code == 0, err
    doc = json.loads(out)
    validate(doc, METRICS_SCHEMA)
    return doc


def agent_rows(pol: dict) -> list[tuple[int, str, dict]]:
    return [(ep["seed"], a, row) for ep in pol["episodes"] for a, row in ep["agents"].items()]


def assert_same_metrics(a: dict, b: dict, rtol: float = 0.0) -> None:
    """Two policies' per-agent metrics: equal, or integrals within ``rtol`` and equal events."""
    ra, rb = agent_rows(a), agent_rows(b)
    assert [(s, n) for s, n, _ in ra] == [(s, n) for s, n, _ in rb]
    for (_, _, x), (_, _, y) in zip(ra, rb, strict=True):
        if rtol == 0.0:
            assert x == y
            continue
        for key in EVENTS:
            assert x[key] == y[key], key
        for key in INTEGRALS:
            assert x[key] == pytest.approx(y[key], rel=rtol, abs=1e-300), key


# ------------------------------------------------------- batched == one at a time
def test_a_batched_sweep_equals_the_one_at_a_time_sweep(capsys):
    """zero and random bit for bit, the reference controller within the tolerance."""
    base = ["-p", "zero", "-p", "random", "-p", "paper-etc", "--seeds", "3-7", "--horizon", "0.1"]
    single = metrics_of(capsys, *base, *RANDOMIZED, "--batch", "1")
    batched = metrics_of(capsys, *base, *RANDOMIZED, "--batch", "5")
    for ps, pb in zip(single["policies"], batched["policies"], strict=True):
        assert ps["execution"] == {"mode": "single", "batch_size": 1, "chunks": [1] * 5}
        assert pb["execution"] == {"mode": "batched", "batch_size": 5, "chunks": [5]}
        assert [e["batch"] for e in pb["episodes"]] == [
            {"chunk": 0, "copy": k, "size": 5} for k in range(5)
        ]
        rtol = 0.0 if ps["name"] in ("zero", "random") else CLOSED_LOOP_RTOL
        assert_same_metrics(ps, pb, rtol)
    returns = [e["aggregate"]["return"] for e in batched["policies"][1]["episodes"]]
    assert len(set(returns)) == 5  # five different randomized episodes


def test_chunk_sizes_give_the_same_metrics_within_the_tolerance(capsys):
    base = ["-p", "paper-etc-practical", "--seeds", "0-4", "--horizon", "0.1", *RANDOMIZED]
    docs = {b: metrics_of(capsys, *base, "--batch", b) for b in ("2", "3")}
    assert docs["2"]["policies"][0]["execution"]["chunks"] == [2, 2, 1]
    assert docs["3"]["policies"][0]["execution"]["chunks"] == [3, 2]
    assert docs["3"]["evaluation"]["batch_size"] == 3
    assert_same_metrics(docs["2"]["policies"][0], docs["3"]["policies"][0], CLOSED_LOOP_RTOL)


def test_the_batched_copies_are_the_single_env_episodes():
    """Copy k of the vector env against rollout() on parallel_env (per-copy seeds)."""
    kw = dict(
        horizon=0.1,
        init_angle=0.2,
        init_deflection=0.01,
        param_spread=10.0,
        randomize_disturbance_phase=True,
        terminate_on_violation=False,
    )
    seeds = [11, 12, 13]
    env = parallel_env(**kw)
    for name in ("zero", "random", "etc-43"):
        spec = parse_policy(name)
        venv = vector_env(len(seeds), **kw)
        batch = rollout_batch(venv, make_policy(spec, env), seeds)
        for seed, tb in zip(seeds, batch, strict=True):
            ts = rollout(env, make_policy(spec, env), seed=seed)
            ms, mb = episode_metrics(ts, seed), episode_metrics(tb, seed)
            rtol = 0.0 if name != "etc-43" else CLOSED_LOOP_RTOL
            for agent in ms["agents"]:
                x, y = ms["agents"][agent], mb["agents"][agent]
                for key in EVENTS:
                    assert x[key] == y[key]
                for key in INTEGRALS:
                    assert x[key] == pytest.approx(y[key], rel=rtol, abs=1e-300), (name, key)
            if name != "etc-43":
                assert ms == mb  # open loop: the whole episode document


def test_random_policy_is_a_pure_function_of_each_seed():
    env = parallel_env(horizon=0.01)
    obs = np.zeros((3, 6, env.observation_space("manipulator_1").shape[0]), np.float32)
    pol = RandomPolicy(env)
    pol.reset_batch(3, seeds=[5, 6, 5])
    a = pol.act(obs)
    assert a.shape == (3, 6, 4) and a.dtype == np.float32
    np.testing.assert_array_equal(a[0], a[2])
    single = RandomPolicy(env)
    single.reset(6)
    d = single({agent: obs[1, i] for i, agent in enumerate(env.possible_agents)})
    np.testing.assert_array_equal(a[1], np.stack([d[agent] for agent in env.possible_agents]))
    zero = ZeroPolicy(env)
    zero.reset_batch(3)
    np.testing.assert_array_equal(zero.act(obs), np.tile([0, 0, -1, -1], (3, 6, 1)))


# ---------------------------------------------------------------- reproducibility
def test_the_same_command_gives_an_identical_metrics_json(tmp_path, capsys):
    args = ["-p", "zero", "-p", "paper-etc", "--seeds", "0-2", "--horizon", "0.05", "--batch", "2"]
    files = {}
    out = tmp_path / "out"
    for name, jobs in (("a", "1"), ("b", "1"), ("c", "2")):
        code, _, err = run(
            capsys, *args, "--jobs", jobs, "--quiet", "--no-figures", "--out", str(out)
        )
        assert code == 0, err
        names = ("metrics.json", "metrics.csv", "summary.md", "manifest.json")
        files[name] = {f: (out / f).read_bytes() for f in names}
    manifest = json.loads(files["a"].pop("manifest.json"))  # the timestamps and wall times
    files["b"].pop("manifest.json"), files["c"].pop("manifest.json")
    assert files["a"] == files["b"]  # byte for byte: no timestamp, no wall time
    doc = json.loads(files["a"]["metrics.json"])
    assert "generated_at" not in doc and "wall_time" not in doc
    assert all("wall_time" not in ep for p in doc["policies"] for ep in p["episodes"])
    # --jobs changes the command line only, never the numbers
    other = json.loads(files["c"]["metrics.json"])
    doc["generator"].pop("argv"), other["generator"].pop("argv")
    assert doc == other
    assert manifest["generated_at"] and manifest["timing"]["wall_time"] > 0
    assert [p["chunks"] for p in manifest["timing"]["policies"]] == [[2, 1], [2, 1]]


# ----------------------------------------------------------------------- sampling
def test_sampling_native_and_common(capsys):
    base = ["-p", "paper-etc", "-p", "zero", "--horizon", "0.06"]
    native = metrics_of(capsys, *base, "--sampling", "native", "--frame-skip", "3")
    assert native["evaluation"]["sampling"] == "native"
    ref, zero = native["policies"]
    assert ref["sampling"]["frame_skip"] == 1 and ref["sampling"]["native_frame_skip"] == 1
    assert ref["episodes"][0]["n_steps"] == 60 and "design rate" in ref["sampling"]["source"]
    assert zero["sampling"]["frame_skip"] == 3 and zero["sampling"]["native_frame_skip"] is None
    assert zero["episodes"][0]["n_steps"] == 20
    assert ref["sampling"]["horizon"] == pytest.approx(zero["sampling"]["horizon"])
    assert ref["sampling"]["dt"] == zero["sampling"]["dt"] == 0.001
    # --frame-skip alone means one sampling for every policy
    common = metrics_of(capsys, *base, "--frame-skip", "3")
    assert common["evaluation"]["sampling"] == "common"
    assert [p["sampling"]["frame_skip"] for p in common["policies"]] == [3, 3]
    assert common["policies"][0]["episodes"][0]["n_steps"] == 20
    # the notes say who runs away from its own sampling
    code, _, err = run(capsys, *base, "--frame-skip", "3", "--format", "csv")
    assert code == 0 and "not at its design sampling 1" in err
    code, out, err = run(capsys, *base, "--sampling", "native", "--frame-skip", "3")
    assert "does not apply to paper-etc" in err
    assert "sampling (env step)" in out and "1 (frame_skip 1)" in out and "3 (frame_skip 3)" in out
    # --max-cycles counts steps at the run's sampling: the same seconds for everyone
    mc = metrics_of(
        capsys, "-p", "paper-etc", "-p", "zero", "--sampling", "native", "--frame-skip", "3",
        "--max-cycles", "4",
    )  # fmt: skip
    assert [p["episodes"][0]["n_steps"] for p in mc["policies"]] == [12, 4]


def test_sampling_defaults_to_native_and_table1_runs_at_the_reference_rate(capsys):
    cfg = eval_config.configure(["-p", "etc-39-practical", "-p", "random", "--horizon", "0.05"])
    assert cfg.sampling == "native" and cfg.batch == settings.DEFAULT_BATCH
    assert [s["frame_skip"] for s in cfg.policy_sampling] == [1, 1]
    cfg = eval_config.configure(["-p", "etc-39-practical", "--frame-skip", "2", "--table1"])
    tasks, src = eval_config.plan(cfg)
    assert cfg.table1_env_kwargs["frame_skip"] == 2  # common: Table 1 at the common rate
    assert src[("practical", "etc-39")] == ("policy", 0, 0)  # the practical episode reused
    cfg = eval_config.configure(["-p", "etc-39-practical", "--sampling", "native", "--table1"])
    assert "frame_skip" not in cfg.table1_env_kwargs and cfg.table1_scenario["sample_time"] == 0.001


# ---------------------------------------------------------- max deflection after T0
def test_max_deflection_after_t0_by_hand():
    env = parallel_env(horizon=0.02, frame_skip=2, terminate_on_violation=False)
    traj = rollout(env, ZeroPolicy(env), seed=0)  # 10 steps of 2 ms: t = 0, 0.002, ..., 0.02
    md = np.zeros((11, 6))
    md[4, :] = 9.0  # t = 0.008: before T0 = 0.01
    md[5, 2] = 0.5  # t = 0.010 = T0: included
    md[7, 2] = 0.7  # the largest after T0 for agent 3
    md[10, 4] = 0.3
    tr = dataclasses.replace(traj, max_deflection=md)
    np.testing.assert_array_equal(max_deflection_after(tr, 0.01), [0, 0, 0.7, 0, 0.3, 0])
    np.testing.assert_array_equal(max_deflection_after(tr, 0.0), np.full(6, 9.0))
    np.testing.assert_array_equal(max_deflection_after(tr, 0.02), [0, 0, 0, 0, 0.3, 0])
    assert np.isnan(max_deflection_after(tr, 0.021)).all()  # the episode ends before T0
    ep = episode_metrics(tr, seed=0, deflection_after=0.01)
    assert ep["agents"]["manipulator_3"]["max_deflection_after_t0"] == 0.7
    assert ep["aggregate"]["max_deflection_after_t0"] == 0.7  # the largest over agents
    late = episode_metrics(tr, seed=1, deflection_after=1.0)
    assert late["aggregate"]["max_deflection_after_t0"] is None
    md2 = md.copy()
    md2[9, 0] = 1.5
    ep2 = episode_metrics(dataclasses.replace(traj, max_deflection=md2), 1, deflection_after=0.01)
    st = summarize([ep, ep2])["max_deflection_after_t0"]
    assert st["max"] == 1.5 and st["n"] == 2  # the largest over agents and seeds


def test_deflection_after_reaches_the_metrics(capsys):
    doc = metrics_of(capsys, "-p", "zero", "--horizon", "0.05", "--deflection-after", "0.03")
    assert doc["evaluation"]["deflection_after"] == 0.03
    ep = doc["policies"][0]["episodes"][0]
    assert ep["aggregate"]["max_deflection_after_t0"] is not None
    doc = metrics_of(capsys, "-p", "zero", "--horizon", "0.05")  # default T0 = 5 s
    assert doc["policies"][0]["summary"]["max_deflection_after_t0"]["n"] == 0
    code, _, err = run(capsys, "-p", "zero", "--deflection-after", "-1")
    assert code == 2 and "--deflection-after" in err


# ------------------------------------------------- every reference combination
def test_every_trigger_has_a_faithful_and_a_practical_policy(capsys):
    triggers = ("paper", "paper-alt", "etc-39", "etc-43", "time", "send-on-delta")
    assert set(REFERENCE_POLICIES.values()) == {
        (t, v) for t in triggers for v in ("faithful", "practical")
    }
    for old in ("paper-etc", "paper-etc-alt", "paper-etc-practical", "etc-39", "etc-43"):
        assert old in BUILTIN_POLICIES  # the earlier names still work
    env = parallel_env(horizon=0.01)
    for name, (trigger, variant) in REFERENCE_POLICIES.items():
        assert reference_policy_name(trigger, variant) == name
        pol = make_policy(parse_policy(name), env)
        assert (pol.trigger_name, pol.variant) == (trigger, variant)
    practical = [n for n, (_, v) in REFERENCE_POLICIES.items() if v == "practical"]
    args = [x for n in practical for x in ("-p", n)]
    doc = metrics_of(capsys, *args, "--seeds", "0-1", "--horizon", "0.03")
    assert [p["name"] for p in doc["policies"]] == practical
    for pol in doc["policies"]:
        assert pol["execution"]["mode"] == "batched" and "practical" in pol["description"]
        assert pol["summary"]["events_input1"]["mean"] >= 6  # t = 0 always transmits
    tt = doc["policies"][practical.index("time-triggered-practical")]
    assert tt["summary"]["event_rate_input1"]["mean"] == 1.0


def test_chunks():
    assert chunks([1, 2, 3, 4, 5], 2) == [(1, 2), (3, 4), (5,)]
    assert chunks([1, 2], 32) == [(1, 2)]
    assert chunks([4], 1) == [(4,)]


def test_the_docs_describe_the_batch_options():
    text = (Path(__file__).resolve().parents[2] / "docs" / "evaluation.md").read_text()
    for item in ("--batch", "--sampling", "--deflection-after", "1e-9", "max_deflection_after_t0"):
        assert item in text, item


def test_a_models_frame_skip_is_its_own_sampling_under_native():
    from baselines.policies import native_frame_skip
    from baselines.policy_specs import PolicySpec

    sp = PolicySpec(
        "sb3:m.zip", "sb3", "sb3-m", "d", model_env_kwargs={"max_cycles": 20, "frame_skip": 10}
    )
    assert native_frame_skip(sp) == 10
    kw, _ = eval_config._merge_env_kwargs({}, [sp], "native")
    assert "frame_skip" not in kw and "max_cycles" not in kw and kw["horizon"] == pytest.approx(0.2)
    kw, _ = eval_config._merge_env_kwargs({}, [sp], "common")
    assert kw["frame_skip"] == 10 and kw["max_cycles"] == 20
    assert native_frame_skip(PolicySpec("sb3:x", "sb3", "x", "d")) is None  # no config.json
    assert native_frame_skip(parse_policy("random")) is None
    assert native_frame_skip(parse_policy("time-triggered-practical")) == 1
    assert native_frame_skip(parse_policy("send-on-delta-codesign")) == 1  # a reference too


# ------------------------------------------------- issue 15: the batch protocol alone
class BatchOnly:
    """The batch protocol only (no ``__call__``): seeded open-loop actions per copy."""

    def __init__(self, env):
        self.n = len(env.possible_agents)

    def reset_batch(self, batch_size, seeds=None):
        self.rngs = [np.random.default_rng(s) for s in seeds]

    def act(self, obs):
        assert obs.ndim == 3 and obs.shape[1] == self.n
        return np.stack([r.uniform(-1, 1, (self.n, 4)) for r in self.rngs]).astype(np.float32)


class InfAfterThree:
    """Both protocols; copy/episode of seed 4 returns inf at its third step."""

    def __init__(self, env):
        self.agents = env.possible_agents

    def _row(self, seed, k):
        out = np.zeros((len(self.agents), 4), np.float32)
        out[:, 2:] = -1.0
        if seed == 4 and k == 3:
            out[1, 0] = np.inf
        return out

    def reset(self, seed):
        self.seed, self.k = seed, 0

    def __call__(self, obs):
        self.k += 1
        return dict(zip(self.agents, self._row(self.seed, self.k), strict=True))

    def reset_batch(self, batch_size, seeds=None):
        self.seeds, self.k = list(seeds), 0

    def act(self, obs):
        self.k += 1
        return np.stack([self._row(s, self.k) for s in self.seeds])


def test_a_class_with_only_the_batch_protocol_runs_batched_and_one_at_a_time(capsys):
    base = ["-p", f"{__name__}:BatchOnly", "--seeds", "3-6", "--horizon", "0.05"]
    batched = metrics_of(capsys, *base, "--batch", "4")
    single = metrics_of(capsys, *base, "--batch", "1")
    pb, ps = batched["policies"][0], single["policies"][0]
    assert pb["execution"] == {"mode": "batched", "batch_size": 4, "chunks": [4]}
    assert ps["execution"] == {"mode": "single", "batch_size": 1, "chunks": [1] * 4}
    # seeded per copy: the same episodes (batched matrix products: the last bits may differ)
    assert_same_metrics(ps, pb, CLOSED_LOOP_RTOL)
    one = metrics_of(capsys, "-p", f"{__name__}:BatchOnly", "--seed", "5", "--horizon", "0.05")
    assert one["policies"][0]["execution"]["mode"] == "single"
    assert one["policies"][0]["episodes"][0]["agents"] == ps["episodes"][2]["agents"]


def test_the_batch_of_one_adapter():
    from baselines.policies import BatchOfOne

    env = parallel_env(horizon=0.01)
    pol = make_policy(parse_policy(f"{__name__}:BatchOnly"), env)
    assert isinstance(pol, BatchOfOne) and isinstance(pol.policy, BatchOnly)
    obs, _ = env.reset(seed=2)
    pol.reset(2)
    act = pol(obs)
    assert set(act) == set(env.possible_agents)
    ref = np.random.default_rng(2).uniform(-1, 1, (6, 4)).astype(np.float32)
    np.testing.assert_array_equal(np.stack([act[a] for a in env.possible_agents]), ref)
    assert pol.n == 6  # other attributes read through


@pytest.mark.parametrize("batch", ["1", "3"])
def test_an_inf_action_fails_batched_and_single_the_same_way(capsys, batch):
    code, _, err = run(
        capsys, "-p", f"{__name__}:InfAfterThree", "--seeds", "3-5", "--horizon", "0.05",
        "--quiet", "--batch", batch,
    )  # fmt: skip
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert "ValueError" in last and "manipulator_2" in last and "must be finite" in last, last
    assert "inf" in last and "seed" in last
