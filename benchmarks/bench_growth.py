"""Growth of the vector-env step cost with the grid (n_segments) and the network size (N).

Two sweeps at a fixed batch ``B`` (:data:`GROWTH_BATCH`, chosen so that each point,
build included, takes under about 2 s on one core):

* ``n_segments`` in 10, 20, 40, 80, 160 on the paper network (6 agents);
* ``N`` in 6, 12, 24, 48, 96 agents on generated graphs
  (:func:`flexmas_env.network.generator.random_scenario` with seed 0, the paper's manipulators
  cycled over the agents), n = 20.

Each point times the vector env (``step_arrays``, random actions sampled before the
timed loop, all physics on, ``terminate_on_violation=False``) and the core alone
(:class:`flexmas_env.NetworkSimulator` on the same scenario) in alternating repeats
(best of each), as nanoseconds per agent-step. :func:`plot_growth` draws both sweeps
into a PNG (matplotlib, Agg).

Run alone: ``OMP_NUM_THREADS=1 python benchmarks/bench_growth.py`` (writes
``results/bench_growth.png``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import flexmas_env  # noqa: E402
from benchmarks.bench_core import random_actions, steps_for, time_core_and_env  # noqa: E402
from flexmas_env import NetworkSimulator, paper_scenario  # noqa: E402
from flexmas_env.network.generator import random_scenario  # noqa: E402

SEGMENTS = (10, 20, 40, 80, 160)
AGENTS = (6, 12, 24, 48, 96)
GROWTH_BATCH = 128


def _point(
    scenario, n_segments: int, B: int, budget_s: float, repeats: int, extra_s: float
) -> dict:
    t_start = time.perf_counter()
    N = scenario.n_agents
    env = flexmas_env.vector_env(
        num_envs=B, scenario=scenario, n_segments=n_segments, terminate_on_violation=False
    )
    sim = NetworkSimulator(scenario, n_segments=n_segments, dt=1e-3, batch_size=B)
    env.reset_arrays(seed=0)
    build = time.perf_counter() - t_start
    probe = random_actions(2, B, N, 0)
    for a in probe:
        env.step_arrays(a)
    t0 = time.perf_counter()
    env.step_arrays(probe[0])
    n = steps_for(time.perf_counter() - t0, budget_s)
    t = time_core_and_env(sim, env, random_actions(n, B, N, 1), repeats, extra_s)
    agent_steps = B * N
    # the state rows (ping-pong, (N, B, S + 2 + signals)) and the step matrices
    working_set = 8 * (2 * sim._buf.size + sim._G.size)
    return {
        "n_agents": N,
        "n_segments": n_segments,
        "batch_size": B,
        "state_size": sim.n_state,
        "step_matrix_shape": list(sim._G.shape[1:]),
        "working_set_mb": working_set / 2**20,
        "env_us_per_step": t["env_s_per_step"] * 1e6,
        "env_ns_per_agent_step": t["env_s_per_step"] / agent_steps * 1e9,
        "core_ns_per_agent_step": t["core_s_per_step"] / agent_steps * 1e9,
        "env_agent_steps_per_s": agent_steps / t["env_s_per_step"],
        "build_and_reset_s": build,
        "point_s": time.perf_counter() - t_start,
        "steps_per_repeat": t["steps_per_repeat"],
        "repeats": repeats,
    }


def _slope(x, y) -> float:
    """Exponent of a power law through the points (least squares on log-log)."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def l2_cache_mb() -> float | None:
    """Size of this core's L2 cache [MiB] (Linux sysfs), or None."""
    base = Path("/sys/devices/system/cpu/cpu0/cache")
    for d in sorted(base.glob("index*")):
        try:
            if (d / "level").read_text().strip() == "2":
                size = (d / "size").read_text().strip()
                return int(size.rstrip("K")) / 1024 if size.endswith("K") else None
        except (OSError, ValueError):
            return None
    return None


