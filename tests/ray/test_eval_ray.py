"""flexmas-eval --backend ray and --policy rllib:DIR; flexmas-train --backend rllib."""

from __future__ import annotations

import json

import numpy as np
import pytest

import flexmas_env

pytest.importorskip("ray")

from baselines import evaluate  # noqa: E402
from training import train  # noqa: E402

SWEEP = ["--policy", "zero", "--policy", "paper-etc", "--seeds", "0-3", "--batch", "2"]
TINY = ["--horizon", "0.05", "--quiet", "--format", "json"]


def _metrics(path):
    doc = json.loads((path / "metrics.json").read_text())
    doc["generator"].pop("argv")  # the command line, --backend included
    return doc


def test_ray_sweep_equals_local(ray_local, tmp_path, capsys):
    assert evaluate.main([*SWEEP, *TINY, "--out", str(tmp_path / "local")]) == 0
    assert evaluate.main([*SWEEP, *TINY, "--backend", "ray", "--out", str(tmp_path / "ray")]) == 0
    assert _metrics(tmp_path / "local") == _metrics(tmp_path / "ray")
    for png in (tmp_path / "local").glob("*.png"):
        assert (tmp_path / "ray" / png.name).read_bytes() == png.read_bytes()
    manifest = json.loads((tmp_path / "ray" / "manifest.json").read_text())
    assert manifest["timing"]["backend"] == "ray" and manifest["timing"]["ray_tasks"] == 4


def test_killed_task_reported_the_rest_written(ray_local, tmp_path, capsys):
    out = tmp_path / "out"
    code = evaluate.main(
        [
            *SWEEP,
            "--policy",
            "tests.ray.killer:killed",
            *TINY,
            "--backend",
            "ray",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert code == 1
    assert "tests.ray.killer:killed (seed 0) failed on Ray" in err
    assert "the others were written" in err
    doc = json.loads((out / "metrics.json").read_text())
    assert [p["name"] for p in doc["policies"]] == ["zero", "paper-etc"]
    assert all(len(p["episodes"]) == 4 for p in doc["policies"])
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["timing"]["failed"]) == 4  # one task per seed of the killer
    assert "not measured" in (out / "summary.md").read_text()


TOML = """
seed = 3
num_envs = 2
total_timesteps = 100
[env_kwargs]
horizon = 0.05
frame_skip = 5
[algo_kwargs]
n_steps = 20
batch_size = 40
n_epochs = 1
[policy_kwargs]
net_arch = [16]
[final_eval]
seeds = [1000, 1001]
batch = 2
[output]
verbose = 0
[rllib]
num_env_runners = 1
"""


def test_train_rllib_one_iteration_then_evaluate(ray_local, tmp_path, capsys):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TOML)
    run = tmp_path / "run"
    assert train.main(["--backend", "rllib", "--config", str(cfg), "--out", str(run)]) == 0
    record = json.loads((run / "config.json").read_text())
    assert record["backend"] == "rllib" and record["iterations"] == 1
    assert record["config"]["num_env_runners"] == 1
    assert record["config"]["env"] == {
        "horizon": 0.05,
        "frame_skip": 5,
        "variant": "batched",
        "num_copies": 2,
    }
    assert record["train_config"]["seed"] == 3
    modules = [
        p.name for p in (run / "checkpoint/learner_group/learner/rl_module").iterdir() if p.is_dir()
    ]
    assert modules == ["shared"]  # one shared policy
    ev = json.loads((run / "evaluation.json").read_text())
    assert ev["seeds"] == [1000, 1001] and len(ev["episodes"]) == 2 and ev["backend"] == "rllib"
    capsys.readouterr()

    out = tmp_path / "ev"
    code = evaluate.main(["--policy", f"rllib:{run}", "--episodes", "2", *TINY, "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    pol = json.loads((out / "metrics.json").read_text())["policies"][0]
    assert pol["model"]["framework"] == "rllib" and pol["sampling"]["frame_skip"] == 5
    assert pol["execution"]["mode"] == "batched"


def test_train_rllib_when_every_episode_ends_on_its_first_step(ray_local, tmp_path, capsys):
    """The default (batched) variant passes RLlib's env check (``build_algo()``) and trains
    when a large ``init_angle`` ends every copy on the check's single step."""
    cfg = tmp_path / "wide.toml"
    cfg.write_text(TOML.replace("frame_skip = 5", "frame_skip = 5\ninit_angle = 4.0"))
    # what RLlib's check does: reset with seed 42 (copies 42, 43), one step: both copies end
    venv = flexmas_env.vector_env(num_envs=2, horizon=0.05, frame_skip=5, init_angle=4.0)
    for a in (-1.0, 0.0, 1.0):  # whatever the check's sampled actions
        venv.reset_arrays(seed=42)
        assert venv.step_arrays(np.full((2, 6, 4), a))[2].all()
    run = tmp_path / "run"
    code = train.main(["--backend", "rllib", "--config", str(cfg), "--out", str(run)])
    assert code == 0, capsys.readouterr().err
    record = json.loads((run / "config.json").read_text())
    assert record["config"]["env"] == {
        "horizon": 0.05,
        "frame_skip": 5,
        "init_angle": 4.0,
        "variant": "batched",
        "num_copies": 2,
    }
    ev = json.loads((run / "evaluation.json").read_text())
    assert ev["seeds"] == [1000, 1001] and len(ev["episodes"]) == 2


def test_rllib_policy_folder_checked(tmp_path, capsys):
    code = evaluate.main(["--policy", f"rllib:{tmp_path}", *TINY])
    assert code == 2 and "holds no RLlib module 'shared'" in capsys.readouterr().err
