"""Env steps per second of ``flexmas_v0`` through the PettingZoo parallel API (dict actions).

The single env is the ``B = 1`` adapter on the batched engine. Random actions
(uniform in the action space, about half of the transmit flags set) are sampled
as dicts *before* the timed loop, so the number measures the environment alone:
action validation, physics, observations, rewards, infos and the returned
dicts. The default scenario (all physics on); ``terminate_on_violation`` is off
so that random actions run full episodes (an episode end inside the loop
triggers a reset, which is timed too but happens at most once per 20000 steps).
Target (issue 16): the dict step in at most twice the time of the env's own
simulator (``NetworkSimulator(batch_size=1).step``) on the same commands.

The floor of any PettingZoo env of these agents (issue 25): :class:`NullParallelEnv`, a
do-nothing ``ParallelEnv`` with the same agents and spaces that builds the same five dicts
(the observations as rows of one array, the rewards, terminations and truncations, and the
per-agent infos with the same 14 entries, built by the env's own function), timed in the
same run. Target (issue 25): the env's own work beyond that floor (the dict step minus the
floor) at most 1.5 times a simulator step.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_env.py``.
"""

from __future__ import annotations

import cProfile
import json
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pettingzoo import ParallelEnv  # noqa: E402

from flexmas_env.envs.parallel import _agent_infos  # noqa: E402
from flexmas_env.flexmas_v0 import parallel_env  # noqa: E402

#: Issue 16's target: the dict step over its simulator's step (same commands, same run).
TARGET_OVER_SIMULATOR = 2.0
#: Issue 25's target: the dict step minus the do-nothing floor, over a simulator step.
TARGET_BEYOND_FLOOR = 1.5


class NullParallelEnv(ParallelEnv):
    """A do-nothing PettingZoo ``ParallelEnv`` with ``env``'s agents and spaces.

    ``step`` returns the five dicts ``env.step`` returns, built the same way from arrays held
    since the last ``reset`` (one step's observation, rewards and infos of ``env``): what
    any env of these agents pays for the PettingZoo API alone.
    """

    metadata = {"name": "null_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, env) -> None:
        self.possible_agents = list(env.possible_agents)
        self.agents = list(self.possible_agents)
        self._names = tuple(self.possible_agents)
        self._spaces = {a: (env.observation_space(a), env.action_space(a)) for a in self._names}
        env.reset(seed=0)
        obs, rew, _, _, info = env.step_arrays(np.zeros((1, len(self._names), 4)))
        self._obs, self._rew, self._info = obs, rew, info

    def observation_space(self, agent):
        return self._spaces[agent][0]

    def action_space(self, agent):
        return self._spaces[agent][1]

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        return dict(zip(self._names, self._obs[0], strict=True)), {a: {} for a in self._names}

    def step(self, actions):
        names = self._names
        return (
            dict(zip(names, self._obs[0], strict=True)),
            dict(zip(names, self._rew[0].tolist(), strict=True)),
            dict.fromkeys(names, False),
            dict.fromkeys(names, False),
            _agent_infos(names, self._info),
        )


def bench_env(n_steps: int = 250, repeats: int = 40, seed: int = 0) -> dict:
    """Time ``env.step`` on the default scenario with pre-sampled random dict actions.

    Parameters
    ----------
    n_steps : int
        Env steps per timed repeat (short repeats: on a shared machine the best of
        many short ones is the least disturbed).
    repeats : int
        Timed repeats; the best (least disturbed) one is reported.
    seed : int
        Seed of the actions and of ``reset``.

    Returns
    -------
    dict
        ``env_steps_per_s``, ``agent_steps_per_s``, ``us_per_step`` (best repeat),
        ``us_per_step_median``, ``cpu_us_per_step`` (CPU time of the best repeat),
        ``physics_us_per_step`` (the env's own simulator stepped alone, best repeat),
        ``calls_per_step`` (Python function calls per dict step, cProfile's count),
        ``over_simulator`` (their ratio), ``n_agents``, ``n_steps``, ``repeats``,
        ``target_over_simulator`` and ``meets_target``; ``floor_us_per_step`` (the
        do-nothing :class:`NullParallelEnv`, best repeat), ``beyond_floor_over_simulator``
        (the dict step minus the floor, over the simulator step), ``target_beyond_floor``
        and ``meets_floor_target``.
    """
    env = parallel_env(terminate_on_violation=False)
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    rng = np.random.default_rng(seed)
    samples = rng.uniform(-1.0, 1.0, size=(n_steps, len(agents), 4)).astype(np.float32)
    actions = [dict(zip(agents, samples[k], strict=True)) for k in range(n_steps)]

    null = NullParallelEnv(parallel_env(terminate_on_violation=False))
    null.reset()
    for a in actions[:200]:  # warm-up
        env.step(a)
        null.step(a)
    times, cpus, floors = [], [], []
    for _ in range(repeats):  # the env and the floor in alternating repeats: the same load
        env.reset(seed=seed)
        step = env.step
        c0 = time.process_time()
        t0 = time.perf_counter()
        for a in actions:
            if not env.agents:
                env.reset()
            step(a)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        t0 = time.perf_counter()
        for a in actions:
            null.step(a)
        floors.append(time.perf_counter() - t0)
    k_best = int(np.argmin(times))
    best = times[k_best]
    floor = min(floors)

    # Python function calls per dict step (cProfile's count, builtins included)
    prof = cProfile.Profile()
    env.reset(seed=seed)
    prof.enable()
    for a in actions:
        if not env.agents:
            env.reset()
        step(a)
    prof.disable()
    calls = pstats.Stats(prof).total_calls / n_steps

    sim = env.simulator
    held = [np.ascontiguousarray(s[None, :, :2] * env.engine.action_scale, float) for s in samples]
    physics = np.inf
    for _ in range(repeats):
        sim.reset()
        t0 = time.perf_counter()
        for v in held:
            sim.step(v)
        physics = min(physics, time.perf_counter() - t0)
    env.close()

    steps_per_s = n_steps / best
    return {
        "env_steps_per_s": steps_per_s,
        "agent_steps_per_s": steps_per_s * len(agents),
        "us_per_step": 1e6 * best / n_steps,
        "us_per_step_median": 1e6 * float(np.median(times)) / n_steps,
        "cpu_us_per_step": 1e6 * cpus[k_best] / n_steps,
        "physics_us_per_step": 1e6 * physics / n_steps,
        "calls_per_step": calls,
        "n_agents": len(agents),
        "n_steps": n_steps,
        "repeats": repeats,
        "over_simulator": best / physics,
        "target_over_simulator": TARGET_OVER_SIMULATOR,
        "meets_target": bool(best / physics <= TARGET_OVER_SIMULATOR),
        "floor_us_per_step": 1e6 * floor / n_steps,
        "beyond_floor_over_simulator": (best - floor) / physics,
        "target_beyond_floor": TARGET_BEYOND_FLOOR,
        "meets_floor_target": bool((best - floor) / physics <= TARGET_BEYOND_FLOOR),
    }


if __name__ == "__main__":
    print(json.dumps(bench_env(), indent=2))