def explain(by_n: list[dict], by_agents: list[dict]) -> str:
    """One paragraph on the measured curves, with the fitted exponents."""
    ns = [r["n_segments"] for r in by_n]
    env_n = [r["env_ns_per_agent_step"] for r in by_n]
    core_n = [r["core_ns_per_agent_step"] for r in by_n]
    hi = slice(2, None)  # n = 40..160
    a_env = _slope(ns[hi], env_n[hi])
    a_core = _slope(ns[hi], core_n[hi])
    Ns = [r["n_agents"] for r in by_agents]
    env_a = [r["env_ns_per_agent_step"] for r in by_agents]
    core_a = [r["core_ns_per_agent_step"] for r in by_agents]
    b_env = _slope(Ns, env_a)
    b_core = _slope(Ns, core_a)
    S0, S1 = by_n[0]["step_matrix_shape"], by_n[-1]["step_matrix_shape"]
    overhead = [e - c for e, c in zip(env_n, core_n, strict=True)]
    mb = by_n[-1]["n_agents"] * S1[0] * S1[1] * 8 / 1e6
    flat = "nearly flat" if b_env < 0.3 else "growing"
    l2 = l2_cache_mb()
    cache = ""
    if l2 is not None:
        out_n = [r["n_segments"] for r in by_n if r["working_set_mb"] > l2]
        out_a = [r["n_agents"] for r in by_agents if r["working_set_mb"] > l2]
        cache = (
            f" The core is memory-bound as well as flop-bound: the state rows and step "
            f"matrices (2 x N x B x (2n+9) + N x (2n+4) x (2n+9) doubles) exceed the "
            f"{l2:g} MiB L2 cache of a core for n >= {out_n[0] if out_n else '-'} and for "
            f"N >= {out_a[0] if out_a else '-'} at this B, which adds memory traffic to "
            f"the flops."
        )
    return (
        f"Against the grid: one physics step is one row-times-matrix product per agent and "
        f"copy with the (2n+4) x (2n+9) step matrix ({S0[0]}x{S0[1]} at n = {ns[0]}, "
        f"{S1[0]}x{S1[1]} at n = {ns[-1]}, {mb:.1f} MB for the network), O(n^2) flops per "
        f"agent-step, and the env adds the vibration energy (a quadratic form in the "
        f"banded stiffness matrix, O(n) in the compiled pass) to the O(1) per-agent work "
        f"(observations, rewards, checks); from n = {ns[2]} to {ns[-1]} the cost per "
        f"agent-step grows as n^{a_env:.2f} (env) and n^{a_core:.2f} (core), towards n^2; at "
        f"small n the fixed per-agent work dominates (the env costs {overhead[0]:.0f} ns per "
        f"agent-step more than the core at n = {ns[0]}, {overhead[-1]:.0f} at n = {ns[-1]}). "
        f"Against the network size at n = 20 the cost per agent-step is {flat}, N^{b_env:.2f} "
        f"(env) and N^{b_core:.2f} (core) from N = {Ns[0]} to {Ns[-1]}: the physics is per "
        f"agent, and the protocol terms of the observation (beta = Hbar alpha and Hbar beta, "
        f"per copy in the compiled pass) are O(N) per agent-step, O(N^2) per copy, while the "
        f"env's fixed per-step Python cost is spread over B N agent-steps (small N pays more "
        f"of it per agent-step)." + cache
    )


def bench_growth(
    B: int = GROWTH_BATCH,
    segments=SEGMENTS,
    agents=AGENTS,
    budget_s: float = 0.03,
    repeats: int = 9,
    extra_s: float = 0.6,
) -> dict:
    """Both sweeps (module docstring): rows and the explanation.

    ``extra_s``: further repeats per point while the best one waited for a core
    (:func:`benchmarks.bench_core.time_core_and_env`).
    """
    by_n = [_point(paper_scenario(), n, B, budget_s, repeats, extra_s) for n in segments]
    by_agents = [_point(random_scenario(N, 0), 20, B, budget_s, repeats, extra_s) for N in agents]
    return {
        "batch_size": B,
        "by_segments": by_n,
        "by_agents": by_agents,
        "explanation": explain(by_n, by_agents),
    }


def plot_growth(growth: dict, path: str | Path) -> Path:
    """The two sweeps on log-log axes, with an n^2 guide; written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    B = growth["batch_size"]
    for ax, rows, key, label in (
        (axes[0], growth["by_segments"], "n_segments", "n_segments (paper network, N = 6)"),
        (axes[1], growth["by_agents"], "n_agents", "N agents (random_scenario, n = 20)"),
    ):
        x = np.array([r[key] for r in rows], float)
        env = np.array([r["env_ns_per_agent_step"] for r in rows])
        core = np.array([r["core_ns_per_agent_step"] for r in rows])
        ax.loglog(x, env, "o-", label="vector env (step_arrays)")
        ax.loglog(x, core, "s--", label="core (NetworkSimulator.step)")
        if key == "n_segments":
            ax.loglog(x, core[-1] * (x / x[-1]) ** 2, ":", color="gray", label="~ n^2")
        ax.set_xticks(x, [f"{int(v)}" for v in x])
        ax.minorticks_off()
        ax.set_xlabel(label)
        ax.set_ylabel("ns per agent-step")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Cost of one vector-env step per agent-copy, B = {B}, one thread")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def print_growth(growth: dict) -> None:
    """The two tables and the explanation on the terminal."""
    B = growth["batch_size"]
    print(f"\nGrowth (vector env and core, B = {B}, ns per agent-step; best of repeats)")
    head = f"{'env ns':>9} {'core ns':>9} {'env µs/step':>12} {'working set MiB':>16}"
    print(f"{'n_segments':>10} {'matrix':>9} {head}")
    for r in growth["by_segments"]:
        shape = "x".join(str(v) for v in r["step_matrix_shape"])
        print(
            f"{r['n_segments']:>10} {shape:>9} {r['env_ns_per_agent_step']:>9.0f} "
            f"{r['core_ns_per_agent_step']:>9.0f} {r['env_us_per_step']:>12.0f} "
            f"{r['working_set_mb']:>16.2f}"
        )
    print(f"{'N agents':>10} {'':>9} {head}")
    for r in growth["by_agents"]:
        print(
            f"{r['n_agents']:>10} {'':>9} {r['env_ns_per_agent_step']:>9.0f} "
            f"{r['core_ns_per_agent_step']:>9.0f} {r['env_us_per_step']:>12.0f} "
            f"{r['working_set_mb']:>16.2f}"
        )
    print(growth["explanation"])


if __name__ == "__main__":
    g = bench_growth()
    print_growth(g)
    print(f"wrote {plot_growth(g, 'results/bench_growth.png')}")
