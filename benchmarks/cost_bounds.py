"""The cost bounds and the terminal penalty, and how far the ``zero`` policy is from them.

Prints the per-agent bounds of ``|alpha|`` that the constraints (8) imply, the vibration
bound, each agent's largest step cost (``env.step_penalty``), the largest terminal
penalty at the horizon, and the ``zero`` policy's largest cost rates and mean return per
agent on the randomized scenario (seeds from ``--seeds``, 20 s at 1 ms): the numbers
behind ``flexmas_env.core.reward.VIBRATION_RATE_BOUND`` and docs/learning.md.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/cost_bounds.py [--seeds 100000-100007] [--horizon 20]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.core.reward import VIBRATION_RATE_BOUND  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="100000-100007")
    ap.add_argument("--horizon", type=float, default=20.0)
    args = ap.parse_args(argv)
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    venv = flexmas_env.vector_env(len(seeds), horizon=args.horizon, **RANDOMIZED)
    eng = venv.engine
    dt = venv.sample_time
    alpha = np.sqrt(eng.cost_bounds[:, :2] / dt)
    print(f"alpha bounds (8): input 1 {np.round(alpha[:, 0], 1).tolist()} m, "
          f"input 2 {np.round(alpha[:, 1], 1).tolist()} rad")
    print(f"vibration bound: {VIBRATION_RATE_BOUND:g} J; step penalties "
          f"{np.round(eng.step_penalty, 4).tolist()}")
    print(f"largest terminal penalty at {args.horizon:g} s: {venv.terminal_penalty:.4g}")
    venv.reset_arrays(seed=seeds)
    zero = np.zeros((len(seeds), venv.n_agents, 4))
    zero[..., 2:] = -1.0
    worst = np.zeros(3)
    ret = np.zeros((len(seeds), venv.n_agents))
    for _ in range(venv.max_cycles):
        _, rew, _, _, info = venv.step_arrays(zero)
        ret += rew
        rates = np.stack([info[k] for k in ("cost_alpha1", "cost_alpha2", "cost_vibration")], -1)
        np.maximum(worst, rates.max(axis=(0, 1)) / dt, out=worst)
    print(f"zero policy, seeds {args.seeds}: largest alpha1^2 {worst[0]:.4g} m^2, alpha2^2 "
          f"{worst[1]:.4g} rad^2, E_vib {worst[2]:.4g} J; mean return per agent "
          f"{ret.mean():.4g} (the largest penalty is {venv.terminal_penalty / -ret.mean():.0f} "
          "times it)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
