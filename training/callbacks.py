"""SB3 callbacks of ``flexmas-train``: stop on a signal, checkpoints, progress, held-out evaluation.

All counts are SB3's ``num_timesteps``: agent-steps (one per slot of the
batched VecEnv per step, ``B * N`` per vector-env step).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from training.evaluation import EVAL_FIELDS, PROGRESS_FIELDS, Stopped, append_csv, score
from training.normalize import ObsNormalizer
from training.policy import TrainedPolicy

__all__ = ["StopFlag", "StopOnSignal", "Checkpoints", "Progress", "HeldOutEval"]


class StopFlag:
    """A stop request read by the callbacks (``requested``); :mod:`training.train`'s signal
    handler is one (any object with ``requested`` is)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    @property
    def requested(self) -> bool:
        return self.signum is not None


class StopOnSignal(BaseCallback):
    """Ends ``learn`` at the next env step once :class:`StopFlag` is set (the model is
    then between two steps, consistent, and is checkpointed by the trainer)."""

    def __init__(self, flag: StopFlag) -> None:
        super().__init__()
        self.flag = flag

    def _on_step(self) -> bool:
        return not self.flag.requested


class Checkpoints(BaseCallback):
    """A checkpoint whenever ``num_timesteps`` passes a multiple of ``every``."""

    def __init__(self, run: Any, every: int, keep: int = 0, replay_buffer: bool = False) -> None:
        super().__init__()
        self.run = run
        self.every = int(every)
        self.keep = int(keep)
        self.replay_buffer = replay_buffer
        self._next = 0

    def _on_training_start(self) -> None:
        n = self.model.num_timesteps
        self._next = (n // self.every + 1) * self.every if self.every else math.inf

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self._next:
            self.run.save_checkpoint(
                self.model,
                self.model.get_vec_normalize_env(),
                keep=self.keep,
                replay_buffer=self.replay_buffer,
            )
            n = self.model.num_timesteps
            self._next = (n // self.every + 1) * self.every
            self.run.write_state(num_timesteps=int(n))
        return True


class Progress(BaseCallback):
    """One row of ``progress.csv`` every ``interval`` agent-steps (PPO: every rollout).

    ``mean_reward`` is the raw (unnormalized) reward per agent-step over the
    interval; ``ep_return_mean`` SB3's mean over the last 100 slot-episodes
    (VecMonitor); ``learning_rate`` the optimizer's (set by the last update, from
    ``progress_remaining = 1 - num_timesteps / total_timesteps`` at the end of the
    rollout before it: SB3's schedules).
    """

    def __init__(self, path: Any, interval: int, wall_offset: float = 0.0) -> None:
        super().__init__()
        self.path = path
        self.interval = int(interval)
        self.wall_offset = float(wall_offset)

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        self._reset_window()

    def _reset_window(self) -> None:
        self._sum = 0.0
        self._count = 0
        self._start_steps = self.model.num_timesteps
        self._start_time = time.perf_counter()

    def _on_step(self) -> bool:
        vn = self.model.get_vec_normalize_env()
        rew = vn.get_original_reward() if vn is not None else self.locals.get("rewards")
        if rew is not None and np.size(rew):
            self._sum += float(np.sum(rew))
            self._count += int(np.size(rew))
        if self.model.num_timesteps - self._start_steps >= self.interval:
            self.flush()
        return True

    def flush(self) -> None:
        """Write the current window's row (if it has steps)."""
        if self._count == 0:
            return
        buf = self.model.ep_info_buffer
        ep = float(np.mean([e["r"] for e in buf])) if buf else math.nan
        opt = getattr(self.model.policy, "optimizer", None) or getattr(
            getattr(self.model, "actor", None), "optimizer", None
        )
        lr = float(opt.param_groups[0]["lr"]) if opt is not None else math.nan
        now = time.perf_counter()
        steps = self.model.num_timesteps - self._start_steps
        append_csv(
            self.path,
            PROGRESS_FIELDS,
            {
                "timesteps": int(self.model.num_timesteps),
                "wall_time": self.wall_offset + now - self._t0,
                "mean_reward": self._sum / self._count,
                "ep_return_mean": ep,
                "learning_rate": lr,
                "progress_remaining": float(self.model._current_progress_remaining),
                "agent_steps_per_s": steps / max(now - self._start_time, 1e-9),
            },
        )
        self._reset_window()

    def _on_training_end(self) -> None:
        self.flush()


class HeldOutEval(BaseCallback):
    """Every ``every`` agent-steps: the current policy, deterministic, on held-out seeds.

    Through :class:`training.policy.TrainedPolicy` on the plain env (the same path
    as the final evaluation and ``load_trained``), with the normalization statistics
    of that moment. Logs ``eval/mean_return``, ``eval/std_return``,
    ``eval/events_per_agent_s``, ``eval/terminated``; appends to ``evaluations.csv``;
    saves ``best_model.zip`` (and ``best_vecnormalize.npz``) on a new best mean return.
    """

    def __init__(
        self,
        run: Any,
        config: dict[str, Any],
        every: int,
        seeds: list[int],
        env_kwargs: dict[str, Any],
        flag: StopFlag | None = None,
        wall_offset: float = 0.0,
        best: float = -math.inf,
    ) -> None:
        super().__init__()
        self.run = run
        self.config = config
        self.every = int(every)
        self.seeds = list(seeds)
        self.env_kwargs = dict(env_kwargs)
        self.flag = flag
        self.wall_offset = float(wall_offset)
        self.best = float(best)
        self._policy = None

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        n = self.model.num_timesteps
        self._next = (n // self.every + 1) * self.every
        self._policy = TrainedPolicy(self.model, self.config, ObsNormalizer(None))

    def _on_step(self) -> bool:
        if self.model.num_timesteps < self._next:
            return True
        n = self.model.num_timesteps
        self._next = (n // self.every + 1) * self.every
        self.evaluate()
        return True

    def evaluate(self) -> dict[str, Any] | None:
        vn = self.model.get_vec_normalize_env()
        self._policy.normalizer = ObsNormalizer.from_vec_normalize(vn)
        stop = (lambda: self.flag.requested) if self.flag is not None else None
        try:
            res = score(self._policy, self.env_kwargs, self.seeds, should_stop=stop)
        except Stopped:
            return None
        n = int(self.model.num_timesteps)
        for key in ("mean_return", "std_return", "events_per_agent_s", "terminated"):
            self.logger.record(f"eval/{key}", res[key])
        row = {
            **res,
            "timesteps": n,
            "wall_time": self.wall_offset + time.perf_counter() - self._t0,
        }
        append_csv(self.run.evaluations, EVAL_FIELDS, row)
        if res["mean_return"] > self.best:
            self.best = res["mean_return"]
            self.run.save_model(self.model, vn, self.run.best_model)
            self.run.write_state(best_mean_return=self.best, best_timesteps=n)
        if self.verbose:
            print(f"eval at {n}: mean return {res['mean_return']:.4g}")
        return res
