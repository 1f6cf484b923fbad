"""The SB3 vector env used by training.train and a tiny training (defaults, saving, loading)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from flexmas_env.flexmas_v0 import parallel_env  # noqa: E402
from training.builders import make_vec_env  # noqa: E402
from training.run_config import PPO_DEFAULTS, default_algo_kwargs  # noqa: E402
from training.run_loop import train  # noqa: E402
from training.sb3_vec import VectorEnvVecEnv  # noqa: E402

torch.set_num_threads(1)
KW = dict(horizon=0.2, frame_skip=10)  # 20 env steps per episode


def rollout(venv, seed, n=30):
    venv.seed(seed)
    obs = [venv.reset()]
    rng = np.random.default_rng(0)
    for _ in range(n):
        acts = rng.uniform(-1, 1, size=(venv.num_envs, 4)).astype(np.float32)
        o, r, d, info = venv.step(acts)
        obs.append(o)
    return np.array(obs)


def test_one_slot_per_agent_and_copy():
    venv = make_vec_env(KW, n_envs=2)
    assert isinstance(venv, VectorEnvVecEnv)
    assert venv.num_envs == 12
    assert venv.reset().shape == (12, *venv.observation_space.shape)


def test_seeding_is_reproducible():
    kw = dict(KW, init_angle=0.1, init_deflection=0.01, randomize_disturbance_phase=True)
    a = rollout(VectorEnvVecEnv(2, **kw), seed=5)
    b = rollout(VectorEnvVecEnv(2, **kw), seed=5)
    np.testing.assert_array_equal(a, b)


def test_horizon_end_is_a_truncation_with_the_terminal_observation():
    venv = VectorEnvVecEnv(1, **KW)
    venv.reset()
    for k in range(20):
        obs, rew, done, info = venv.step(np.zeros((venv.num_envs, 4), np.float32))
        if k < 19:
            assert not done.any()
    assert done.all()
    assert all(i["TimeLimit.truncated"] for i in info)
    assert all(i["terminal_observation"].shape == venv.observation_space.shape for i in info)


def test_ppo_defaults_are_large_batches_capped_at_the_rollout():
    assert PPO_DEFAULTS == {"n_steps": 64, "batch_size": 4096, "n_epochs": 4}
    assert default_algo_kwargs("ppo", 384) == PPO_DEFAULTS
    assert default_algo_kwargs("ppo", 6)["batch_size"] == 64 * 6
    assert default_algo_kwargs("ppo", 6, {"n_steps": 8})["batch_size"] == 48
    assert default_algo_kwargs("ppo", 6, {"batch_size": 32})["batch_size"] == 32
    assert default_algo_kwargs("sac", 384, {"buffer_size": 10}) == {"buffer_size": 10}


def test_tiny_ppo_run_saves_a_loadable_model(tmp_path):
    from stable_baselines3 import PPO

    small = {"n_steps": 32, "batch_size": 64, "n_epochs": 1}
    path = train("ppo", timesteps=256, out=tmp_path, env_kwargs=KW, n_envs=1, algo_kwargs=small)
    assert path.exists()
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["env_kwargs"] == KW
    assert config["num_envs"] == 1
    model = PPO.load(path, device="cpu")
    assert (model.n_steps, model.batch_size, model.n_epochs) == (32, 64, 1)
    env = parallel_env(**KW)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs["manipulator_1"], deterministic=True)
    assert env.action_space("manipulator_1").contains(action.astype(np.float32))


def test_tiny_sac_run(tmp_path):
    """Off-policy: the replay buffer reads terminal_observation and TimeLimit.truncated."""
    small = {"buffer_size": 1000, "learning_starts": 60, "batch_size": 32, "train_freq": 4}
    path = train("sac", timesteps=150, out=tmp_path, env_kwargs=KW, n_envs=1, algo_kwargs=small)
    assert path.exists()


def test_bad_training_arguments():
    with pytest.raises(ValueError, match="algo"):
        train("dqn", timesteps=10)
    with pytest.raises(ValueError, match="timesteps"):
        train("ppo", timesteps=0)
    with pytest.raises(ValueError, match="num_envs"):
        train("ppo", timesteps=10, n_envs=0, env_kwargs=KW)
