"""``flexmas-train --backend rllib``: a resolved config trained with RLlib's PPO (one shared
module), its checkpoint and final evaluation. Ray is imported only when a run starts."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import flexmas_env
from flexmas_env.core.plain_data import env_kwargs_from_data
from training.errors import PROG, ConfigError
from training.evaluation import final_evaluation
from training.run_config import PPO_DEFAULTS
from training.run_dir import RunDir, write_json
from training.run_loop import _seed_text

#: Keys of the ``[rllib]`` table (``--backend rllib``; the SB3 backend ignores the table):
#: ``variant`` ("batched", default, or "parallel", :mod:`training.rllib_env`),
#: ``num_copies`` (copies of the batched variant; default ``num_envs``),
#: ``num_env_runners`` (default 0: sampling in the driver), ``num_envs_per_env_runner``,
#: ``num_cpus`` (of a local Ray), ``address`` (a Ray cluster to connect to),
#: ``iterations`` (default: ``total_timesteps`` over the agent-steps of one iteration),
#: ``model`` and ``ppo`` (over the ones mapped from ``policy_kwargs`` / ``algo_kwargs``).
RLLIB_KEYS = (
    "variant",
    "num_copies",
    "num_env_runners",
    "num_envs_per_env_runner",
    "num_cpus",
    "address",
    "iterations",
    "model",
    "ppo",
)


#: SB3 PPO keyword -> RLlib ``PPOConfig.training`` keyword (numbers only; schedules stay SB3's).
_PPO_TO_RLLIB = {
    "learning_rate": "lr",
    "gamma": "gamma",
    "gae_lambda": "lambda_",
    "clip_range": "clip_param",
    "ent_coef": "entropy_coeff",
    "vf_coef": "vf_loss_coeff",
    "n_epochs": "num_epochs",
}


def rllib_config(cfg: Mapping[str, Any], table: Mapping[str, Any]) -> tuple[dict[str, Any], int]:
    """``(train_rllib config, iterations)`` of a resolved config and its ``[rllib]`` table.

    The env is ``env_kwargs`` (plain data) in the ``batched`` variant with ``num_envs``
    copies (``rllib.num_copies``); one iteration samples ``algo_kwargs.n_steps`` steps
    of that env (``n_steps * B * N`` agent-steps, SB3's rollout), minibatches of
    about ``batch_size`` agent-steps (in env steps, capped), ``n_epochs``; the numeric
    PPO settings are mapped by :data:`_PPO_TO_RLLIB`, ``policy_kwargs.net_arch`` (a list
    of ints) and ``activation_fn`` to the model. ``iterations`` defaults to ``total_timesteps``
    over one iteration's agent-steps (at least 1).

    Raises
    ------
    ConfigError
        A bad key or value (naming it).
    """
    unknown = sorted(set(table) - set(RLLIB_KEYS))
    if unknown:
        raise ConfigError(f"rllib: unknown key(s) {unknown}; allowed: {list(RLLIB_KEYS)}")
    if cfg["algo"] != "ppo":
        raise ConfigError(f"algo: --backend rllib trains PPO only, got {cfg['algo']!r}")
    if cfg["mode"] != "full":
        raise ConfigError(f"mode: --backend rllib trains mode 'full' only, got {cfg['mode']!r}")
    variant = table.get("variant", "batched")
    env: dict[str, Any] = {**cfg["env_kwargs"], "variant": variant}
    copies = 1
    if variant == "batched":
        copies = table.get("num_copies", cfg["num_envs"])
        env["num_copies"] = copies
    elif "num_copies" in table:
        raise ConfigError("rllib.num_copies: only the 'batched' variant takes it")
    ak = dict(cfg["algo_kwargs"])
    try:
        n_agents = len(
            flexmas_env.parallel_env(**env_kwargs_from_data(cfg["env_kwargs"])).possible_agents
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"env_kwargs: {exc}") from None
    n_steps = int(ak.get("n_steps", PPO_DEFAULTS["n_steps"]))
    per_iter = n_steps * int(copies if isinstance(copies, int) else 1) * n_agents
    ppo, model = _ppo_and_model(cfg, table, n_steps, per_iter)
    out: dict[str, Any] = {"env": env, "seed": cfg["seed"], "ppo": ppo}
    if model:
        out["model"] = model
    for key in ("num_env_runners", "num_envs_per_env_runner", "num_cpus"):
        if key in table:
            out[key] = table[key]
    iterations = table.get("iterations")
    if iterations is None:
        iterations = max(1, math.ceil(int(cfg["total_timesteps"]) / max(1, per_iter)))
    if not isinstance(iterations, int) or isinstance(iterations, bool) or iterations < 1:
        raise ConfigError(f"rllib.iterations: must be an integer >= 1, got {iterations!r}")
    address = table.get("address")
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise ConfigError(f"rllib.address: must be a Ray address string, got {address!r}")
    from training.rllib_train import resolve_rllib_config

    try:
        resolved = resolve_rllib_config(out)
    except ValueError as exc:
        raise ConfigError(f"rllib: {exc}") from None
    return resolved, iterations


def _ppo_and_model(
    cfg: Mapping[str, Any], table: Mapping[str, Any], n_steps: int, per_iter: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    """RLlib's ``ppo`` and ``model`` settings: mapped from ``algo_kwargs`` and
    ``policy_kwargs`` (:func:`rllib_config`), then the ``[rllib]`` table's over them."""
    ak = cfg["algo_kwargs"]
    ppo: dict[str, Any] = {
        "train_batch_size_per_learner": n_steps,
        # RLlib counts both in steps of the (batched) env: B * N agent-steps each
        "minibatch_size": max(
            1,
            min(
                n_steps,
                int(ak.get("batch_size", PPO_DEFAULTS["batch_size"])) * n_steps // max(1, per_iter),
            ),
        ),
    }
    for sb3_key, rl_key in _PPO_TO_RLLIB.items():
        v = ak.get(sb3_key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            ppo[rl_key] = int(v) if rl_key == "num_epochs" else float(v)
    ppo.update(table.get("ppo", {}))
    model: dict[str, Any] = {}
    pk = cfg["policy_kwargs"]
    arch = pk.get("net_arch")
    if isinstance(arch, list) and arch and all(isinstance(h, int) for h in arch):
        model["fcnet_hiddens"] = list(arch)
    if isinstance(pk.get("activation_fn"), str):
        model["fcnet_activation"] = pk["activation_fn"]
    model.update(table.get("model", {}))
    return ppo, model


class _RLlibEvalPolicy:
    """An RLlib policy with what :func:`training.evaluation.final_evaluation` reads."""

    algo = "ppo"
    mode = "full"
    mode_options: dict[str, Any] = {}

    def __init__(self, policy: Any, env_kwargs: Mapping[str, Any]) -> None:
        self.policy = policy
        self.env_kwargs = dict(env_kwargs)
        env = flexmas_env.parallel_env(**self._kwargs({}))
        self.frame_skip = int(env.frame_skip) if hasattr(env, "frame_skip") else None
        self.sample_time = float(env.sample_time)
        env.close()

    def _kwargs(self, over: Mapping[str, Any]) -> dict[str, Any]:
        return env_kwargs_from_data({**self.env_kwargs, **over})

    def make_vector_env(self, num_envs: int, autoreset_mode: str, **over: Any) -> Any:
        return flexmas_env.vector_env(
            num_envs=num_envs, autoreset_mode=autoreset_mode, **self._kwargs(over)
        )

    def check_env(self, env: Any) -> None:
        """Nothing to check: the module was trained on these env options."""

    def reset_batch(self, batch_size: int, seeds: Any = None) -> None:
        self.policy.reset_batch(batch_size, seeds)

    def act(self, observations: Any) -> Any:
        return self.policy.act(observations)


def run_rllib(
    cfg: Mapping[str, Any],
    table: Mapping[str, Any],
    out: str | Path,
    *,
    force: bool = False,
    log: Any = None,
) -> Path:
    """Train with RLlib (``--backend rllib``) into ``out``; returns the checkpoint folder.

    ``out/config.json`` is :func:`training.rllib_train.train_rllib`'s record with the
    resolved flexmas-train config (``train_config``), the ``[rllib]`` table and
    ``backend: "rllib"`` added; ``out/evaluation.json`` is
    :func:`training.evaluation.final_evaluation` of the trained module on
    ``final_eval.seeds`` (none when empty).
    """
    say = log if log is not None else (lambda *a: None)
    resolved, iterations = rllib_config(cfg, table)
    rd = RunDir(out)
    rd.prepare(force=force, lock=True)  # the folder's lock, as an SB3 run takes it
    try:
        return _train_rllib_locked(cfg, table, rd, resolved, iterations, say)
    finally:
        rd.unlock()


def _train_rllib_locked(
    cfg: Mapping[str, Any],
    table: Mapping[str, Any],
    rd: RunDir,
    resolved: dict[str, Any],
    iterations: int,
    say: Callable[..., None],
) -> Path:
    """:func:`run_rllib` in its locked run folder ``rd``."""
    import ray

    from training.rllib_train import CONFIG_FILE, load_rllib_policy, train_rllib

    address = table.get("address")
    started = False
    if address and not ray.is_initialized():
        ray.init(address=address, configure_logging=False, log_to_driver=False)
        started = True
    try:
        say(f"{PROG}: RLlib PPO, {iterations} iteration(s), env {resolved['env']}")
        ckpt = train_rllib(resolved, rd.path, iterations)
    finally:
        if started:
            ray.shutdown()
    record_path = rd.path / CONFIG_FILE
    record = json.loads(record_path.read_text())
    record.update({"backend": "rllib", "train_config": dict(cfg), "rllib": dict(table)})
    record_path.write_text(json.dumps(record, indent=2) + "\n")
    progress = [
        json.loads(line) for line in (rd.path / "progress.json").read_text().splitlines() if line
    ]
    steps = progress[-1].get("agent_steps") if progress else None
    if cfg["final_eval"]["seeds"]:
        say(f"{PROG}: evaluating on seeds {_seed_text(cfg['final_eval']['seeds'])}")
        policy = _RLlibEvalPolicy(load_rllib_policy(rd.path), cfg["env_kwargs"])
        doc = final_evaluation(policy, cfg)
        doc["num_timesteps"] = None if steps is None else int(steps)
        doc["backend"] = "rllib"
        write_json(rd.evaluation, doc)
        say(f"{PROG}: mean return per agent {doc['mean_return']:.6g} -> {rd.evaluation}")
    return ckpt
