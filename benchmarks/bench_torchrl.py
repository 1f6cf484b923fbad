"""TorchRL and BenchMARL throughput: the batched TorchRL env against ``PettingZooWrapper``.

Two parts, each printing a markdown table and then its JSON (or writing it with ``--json``):

**Collector** (the default; any venv with torchrl, 0.10-0.14): TorchRL's collector
(``Collector``, ``SyncDataCollector`` before torchrl 0.12) on

``batched``      :class:`flexmas_env.envs.torchrl_env.FlexMASTorchRLEnv` at ``B`` copies
                 (``--batches``, default 1, 64, 1024);
``pettingzoo``   TorchRL's ``PettingZooWrapper`` over one ``parallel_env`` (one copy,
                 as a user without the batched env has it);
``engine``       ``vector_env(B).step_arrays`` with pre-sampled random actions, no TorchRL:
                 the ceiling of the batched env at the same ``B``;

with two policies: ``random`` (TorchRL's ``RandomPolicy`` on the action spec) and ``mlp``
(a ``MultiAgentMLP``, shared parameters, 2 x 64 tanh units, then tanh: one forward per
step for all copies and agents, under ``no_grad`` as the collector runs it). Agent-steps/s
= frames x N / time (a frame is one env step of one copy), the best of ``--repeats``
timed runs of ``--batches-per-run`` collector batches after a warm-up batch, on the wall
clock (``perf_counter``) and on the process's CPU clock (``process_time``; on a shared
machine the wall clock also counts other processes' turns). The env: the paper scenario,
``--frame-skip`` 1 (one 1 ms physics step per env step) and ``--horizon`` 0.2 s episodes
(200 steps: at B <= 64 the timed batches hold endings and resets). Target (issue 18): ``batched`` at
B = 64 at least 20 times ``pettingzoo`` (agent-steps/s, same policy).

**BenchMARL** (``--benchmarl``; BenchMARL's venv, ``make test-benchmarl`` builds it): a
BenchMARL MAPPO experiment with BenchMARL's default experiment, algorithm and model
configs (6000 frames per iteration, trained in 45 passes over 15 minibatches of 400;
MLPs of 2 x 256) and
``--iterations`` iterations, no evaluation and no logger, on

``batched``      the task ``flexmas/paper`` (one :class:`FlexMASTorchRLEnv` of
                 ``n_envs_per_worker`` copies);
``pettingzoo``   the hand-written ``TaskClass`` of ``benchmarks/benchmarl_parts.py``
                 (``PettingZooWrapper`` over one ``parallel_env``, the same options),
                 which BenchMARL runs as a ``SerialEnv`` of ``n_envs_per_worker`` copies;

both with ``max_steps`` = ``--max-steps`` (100 steps of 10 ms) and ``n_envs_per_worker``
from ``--envs`` (default 10, BenchMARL's, and 60). Reported: frames/s of collection and
end to end (collection + training, over the iterations after the first), from the
experiment's callbacks.

Run (one thread)::

    OMP_NUM_THREADS=1 python benchmarks/bench_torchrl.py [--quick] [--json FILE]
    OMP_NUM_THREADS=1 .venv-benchmarl/bin/python benchmarks/bench_torchrl.py --benchmarl
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

import flexmas_env  # noqa: E402
from benchmarks.bench import git_commit  # noqa: E402

torch.set_num_threads(1)
warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=FutureWarning)
warnings.filterwarnings("ignore", message=".*PettingZoo.*", category=UserWarning)

TARGET_B = 64
TARGET_RATIO = 20.0


# ----------------------------------------------------------------------------- machine
def machine() -> dict:
    import tensordict
    import torchrl

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    out = {
        "cpu_model": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "torchrl": torchrl.__version__,
        "tensordict": tensordict.__version__,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "git_commit": git_commit("benchmarks/bench_torchrl.py"),
        "load_average_start": [round(v, 2) for v in os.getloadavg()],
    }
    try:
        import benchmarl

        out["benchmarl"] = benchmarl.__version__
    except ImportError:
        pass
    return out


# --------------------------------------------------------------------------- collector
def _collector_class():
    try:
        from torchrl.collectors import Collector
    except ImportError:  # torchrl < 0.12
        from torchrl.collectors import SyncDataCollector as Collector
    return Collector


def make_env(kind: str, B: int, options: dict):
    """The TorchRL env of ``kind`` (``batched`` with ``B`` copies, or ``pettingzoo``)."""
    if kind == "batched":
        from flexmas_env.envs.torchrl_env import FlexMASTorchRLEnv

        return FlexMASTorchRLEnv(B, seed=0, **options)
    from torchrl.envs import PettingZooWrapper

    e = flexmas_env.parallel_env(**options)
    env = PettingZooWrapper(e, group_map={"agents": list(e.possible_agents)}, use_mask=False)
    env.set_seed(0)
    return env


def make_policy(kind: str, env):
    if kind == "random":
        from torchrl.envs.utils import RandomPolicy

        return RandomPolicy(env.full_action_spec)
    from tensordict.nn import TensorDictModule
    from torch import nn
    from torchrl.modules import MultiAgentMLP

    torch.manual_seed(0)
    obs_dim = env.observation_spec["agents", "observation"].shape[-1]
    n_agents = env.full_action_spec["agents", "action"].shape[-2]
    net = nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=4,
            n_agents=n_agents,
            centralized=False,
            share_params=True,
            depth=2,
            num_cells=64,
            activation_class=nn.Tanh,
        ),
        nn.Tanh(),
    )
    return TensorDictModule(
        net, in_keys=[("agents", "observation")], out_keys=[("agents", "action")]
    )


def _timed(fn, repeats: int) -> tuple[float, float]:
    """Best wall and best CPU time of ``repeats`` calls."""
    walls, cpus = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def bench_collector(
    kind: str, policy_kind: str, B: int, steps: int, n_batches: int, repeats: int, options: dict
) -> dict:
    """Agent-steps/s of a collector: ``steps`` env steps per copy per batch."""
    t0 = time.perf_counter()
    env = make_env(kind, B, options)
    n_agents = 6
    policy = make_policy(policy_kind, env)
    frames = B * steps
    Collector = _collector_class()
    col = Collector(env, policy, frames_per_batch=frames, total_frames=-1)
    it = iter(col)
    batch = next(it)  # warm-up
    assert batch.numel() == frames

    def run():
        for _ in range(n_batches):
            next(it)

    wall, cpu = _timed(run, repeats)
    col.shutdown()
    n = frames * n_batches * n_agents
    return {
        "env": kind,
        "policy": policy_kind,
        "B": B,
        "frames_per_batch": frames,
        "batches": n_batches,
        "agent_steps_per_s_wall": n / wall,
        "agent_steps_per_s_cpu": n / cpu,
        "us_per_env_step_wall": wall / (steps * n_batches) * 1e6,
        "seconds": round(time.perf_counter() - t0, 1),
    }


def bench_engine(B: int, steps: int, repeats: int, options: dict) -> dict:
    venv = flexmas_env.vector_env(B, **options)
    venv.reset_arrays(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, size=(steps, B, venv.n_agents, 4))

    def run():
        for a in acts:
            venv.step_arrays(a)

    run()  # warm-up
    wall, cpu = _timed(run, repeats)
    n = steps * B * venv.n_agents
    return {
        "env": "engine",
        "policy": "random",
        "B": B,
        "agent_steps_per_s_wall": n / wall,
        "agent_steps_per_s_cpu": n / cpu,
        "us_per_env_step_wall": wall / steps * 1e6,
    }


def _steps(args, B: int) -> int:
    """Env steps per copy in one collector batch: about ``--frames`` frames, within
    ``[--min-steps, --pz-steps]``."""
    return max(args.min_steps, min(args.pz_steps, args.frames // B))


def run_collector(args) -> dict:
    options = {"frame_skip": args.frame_skip, "horizon": args.horizon}
    rows = []
    for policy in ("random", "mlp"):
        print(f"pettingzoo, {policy} ...", file=sys.stderr, flush=True)
        rows.append(
            bench_collector(
                "pettingzoo", policy, 1, args.pz_steps, args.batches_per_run, args.repeats, options
            )
        )
        for B in args.batches:
            steps = _steps(args, B)
            print(f"batched B={B}, {policy} ...", file=sys.stderr, flush=True)
            rows.append(
                bench_collector(
                    "batched", policy, B, steps, args.batches_per_run, args.repeats, options
                )
            )
    for B in args.batches:
        steps = _steps(args, B)
        rows.append(bench_engine(B, steps * args.batches_per_run, args.repeats, options))
    res = {"part": "collector", "options": options, "rows": rows}
    pz = {r["policy"]: r for r in rows if r["env"] == "pettingzoo"}
    summary = {}
    for r in rows:
        if r["env"] == "batched":
            for clock in ("wall", "cpu"):
                key = f"agent_steps_per_s_{clock}"
                r[f"vs_pettingzoo_{clock}"] = r[key] / pz[r["policy"]][key]
            if r["B"] == TARGET_B:
                summary[r["policy"]] = r["vs_pettingzoo_cpu"]
        eng = [e for e in rows if e["env"] == "engine" and e["B"] == r["B"]]
        if r["env"] == "batched" and eng:
            r["vs_engine_cpu"] = r["agent_steps_per_s_cpu"] / eng[0]["agent_steps_per_s_cpu"]
    res["target"] = {
        "what": f"batched at B = {TARGET_B} / pettingzoo, agent-steps/s (CPU clock)",
        "target": TARGET_RATIO,
        "measured": summary,
        "met": bool(summary) and all(v >= TARGET_RATIO for v in summary.values()),
    }
    return res


def _fmt(x: float) -> str:
    e = int(np.floor(np.log10(x)))
    return f"{x / 10**e:.2f} x 10^{e}"


def markdown_collector(res: dict) -> str:
    lines = [
        "| env | policy | B | agent-steps/s (CPU) | agent-steps/s (wall) | µs per env step (wall) "
        "| batched / pettingzoo (CPU) | batched / engine (CPU) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in res["rows"]:
        vs = f"{r['vs_pettingzoo_cpu']:.1f}" if "vs_pettingzoo_cpu" in r else ""
        ve = f"{r['vs_engine_cpu']:.2f}" if "vs_engine_cpu" in r else ""
        lines.append(
            f"| {r['env']} | {r['policy']} | {r['B']} | {_fmt(r['agent_steps_per_s_cpu'])} "
            f"| {_fmt(r['agent_steps_per_s_wall'])} | {r['us_per_env_step_wall']:.0f} "
            f"| {vs} | {ve} |"
        )
    t = res["target"]
    got = ", ".join(f"{k} {v:.1f}x" for k, v in t["measured"].items())
    lines.append("")
    lines.append(
        f"Target: {t['what']} >= {t['target']:g}: {got}: {'met' if t['met'] else 'missed'}."
    )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- BenchMARL
def bench_benchmarl(kind: str, n_envs: int, args) -> dict:
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from benchmarks.benchmarl_parts import Clock, FlexMASPettingZooClass
    from flexmas_env.envs.benchmarl_task import FlexMASTask

    task = FlexMASTask.PAPER.get_from_yaml()
    task.config["max_steps"] = args.max_steps
    if kind == "pettingzoo":
        task = FlexMASPettingZooClass(name="PAPER", config=dict(task.config))
    cfg = ExperimentConfig.get_from_yaml()
    cfg.on_policy_n_envs_per_worker = n_envs
    if args.frames_per_iteration is not None:
        cfg.on_policy_collected_frames_per_batch = args.frames_per_iteration
    if args.minibatch_iters is not None:
        cfg.on_policy_n_minibatch_iters = args.minibatch_iters
    cfg.max_n_iters = args.iterations
    cfg.max_n_frames = None
    cfg.evaluation = False
    cfg.loggers = []
    cfg.create_json = False
    cfg.render = False
    cfg.checkpoint_at_end = False
    cfg.save_folder = str(args.tmp)

    clock = Clock()

    torch.manual_seed(0)
    t_build = time.perf_counter()
    exp = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=cfg,
        callbacks=[clock],
    )
    t0 = (time.perf_counter(), time.process_time())
    exp.run()
    stamps = clock.stamps
    # iterations: [start, collected, trained]; the first one (warm-up) is left out
    starts = [t0] + [(w, c) for k, w, c, _ in stamps if k == "trained"][:-1]
    coll = [(w, c, n) for k, w, c, n in stamps if k == "collected"]
    ends = [(w, c) for k, w, c, _ in stamps if k == "trained"]
    frames = sum(n for _, _, n in coll[1:])
    pairs = list(zip(starts[1:], coll[1:], strict=True))
    c_wall = sum(cw - s[0] for s, (cw, _, _) in pairs)
    c_cpu = sum(cc - s[1] for s, (_, cc, _) in pairs)
    e_wall = ends[-1][0] - ends[0][0]
    e_cpu = ends[-1][1] - ends[0][1]
    return {
        "env": kind,
        "n_envs_per_worker": n_envs,
        "frames_per_iteration": coll[0][2],
        "iterations_timed": len(coll) - 1,
        "collection_frames_per_s_wall": frames / c_wall,
        "collection_frames_per_s_cpu": frames / c_cpu,
        "end_to_end_frames_per_s_wall": frames / e_wall,
        "end_to_end_frames_per_s_cpu": frames / e_cpu,
        "seconds": round(time.perf_counter() - t_build, 1),
    }


def run_benchmarl(args) -> dict:
    import tempfile

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        args.tmp = tmp
        for n_envs in args.envs:
            for kind in ("pettingzoo", "batched"):
                print(f"BenchMARL MAPPO, {kind}, {n_envs} envs ...", file=sys.stderr, flush=True)
                rows.append(bench_benchmarl(kind, n_envs, args))
    for r in rows:
        if r["env"] == "batched":
            (pz,) = [
                p
                for p in rows
                if p["env"] == "pettingzoo" and p["n_envs_per_worker"] == r["n_envs_per_worker"]
            ]
            for what in ("collection", "end_to_end"):
                key = f"{what}_frames_per_s_cpu"
                r[f"{what}_vs_pettingzoo_cpu"] = r[key] / pz[key]
    return {
        "part": "benchmarl",
        "algorithm": "mappo",
        "max_steps": args.max_steps,
        "iterations": args.iterations,
        "frames_per_iteration": args.frames_per_iteration or "BenchMARL's (6000)",
        "minibatch_iters": args.minibatch_iters or "BenchMARL's (45)",
        "rows": rows,
    }


def markdown_benchmarl(res: dict) -> str:
    lines = [
        "| env | n_envs_per_worker | frames/iteration | collection frames/s (CPU) "
        "| end-to-end frames/s (CPU) | end-to-end frames/s (wall) | batched / pettingzoo: "
        "collection, end to end (CPU) |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in res["rows"]:
        vs = (
            f"{r['collection_vs_pettingzoo_cpu']:.1f}, {r['end_to_end_vs_pettingzoo_cpu']:.1f}"
            if "collection_vs_pettingzoo_cpu" in r
            else ""
        )
        lines.append(
            f"| {r['env']} | {r['n_envs_per_worker']} | {r['frames_per_iteration']} "
            f"| {r['collection_frames_per_s_cpu']:.0f} | {r['end_to_end_frames_per_s_cpu']:.0f} "
            f"| {r['end_to_end_frames_per_s_wall']:.0f} | {vs} |"
        )
    return "\n".join(lines) + "\n"


# -------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--benchmarl", action="store_true", help="the BenchMARL part (its venv)")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024], help="B values")
    p.add_argument("--frames", type=int, default=6400, help="frames per collector batch (about)")
    p.add_argument(
        "--min-steps", type=int, default=20, help="env steps per copy per batch, at least"
    )
    p.add_argument(
        "--pz-steps", type=int, default=200, help="steps per batch: PettingZooWrapper, at most"
    )
    p.add_argument("--batches-per-run", type=int, default=3)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--frame-skip", type=int, default=1)
    p.add_argument("--horizon", type=float, default=0.2)
    p.add_argument(
        "--envs", type=int, nargs="+", default=[10, 60], help="BenchMARL n_envs_per_worker"
    )
    p.add_argument(
        "--iterations", type=int, default=2, help="BenchMARL iterations (first: warm-up)"
    )
    p.add_argument("--max-steps", type=int, default=100, help="BenchMARL task max_steps")
    p.add_argument(
        "--frames-per-iteration", type=int, help="BenchMARL frames per iteration (default 6000)"
    )
    p.add_argument("--minibatch-iters", type=int, help="BenchMARL PPO epochs (default 45)")
    p.add_argument("--quick", action="store_true", help="a short check of the script")
    p.add_argument("--json", help="write the JSON here (default: print it after the table)")
    args = p.parse_args(argv)
    if args.quick:
        args.batches, args.frames, args.pz_steps = [1, 64], 640, 50
        args.batches_per_run, args.repeats = 1, 1
        args.envs, args.iterations = [10], 2
        args.frames_per_iteration, args.minibatch_iters = 1000, 1
    t0 = time.perf_counter()
    info = machine()
    if args.benchmarl:
        res = run_benchmarl(args)
        table = markdown_benchmarl(res)
    else:
        res = run_collector(args)
        table = markdown_collector(res)
    info["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    res["machine"] = info
    res["command"] = "python benchmarks/bench_torchrl.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    res["seconds"] = round(time.perf_counter() - t0, 1)
    print(
        f"{info['cpu_model']}, {info['cores']} cores, torch {info['torch']} "
        f"({info['torch_threads']} thread), torchrl {info['torchrl']}; load average "
        f"{info['load_average_start'][0]:g} at the start, {info['load_average_end'][0]:g} at the "
        f"end; commit {info['git_commit']}; "
        f"{res['seconds']:.0f} s\n"
    )
    print(table)
    text = json.dumps(res, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
