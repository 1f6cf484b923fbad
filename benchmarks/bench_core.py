"""The physics core against the vector env: agent-steps/s, reset cost and peak memory.

* :func:`bench_throughput`: the core alone (:class:`flexmas_env.NetworkSimulator`,
  ``step(v (B, N, 2))``), the vector env (``flexmas_env.vector_env``,
  ``step_arrays(actions (B, N, 4))``) and the bare batched product of the core's shapes
  (:func:`bare_product`, what the physics cannot go below) on the paper network (6 agents, n = 20,
  dt = 1 ms, frame_skip 1, backlash + saturation, disturbances and uncertainties
  on, no parameter spread) for B = 1, 64, 1024, 4096. Random actions (uniform in
  ``[-1, 1]``, about half of the transmit flags set) are sampled before the timed
  loop; the core gets the same commands (``actions[..., :2] * action_scale``).
  The three are timed in alternating repeats, so all see the same
  load; each reports its best repeat. ``terminate_on_violation=False`` so that
  random actions never end an episode inside the timed loop (an episode end would
  time a masked reset).
* :func:`bench_batch_config` (run in a fresh subprocess per configuration by
  ``benchmarks/bench.py``, ``python benchmarks/bench_core.py --config B SPREAD``):
  the cost of the first reset (every copy draws its episode; with a parameter
  spread each copy-agent gets its own ZOH matrix, one ``expm`` per distinct
  parameter set), the step rates of that configuration (core = the env's own
  simulator, with per-copy matrices when spread), and the process's peak
  resident memory (``VmHWM``, :func:`maxrss_mb`) against its value after the imports.

Every number is wall time (``time.perf_counter``), best of the repeats; the
CPU time of the same repeat (``time.process_time``) is kept too: on a loaded
machine wall > CPU says the process waited for a core, and while the best repeat
is such a disturbed one, up to ``extra_s`` seconds of further repeats are run.
"""

from __future__ import annotations

import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import flexmas_env  # noqa: E402
from flexmas_env import NetworkSimulator, paper_scenario  # noqa: E402

BATCH_SIZES = (1, 64, 1024, 4096)
#: Issue 16's targets, ratios of rates in the same run at these batch sizes: the vector env
#: at least this fraction of the core (the env's own work at most 0.43 of the physics) ...
TARGET_BATCH_SIZES = (64, 1024, 4096)
TARGET_ENV_OVER_CORE = 0.7
#: ... and the core at least this fraction of the bare batched product of its own shapes.
TARGET_CORE_OVER_BARE = 0.7


def maxrss_mb() -> float:
    """Peak resident set size of this process so far [MiB].

    ``VmHWM`` of ``/proc/self/status`` (the high-water mark of this process's own
    memory map): ``ru_maxrss`` would not do in a subprocess, because Linux carries
    the parent's peak over ``fork`` + ``exec`` into it. ``ru_maxrss`` where there
    is no ``/proc``.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def random_actions(n: int, B: int, N: int, seed: int = 0) -> np.ndarray:
    """``n`` random action arrays ``(B, N, 4)`` float32, uniform in [-1, 1]."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(n, B, N, 4)).astype(np.float32)


def steps_for(seconds_per_step: float, budget_s: float, lo: int = 3, hi: int = 20000) -> int:
    """Steps per timed repeat so that one repeat takes about ``budget_s``."""
    return int(min(hi, max(lo, budget_s / max(seconds_per_step, 1e-9))))


