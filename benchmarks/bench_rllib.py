"""RLlib's sampling speed of the two variants of :mod:`training.rllib_env` (the table of its
module docstring and of docs/performance.md).

    .venv-ray/bin/python benchmarks/bench_rllib.py [--frame-skip 10] [--seconds 5]

Starts a local Ray with 2 CPUs (unless one runs) and prints one JSON line per (variant,
B): copy-steps/s of the env alone (random actions) and of RLlib's ``EnvRunner.sample``
with PPO's default module, in one local env runner. Needs the ``.[ray]`` extra.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import ray  # noqa: E402

from training.rllib_env import VARIANTS, env_creator  # noqa: E402
from training.rllib_train import build_ppo_config, resolve_rllib_config  # noqa: E402


def bench(
    frame_skip: int = 10, copies: tuple[int, ...] = (1, 8, 32), seconds: float = 5.0
) -> list[dict]:
    """Sampling speed of both variants in one local env runner (the table of
    :mod:`training.rllib_env`).

    Starts a local Ray with 2 CPUs unless one runs. One row per (variant, B): the
    env alone and RLlib's ``EnvRunner.sample`` in copy-steps/s.
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    rows = []
    try:
        for B in copies:
            for variant in VARIANTS:
                env_cfg: dict = {"horizon": 2.0, "frame_skip": frame_skip, "variant": variant}
                if variant == "batched":
                    env_cfg["num_copies"] = B
                n_envs = 1 if variant == "batched" else B
                per_step = B if variant == "batched" else 1
                envs = [env_creator(env_cfg) for _ in range(n_envs)]
                obs = [e.reset(seed=k)[0] for k, e in enumerate(envs)]
                rng = np.random.default_rng(0)
                n, t0 = 0, time.perf_counter()
                while time.perf_counter() - t0 < seconds / 2:
                    for k, e in enumerate(envs):
                        act = {a: rng.uniform(-1, 1, 4).astype(np.float32) for a in obs[k]}
                        o, _, term, trunc, _ = e.step(act)
                        obs[k] = e.reset()[0] if term["__all__"] or trunc["__all__"] else o
                        n += per_step
                raw = n / (time.perf_counter() - t0)
                cfg = resolve_rllib_config(
                    {
                        "env": env_cfg,
                        "num_envs_per_env_runner": n_envs,
                        "ppo": {"train_batch_size_per_learner": 512, "minibatch_size": 128},
                    }
                )
                algo = build_ppo_config(cfg).build_algo()
                try:
                    runner = algo.env_runner
                    runner.sample(num_timesteps=200)
                    steps, t0 = 0, time.perf_counter()
                    while time.perf_counter() - t0 < seconds:
                        steps += sum(len(ep) for ep in runner.sample(num_timesteps=512))
                    rate = steps * per_step / (time.perf_counter() - t0)
                finally:
                    algo.stop()
                rows.append(
                    {
                        "variant": variant,
                        "copies": B,
                        "frame_skip": frame_skip,
                        "env_copy_steps_per_s": round(raw),
                        "rllib_copy_steps_per_s": round(rate),
                    }
                )
    finally:
        if started:
            ray.shutdown()
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print the rows of :func:`bench` as JSON lines."""
    parser = argparse.ArgumentParser(prog="python benchmarks/bench_rllib.py")
    parser.add_argument("--frame-skip", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=5.0, help="timed seconds per row")
    args = parser.parse_args(argv)
    for row in bench(args.frame_skip, seconds=args.seconds):
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
