"""The ``flexmas-eval`` command: runs, outputs, formats, bad arguments, atomic output, SB3."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from baselines.evaluate import main  # noqa: E402
from baselines.figures import FIGURE_KINDS  # noqa: E402
from baselines.policy_builtins import BUILTIN_POLICIES  # noqa: E402
from baselines.schema import METRICS_SCHEMA, validate  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SHORT = ["--horizon", "0.5", "--quiet"]


# ------------------------------------------------------------------- helpers
class FailingPolicy:
    """A user policy (module:callable) that raises after a few steps."""

    def __init__(self, env):
        self.agents, self.n = env.possible_agents, 0

    def __call__(self, obs):
        self.n += 1
        if self.n > 20:
            raise RuntimeError("simulated failure in the middle of an episode")
        return {a: np.array([0, 0, -1, -1], np.float32) for a in self.agents}


class InterruptingPolicy(FailingPolicy):
    """Simulates Ctrl-C in the middle of an episode."""

    def __call__(self, obs):
        self.n += 1
        if self.n > 20:
            raise KeyboardInterrupt
        return {a: np.array([0, 0, -1, -1], np.float32) for a in self.agents}


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def siblings(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(f".{folder.name}"))


def pixel_std(path: Path) -> float:
    from PIL import Image

    with Image.open(path) as im:
        a = np.asarray(im.convert("L"), dtype=float)
    return float(a.std())


# -------------------------------------------------------------- built-in runs
def test_every_builtin_policy_runs_and_the_json_validates(tmp_path, capsys):
    out = tmp_path / "all"
    args = [x for name in BUILTIN_POLICIES for x in ("--policy", name)]
    code, stdout, err = run(capsys, *args, *SHORT, "--no-figures", "--out", str(out))
    assert code == 0, err
    doc = json.loads((out / "metrics.json").read_text())
    validate(doc, METRICS_SCHEMA)
    assert [p["name"] for p in doc["policies"]] == list(BUILTIN_POLICIES)
    assert doc["scenario"]["n_steps"] == 500 and doc["scenario"]["horizon"] == pytest.approx(0.5)
    by = {p["name"]: p["episodes"][0] for p in doc["policies"]}
    for name, ep in by.items():
        assert ep["n_steps"] == 500 and ep["truncated"], name
        assert set(ep["agents"]) == set(doc["scenario"]["agents"])
    # what the policies are: no control never transmits; time-triggered every sample
    assert by["zero"]["aggregate"]["events_input1"] == 0
    assert by["time-triggered"]["aggregate"]["event_rate_input1"] == 1.0
    assert by["time-triggered"]["aggregate"]["event_rate_input2"] == 1.0
    assert 0.3 < by["random"]["aggregate"]["event_rate_input1"] < 0.7
    assert 0 < by["paper-etc"]["aggregate"]["event_rate_input1"] < 1
    # the controller brings the angles towards the references, no control does not
    assert by["paper-etc"]["aggregate"]["iae_alpha2"] < by["zero"]["aggregate"]["iae_alpha2"]
    # the stdout table names every policy and metric rows
    assert "settling time 5 %" in stdout and "time-triggered" in stdout
    assert (out / "metrics.csv").is_file() and (out / "summary.md").is_file()
    assert json.loads((out / "metrics.schema.json").read_text()) == json.loads(
        json.dumps(METRICS_SCHEMA)
    )


def test_figures_exist_and_are_not_blank(tmp_path, capsys):
    out = tmp_path / "figs"
    code, stdout, err = run(
        capsys,
        "--policy",
        "zero",
        "--policy",
        "paper-etc",
        *SHORT,
        "--out",
        str(out),
        "--format",
        "markdown",
    )
    assert code == 0, err
    doc = json.loads((out / "metrics.json").read_text())
    expected = ["summary.png"]
    for pol in doc["policies"]:
        assert pol["figures"] == [f"{pol['label']}_{k}.png" for k in FIGURE_KINDS]
        expected += pol["figures"]
    for name in expected:
        path = out / name
        assert path.is_file(), name
        assert pixel_std(path) > 5.0, f"{name} looks blank"
    # the markdown summary went to stdout and to summary.md, with the figure links
    md = (out / "summary.md").read_text()
    assert stdout == md
    assert "| metric | unit | zero | paper-etc |" in md
    assert "(paper-etc_vibration.png)" in md
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["files"]) == sorted(p.name for p in out.iterdir())


def test_a_blank_image_fails_the_pixel_check(tmp_path):
    from PIL import Image

    Image.new("RGB", (50, 50), "white").save(tmp_path / "blank.png")
    assert pixel_std(tmp_path / "blank.png") == 0.0


def test_formats_on_stdout(capsys):
    base = ["--policy", "zero", "--policy", "time-triggered", "--horizon", "0.05", "--quiet"]
    code, out, err = run(capsys, *base, "--format", "json")
    assert code == 0, err
    doc = json.loads(out)
    validate(doc, METRICS_SCHEMA)
    code, out, _ = run(capsys, *base, "--format", "csv")
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 2 * (6 + 1)  # 2 policies x (6 agents + aggregate)
    assert {r["agent"] for r in rows} >= {"aggregate", "manipulator_6"}
    tt = [r for r in rows if r["policy"] == "time-triggered" and r["agent"] == "aggregate"]
    assert int(tt[0]["events_input1"]) == 6 * 50
    code, out, _ = run(capsys, *base, "--format", "markdown")
    assert out.startswith("# flexmas-eval") and "| metric | unit | zero | time-triggered |" in out
    code, out, _ = run(capsys, *base, "--format", "table")
    assert out.splitlines()[0].split()[:2] == ["metric", "unit"]


def test_seeds_episodes_and_summary_statistics(capsys):
    code, out, err = run(
        capsys,
        "--policy",
        "random",
        "--horizon",
        "0.05",
        "--episodes",
        "3",
        "--seed",
        "4",
        "--quiet",
        "--format",
        "json",
        "--randomize-disturbance-phase",
    )
    assert code == 0, err
    doc = json.loads(out)
    assert doc["seeds"] == [4, 5, 6]
    eps = doc["policies"][0]["episodes"]
    assert [e["seed"] for e in eps] == [4, 5, 6]
    assert len({e["aggregate"]["return"] for e in eps}) == 3  # seeded differently
    st = doc["policies"][0]["summary"]["return"]
    vals = [e["aggregate"]["return"] for e in eps]
    assert st["n"] == 3 and st["mean"] == pytest.approx(np.mean(vals))
    assert doc["scenario"]["env_kwargs"]["randomize_disturbance_phase"] is True
    code, out, _ = run(
        capsys,
        "--policy",
        "random",
        "--horizon",
        "0.05",
        "--seeds",
        "1,3-4",
        "--quiet",
        "--format",
        "json",
    )
    assert json.loads(out)["seeds"] == [1, 3, 4]
    # same seed, same numbers
    code, a, _ = run(
        capsys, "--policy", "random", "--horizon", "0.05", "--quiet", "--format", "csv"
    )
    code, b, _ = run(
        capsys, "--policy", "random", "--horizon", "0.05", "--quiet", "--format", "csv"
    )
    assert a == b


def test_module_callable_matches_the_builtin(capsys):
    base = ["--horizon", "0.2", "--quiet", "--format", "json"]
    _, a, _ = run(capsys, "--policy", "paper-etc", *base)
    _, b, _ = run(capsys, "--policy", "flexmas_env.reference.controller:PaperETCController", *base)
    ea = json.loads(a)["policies"][0]["episodes"][0]["agents"]
    eb = json.loads(b)["policies"][0]["episodes"][0]["agents"]
    for agent in ea:
        for key in ("events_input1", "events_input2", "iae_alpha1", "return"):
            assert ea[agent][key] == eb[agent][key]


def test_scenario_switches_reach_the_env(capsys):
    code, out, err = run(
        capsys,
        "--policy",
        "zero",
        "--max-cycles",
        "10",
        "--frame-skip",
        "3",
        "--dt",
        "0.002",
        "--no-disturbances",
        "--no-uncertainties",
        "--reward-weights",
        "alpha1=2,trigger=0",
        "--quiet",
        "--format",
        "json",
    )
    assert code == 0, err
    sc = json.loads(out)["scenario"]
    assert sc["n_steps"] == 10 and sc["sample_time"] == pytest.approx(0.006)
    kw = sc["env_kwargs"]
    assert kw["disturbances"] is False and kw["uncertainties"] is False
    assert kw["reward_weights"] == {"alpha1": 2.0, "trigger": 0.0}
    assert kw["terminate_on_violation"] is False  # the evaluation default


# ----------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policy", "nope"], "unknown policy 'nope'"),
        (["--policy", "sb3:/no/such/model.zip"], "model file not found"),
        (["--policy", "zero", "--horizon", "0"], "argument --horizon: must be a number > 0"),
        (["--policy", "zero", "--horizon", "-1"], "argument --horizon"),
        (["--policy", "zero", "--horizon", "abc"], "argument --horizon"),
        (["--policy", "zero", "--frame-skip", "0"], "argument --frame-skip"),
        (["--policy", "zero", "--n-segments", "2"], "argument --n-segments"),
        (["--policy", "zero", "--param-spread", "100"], "argument --param-spread"),
        (["--policy", "zero", "--format", "xml"], "argument --format"),
        (["--policy", "zero", "--reward-weights", "speed=1"], "argument --reward-weights"),
        (["--policy", "zero", "--seeds", "1", "--seed", "2"], "give --seeds, or --seed"),
        (["--policy", "zero", "--seeds", "x"], "argument --seeds"),
        (["--policy", "zero", "--horizon", "1", "--max-cycles", "5"], "not both"),
        (["--policy", "zero", "--bogus"], "unrecognized arguments: --bogus"),
        ([], "give at least one --policy"),
        (["--policy", "nomodule_xyz:make"], "cannot import module"),
        (["table1", "--policy", "zero"], "unrecognized arguments"),
        (["table1", "--horizon", "0"], "argument --horizon"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    code, stdout, err = run(capsys, *args, "--out", str(out))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flexmas-eval: error: ")
    assert message in lines[0]
    assert stdout == ""
    assert not out.exists() and siblings(out) == []


def test_files_that_are_not_sb3_models_exit_2(tmp_path, capsys):
    fake = tmp_path / "model.zip"
    fake.write_text("this is not a model")
    code, _, err = run(capsys, "--policy", f"sb3:{fake}")
    assert code == 2 and "is not a stable-baselines3 model" in err
    assert len(err.strip().splitlines()) == 1


def test_out_must_be_a_directory_we_may_replace(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    code, _, err = run(capsys, "--policy", "zero", "--out", str(afile))
    assert code == 2 and "is not a directory" in err
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "precious.txt").write_text("keep me")
    code, _, err = run(capsys, "--policy", "zero", "--out", str(foreign))
    assert code == 2 and "not a flexmas-eval output" in err
    assert (foreign / "precious.txt").read_text() == "keep me"
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run(
        capsys,
        "--policy",
        "zero",
        "--horizon",
        "0.01",
        "--no-figures",
        "--quiet",
        "--out",
        str(empty),
    )
    assert code == 0, err
    assert (empty / "metrics.json").is_file()


def test_argparse_errors_exit_2_in_a_real_process(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "baselines.evaluate", "--policy", "zero", "--horizon", "0"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "baselines.evaluate", "--list-policies"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert (
        proc.returncode == 0 and "paper-etc-practical" in proc.stdout and "sb3:PATH" in proc.stdout
    )


# ------------------------------------------------------------------ atomic output
def _first_run(out: Path, capsys) -> dict[str, bytes]:
    code, _, err = run(
        capsys,
        "--policy",
        "zero",
        "--horizon",
        "0.05",
        "--quiet",
        "--no-figures",
        "--out",
        str(out),
    )
    assert code == 0, err
    return snapshot(out)


def test_a_run_failing_midway_leaves_out_unchanged(tmp_path, capsys):
    out = tmp_path / "res"
    before = _first_run(out, capsys)
    code, stdout, err = run(
        capsys,
        "--policy",
        "zero",
        "--policy",
        "tests.baselines.test_cli:FailingPolicy",
        "--horizon",
        "0.1",
        "--quiet",
        "--no-figures",
        "--out",
        str(out),
    )
    assert code == 1
    assert "simulated failure" in err.strip().splitlines()[-1]
    assert "left unchanged" in err
    assert snapshot(out) == before
    assert siblings(out) == []


def test_a_run_failing_while_writing_figures_leaves_no_half_written_output(
    tmp_path, capsys, monkeypatch
):
    from baselines import figures

    calls = []

    def fail_on_second(traj, label, out_dir, name=None):
        calls.append(label)
        if len(calls) == 2:
            raise OSError("disk full (simulated)")
        path = Path(out_dir) / f"{label}_tip.png"
        path.write_bytes(b"a figure")  # the first policy's figure, in the temporary folder
        return [path.name]

    monkeypatch.setattr(figures, "policy_figures", fail_on_second)
    fresh = tmp_path / "new" / "deeper"
    code, _, err = run(
        capsys,
        "--policy",
        "zero",
        "--policy",
        "random",
        "--horizon",
        "0.05",
        "--quiet",
        "--out",
        str(fresh),
    )
    assert code == 1 and "disk full" in err
    assert len(calls) == 2  # the first policy's figure was written (into the temp folder)
    assert not fresh.exists() and not (tmp_path / "new").exists()
    # and over an existing result
    out = tmp_path / "res"
    before = _first_run(out, capsys)
    calls.clear()
    code, _, _ = run(
        capsys,
        "--policy",
        "zero",
        "--policy",
        "random",
        "--horizon",
        "0.05",
        "--quiet",
        "--out",
        str(out),
    )
    assert code == 1 and snapshot(out) == before and siblings(out) == []


def test_an_interrupted_run_exits_130_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "res"
    code, _, err = run(
        capsys,
        "--policy",
        "tests.baselines.test_cli:InterruptingPolicy",
        "--horizon",
        "0.1",
        "--quiet",
        "--out",
        str(out),
    )
    assert code == 130 and "interrupted" in err
    assert not out.exists() and siblings(out) == []


def test_a_successful_run_replaces_out(tmp_path, capsys):
    out = tmp_path / "res"
    _first_run(out, capsys)
    code, _, err = run(
        capsys,
        "--policy",
        "time-triggered",
        "--horizon",
        "0.05",
        "--quiet",
        "--no-figures",
        "--out",
        str(out),
    )
    assert code == 0, err
    doc = json.loads((out / "metrics.json").read_text())
    assert [p["name"] for p in doc["policies"]] == ["time-triggered"]
    assert siblings(out) == []


# ------------------------------------------------------------------- progress bar
def test_progress_bar_only_on_a_terminal(capsys, monkeypatch):
    base = ["--policy", "zero", "--horizon", "0.02", "--format", "json"]
    code, _, err = run(capsys, *base)  # captured stdout is not a terminal
    assert code == 0 and "episode" not in err
    monkeypatch.setattr(sys.stdout, "isatty", lambda: True, raising=False)
    code, _, err = run(capsys, *base)
    assert code == 0 and "episode" in err  # tqdm's bar (on stderr)
    code, _, err = run(capsys, *base, "--quiet")
    assert code == 0 and err == ""


# -------------------------------------------------------------------- SB3 models
@pytest.fixture(scope="module")
def sb3_model(tmp_path_factory):
    pytest.importorskip("stable_baselines3")
    from training.run_loop import train

    out = tmp_path_factory.mktemp("ppo")
    path = train(
        "ppo",
        timesteps=256,
        out=out,
        env_kwargs=dict(horizon=0.2, frame_skip=10),
        algo_kwargs={"n_steps": 32, "batch_size": 64, "n_epochs": 1},
    )
    return path


def test_sb3_model_loads_and_evaluates(sb3_model, tmp_path, capsys):
    out = tmp_path / "sb3"
    code, stdout, err = run(
        capsys,
        "--policy",
        f"sb3:{sb3_model}",
        "--policy",
        "zero",
        "--out",
        str(out),
        "--format",
        "json",
        "--no-figures",
    )
    assert code == 0, err
    doc = json.loads(stdout)
    validate(doc, METRICS_SCHEMA)
    # the env was rebuilt with the model's config.json env_kwargs, for every policy; its
    # frame_skip is the model's own sampling (--sampling native, the default)
    sc = doc["scenario"]
    assert sc["env_kwargs"]["horizon"] == 0.2 and "frame_skip" not in sc["env_kwargs"]
    assert doc["evaluation"]["sampling"] == "native"
    pol, zero = doc["policies"]
    assert pol["kind"] == "sb3" and pol["model"]["algo"] == "ppo"
    assert pol["model"]["env_kwargs"] == {"horizon": 0.2, "frame_skip": 10}
    assert pol["sampling"]["frame_skip"] == 10 and pol["sampling"]["native_frame_skip"] == 10
    assert pol["sampling"]["sample_time"] == pytest.approx(0.01)
    assert pol["episodes"][0]["n_steps"] == 20
    assert zero["sampling"]["frame_skip"] == 1 and zero["episodes"][0]["n_steps"] == 200
    assert "config.json" in err and "its own sampling" in err  # the notes saying so
    assert (out / "metrics.json").is_file()
    # --sampling common: the model's frame_skip for every policy (the 1.x behaviour)
    code, stdout, err = run(
        capsys, "--policy", f"sb3:{sb3_model}", "--policy", "zero", "--sampling", "common",
        "--seeds", "0-2", "--batch", "2", "--format", "json", "--quiet",
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["scenario"]["env_kwargs"]["frame_skip"] == 10 and doc["scenario"]["n_steps"] == 20
    assert [p["sampling"]["frame_skip"] for p in doc["policies"]] == [10, 10]
    assert [p["episodes"][0]["n_steps"] for p in doc["policies"]] == [20, 20]
    # the model acts on a batch: chunks of 2 and 1 (the last alone on parallel_env)
    ex = doc["policies"][0]["execution"]
    assert ex == {"mode": "batched", "batch_size": 2, "chunks": [2, 1]}
    assert [e["batch"] for e in doc["policies"][0]["episodes"]] == [
        {"chunk": 0, "copy": 0, "size": 2},
        {"chunk": 0, "copy": 1, "size": 2},
        {"chunk": 1, "copy": 0, "size": 1},
    ]


def test_sb3_model_on_a_mismatched_env_is_refused(sb3_model, capsys):
    code, _, err = run(capsys, "--policy", f"sb3:{sb3_model}", "--observation-mode", "profile")
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    # a flexmas-train run is checked by its loader: the layout it was trained on
    assert "observation" in err and "trained on" in err


def test_sb3_model_without_config_uses_the_options(sb3_model, tmp_path, capsys):
    import shutil

    bare = tmp_path / "bare.zip"
    shutil.copy(sb3_model, bare)
    code, out, err = run(
        capsys, "--policy", f"sb3:{bare}", "--horizon", "0.05", "--quiet", "--format", "json"
    )
    assert code == 0, err
    doc = json.loads(out)
    assert doc["policies"][0]["model"]["algo"] == "ppo"  # found from the zip itself
    assert doc["scenario"]["n_steps"] == 50 and "frame_skip" not in doc["scenario"]["env_kwargs"]


BARE_KWARGS = {"horizon": 0.2, "frame_skip": 10}


@pytest.fixture()
def bare_model(sb3_model, tmp_path):
    """The model file alone (no run folder): a plain SB3 model, called on raw observations."""
    import shutil

    bare = tmp_path / "bare.zip"
    shutil.copy(sb3_model, bare)
    return bare


def test_sb3_policy_calls_the_model_on_each_agents_own_observation(bare_model):
    from stable_baselines3 import PPO

    from baselines.policies import make_policy
    from baselines.policy_specs import parse_policy
    from flexmas_env import parallel_env

    sb3_model = bare_model
    spec = parse_policy(f"sb3:{sb3_model}")
    assert spec.mode is None
    env = parallel_env(**BARE_KWARGS)
    pol = make_policy(spec, env)
    model = PPO.load(sb3_model, device="cpu")
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        acts = pol(obs)
        for agent in env.possible_agents:
            alone, _ = model.predict(obs[agent], deterministic=True)
            np.testing.assert_allclose(acts[agent], alone, rtol=1e-5, atol=1e-6)
        obs, *_ = env.step(acts)


def test_sb3_policy_acts_on_a_batch_of_copies(bare_model):
    """act(obs (B, N, D)): one predict over all B x N agent observations."""
    from stable_baselines3 import PPO

    from baselines.policies import make_policy
    from baselines.policy_specs import parse_policy
    from flexmas_env import parallel_env, vector_env

    sb3_model = bare_model
    spec = parse_policy(f"sb3:{sb3_model}")
    pol = make_policy(spec, parallel_env(**BARE_KWARGS))
    venv = vector_env(3, **BARE_KWARGS)
    obs, _ = venv.reset_arrays(seed=[0, 1, 2])
    pol.reset_batch(3)
    act = pol.act(obs)
    assert act.shape == (3, 6, 4) and act.dtype == np.float32
    model = PPO.load(sb3_model, device="cpu")
    for b in range(3):
        alone, _ = model.predict(obs[b], deterministic=True)
        np.testing.assert_allclose(act[b], alone, rtol=1e-5, atol=1e-6)


def test_help_exits_0(capsys):
    for args in (["--help"], ["table1", "--help"]):
        code, out, err = run(capsys, *args)
        assert code == 0 and out.startswith("usage: flexmas-eval") and err == ""


def test_a_one_step_episode(capsys):
    code, out, err = run(
        capsys, "--policy", "paper-etc", "--max-cycles", "1", "--quiet", "--format", "json"
    )
    assert code == 0, err
    doc = json.loads(out)
    validate(doc, METRICS_SCHEMA)
    a1 = doc["policies"][0]["episodes"][0]["agents"]["manipulator_1"]
    assert a1["events_input1"] == 1 and a1["events_input2"] == 1  # t = 0 always transmits
    assert a1["min_inter_event_time_input1"] is None
    assert a1["event_rate_input1"] == 1.0


def test_the_codesign_policy_runs_batched_as_it_runs_alone(tmp_path, capsys):
    """``send-on-delta-codesign`` from flexmas-eval: batched (a trigger object reset to the
    batch) it gives each seed's episode of a single-env run: the same events, the integrals
    within the closed loop's tolerance across batch sizes (1e-9, tests/baselines/test_batch.py)."""
    docs = {}
    for batch in ("1", "3"):
        out = tmp_path / f"b{batch}"
        common = ["--seeds", "0-2", "--horizon", "0.3", "--batch", batch, "--quiet"]
        code, _, err = run(capsys, "-p", "send-on-delta-codesign", *common, "--no-figures",
                           "--init-angle", "0.2", "--out", str(out))  # fmt: skip
        assert code == 0, err
        docs[batch] = json.loads((out / "metrics.json").read_text())
        validate(docs[batch], METRICS_SCHEMA)
    one, three = (docs[b]["policies"][0] for b in ("1", "3"))
    assert one["name"] == "send-on-delta-codesign" and "CODESIGN" in one["description"]
    assert three["execution"]["mode"] == "batched" and three["execution"]["chunks"] == [3]
    for a, b in zip(one["episodes"], three["episodes"], strict=True):
        x, y = a["aggregate"], b["aggregate"]
        for key in ("events_input1", "events_input2", "constraint_violated"):
            assert x[key] == y[key], key
        for key in ("iae_alpha1", "iae_alpha2", "return"):
            assert x[key] == pytest.approx(y[key], rel=1e-9), key
        assert 12 <= x["events_input1"] + x["events_input2"] < 600  # t = 0 sends; not always
