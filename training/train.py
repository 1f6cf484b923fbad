"""Train a parameter-shared SB3 policy (PPO or SAC) on flexmas_env.

``python -m training.train --algo ppo --timesteps 200000 --out runs/ppo``
writes ``runs/ppo/model.zip`` and ``runs/ppo/config.json`` (the env kwargs it
was trained with, which ``flexmas-eval --policy sb3:runs/ppo/model.zip`` reads
back). One policy acts for every agent on its own observation.

torch runs with one thread: on 2 cores more threads make PPO 25-70x slower.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

ALGOS = ("ppo", "sac")


def make_vec_env(env_kwargs: dict[str, Any], n_envs: int = 1):
    """A :class:`training.sb3_vec.ParallelEnvVecEnv` of ``n_envs`` flexmas envs."""
    import flexmas_env
    from training.sb3_vec import ParallelEnvVecEnv

    return ParallelEnvVecEnv([lambda: flexmas_env.parallel_env(**env_kwargs)] * n_envs)


def train(
    algo: str = "ppo",
    timesteps: int = 100_000,
    out: str | Path = "runs/ppo",
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int = 1,
    seed: int = 0,
    algo_kwargs: dict[str, Any] | None = None,
    verbose: int = 0,
) -> Path:
    """Train and save; returns the path of ``model.zip``.

    Parameters
    ----------
    algo : {"ppo", "sac"}
    timesteps : int
        Total agent-steps (SB3 counts each slot of the vector env).
    out : path
        Output folder.
    env_kwargs : dict
        Keyword arguments of :func:`flexmas_env.parallel_env`.
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch
    from stable_baselines3 import PPO, SAC

    torch.set_num_threads(1)
    if algo not in ALGOS:
        raise ValueError(f"train: field 'algo' must be one of {ALGOS}, got {algo!r}")
    if timesteps < 1:
        raise ValueError(f"train: field 'timesteps' must be >= 1, got {timesteps}")
    env_kwargs = dict(env_kwargs or {})
    venv = make_vec_env(env_kwargs, n_envs)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    model = cls("MlpPolicy", venv, seed=seed, verbose=verbose, device="cpu", **(algo_kwargs or {}))
    model.learn(total_timesteps=int(timesteps))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "model.zip"
    model.save(path)
    config = {"algo": algo, "timesteps": int(timesteps), "seed": seed, "env_kwargs": env_kwargs}
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    venv.close()
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training.train", description=__doc__)
    parser.add_argument("--algo", choices=ALGOS, default="ppo")
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--out", default="runs/ppo")
    parser.add_argument("--n-envs", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--horizon", type=float, default=5.0, help="episode length [s]")
    parser.add_argument("--frame-skip", type=int, default=10, help="physics steps per action")
    args = parser.parse_args(argv)
    env_kwargs = {"horizon": args.horizon, "frame_skip": args.frame_skip}
    try:
        path = train(
            args.algo, args.timesteps, args.out, env_kwargs, args.n_envs, args.seed, verbose=1
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"saved {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
