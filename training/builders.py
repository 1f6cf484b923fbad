"""The SB3 pieces of a ``flexmas-train`` run: the training env (the mode env on the batched
engine, ``VecMonitor``, ``VecNormalize``) and the model (PPO or SAC, the flag bias)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from flexmas_env.learning.modes import make_mode_env
from training.algo_options import make_schedule
from training.errors import ConfigError
from training.policy import translate_policy_kwargs
from training.run_config import DEFAULT_N_ENVS


def make_vec_env(
    env_kwargs: dict[str, Any],
    n_envs: int = DEFAULT_N_ENVS,
    mode: str = "full",
    mode_options: Mapping[str, Any] | None = None,
):
    """A :class:`training.sb3_vec.VectorEnvVecEnv` of ``n_envs`` copies of the mode env."""
    from training.sb3_vec import VectorEnvVecEnv

    if mode == "full" and not mode_options:
        return VectorEnvVecEnv(n_envs, **env_kwargs)
    env = make_mode_env(mode, n_envs, "same_step", dict(mode_options or {}), **env_kwargs)
    return VectorEnvVecEnv(env=env)


def make_training_env(cfg: Mapping[str, Any]):
    """``VecNormalize(VecMonitor(VectorEnvVecEnv(mode env)))`` of a resolved config."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = make_vec_env(cfg["env_kwargs"], cfg["num_envs"], cfg["mode"], cfg["mode_options"])
    nz = cfg["normalize"]
    return VecNormalize(
        VecMonitor(venv),
        norm_obs=nz["norm_obs"],
        norm_reward=nz["norm_reward"],
        clip_obs=nz["clip_obs"],
        clip_reward=nz["clip_reward"],
        gamma=float(cfg["algo_kwargs"].get("gamma", 0.99)),
    )


def _algo_kwargs_for_sb3(cfg: Mapping[str, Any]) -> dict[str, Any]:

    kw = dict(cfg["algo_kwargs"])
    for key in ("learning_rate", "clip_range"):
        if key in kw:
            kw[key] = make_schedule(kw[key], f"algo_kwargs.{key}")
    if isinstance(kw.get("train_freq"), list):
        kw["train_freq"] = tuple(kw["train_freq"])
    return kw


def build_model(cfg: Mapping[str, Any], venv: Any, tensorboard_log: str | None = None):
    """A new SB3 model of a resolved config on ``venv`` (``ConfigError`` if SB3 refuses a value)."""
    import torch
    from stable_baselines3 import PPO, SAC

    torch.set_num_threads(1)
    cls = {"ppo": PPO, "sac": SAC}[cfg["algo"]]
    try:
        model = cls(
            "MlpPolicy",
            venv,
            seed=cfg["seed"],
            verbose=cfg["output"]["verbose"],
            device="cpu",
            tensorboard_log=tensorboard_log,
            policy_kwargs=translate_policy_kwargs(cfg["policy_kwargs"]) or None,
            **_algo_kwargs_for_sb3(cfg),
        )
    except (TypeError, ValueError, AssertionError) as exc:
        msg = str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{cfg['algo'].upper()} refused the config: {msg}") from None
    init_flag_bias(model, cfg.get("policy_init", {}).get("flag_bias"))
    return model


def init_flag_bias(model: Any, bias: float | None) -> None:
    """Set the initial bias of the flag outputs' means (the last two action entries):
    PPO's ``action_net``, SAC's ``actor.mu`` (then squashed by tanh). None: unchanged."""
    if bias is None:
        return
    import torch

    layer = model.policy.action_net if hasattr(model.policy, "action_net") else model.actor.mu
    with torch.no_grad():
        layer.bias[-2:] = float(bias)
