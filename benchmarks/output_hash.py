"""A hash of everything the vector env returns over 300 random steps, to compare two commits.

A speed change that should keep the numbers (a pass rewritten, a copy removed) is checked
by running this script in a worktree of each commit on the same machine: the two hashes
are equal when every observation, reward, flag and info array is the same bit for bit.
Four configurations: 130 copies (two spans of the engine), one copy, 7 copies with
``param_spread=5`` and ``frame_skip=3``, and 3 copies; random actions (float32, about half
of the transmit flags set) of a fixed seed, the env's default endings and autoresets.

Run: ``OMP_NUM_THREADS=1 python benchmarks/output_hash.py`` (about 10 s once compiled;
``PYTHONPATH`` set to the worktree whose package is to be hashed).
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import flexmas_env  # noqa: E402
from benchmarks.bench_core import random_actions  # noqa: E402

#: (copies, keyword arguments of vector_env)
CONFIGS: tuple[tuple[int, dict], ...] = (
    (130, {}),
    (1, {}),
    (7, {"param_spread": 5.0, "frame_skip": 3}),
    (3, {}),
)
STEPS = 300


def output_hash(steps: int = STEPS) -> str:
    """The SHA-256 of every returned array of ``steps`` random steps in :data:`CONFIGS`."""
    h = hashlib.sha256()
    for B, kwargs in CONFIGS:
        env = flexmas_env.vector_env(num_envs=B, **kwargs)
        obs, _ = env.reset_arrays(seed=3)
        h.update(obs.tobytes())
        for a in random_actions(steps, B, env.n_agents, 5):
            obs, rew, term, trunc, info = env.step_arrays(a)
            for x in (obs, rew, term, trunc):
                h.update(x.tobytes())
            for key in sorted(info):
                value = info[key]
                if isinstance(value, np.ndarray):
                    h.update(key.encode())
                    h.update(np.ascontiguousarray(value).tobytes())
    return h.hexdigest()


if __name__ == "__main__":
    print(output_hash())
