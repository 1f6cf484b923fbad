"""PPO throughput (agent-steps/s) through the SB3 ``VecEnv`` adapters of ``training/``.

Three vector envs with the same slots and spaces, each trained by the same PPO
(``n_steps=64, batch_size=4096, n_epochs=4``, SB3's default ``MlpPolicy``,
``device="cpu"``, one torch thread: the defaults of :mod:`training.train`):

``vector``    :class:`training.sb3_vec.VectorEnvVecEnv` at ``B = 64`` copies
              (``64 x 6 = 384`` slots), one batched engine;
``parallel``  :class:`training.sb3_vec.ParallelEnvVecEnv` over 64 ``parallel_env``
              (the same 384 slots, a Python loop over env objects);
``null``      a do-nothing ``VecEnv`` with the same spaces and slots (zero
              observations and rewards, never done): the trainer's own ceiling.

For each: ``end_to_end`` (``model.learn``: collection and the PPO update) and
``collect`` (``collect_rollouts`` alone: policy forward, env step, SB3's per-slot
loops, the rollout buffer), both in agent-steps/s (SB3's ``num_timesteps``:
one per slot and step), the best of the rollouts after a first warm-up one
(the JSON has the means too); and
``env`` (``venv.step`` alone with pre-sampled random actions). Two clocks: ``wall``
(``perf_counter``) and ``cpu`` (``process_time``, the process's own CPU time,
what an otherwise idle core gives; on a shared machine wall time also counts
other processes' turns). The env runs with
``frame_skip=1`` (one 1 ms physics step per env step) and its default options
otherwise (``--horizon`` s episodes, constraint terminations on).

``staggered``  :class:`training.sb3_vec.VectorEnvVecEnv` on the ``full`` mode with the
              staggered starts of the learnable-triggers issue (4 s episodes from a
              start in [0, 16] s, :data:`STAGGERED_OPTIONS`), and ``null_staggered``,
              the do-nothing ``VecEnv`` of its spaces.

Targets (issue 16): ``vector`` and ``staggered`` end to end at least 0.8 of their
do-nothing ceilings, and ``vector`` at least 3 times ``parallel`` (judged on the
``cpu`` clock).

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_ppo.py [--rollouts 4] [--json PATH]``
(about a minute on 2 cores; writes ``results/bench_ppo.json`` by default).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

PPO_KWARGS = {"n_steps": 64, "batch_size": 4096, "n_epochs": 4}
B = 64
#: The staggered-start rows: the ``full`` mode with the learnable-triggers issue's staggered
#: starts (``training/configs/ppo_threshold.toml``'s 4 s episodes from t0 in [0, 16] s).
STAGGERED_OPTIONS = {"start_time_max": 16.0}
STAGGERED_ENV = {"frame_skip": 1, "horizon": 4.0}
#: Targets: ``vector`` (and ``staggered``) end to end at least this fraction of their
#: do-nothing ceiling (``null``, ``null_staggered``: the same spaces and slots) ...
TARGET_OVER_NULL = 0.8
#: ... and ``vector`` at least this many times ``parallel``.
TARGET_OVER_PARALLEL = 3.0


def make_null_vec_env(num_envs: int, observation_space, action_space):
    """A ``VecEnv`` that does nothing: zero observations and rewards, never done."""
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class NullVecEnv(VecEnv):
        render_mode = None

        def __init__(self) -> None:
            super().__init__(num_envs, observation_space, action_space)
            self._obs = np.zeros((num_envs, *observation_space.shape), observation_space.dtype)
            self._rew = np.zeros(num_envs, np.float32)
            self._done = np.zeros(num_envs, bool)

        def reset(self):
            return self._obs.copy()

        def step_async(self, actions) -> None:
            pass

        def step_wait(self):
            infos = [{} for _ in range(self.num_envs)]
            return self._obs.copy(), self._rew.copy(), self._done.copy(), infos

        def close(self) -> None:
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self, attr_name)] * len(list(self._get_indices(indices)))

        def set_attr(self, attr_name, value, indices=None) -> None:
            setattr(self, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            raise AttributeError(method_name)

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(list(self._get_indices(indices)))

    return NullVecEnv()


def make_envs(horizon: float) -> dict:
    import flexmas_env
    from flexmas_env.learning.modes import make_mode_env
    from training.sb3_vec import ParallelEnvVecEnv, VectorEnvVecEnv

    kw = {"frame_skip": 1, "horizon": horizon}
    vector = VectorEnvVecEnv(B, **kw)

    def staggered():
        env = make_mode_env("full", B, "same_step", STAGGERED_OPTIONS, **STAGGERED_ENV)
        return VectorEnvVecEnv(env=env)

    probe = staggered()
    return {
        "vector": lambda: VectorEnvVecEnv(B, **kw),
        "parallel": lambda: ParallelEnvVecEnv([lambda: flexmas_env.parallel_env(**kw)] * B),
        "null": lambda: make_null_vec_env(
            vector.num_envs, vector.observation_space, vector.action_space
        ),
        "staggered": staggered,
        "null_staggered": lambda: make_null_vec_env(
            probe.num_envs, probe.observation_space, probe.action_space
        ),
    }


def _now() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def bench_env_step(venv, n_steps: int, seed: int = 0) -> dict:
    """Agent-steps/s (wall, cpu) of ``venv.step`` alone, pre-sampled uniform random actions."""
    rng = np.random.default_rng(seed)
    acts = rng.uniform(-1, 1, size=(n_steps, venv.num_envs, 4)).astype(np.float32)
    venv.seed(seed)
    venv.reset()
    venv.step(acts[0])
    w0, c0 = _now()
    for a in acts[1:]:
        venv.step(a)
    w1, c1 = _now()
    steps = (n_steps - 1) * venv.num_envs
    return {"wall": steps / (w1 - w0), "cpu": steps / (c1 - c0)}


def bench_ppo(venv, rollouts: int, seed: int = 0) -> dict:
    """End-to-end and collection agent-steps/s of PPO, per rollout 2..``rollouts``:
    the best (least disturbed by other processes) and the mean."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)

    class Clock(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.starts: list[tuple[float, float]] = []
            self.ends: list[tuple[float, float]] = []
            self.episode_ends = 0

        def _on_rollout_start(self) -> None:
            self.starts.append(_now())

        def _on_step(self) -> bool:
            self.episode_ends += int(np.count_nonzero(self.locals["dones"]))
            return True

        def _on_rollout_end(self) -> None:
            self.ends.append(_now())

    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **PPO_KWARGS)
    per_rollout = PPO_KWARGS["n_steps"] * venv.num_envs
    clock = Clock()
    model.learn(total_timesteps=rollouts * per_rollout, callback=clock)
    end = _now()
    out = {"agent_steps_per_rollout": per_rollout, "slot_episode_ends": clock.episode_ends}
    for c, clk in enumerate(("wall", "cpu")):
        starts = [t[c] for t in clock.starts] + [end[c]]  # a rollout ends at the next start
        e2e = [per_rollout / (starts[i + 1] - starts[i]) for i in range(1, rollouts)]
        col = [per_rollout / (clock.ends[i][c] - starts[i]) for i in range(1, rollouts)]
        out[clk] = {
            "end_to_end": max(e2e),
            "collect": max(col),
            "end_to_end_mean": len(e2e) / sum(1 / r for r in e2e),
            "collect_mean": len(col) / sum(1 / r for r in col),
        }
    return out