def _timed(fn, args_seq) -> tuple[float, float]:
    """Wall and CPU seconds of ``fn(a)`` for every ``a`` in ``args_seq``."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    for a in args_seq:
        fn(a)
    return time.perf_counter() - t0, time.process_time() - c0


def time_core_and_env(
    sim, env, actions: np.ndarray, repeats: int, extra_s: float = 0.0, undisturbed: float = 0.95
) -> dict[str, float]:
    """Alternate timed repeats of ``sim.step`` and ``env.step_arrays`` over ``actions``.

    Returns the best wall seconds per step of each (and the CPU seconds of that repeat).
    After ``repeats`` pairs, up to ``extra_s`` seconds of further pairs while either best
    repeat was disturbed (its CPU time under ``undisturbed`` times its wall time: the
    process waited for a core), so that a shared machine's quiet moments are caught.
    """
    v = [np.ascontiguousarray(a[..., :2] * env.action_scale, dtype=np.float64) for a in actions]
    acts = list(actions)
    n = len(acts)
    best = {"core": (np.inf, np.inf), "env": (np.inf, np.inf), "bare": (np.inf, np.inf)}
    bare = bare_product(sim)

    def disturbed() -> bool:
        return any(c < undisturbed * w for w, c in best.values())

    done = 0
    t_end = np.inf
    while done < repeats or (disturbed() and time.perf_counter() < t_end):
        if int(env.engine.cycles.max()) + n >= env.max_cycles:
            env.reset_arrays(seed=0)  # outside the timer: no truncation inside a repeat
        for key, fn, seq in (
            ("core", sim.step, v),
            ("env", env.step_arrays, acts),
            ("bare", bare, acts),
        ):
            wall, cpu = _timed(fn, seq)
            if wall < best[key][0]:
                best[key] = (wall, cpu)
        done += 1
        if done == repeats:
            t_end = time.perf_counter() + extra_s
    repeats = done
    return {
        "core_s_per_step": best["core"][0] / n,
        "core_cpu_s_per_step": best["core"][1] / n,
        "env_s_per_step": best["env"][0] / n,
        "env_cpu_s_per_step": best["env"][1] / n,
        "bare_s_per_step": best["bare"][0] / n,
        "steps_per_repeat": n,
        "repeats": repeats,
    }


def bare_product(sim: NetworkSimulator):
    """The physics' bare batched product at the simulator's own shapes, as a function of one
    (ignored) argument: ``np.matmul`` of the rows ``(N, B, S + 2)`` with the step blocks
    (``(N, S + 2, X)``, or one per copy-agent with per-copy parameters) into a buffer of its
    own, with nothing else of a step (actuators, forces, clocks)."""
    S = sim.n_state
    rows = np.array(sim._buf[..., : S + 2])
    out = np.empty_like(sim._nxt)
    if sim.per_copy_parameters:
        blocks = sim._Gc
        return lambda _: np.matmul(rows[..., None, :], blocks, out=out[..., None, :])
    G = sim._G
    return lambda _: np.matmul(rows, G, out=out)


def _row(B: int, N: int, t: dict[str, float], **extra) -> dict:
    core_rate = B * N / t["core_s_per_step"]
    env_rate = B * N / t["env_s_per_step"]
    return {
        "batch_size": B,
        "n_agents": N,
        **extra,
        "core_us_per_step": t["core_s_per_step"] * 1e6,
        "core_agent_steps_per_s": core_rate,
        "env_us_per_step": t["env_s_per_step"] * 1e6,
        "env_agent_steps_per_s": env_rate,
        "env_over_core": env_rate / core_rate,
        "bare_us_per_step": t["bare_s_per_step"] * 1e6,
        "core_over_bare": t["bare_s_per_step"] / t["core_s_per_step"],
        "core_cpu_over_wall": t["core_cpu_s_per_step"] / t["core_s_per_step"],
        "env_cpu_over_wall": t["env_cpu_s_per_step"] / t["env_s_per_step"],
        "steps_per_repeat": t["steps_per_repeat"],
        "repeats": t["repeats"],
    }


def bench_throughput(
    batch_sizes=BATCH_SIZES,
    n_segments: int = 20,
    budget_s: float = 0.05,
    repeats: int = 15,
    seed: int = 0,
    extra_s: float = 4.0,
) -> dict:
    """The core and the vector env at each ``B`` (module docstring).

    Returns
    -------
    dict
        ``throughput``: one row per ``B`` (µs per step, agent-steps/s of both, their
        ratio env/core, CPU/wall of the best repeats), ``targets``: the B = 1024 checks.
    """
    sc = paper_scenario()
    N = sc.n_agents
    rows = []
    for B in batch_sizes:
        sim = NetworkSimulator(sc, n_segments=n_segments, dt=1e-3, batch_size=B)
        env = flexmas_env.vector_env(
            num_envs=B, n_segments=n_segments, terminate_on_violation=False
        )
        env.reset_arrays(seed=seed)
        probe = random_actions(3, B, N, seed)
        for a in probe:  # warm-up; per-step probe for the repeat length
            env.step_arrays(a)
        t0 = time.perf_counter()
        env.step_arrays(probe[0])
        n = steps_for(time.perf_counter() - t0, budget_s)
        t = time_core_and_env(sim, env, random_actions(n, B, N, seed + 1), repeats, extra_s)
        rows.append(_row(B, N, t, n_segments=n_segments, param_spread=0.0))
        del sim, env
    return {"throughput": rows, "throughput_targets": ratio_targets(rows)}


def ratio_targets(rows: list[dict]) -> dict:
    """Issue 16's ratio targets of the rows at :data:`TARGET_BATCH_SIZES`: the vector env at
    least :data:`TARGET_ENV_OVER_CORE` of the core and the core at least
    :data:`TARGET_CORE_OVER_BARE` of its bare product, both measured in the same run."""
    out = {}
    for r in rows:
        B = r["batch_size"]
        if B not in TARGET_BATCH_SIZES:
            continue
        out[str(B)] = {
            "env_over_core": r["env_over_core"],
            "env_over_core_met": bool(r["env_over_core"] >= TARGET_ENV_OVER_CORE),
            "core_over_bare": r["core_over_bare"],
            "core_over_bare_met": bool(r["core_over_bare"] >= TARGET_CORE_OVER_BARE),
        }
    return out


def bench_batch_config(
    B: int = 4096,
    param_spread: float = 0.0,
    budget_s: float = 0.1,
    repeats: int = 7,
    extra_s: float = 4.0,
) -> dict:
    """One configuration in this (fresh) process: reset cost, step rates, peak memory.

    The core here is the env's own simulator (``env.simulator``): with a spread it
    holds one ZOH matrix per copy and agent, which is what the spread row measures.
    """
    rss0 = maxrss_mb()
    env = flexmas_env.vector_env(
        num_envs=B, terminate_on_violation=False, param_spread=param_spread
    )
    N = env.n_agents
    t0 = time.perf_counter()
    env.reset_arrays(seed=0)
    reset_first = time.perf_counter() - t0
    rss_reset = maxrss_mb()
    t0 = time.perf_counter()
    env.reset_arrays(seed=0)  # same seeds again: every matrix from the cache
    reset_again = time.perf_counter() - t0
    probe = random_actions(2, B, N, 0)
    for a in probe:
        env.step_arrays(a)
    t0 = time.perf_counter()
    env.step_arrays(probe[0])
    n = steps_for(time.perf_counter() - t0, budget_s / 2)
    t = time_core_and_env(env.simulator, env, random_actions(n, B, N, 1), repeats, extra_s)
    row = _row(B, N, t, n_segments=env.config.n_segments, param_spread=param_spread)
    return {
        **row,
        "reset_first_s": reset_first,
        "reset_same_seeds_s": reset_again,
        "maxrss_after_imports_mb": rss0,
        "maxrss_after_reset_mb": rss_reset,
        "maxrss_peak_mb": maxrss_mb(),
        "peak_increase_mb": maxrss_mb() - rss0,
    }


def pass_costs(B: int = 1024, repeats: int = 7, n: int = 30) -> dict[str, float]:
    """Each compiled pass of a step alone on the whole batch, µs per call (best repeat).

    The vector env of :func:`bench_throughput` at ``B`` copies, after a few random steps:
    ``check_actions`` and ``hold_actions`` (the action pass), ``drive`` (actuators and
    forces), the physics step (``NetworkSimulator.step``: forces, products, swap),
    ``cost_rates`` (the cost rates with the vibration energy), ``observe`` (the protocol
    sums and the observations), ``finish`` (the end-of-step pass: cost rates, observations,
    scores); ``python benchmarks/bench_core.py --passes [B]`` prints them.
    """
    from flexmas_env.core import observation_pass as _ko
    from flexmas_env.core import passes as _k

    env = flexmas_env.vector_env(num_envs=B, terminate_on_violation=False)
    env.reset_arrays(seed=0)
    for a in random_actions(3, B, env.n_agents, 0):
        env.step_arrays(a)
    eng, sim = env.engine, env.simulator
    A = random_actions(1, B, env.n_agents, 1)[0].astype(np.float64)
    N, D = env.n_agents, eng.n_obs
    trig, ntrig = np.empty((B, N, 2), dtype=bool), np.zeros((B, N), dtype=np.int64)
    held, last, counts = eng.held.copy(), eng.last_trigger.copy(), eng.counts.copy()
    observed = (np.empty((B, N, D), np.float32), np.empty((0, N, D)), np.empty((B, N, 2)),
                np.empty((B, N, 2)), np.empty(B, dtype=bool))  # fmt: skip
    scores = (np.empty((B, N, 4)), np.empty((B, N)), np.empty((B, N, 2)),
              np.empty((B, N, 2), dtype=bool))  # fmt: skip
    vib, cycles = tuple(sim.vibration_operands()), eng.cycles.copy()
    force = sim.forcing(eng.held)
    clocks = sim.clocks.copy()
    act = sim.actuator
    tau, rows, steps = act.tau.copy(), sim.rows.copy(), clocks.copy()  # drive's scratch
    calls = {
        "check_actions": lambda: _k.check_actions(A),
        "hold_actions": lambda: _k.hold_actions(
            A, eng._action_scale_k, clocks, eng.dt, held, last, counts, trig, ntrig, 0, B
        ),
        "drive": lambda: _k.drive(
            force[0], tau, act.stacked, act.nonlinear, force[2], sim._f_coef, force[3], rows,
            sim.n_state, sim._f_sig, force[1], steps, 0, B,
        ),
        "physics_step": lambda: sim.step(eng.held),
        "cost_rates": lambda: _k.cost_rates(
            sim.rows, eng._rate_consts, vib, eng._work, eng._acc, False, 0, B
        ),
        "observe": lambda: _ko.observe(sim.rows, eng._obs_consts, eng._episode, observed),
        "finish": lambda: _k.finish(
            sim.rows, ntrig, eng._rate_consts, eng._obs_consts, vib, eng._last_work,
            eng._prev_rate, eng._episode, eng._score, observed, scores, cycles, 0, B,
        ),
    }
    out = {}
    for name, fn in calls.items():
        fn()
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            best = min(best, (time.perf_counter() - t0) / n)
        out[name] = 1e6 * best
    return out


def pass_costs_in_step(B: int = 1024, steps: int = 40, repeats: int = 5) -> dict[str, float]:
    """The same passes inside the vector env's step, µs per step (best repeat of each).

    :func:`pass_costs` times each pass alone, on operands that stay in the caches and
    with the same actions at every call. Inside a step the passes read what the physics'
    product has just pushed out of the caches, write fresh output arrays and see new
    actions each step (``steps`` pre-sampled random steps per repeat). Here the engine's
    own kernels (the module attributes it calls: ``check_actions``, ``hold_actions``,
    ``drive``, ``finish``) and the simulator's ``advance`` (drive and the span's
    product) are wrapped with a timer while ``step_arrays`` runs: ``product`` is
    ``advance`` without ``drive``, ``rest`` is the step without all of them (the
    engine's and the front's Python, the output arrays, the infos). ``python
    benchmarks/bench_core.py --in-step [B]`` prints them.
    """
    from flexmas_env.core import passes as _k

    env = flexmas_env.vector_env(num_envs=B, terminate_on_violation=False)
    env.reset_arrays(seed=0)
    sim = env.simulator
    A = random_actions(steps, B, env.n_agents, 2)
    for a in A[:3]:
        env.step_arrays(a)
    spent: dict[str, int] = {}

    def timed(name: str, fn):
        def call(*args):
            t0 = time.perf_counter_ns()
            out = fn(*args)
            spent[name] = spent.get(name, 0) + time.perf_counter_ns() - t0
            return out

        return call

    names = ("check_actions", "hold_actions", "drive", "finish")
    originals = {name: getattr(_k, name) for name in names}
    best: dict[str, float] = {}
    try:
        for name in names:
            setattr(_k, name, timed(name, originals[name]))
        sim.advance = timed("advance", sim.advance)  # type: ignore[method-assign]
        for _ in range(repeats):
            spent.clear()
            t0 = time.perf_counter_ns()
            for a in A:
                env.step_arrays(a)
            total = time.perf_counter_ns() - t0
            per = {k: v / 1e3 / steps for k, v in spent.items()}
            per["product"] = per.pop("advance") - per["drive"]
            per["rest"] = total / 1e3 / steps - sum(per.values())
            per["step"] = total / 1e3 / steps
            for k, v in per.items():
                best[k] = min(best.get(k, float("inf")), v)
    finally:
        for name in names:
            setattr(_k, name, originals[name])
        del sim.advance
    return best


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--config":
        out = bench_batch_config(int(sys.argv[2]), float(sys.argv[3]))
    elif len(sys.argv) in (2, 3) and sys.argv[1] == "--passes":
        out = pass_costs(int(sys.argv[2]) if len(sys.argv) == 3 else 1024)
    elif len(sys.argv) in (2, 3) and sys.argv[1] == "--in-step":
        out = pass_costs_in_step(int(sys.argv[2]) if len(sys.argv) == 3 else 1024)
    else:
        out = bench_throughput()
    print(json.dumps(out, indent=2))
