"""The unit of work of ``flexmas-eval``: a :class:`Task` (one policy on one chunk of seeds,
or one Table 1 run) and :func:`run_task`, which runs it where it lands (this process, a
``--jobs`` worker or a Ray task) and returns its :class:`TaskResult`. Nothing here knows
of the command line."""

from __future__ import annotations

import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import flexmas_env
from baselines.metrics import (
    DEFLECTION_AFTER,
    episode_metrics,
)
from baselines.policies import make_policy
from baselines.policy_specs import PolicyError, PolicySpec
from baselines.schema import METRICS_SCHEMA
from baselines.table1 import table1_cell
from flexmas_env.analysis.rollout import is_batched_policy, rollout, rollout_batch_iter
from flexmas_env.reference.controller import PaperETCController


def make_env(env_kwargs: Mapping[str, Any]) -> Any:
    return flexmas_env.parallel_env(**env_kwargs)


@dataclass(frozen=True)
class Task:
    """A chunk of episodes: a policy (a spec, or a (variant, trigger) of Table 1) on seeds.

    ``seeds`` are run as the copies of one vector env when ``batched`` and there are
    several, else one at a time on ``parallel_env`` (a fresh policy per episode; by
    :func:`~flexmas_env.analysis.rollout.rollout`, on the env's arrays for a policy
    that acts on batches, bit for bit the dict path's episode).
    """

    key: tuple[Any, ...]
    seeds: tuple[int, ...]
    env_kwargs: dict[str, Any]
    profile_every: int
    spec: PolicySpec | None = None
    controller: tuple[str, str] | None = None
    figures_dir: str | None = None
    figures_name: str | None = None
    want_metrics: bool = True
    want_table1: bool = False
    batched: bool = False
    chunk: int = 0
    deflection_after: float = DEFLECTION_AFTER

    @property
    def seed(self) -> int:
        """The first seed."""
        return self.seeds[0]

    @property
    def title(self) -> str:
        what = (
            self.spec.spec
            if self.spec is not None
            else "table1 {}/{}".format(*(self.controller or ("", "")))
        )
        if len(self.seeds) == 1:
            return f"{what} (seed {self.seeds[0]})"
        return f"{what} (seeds {self.seeds[0]}..{self.seeds[-1]}, {len(self.seeds)} copies)"


@dataclass
class TaskResult:
    """What a worker sends back: per episode of the chunk its metrics (or None)."""

    key: tuple[Any, ...]
    metrics: list[dict[str, Any] | None]
    table1_cell: dict[str, Any] | None
    figures: list[str]
    mode: str = "single"
    wall_time: float = 0.0


class PolicyRuntimeError(RuntimeError):
    """A policy or the simulation failed during an episode."""


def schema_kind(kind: str) -> str:
    """The ``kind`` of metrics.json: ``rllib`` where the schema knows it, else ``module``
    (an RLlib checkpoint is then told apart by its ``model.framework``)."""
    enum = METRICS_SCHEMA["$defs"]["policy"]["properties"]["kind"]["enum"]
    return kind if kind in enum else "module"


def _build_policy(task: Task, env: Any) -> Any:
    if task.spec is not None:
        return make_policy(task.spec, env)  # PolicyError naming it if the factory fails
    variant, trigger = task.controller  # type: ignore[misc]
    return PaperETCController(env, trigger=trigger, variant=variant)


def _episodes(task: Task, env: Any) -> Any:
    """Yield ``(copy, trajectory)`` of the chunk, and the mode first."""
    policy = _build_policy(task, env)
    if task.batched and len(task.seeds) > 1 and is_batched_policy(policy):
        yield "batched"
        venv = flexmas_env.vector_env(
            num_envs=len(task.seeds), autoreset_mode="next_step", **task.env_kwargs
        )
        try:
            yield from enumerate(
                rollout_batch_iter(venv, policy, task.seeds, profile_every=task.profile_every)
            )
        finally:
            venv.close()
        return
    yield "single"
    for j, seed in enumerate(task.seeds):
        if j:
            policy = _build_policy(task, env)  # a fresh policy for every episode
        yield j, rollout(env, policy, seed=seed, profile_every=task.profile_every)


def run_task(task: Task) -> TaskResult:
    """Run one chunk of episodes (in this process or a worker), measure them, draw figures.

    The figures of the chunk's first episode (when ``task.figures_dir`` is set) are
    drawn where the episode ran (so ``--jobs`` parallelizes them too) into the run's
    temporary output folder. Each trajectory is measured and dropped before the next
    is built, so a chunk holds its recording buffers and one trajectory at a time.
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    B = len(task.seeds)
    metrics: list[dict[str, Any] | None] = []
    cell = None
    figures: list[str] = []
    first = None
    t0 = time.perf_counter()
    env = make_env(task.env_kwargs)
    try:
        gen = _episodes(task, env)
        mode = next(gen)
        size = B if mode == "batched" else 1
        while True:
            try:
                item = next(gen)
            except StopIteration:
                break
            except KeyboardInterrupt:
                raise
            except PolicyError:
                raise
            except BaseException as exc:  # SystemExit from policy code is a failed policy too
                title = task.title
                if mode == "single" and B > 1:  # the episode that failed
                    title = replace(task, seeds=(task.seeds[len(metrics)],)).title
                text = " ".join(str(exc).split())
                hit = re.search(r"\bcopy (\d+)\b", text) if mode == "batched" else None
                if hit and int(hit.group(1)) < B:  # the env names the copy: name its seed
                    k = int(hit.group(1))
                    text = text.replace(hit.group(0), f"{hit.group(0)} (seed {task.seeds[k]})", 1)
                raise PolicyRuntimeError(f"{title} failed: {type(exc).__name__}: {text}") from exc
            j, traj = item
            batch = {"chunk": task.chunk, "copy": j if mode == "batched" else 0, "size": size}
            metrics.append(
                episode_metrics(
                    traj,
                    seed=task.seeds[j],
                    deflection_after=task.deflection_after,
                    batch=batch,
                )
                if task.want_metrics
                else None
            )
            if j == 0:
                if task.figures_dir is not None:
                    first = traj
                if task.want_table1:
                    cell = table1_cell(traj)
            del traj, item
    finally:
        env.close()
    wall = time.perf_counter() - t0
    if task.figures_dir is not None and task.spec is not None and first is not None:
        from baselines import figures as figs

        figures = figs.policy_figures(
            first, task.spec.label, task.figures_dir, name=task.figures_name or task.spec.spec
        )
    return TaskResult(task.key, metrics, cell, figures, mode, wall)
