"""Evaluation of a trained policy on held-out seeds, and the run's learning curve.

* :func:`score` -- one deterministic episode per seed on the plain vector env, the
  policy driven through :class:`training.policy.TrainedPolicy` (the mode's logic
  and the normalization outside the training VecEnv): returns, event rates and
  terminations. The evaluation callback uses it during training.
* :func:`final_evaluation` -- the document of ``evaluation.json``: the episodes of
  :func:`flexmas_env.analysis.rollout.rollout_batch` measured with
  :func:`baselines.metrics.episode_metrics` (the fields of ``flexmas-eval``'s
  ``metrics.json``, :data:`baselines.schema.AGENT_FIELDS`) and their
  :func:`baselines.metrics.summarize` statistics.
* :func:`plot_learning_curve` -- ``learning_curve.png`` from ``progress.csv`` and
  ``evaluations.csv``.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import flexmas_env
from baselines.metrics import episode_metrics, json_safe, scenario_info, summarize
from flexmas_env.analysis.rollout import rollout_batch

__all__ = [
    "score",
    "final_evaluation",
    "plot_learning_curve",
    "append_csv",
    "read_csv",
    "PROGRESS_FIELDS",
    "EVAL_FIELDS",
]

#: Columns of ``progress.csv``.
PROGRESS_FIELDS = (
    "timesteps",
    "wall_time",
    "mean_reward",
    "ep_return_mean",
    "learning_rate",
    "progress_remaining",
    "agent_steps_per_s",
)
#: Columns of ``evaluations.csv``.
EVAL_FIELDS = (
    "timesteps",
    "wall_time",
    "mean_return",
    "std_return",
    "events_per_agent_s",
    "terminated",
    "episodes",
)


class Stopped(Exception):
    """The evaluation was stopped (a signal asked the run to stop)."""


def score(
    policy: Any,
    env_kwargs: Mapping[str, Any],
    seeds: Sequence[int],
    should_stop: Callable[[], bool] | None = None,
) -> dict[str, Any]:
    """One deterministic episode per seed (copies of one vector env); summary numbers.

    ``mean_return`` is the mean over episodes of the mean over agents of the
    episode's summed reward; ``events_per_agent_s`` the transmissions per agent
    and second (both inputs); ``terminated`` the episodes that ended early.

    Raises
    ------
    Stopped
        ``should_stop()`` became true (checked every 100 steps).
    """
    B = len(seeds)
    venv = flexmas_env.vector_env(B, autoreset_mode="next_step", **dict(env_kwargs))
    policy.check_env(venv)
    try:
        obs, _ = venv.reset_arrays(seed=list(seeds))
        policy.reset_batch(B)
        ret = np.zeros((B, venv.n_agents))
        active = np.ones(B, dtype=bool)
        length = np.zeros(B, dtype=np.int64)
        events = np.zeros(B)
        terminated = np.zeros(B, dtype=bool)
        idle = np.array([0.0, 0.0, -1.0, -1.0], dtype=np.float32)
        k = 0
        while active.any():
            act = policy.act(obs)
            if not active.all():
                act[~active] = idle
            obs, rew, term, trunc, infos = venv.step_arrays(act)
            ret[active] += rew[active]
            events[active] += infos["triggered"][active].sum(axis=(1, 2))
            length[active] += 1
            done = active & (term | trunc)
            terminated |= done & term
            active &= ~done
            k += 1
            if should_stop is not None and k % 100 == 0 and should_stop():
                raise Stopped
        per_ep = ret.mean(axis=1)
        duration = length * venv.sample_time
        return {
            "mean_return": float(per_ep.mean()),
            "std_return": float(per_ep.std()),
            "events_per_agent_s": float(np.mean(events / (venv.n_agents * duration))),
            "terminated": int(terminated.sum()),
            "episodes": B,
            "returns": per_ep.tolist(),
        }
    finally:
        venv.close()


def final_evaluation(
    policy: Any,
    config: Mapping[str, Any],
    seeds: Sequence[int] | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    batch: int | None = None,
) -> dict[str, Any]:
    """The ``evaluation.json`` document: every seed's episode metrics and their summary.

    The env is the training env with ``final_eval.env_kwargs`` over it (default
    ``terminate_on_violation = false``: every episode runs its whole horizon, as in
    ``flexmas-eval``). Episodes run ``batch`` at a time as copies of one vector env
    (:func:`flexmas_env.analysis.rollout.rollout_batch`).
    """
    fe = config.get("final_eval", {})
    seeds = list(fe.get("seeds", []) if seeds is None else seeds)
    over = dict(fe.get("env_kwargs", {}) if env_overrides is None else env_overrides)
    batch = int(fe.get("batch", 5) if batch is None else batch)
    env_kwargs = {**policy.env_kwargs, **over}
    t0 = time.perf_counter()
    episodes: list[dict[str, Any]] = []
    scen = None
    for i in range(0, len(seeds), batch):
        chunk = seeds[i : i + batch]
        venv = policy.make_vector_env(len(chunk), "next_step", **over)
        try:
            policy.check_env(venv)
            if scen is None:
                scen = scenario_info(venv, env_kwargs)
            trajs = rollout_batch(venv, policy, chunk, profile_every=max(1, venv.max_cycles))
        finally:
            venv.close()
        episodes += [episode_metrics(tr, seed=s) for tr, s in zip(trajs, chunk, strict=True)]
    returns = [float(np.mean([a["return"] for a in ep["agents"].values()])) for ep in episodes]
    doc = {
        "format": "flexmas-train-evaluation-v1",
        "algo": policy.algo,
        "mode": policy.mode,
        "mode_options": policy.mode_options,
        "sampling": {
            "dt": float(env_kwargs.get("dt", 1e-3)),
            "frame_skip": policy.frame_skip,
            "sample_time": policy.sample_time,
        },
        "scenario": scen,
        "seeds": seeds,
        "mean_return": float(np.mean(returns)) if returns else None,
        "episodes": episodes,
        "summary": summarize(episodes) if episodes else {},
        "wall_time": time.perf_counter() - t0,
    }
    return json_safe(doc)


# --------------------------------------------------------------------------- CSV
def append_csv(path: Path, fields: Sequence[str], row: Mapping[str, Any]) -> None:
    """Append one row (writing the header first if the file is new)."""
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(fields), extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow({k: _fmt(row.get(k)) for k in fields})


def _fmt(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    return v


def read_csv(path: Path) -> list[dict[str, float]]:
    """Rows of a CSV of numbers (empty cells as NaN); [] if the file is missing."""
    if not path.exists():
        return []
    rows = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            try:
                rows.append(
                    {k: (float(v) if v not in ("", None) else math.nan) for k, v in r.items()}
                )
            except ValueError:
                continue
    return rows


def truncate_csv(path: Path, max_timesteps: int) -> None:
    """Keep the rows with ``timesteps <= max_timesteps`` (on resume from a checkpoint)."""
    if not path.exists():
        return
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    head, body = rows[0], rows[1:]
    i = head.index("timesteps") if "timesteps" in head else 0
    keep = [r for r in body if r and r[i] and float(r[i]) <= max_timesteps]
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        csv.writer(fh).writerows([head, *keep])
    tmp.replace(path)


def plot_learning_curve(progress: Path, evaluations: Path, out: Path, title: str = "") -> bool:
    """Draw ``learning_curve.png``; False if there is nothing to draw yet."""
    prog = read_csv(progress)
    evals = read_csv(evaluations)
    if not prog and not evals:
        return False
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax = axes[0]
    if prog:
        x = [r["timesteps"] for r in prog]
        ax.plot(x, [r["mean_reward"] for r in prog], lw=1, label="mean reward per agent-step")
    ax.set_ylabel("training reward")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax = axes[1]
    if prog:
        x = [r["timesteps"] for r in prog]
        y = [r["ep_return_mean"] for r in prog]
        if any(math.isfinite(v) for v in y):
            ax.plot(x, y, ".-", lw=1, ms=3, label="training episodes (mean return per agent)")
    if evals:
        x = np.array([r["timesteps"] for r in evals])
        m = np.array([r["mean_return"] for r in evals])
        s = np.array([r["std_return"] for r in evals])
        ax.plot(x, m, "o-", ms=4, label="held-out seeds (mean return per agent)")
        ax.fill_between(x, m - s, m + s, alpha=0.2)
    ax.set_xlabel("agent-steps")
    ax.set_ylabel("episode return")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    tmp = out.with_name(f".{out.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(out)
    return True