def run(rollouts: int = 4, horizon: float = 20.0, env_steps: int = 300) -> dict:
    if rollouts < 2:
        raise ValueError("bench_ppo: --rollouts must be >= 2 (the first one is a warm-up)")
    makers = make_envs(horizon)
    rows = {}
    for name, make in makers.items():
        venv = make()
        row = bench_ppo(venv, rollouts)
        env = bench_env_step(venv, env_steps) if not name.startswith("null") else None
        for clk in ("wall", "cpu"):
            row[clk]["env"] = None if env is None else env[clk]
        venv.close()
        rows[name] = row
        print(f"  {name}: done", file=sys.stderr, flush=True)
    ratios = {}
    for clk in ("wall", "cpu"):
        vec = rows["vector"][clk]["end_to_end"]
        ratios[clk] = {
            "vector_over_null": vec / rows["null"][clk]["end_to_end"],
            "vector_over_parallel": vec / rows["parallel"][clk]["end_to_end"],
            "staggered_over_null": rows["staggered"][clk]["end_to_end"]
            / rows["null_staggered"][clk]["end_to_end"],
        }
    r = ratios["cpu"]
    return {
        "config": {
            **PPO_KWARGS,
            "policy": "MlpPolicy (SB3 default network)",
            "copies": B,
            "slots": B * 6,
            "frame_skip": 1,
            "horizon_s": horizon,
            "rollouts": rollouts,
            "warmup_rollouts": 1,
            "torch_threads": 1,
            "cpu_count": os.cpu_count(),
        },
        "clocks": {
            "wall": "time.perf_counter: what a run takes on this machine, as loaded as it is",
            "cpu": "time.process_time: the process's own CPU time (one torch and one BLAS "
            "thread), what an otherwise idle core gives; the targets are judged on it",
        },
        "agent_steps_per_s": rows,
        "ratios": ratios,
        "targets": {
            "vector_over_null": TARGET_OVER_NULL,
            "staggered_over_null": TARGET_OVER_NULL,
            "vector_over_parallel": TARGET_OVER_PARALLEL,
        },
        "meets_targets": bool(
            r["vector_over_null"] >= TARGET_OVER_NULL
            and r["staggered_over_null"] >= TARGET_OVER_NULL
            and r["vector_over_parallel"] >= TARGET_OVER_PARALLEL
        ),
    }


