"""The warm-up (flexmas_env.analysis.warmup) calls what a run calls: after it, the usual
first steps of a user need no kernel signature that it did not compile (or load)."""

from __future__ import annotations

import sys

import numpy as np
from numba.core.registry import CPUDispatcher

import flexmas_env
from flexmas_env.analysis import warmup
from flexmas_env.analysis.rollout import rollout, rollout_batch
from flexmas_env.reference.controller import PaperETCController


def _signatures() -> dict[str, set]:
    """Every flexmas_env kernel's signatures in this process (compiled or loaded)."""
    out = {}
    for name, mod in list(sys.modules.items()):
        if not name.startswith("flexmas_env."):
            continue
        for attr, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == name:
                out[f"{name}.{attr}"] = set(obj.signatures)
    return out


def _new_signatures(fn) -> list[str]:
    """The kernels that got a signature (compiled, or loaded from the cache) while ``fn``
    ran: what the warm-up did not call."""
    before = _signatures()
    fn()
    after = _signatures()
    return sorted(k for k, sig in after.items() if sig - before.get(k, set()))


def test_after_the_warm_up_a_first_run_compiles_nothing():
    warmup.warm()

    def first_run():
        env = flexmas_env.parallel_env(horizon=0.005)
        env.reset(seed=3)
        env.step({a: np.full(4, 0.5, dtype=np.float64) for a in env.possible_agents})
        rollout(env, PaperETCController(env), seed=1)
        venv = flexmas_env.vector_env(3, horizon=0.005, init_angle=0.1, param_spread=5.0)
        venv.reset_arrays(seed=0)
        venv.step_arrays(np.zeros((3, venv.n_agents, 4), dtype=np.float32))
        rollout_batch(venv, PaperETCController(venv, variant="practical"), seeds=[0, 1, 2])

    assert _new_signatures(first_run) == []


def test_the_warm_up_command_says_it_is_done(capsys):
    assert warmup.main([]) == 0
    assert "compiled kernels ready" in capsys.readouterr().out
