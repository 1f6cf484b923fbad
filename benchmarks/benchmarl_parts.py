"""BenchMARL pieces of ``python benchmarks/bench_torchrl.py --benchmarl`` (BenchMARL's venv),
at module level because BenchMARL pickles an experiment's task and callbacks.

* :class:`FlexMASPettingZooClass`: the task a user writes for ``parallel_env`` without the
  batched task, a ``PettingZooClass`` whose env is TorchRL's ``PettingZooWrapper`` over one
  ``parallel_env`` (BenchMARL runs it as a ``SerialEnv`` of ``n_envs_per_worker`` copies);
  its config is a flexmas task's (``max_steps``, ``env_config``).
* :class:`Clock`: a callback that stamps the end of each collection and training.
"""

from __future__ import annotations

import time

from benchmarl.environments import PettingZooClass
from benchmarl.experiment import Callback
from torchrl.envs import PettingZooWrapper

import flexmas_env
from flexmas_env.envs.benchmarl_task import check_task_config


class FlexMASPettingZooClass(PettingZooClass):
    """``PettingZooWrapper(parallel_env(**env_config, max_cycles=max_steps))``, one copy."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        kwargs = check_task_config(self.config, "pettingzoo")

        def make():
            e = flexmas_env.parallel_env(**kwargs)
            env = PettingZooWrapper(
                e,
                group_map={"agents": list(e.possible_agents)},
                use_mask=False,
                return_state=True,
                device=device,
            )
            if seed is not None:
                env.set_seed(seed)
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        return int(self.config["max_steps"])


class Clock(Callback):
    """``stamps``: ``(what, wall, cpu, frames)`` at each collected batch and training end."""

    def __init__(self) -> None:
        super().__init__()
        self.stamps: list[tuple[str, float, float, int]] = []

    def on_batch_collected(self, batch) -> None:
        self.stamps.append(("collected", time.perf_counter(), time.process_time(), batch.numel()))

    def on_train_end(self, training_td, group) -> None:
        self.stamps.append(("trained", time.perf_counter(), time.process_time(), 0))