def table(result: dict) -> str:
    rows = result["agent_steps_per_s"]
    lines = [
        "| VecEnv | clock | end to end | collect | env step alone |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    for clk in ("cpu", "wall"):
        for name, row in rows.items():
            r = row[clk]
            env = "-" if r["env"] is None else f"{r['env']:,.0f}"
            lines.append(
                f"| {name} | {clk} | {r['end_to_end']:,.0f} | {r['collect']:,.0f} | {env} |"
            )
    c = result["config"]
    lines.append("")
    lines.append(
        f"agent-steps/s; PPO n_steps={c['n_steps']}, batch_size={c['batch_size']}, "
        f"n_epochs={c['n_epochs']}, {c['policy']}, {c['copies']} copies = {c['slots']} slots, "
        f"frame_skip={c['frame_skip']}, horizon {c['horizon_s']:g} s, "
        f"best of {c['rollouts'] - 1} timed rollouts after 1 warm-up"
    )
    for clk in ("cpu", "wall"):
        r = result["ratios"][clk]
        lines.append(
            f"{clk}: vector / null = {r['vector_over_null']:.2f} (target >= "
            f"{TARGET_OVER_NULL:g}), staggered / its null = {r['staggered_over_null']:.2f} "
            f"(target >= {TARGET_OVER_NULL:g}), vector / parallel = "
            f"{r['vector_over_parallel']:.2f} (target >= {TARGET_OVER_PARALLEL:g})"
        )
    lines.append("targets (on cpu): " + ("met" if result["meets_targets"] else "MISSED"))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="benchmarks/bench_ppo.py", description=__doc__)
    parser.add_argument("--rollouts", type=int, default=4, help="PPO rollouts, first is warm-up")
    parser.add_argument("--horizon", type=float, default=20.0, help="episode length [s]")
    parser.add_argument("--env-steps", type=int, default=300, help="steps of the env-alone timing")
    parser.add_argument("--json", default="results/bench_ppo.json", help="output JSON path")
    args = parser.parse_args(argv)
    result = run(args.rollouts, args.horizon, args.env_steps)
    print(table(result))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
