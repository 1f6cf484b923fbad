"""The BenchMARL tasks flexmas/paper and flexmas/random (flexmas_env/benchmarl_task).

Short episodes (``max_steps=20``: 0.2 s at 10 ms per step), so that episodes end within
the few thousand frames of a run.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from flexmas_env.envs.benchmarl_task import FlexMASTask, check_task_config

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[2]
STEPS = 20
#: A few thousand frames per run: batches of 1000 frames (50 copies x one 20-step episode).
SMALL = {
    "max_n_frames": 3000,
    "on_policy_collected_frames_per_batch": 1000,
    "on_policy_n_envs_per_worker": 50,
    "on_policy_minibatch_size": 250,
    "on_policy_n_minibatch_iters": 2,
    "off_policy_collected_frames_per_batch": 500,
    "off_policy_n_envs_per_worker": 25,
    "off_policy_n_optimizer_steps": 2,
    "off_policy_train_batch_size": 64,
    "off_policy_memory_size": 2000,
    "evaluation_interval": 1000,
    "evaluation_episodes": 4,
    "loggers": [],
    "render": False,
    "create_json": False,
}


def _task(name: str = "PAPER"):
    task = FlexMASTask[name].get_from_yaml()
    task.config["max_steps"] = STEPS
    return task


def _experiment_config(tmp_path, **extra):
    from benchmarl.experiment import ExperimentConfig

    cfg = ExperimentConfig.get_from_yaml()
    for key, value in {**SMALL, **extra}.items():
        setattr(cfg, key, value)
    cfg.save_folder = str(tmp_path)
    return cfg


def _models():
    from benchmarl.models.mlp import MlpConfig

    model = MlpConfig.get_from_yaml()
    model.num_cells = [32, 32]
    return model


def test_tasks_are_registered_with_their_yaml():
    from benchmarl.environments import task_config_registry

    assert task_config_registry["flexmas/paper"] is FlexMASTask.PAPER
    assert task_config_registry["flexmas/random"] is FlexMASTask.RANDOM
    paper = FlexMASTask.PAPER.get_from_yaml()
    assert paper.config == {
        "max_steps": 2000,
        "env_config": {"scenario": "paper", "frame_skip": 10},
    }
    rnd = FlexMASTask.RANDOM.get_from_yaml().get_env_fun(2, True, 0, "cpu")()
    c = rnd.vector_env.config
    assert (c.init_angle, c.init_deflection, c.param_spread) == (0.2, 0.01, 10.0)
    assert c.randomize_disturbance_phase and c.max_cycles == 2000 and c.frame_skip == 10
    assert rnd.batch_size == torch.Size([2])


def test_task_config_is_checked():
    with pytest.raises(ValueError, match=r"max_steps: must be an integer >= 1"):
        check_task_config({"max_steps": 0, "env_config": {}})
    with pytest.raises(ValueError, match=r"\['horizon'\] not allowed"):
        check_task_config({"max_steps": 5, "env_config": {"horizon": 2.0}})
    with pytest.raises(ValueError, match=r"task.env_config: unknown field\(s\) \[.n_envs.\]"):
        check_task_config({"max_steps": 5, "env_config": {"n_envs": 3}})
    with pytest.raises(ValueError, match="unknown field"):
        check_task_config({"max_steps": 5, "env_config": {}, "extra": 1})
    kw = check_task_config({"max_steps": 5, "env_config": {"scenario": "paper"}})
    assert kw["max_cycles"] == 5


def test_env_and_specs_as_benchmarl_sees_them():
    task = _task()
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    check_env_specs(env)
    assert env.max_cycles == STEPS and task.max_steps(env) == STEPS
    assert task.group_map(env) == {"agents": [f"manipulator_{i}" for i in range(1, 7)]}
    obs = task.observation_spec(env)
    assert set(obs.keys(True, True)) == {("agents", "observation")}
    assert obs["agents", "observation"].shape == (6, 26)
    assert list(task.state_spec(env).keys()) == ["state"]
    info = task.info_spec(env)
    assert ("agents", "info", "cost_triggers") in info.keys(True, True)
    assert task.action_spec(env)["agents", "action"].shape == (6, 4)
    assert not task.supports_discrete_actions() and task.supports_continuous_actions()
    with pytest.raises(ValueError, match="continuous only"):
        task.get_env_fun(3, False, 0, "cpu")
    # copy k starts from seed + k: two envs seeded 0 and 1 share copies 1.. and 0..
    e1 = task.get_env_fun(3, True, 1, "cpu")()
    o0 = env.reset()["agents", "observation"]
    o1 = e1.reset()["agents", "observation"]
    np.testing.assert_array_max_ulp(o0[1:].numpy(), o1[:2].numpy(), maxulp=1)


@pytest.mark.parametrize("algo", ["mappo", "ippo", "masac", "maddpg", "isac", "iddpg"])
def test_one_iteration_of_each_continuous_algorithm(algo, tmp_path):
    from benchmarl.algorithms import algorithm_config_registry
    from benchmarl.experiment import Experiment

    cfg = _experiment_config(tmp_path, max_n_iters=1, max_n_frames=None, evaluation=False)
    exp = Experiment(
        task=_task(),
        algorithm_config=algorithm_config_registry[algo].get_from_yaml(),
        model_config=_models(),
        critic_model_config=_models(),
        seed=0,
        config=cfg,
    )
    assert exp.test_env.batch_size == torch.Size([4])  # evaluation_episodes copies
    exp.run()
    assert exp.n_iters_performed == 1
    assert exp.total_frames == cfg.collected_frames_per_batch(exp.on_policy)
    # BenchMARL's torchvision (PyPI's does not import beside the CPU torch) stays unused
    assert "torchvision" not in sys.modules


@pytest.mark.parametrize("algo", ["qmix", "vdn", "iql"])
def test_discrete_action_algorithms_are_refused(algo, tmp_path):
    from benchmarl.algorithms import algorithm_config_registry
    from benchmarl.experiment import Experiment

    with pytest.raises(ValueError, match="not compatible"):
        Experiment(
            task=_task(),
            algorithm_config=algorithm_config_registry[algo].get_from_yaml(),
            model_config=_models(),
            critic_model_config=_models(),
            seed=0,
            config=_experiment_config(tmp_path),
        )


def _run(args, cwd):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "flexmas_env.envs.benchmarl_task", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def _overrides(algo, frames, extra=()):
    small = {k: v for k, v in SMALL.items() if k not in ("loggers", "create_json")}
    small["max_n_frames"] = frames
    out = [f"algorithm={algo}", "task=flexmas/paper", f"task.max_steps={STEPS}"]
    out += [f"experiment.{k}={v}" for k, v in small.items()]
    out += ["experiment.loggers=[csv]", "experiment.checkpoint_at_end=true", "seed=0"]
    out += ["model.num_cells=[32,32]", "critic_model.num_cells=[32,32]", *extra]
    return out


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_entry_point_runs_evaluates_checkpoints_and_resumes(algo, tmp_path):
    """``python -m flexmas_env.envs.benchmarl_task``: benchmarl.run on the task, 3000 frames
    (3 iterations, an evaluation after each), a checkpoint, then a resumed fourth iteration."""
    out = _run(_overrides(algo, 3000, ["hydra.run.dir=run"]), tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"Algorithm: {algo}, Task: flexmas/paper" in out.stdout
    (exp_dir,) = [p for p in (tmp_path / "run").iterdir() if p.name.startswith(f"{algo}_paper")]
    ckpt = exp_dir / "checkpoints" / "checkpoint_3000.pt"
    assert ckpt.is_file()
    (jfile,) = list(exp_dir.glob("*.json"))
    metrics = json.loads(jfile.read_text())["flexmas"]["paper"][algo]["seed_0"]
    steps = [k for k in metrics if k.startswith("step_")]
    assert len(steps) == 3  # one evaluation per iteration
    for k in steps:
        returns = metrics[k]["return"]
        assert len(returns) == SMALL["evaluation_episodes"]
        assert all(math.isfinite(r) and r < 0 for r in returns)  # costs only
    length = (exp_dir / exp_dir.name / "scalars" / "eval_reward_episode_len_mean.csv").read_text()
    assert {float(line.split(",")[1]) for line in length.split()} == {float(STEPS)}
    # resume from the checkpoint: one more iteration, the frame count goes on
    out2 = _run(
        _overrides(algo, 4000, ["hydra.run.dir=run2", f"experiment.restore_file={ckpt}"]),
        tmp_path,
    )
    assert out2.returncode == 0, out2.stderr[-3000:]
    assert (exp_dir / "checkpoints" / "checkpoint_4000.pt").is_file()


def test_entry_point_refuses_its_own_search_path(tmp_path):
    out = _run(["algorithm=mappo", "task=flexmas/paper", "hydra.searchpath=[file://x]"], tmp_path)
    assert out.returncode != 0 and "hydra.searchpath is set by this entry point" in out.stderr
