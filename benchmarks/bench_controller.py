"""The reference controller's own cost, the paper run against the physics, the 64-seed ratio.

``run(quick=False)`` returns a dict (the lead's ``benchmarks/bench.py`` merges it);
run alone it prints a table and the JSON:
``OMP_NUM_THREADS=1 python benchmarks/bench_controller.py [--quick]``.

Three measurements (and the paper run's parts), each a ratio or a cost measured within
this run:

* **controller per copy-step** (``controller``): :class:`PaperETCController`
  (``trigger="paper"``, ``variant="faithful"``) replaying recorded observations,
  the env not stepped: at ``B = 1`` through the dict call ``ctl(obs)`` and through
  ``ctl.act(obs (1, N, D))`` (what :func:`flexmas_env.analysis.rollout.rollout` calls),
  at ``B = 64`` through ``ctl.act(obs (64, N, D))`` on the randomized vector env's
  observations (:data:`flexmas_env.core.env_config.RANDOMIZED` starts; ``B = 64`` is the
  per-call time divided by 64). The observations are those of a closed-loop run of
  the same controller, so the replay takes the decisions of that run. Best of
  several repeats (a shared machine disturbs some).
* **the paper run** (``paper_run``): ``rollout(parallel_env(), PaperETCController(env),
  seed=0)`` (20 s at 1 ms, 20000 steps: env, controller and recording; the controller
  acts on batches, so ``rollout`` drives the env's arrays) against
  ``NetworkSimulator.step`` of that env's own simulator (``batch_size=1``) stepped
  alone 20000 times with the run's held commands, and the same run on the dict path
  (the controller behind :class:`DictPolicy`, its dict protocol alone: how every
  rollout ran before issue 25; the same trajectory bit for bit). The three alternate
  (``repeats`` each) and the best of each is compared. Target (issue 25): at most 4
  times (issue 16's was 3).
* **the paper run's parts** (``paper_run_parts``): the same loop without the front and
  the recording (``engine.step(ctl.act(obs))``), and the engine's step and the
  controller's ``act`` alone, each against the simulator (what the target leaves to them).
* **64 seeds** (``seeds_64``): :func:`benchmarks.bench_reference.bench_reference`, 64
  randomized seeds of the reference on the vector env against one seed on the
  single env, in alternating chunks. Target (issue 16): at most 4 times.

``quick=True`` shortens every horizon (1-2 s) and the repeats: a smoke run, not the
numbers to quote.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import flexmas_env  # noqa: E402
from benchmarks.bench_reference import RANDOMIZED, TARGET_RATIO, bench_reference  # noqa: E402
from flexmas_env.analysis.rollout import rollout  # noqa: E402
from flexmas_env.reference import PaperETCController  # noqa: E402

#: Targets (ratios measured in the same run): the paper run's of issue 25, the 64 seeds'
#: of issue 16.
TARGET_PAPER_RUN_RATIO = 4.0
TARGET_64_SEEDS_RATIO = TARGET_RATIO


class DictPolicy:
    """A policy's dict protocol alone (``reset``, ``__call__``, the recorded commands): a
    batched policy behind it runs on :func:`rollout`'s dict path."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy

    def reset(self, seed: int | None = None) -> None:
        self.policy.reset(seed)

    def __call__(self, observations: Any) -> Any:
        return self.policy(observations)

    @property
    def continuous_command(self) -> np.ndarray:
        return self.policy.continuous_command

    @property
    def held_command(self) -> np.ndarray:
        return self.policy.held_command


def _best(fn: Any, repeats: int) -> float:
    """The least disturbed of ``repeats`` wall times [s] of ``fn()``."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return float(best)


def controller_cost(n_steps: int, repeats: int, batch: int = 64) -> dict[str, float]:
    """The controller's own time per copy-step [us], at ``B = 1`` and ``B = batch``.

    Parameters
    ----------
    n_steps : int
        Recorded observations replayed per repeat (a closed-loop run's first steps).
    repeats : int
        Timed repeats; the best is reported.
    batch : int
        ``B`` of the batched measurement.

    Returns
    -------
    dict
        ``b1_dict_us``, ``b1_act_us``: one call at ``B = 1`` [us] (dict and array API);
        ``bB_us_per_copy``: one ``act`` at ``B = batch`` divided by ``batch`` [us];
        ``bB_us_per_call`` [us]; ``batch``; ``n_steps``.
    """
    env = flexmas_env.parallel_env()
    ctl = PaperETCController(env)
    obs, _ = env.reset(seed=0)
    ctl.reset()
    recorded = []
    for _ in range(n_steps):
        recorded.append({a: o.copy() for a, o in obs.items()})
        obs, *_ = env.step(ctl(obs))
        if not env.agents:
            break
    arrays = [np.stack([o[a] for a in env.possible_agents])[None] for o in recorded]

    def replay_dict() -> None:
        ctl.reset()
        for o in recorded:
            ctl(o)

    def replay_act() -> None:
        ctl.reset()
        for o in arrays:
            ctl.act(o)

    replay_dict()  # warm-up (the kernels load from numba's cache)
    b1_dict = _best(replay_dict, repeats) / len(recorded)
    b1_act = _best(replay_act, repeats) / len(arrays)

    venv = flexmas_env.vector_env(num_envs=batch, autoreset_mode="next_step", **RANDOMIZED)
    vctl = PaperETCController(venv)
    vobs, _ = venv.reset_arrays(seed=0)
    vctl.reset_batch(batch)
    vrec = []
    for _ in range(n_steps):
        vrec.append(vobs.copy())
        vobs, *_ = venv.step_arrays(vctl.act(vobs))

    def replay_batch() -> None:
        vctl.reset_batch(batch)
        for o in vrec:
            vctl.act(o)

    replay_batch()
    per_call = _best(replay_batch, repeats) / len(vrec)
    return {
        "b1_dict_us": 1e6 * b1_dict,
        "b1_act_us": 1e6 * b1_act,
        "bB_us_per_call": 1e6 * per_call,
        "bB_us_per_copy": 1e6 * per_call / batch,
        "batch": batch,
        "n_steps": len(recorded),
    }


def paper_run(horizon: float | None, repeats: int) -> dict[str, Any]:
    """The paper run's wall time against its env's simulator stepped alone.

    Parameters
    ----------
    horizon : float or None
        Episode length [s] (None: the env's 20 s).
    repeats : int
        Alternating repeats of each; the best of each is compared.

    Returns
    -------
    dict
        ``paper_run_s``, ``simulator_s``, ``dict_path_s`` (best of each), ``ratio`` and
        ``dict_path_ratio`` (over the simulator), ``steps``, ``events`` (agent 1's events
        per input, to see the run is the paper run), ``us_per_step`` of the three,
        ``target_ratio``, ``meets_target``.
    """
    kw = {} if horizon is None else {"horizon": horizon}
    env = flexmas_env.parallel_env(**kw)
    ctl = PaperETCController(env)
    traj = rollout(env, ctl, seed=0)  # warm-up; its commands drive the simulator below
    dict_policy = DictPolicy(ctl)
    rollout(env, dict_policy, seed=0)
    sim = env.simulator
    held = [np.array(c[None], dtype=float) for c in traj.command]  # writeable, as the env's

    def physics() -> float:
        sim.reset()  # not timed
        step = sim.step
        t0 = time.perf_counter()
        for h in held:
            step(h)
        return time.perf_counter() - t0

    physics()  # warm-up (a compiled kernel of the simulator may load or compile)
    run_s, sim_s, dict_s = np.inf, np.inf, np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = rollout(env, ctl, seed=0)
        run_s = min(run_s, time.perf_counter() - t0)
        sim_s = min(sim_s, physics())
        t0 = time.perf_counter()
        rollout(env, dict_policy, seed=0)
        dict_s = min(dict_s, time.perf_counter() - t0)
    ratio = run_s / sim_s
    n = traj.n_steps
    return {
        "paper_run_s": float(run_s),
        "simulator_s": float(sim_s),
        "dict_path_s": float(dict_s),
        "ratio": float(ratio),
        "dict_path_ratio": float(dict_s / sim_s),
        "steps": int(n),
        "events_agent1": traj.event_counts[0].tolist(),
        "paper_run_us_per_step": 1e6 * run_s / n,
        "simulator_us_per_step": 1e6 * sim_s / n,
        "dict_path_us_per_step": 1e6 * dict_s / n,
        "target_ratio": TARGET_PAPER_RUN_RATIO,
        "meets_target": bool(ratio <= TARGET_PAPER_RUN_RATIO),
    }


def paper_run_parts(horizon: float | None, repeats: int) -> dict[str, Any]:
    """Where the paper run's time goes: its loop without front and recording, and its parts.

    Parameters
    ----------
    horizon : float or None
        Episode length [s] (None: the env's 20 s).
    repeats : int
        Alternating repeats of each; the best of each is reported.

    Returns
    -------
    dict
        ``bare_loop_s``: ``obs = engine.step(ctl.act(obs))[0]`` over the episode on the
        single env's engine (no front, nothing recorded); ``engine_s``:
        :meth:`NetworkEngine.step` alone with that loop's actions; ``controller_s``:
        ``ctl.act`` alone on its observations; ``simulator_s``: the simulator alone with
        its held commands (as :func:`paper_run`); each ``*_ratio`` over the simulator and
        ``*_us_per_step``; ``steps``.
    """
    kw = {} if horizon is None else {"horizon": horizon}
    env = flexmas_env.parallel_env(**kw)
    ctl = PaperETCController(env)
    eng, sim, n = env.engine, env.simulator, int(env.max_cycles)
    observations, actions, held = [], [], []
    obs, _ = eng.reset([0])
    ctl.reset_batch(1)
    for _ in range(n):  # the run once: what the parts replay
        observations.append(obs)
        actions.append(ctl.act(obs))
        obs, *_, info = eng.step(actions[-1])
        held.append(np.array(info["command"], dtype=float))

    def bare() -> None:
        o, _ = eng.reset([0])
        ctl.reset_batch(1)
        act, step = ctl.act, eng.step
        for _ in range(n):
            o = step(act(o))[0]

    def engine() -> None:
        eng.reset([0])
        for a in actions:
            eng.step(a)

    def controller() -> None:
        ctl.reset_batch(1)
        for o in observations:
            ctl.act(o)

    def physics() -> None:
        sim.reset()
        for h in held:
            sim.step(h)

    parts = {"bare_loop": bare, "engine": engine, "controller": controller, "simulator": physics}
    best = dict.fromkeys(parts, np.inf)
    for fn in parts.values():
        fn()  # warm-up
    for _ in range(repeats):
        for name, fn in parts.items():
            best[name] = min(best[name], _best(fn, 1))
    out: dict[str, Any] = {"steps": n}
    for name, t in best.items():
        out[f"{name}_s"] = float(t)
        out[f"{name}_us_per_step"] = 1e6 * t / n
        if name != "simulator":
            out[f"{name}_ratio"] = float(t / best["simulator"])
    return out


def run(quick: bool = False) -> dict[str, Any]:
    """All three measurements (module docstring); ``quick``: short horizons, few repeats."""
    ctl = controller_cost(n_steps=300 if quick else 2000, repeats=3 if quick else 5)
    paper = paper_run(horizon=2.0 if quick else None, repeats=1 if quick else 3)
    parts = paper_run_parts(horizon=2.0 if quick else None, repeats=1 if quick else 3)
    seeds = bench_reference(horizon=1.0 if quick else None)
    ratio64 = seeds["ratio_vector_over_single"]
    return {
        "quick": quick,
        "controller": ctl,
        "paper_run": paper,
        "paper_run_parts": parts,
        "seeds_64": {
            "ratio": ratio64,
            "target_ratio": TARGET_64_SEEDS_RATIO,
            "meets_target": bool(ratio64 <= TARGET_64_SEEDS_RATIO),
            "vector_controller_us_per_step": 1e6
            * seeds["vector_controller_s"]
            / seeds["steps_per_episode"],
            "single_controller_us_per_step": 1e6
            * seeds["single_controller_s"]
            / max(seeds["single_steps"], 1),
            **{k: seeds[k] for k in ("vector_wall_s", "single_wall_s", "vector_env_s")},
            "single_env_s": seeds["single_env_s"],
        },
    }


def table(r: dict[str, Any]) -> str:
    """The results as a plain-text table."""
    c, p, q, s = r["controller"], r["paper_run"], r["paper_run_parts"], r["seeds_64"]
    rows = [
        ("controller, B = 1, dict call", f"{c['b1_dict_us']:.1f} us / copy-step"),
        ("controller, B = 1, act", f"{c['b1_act_us']:.1f} us / copy-step"),
        (
            f"controller, B = {c['batch']}, act",
            f"{c['bB_us_per_copy']:.2f} us / copy-step ({c['bB_us_per_call']:.0f} us / call)",
        ),
        (
            "paper run / simulator's steps",
            f"{p['ratio']:.2f} ({p['paper_run_s']:.2f} s / {p['simulator_s']:.2f} s, "
            f"{p['steps']} steps; target <= {p['target_ratio']:g}: "
            f"{'met' if p['meets_target'] else 'not met'})",
        ),
        (
            "  the same on the dict path",
            f"{p['dict_path_ratio']:.2f} ({p['dict_path_s']:.2f} s)",
        ),
        (
            "  its loop without front, recording",
            f"{q['bare_loop_ratio']:.2f} (engine.step alone {q['engine_ratio']:.2f}, "
            f"ctl.act alone {q['controller_ratio']:.2f})",
        ),
        (
            "64 seeds / 1 seed",
            f"{s['ratio']:.2f} (target <= {s['target_ratio']:g}: "
            f"{'met' if s['meets_target'] else 'not met'}; controller "
            f"{s['vector_controller_us_per_step']:.0f} us vs "
            f"{s['single_controller_us_per_step']:.0f} us per step)",
        ),
    ]
    width = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{width}}  {b}" for a, b in rows)


if __name__ == "__main__":
    results = run(quick="--quick" in sys.argv[1:])
    print(table(results))
    print(json.dumps(results, indent=2))
