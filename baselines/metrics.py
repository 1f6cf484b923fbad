"""Per-agent and aggregated metrics of recorded episodes, and the ``metrics.json`` document.

:func:`episode_metrics` turns one :class:`flexmas_env.analysis.rollout.Trajectory` into
the JSON-ready dict of one episode (``agents`` and ``aggregate``), with the
fields and definitions of :data:`baselines.schema.AGENT_FIELDS`;
:func:`summarize` gives the statistics over episodes; :func:`metrics_document`
assembles and validates the whole versioned document.

Settling time (the definition every settling field uses)
--------------------------------------------------------
For a non-negative error ``e_k`` at the sample times ``t_k`` (``k = 0..T``)
and a tolerance ``tol``: the settling time is ``t_k`` for the smallest ``k``
such that ``e_j <= tol`` for every ``j >= k`` up to the end of the episode; 0
if the error is never outside the band; ``None`` (JSON null) if it is outside
at the last sample. For the angle ``e = |theta_i - a_i theta_d|`` and
``tol = 0.05 |theta_d|`` (or 0.02); for the tip ``e = |x_i(l) - a_i l theta_d|``
and ``tol = 0.05 l |theta_d|``. "Stays" can only be judged up to the end of
the recorded episode.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from baselines.schema import (
    AGENT_FIELDS,
    AGGREGATION,
    METRICS_SCHEMA,
    METRICS_SCHEMA_ID,
    METRICS_SCHEMA_VERSION,
    validate,
)
from flexmas_env.analysis.trajectory import inter_event_times
from flexmas_env.analysis.trajectory import settling_time as _settling_time

__all__ = [
    "SETTLING_TOLERANCES",
    "DEFLECTION_AFTER",
    "max_deflection_after",
    "settling_time",
    "episode_metrics",
    "aggregate",
    "summarize",
    "events_by_input",
    "events_markdown",
    "scenario_info",
    "metrics_document",
    "json_safe",
]

#: Relative settling bands (fractions of |theta_d|): the ``_5pct`` and ``_2pct`` fields.
SETTLING_TOLERANCES: tuple[float, float] = (0.05, 0.02)
#: Default T0 [s] of ``max_deflection_after_t0`` (``--deflection-after``).
DEFLECTION_AFTER = 5.0


def json_safe(x: Any) -> Any:
    """``x`` with NumPy scalars and arrays as Python values and NaN / inf as ``None``."""
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def settling_time(t: np.ndarray, error: np.ndarray, tol: float | np.ndarray) -> np.ndarray:
    """:func:`~flexmas_env.analysis.trajectory.settling_time` with NaN (JSON null) for "never
    settles"."""
    st = _settling_time(t, error, tol)
    return np.where(np.isinf(st), np.nan, st)


def _trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    if y.shape[0] < 2:
        return np.zeros(y.shape[1:])
    dt = np.diff(t)
    return np.tensordot(dt, 0.5 * (y[1:] + y[:-1]), axes=(0, 0))


def max_deflection_after(traj: Any, t0: float = DEFLECTION_AFTER) -> np.ndarray:
    """``max_{t_k >= t0} max_s |y_i(s, t_k)|`` per agent, shape (N,); NaN if no ``t_k >= t0``.

    The samples are ``traj.t`` (``k * sample_time``); ``t_k >= t0`` is decided on
    the sample index (``k >= ceil(t0 / sample_time)``, with a relative ``1e-9``
    slack so that ``t0 = 5`` includes the sample at 5 s despite rounding).
    """
    if not t0 >= 0:
        raise ValueError(f"t0 must be a number >= 0, got {t0!r}")
    maxdef = np.asarray(traj.max_deflection, dtype=float)
    dt = float(traj.sample_time)
    k0 = max(0, math.ceil(t0 / dt - 1e-9 * max(1.0, t0 / dt)))
    if k0 >= maxdef.shape[0]:
        return np.full(maxdef.shape[1], np.nan)
    return maxdef[k0:].max(axis=0)


def _settling_times(
    t: np.ndarray, theta_err: np.ndarray, tip_err: np.ndarray, refs: np.ndarray
) -> dict[str, np.ndarray]:
    """Each agent's hub-angle and tip settling times, for every tolerance of
    :data:`SETTLING_TOLERANCES` (``settling_time_5pct``, ``tip_settling_time_5pct``, ...)."""
    settle = {}
    for frac in SETTLING_TOLERANCES:
        pct = round(frac * 100)
        settle[f"settling_time_{pct}pct"] = settling_time(t, theta_err, frac * np.abs(refs[:, 0]))
        settle[f"tip_settling_time_{pct}pct"] = settling_time(t, tip_err, frac * np.abs(refs[:, 1]))
    return settle


def _input_fields(
    counts: np.ndarray, rate: np.ndarray, ivals: Any, ratio: np.ndarray, margin: np.ndarray
) -> dict[str, Any]:
    """One agent's per-input fields (inputs 1 and 2): events, event rate, inter-event
    times, then the largest ``|beta| / h`` and the smallest constraint margin."""
    row: dict[str, Any] = {}
    for m in range(2):
        gaps = ivals[m][:, 1]
        row[f"events_input{m + 1}"] = int(counts[m])
        row[f"event_rate_input{m + 1}"] = rate[m]
        row[f"min_inter_event_time_input{m + 1}"] = gaps.min() if gaps.size else None
        row[f"mean_inter_event_time_input{m + 1}"] = gaps.mean() if gaps.size else None
    for m in range(2):
        row[f"max_beta_ratio_input{m + 1}"] = ratio[m]
    for m in range(2):
        row[f"min_constraint_margin_input{m + 1}"] = margin[m]
    return row


def _max_after(t: np.ndarray, t5: np.ndarray, maxdef: np.ndarray) -> np.ndarray:
    """Each agent's largest deflection from its settling time ``t5`` on (NaN: never settled)."""
    after = np.full(maxdef.shape[1], np.nan)
    for i in range(maxdef.shape[1]):
        if np.isfinite(t5[i]):
            k0 = int(np.searchsorted(t, t5[i] - 1e-12))
            after[i] = maxdef[k0:, i].max()
    return after


def _constraint_stats(
    beta: np.ndarray, h_lo: np.ndarray, h_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per agent and input ``(N, 2)``: the largest ``|beta| / h`` (``h`` the bound on the
    side of ``beta``), the smallest margin to the output constraint (8), and whether it
    broke (the margin not > 0)."""
    h = np.where(beta > 0.0, h_hi, h_lo)
    ratio = (np.abs(beta) / h).max(axis=0)  # (N, 2)
    margin = np.minimum(h_hi - beta, beta + h_lo).min(axis=0)  # (N, 2)
    return ratio, margin, ~(margin > 0.0)


def episode_metrics(
    traj: Any,
    seed: int | None = None,
    *,
    deflection_after: float = DEFLECTION_AFTER,
    batch: Mapping[str, int] | None = None,
) -> dict[str, Any]:
    """The metrics of one recorded episode, JSON-ready (schema ``$defs/episode``).

    Parameters
    ----------
    traj : flexmas_env.analysis.rollout.Trajectory
        The episode.
    seed : int, optional
        Recorded in the result.
    deflection_after : float
        T0 [s] of ``max_deflection_after_t0``.
    batch : dict, optional
        ``chunk``, ``copy``, ``size``: where the episode ran (default: alone, chunk 0).

    Returns
    -------
    dict
        :data:`baselines.schema.EPISODE_FIELDS`, ``agents`` (agent -> the
        :data:`baselines.schema.AGENT_FIELDS`) and ``aggregate``.

    Long for its docstring (every metric it returns, with its unit); the code is about 60 lines.
    """
    t = np.asarray(traj.t, dtype=float)
    T = int(traj.n_steps)
    dt = float(traj.sample_time)
    N = len(traj.agents)
    refs = np.asarray(traj.references, dtype=float)  # (N, 2): a theta_d, a l theta_d
    theta_err = np.abs(np.asarray(traj.theta) - refs[:, 0])
    tip_err = np.abs(np.asarray(traj.x_tip) - refs[:, 1])
    alpha = np.asarray(traj.alpha, dtype=float)
    beta = np.asarray(traj.beta, dtype=float)
    h_lo = np.asarray(traj.h_lo, dtype=float)
    h_hi = np.asarray(traj.h_hi, dtype=float)

    settle = _settling_times(t, theta_err, tip_err, refs)
    t5 = settle[f"settling_time_{round(SETTLING_TOLERANCES[0] * 100)}pct"]
    maxdef = np.asarray(traj.max_deflection, dtype=float)
    after = _max_after(t, t5, maxdef)
    after_t0 = max_deflection_after(traj, deflection_after)

    iae = _trapezoid(np.abs(alpha), t)  # (N, 2)
    terms = {k: np.asarray(v, dtype=float).sum(axis=0) for k, v in traj.reward_terms.items()}
    ret = np.asarray(traj.rewards, dtype=float).sum(axis=0)
    trig = np.asarray(traj.triggered, dtype=bool)
    counts = trig.sum(axis=0)  # (N, 2)
    rate = counts / max(T, 1)
    ivals = inter_event_times(trig, dt)
    ratio, margin, violated = _constraint_stats(beta, h_lo, h_hi)

    agents: dict[str, dict[str, Any]] = {}
    for i, name in enumerate(traj.agents):
        row: dict[str, Any] = {
            "return": ret[i],
            "cost_alpha1": terms.get("cost_alpha1", np.zeros(N))[i],
            "cost_alpha2": terms.get("cost_alpha2", np.zeros(N))[i],
            "cost_vibration": terms.get("cost_vibration", np.zeros(N))[i],
            "cost_triggers": int(round(terms.get("cost_triggers", counts.sum(axis=1))[i])),
            "iae_alpha1": iae[i, 0],
            "iae_alpha2": iae[i, 1],
            **{k: v[i] for k, v in settle.items()},
            "final_abs_alpha1": abs(alpha[-1, i, 0]),
            "final_abs_alpha2": abs(alpha[-1, i, 1]),
            "max_vibration": maxdef[:, i].max(),
            "max_vibration_after_settling": after[i],
            "max_deflection_after_t0": after_t0[i],
            "vibration_energy_integral": terms.get("cost_vibration", np.full(N, np.nan))[i],
        }
        row.update(_input_fields(counts[i], rate[i], ivals[i], ratio[i], margin[i]))
        row["constraint_violated"] = bool(violated[i].any())
        agents[name] = {k: json_safe(row[k]) for k in AGENT_FIELDS}

    return {
        "seed": None if seed is None else int(seed),
        "n_steps": T,
        "duration": T * dt,
        "terminated": bool(traj.terminated),
        "truncated": bool(traj.truncated),
        "termination_reason": traj.termination_reason,
        "termination_detail": traj.termination_detail,
        "batch": dict(batch) if batch is not None else {"chunk": 0, "copy": 0, "size": 1},
        "agents": agents,
        "aggregate": aggregate(agents),
    }


def aggregate(agents: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Combine the agents' metrics with the rules of :data:`baselines.schema.AGGREGATION`."""
    out: dict[str, Any] = {}
    rows = list(agents.values())
    for key, rule in AGGREGATION.items():
        vals = [r[key] for r in rows]
        nonnull = [v for v in vals if v is not None]
        if rule == "any":
            out[key] = any(bool(v) for v in vals)
        elif rule == "max_or_null":
            out[key] = None if len(nonnull) < len(vals) or not vals else max(nonnull)
        elif rule == "min_nonnull":
            out[key] = min(nonnull) if nonnull else None
        elif rule == "mean_nonnull":
            out[key] = float(np.mean(nonnull)) if nonnull else None
        elif rule == "sum":
            out[key] = sum(vals)
        elif rule == "max":
            out[key] = max(vals)
        elif rule == "min":
            out[key] = min(vals)
        elif rule == "mean":
            out[key] = float(np.mean(vals))
        else:  # pragma: no cover - the table is fixed
            raise ValueError(f"unknown aggregation rule {rule!r}")
        out[key] = json_safe(out[key])
    return out


def summarize(episodes: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Statistics over episodes of each aggregate field (schema ``$defs/stats``)."""
    out: dict[str, dict[str, Any]] = {}
    for key in AGGREGATION:
        vals = [ep["aggregate"][key] for ep in episodes]
        if vals and all(isinstance(v, bool) for v in vals):
            out[key] = {"count_true": sum(vals), "n": len(vals)}
            continue
        x = np.array([v for v in vals if v is not None], dtype=float)
        if x.size == 0:
            out[key] = {"mean": None, "std": None, "min": None, "max": None, "n": 0}
        else:
            out[key] = json_safe(
                {
                    "mean": x.mean(),
                    "std": x.std(),
                    "min": x.min(),
                    "max": x.max(),
                    "n": int(x.size),
                }
            )
    return out


def events_by_input(
    episodes: Sequence[Mapping[str, Any]],
) -> tuple[dict[str, list[int]], int]:
    """Events per agent and input summed over ``episodes``, and the silent inputs.

    Returns ``{agent: [events of input 1, events of input 2]}`` and the number of
    (agent, input, episode) triples with at most one event (the first sample's, which
    every reference trigger transmits): inputs a policy switched off.
    """
    by: dict[str, list[int]] = {}
    silent = 0
    for ep in episodes:
        for agent, m in ep["agents"].items():
            row = by.setdefault(agent, [0, 0])
            for i in (0, 1):
                ev = int(m[f"events_input{i + 1}"])
                row[i] += ev
                silent += ev <= 1
    return by, silent


def events_markdown(policies: Sequence[Mapping[str, Any]], label: str = "name") -> str:
    """A markdown table of :func:`events_by_input` per policy (``policy[label]`` names it)."""
    agents = list(policies[0]["episodes"][0]["agents"])
    head = ["policy", *(f"{a}: input 1 / 2" for a in agents), "silent inputs"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for pol in policies:
        by, silent = events_by_input(pol["episodes"])
        n = len(pol["episodes"]) * len(agents) * 2
        cells = [f"{by[a][0]} / {by[a][1]}" for a in agents]
        lines.append("| " + " | ".join([f"`{pol[label]}`", *cells, f"{silent} of {n}"]) + " |")
    return "\n".join(lines)


def scenario_info(env: Any, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The ``scenario`` block: the env kwargs and what the env derived from them."""
    sc = env.scenario
    return json_safe(
        {
            "env_kwargs": dict(env_kwargs),
            "agents": list(env.possible_agents),
            "n_agents": len(env.possible_agents),
            "sample_time": float(env.sample_time),
            "n_steps": int(env.max_cycles),
            "horizon": float(env.max_cycles * env.sample_time),
            "theta_d": float(sc.theta_d),
            "gauge": [float(a) for a in sc.graph.gauge],
            "h_lo": [float(v) for v in sc.h_lo],
            "h_hi": [float(v) for v in sc.h_hi],
        }
    )


def definitions() -> dict[str, Any]:
    """The ``definitions`` block: field -> '[unit] text', and the aggregation rules."""
    return {
        "agent_fields": {k: f"[{u}] {d}" for k, (_, u, d) in AGENT_FIELDS.items()},
        "aggregation": dict(AGGREGATION),
    }


def metrics_document(
    *,
    scenario: Mapping[str, Any],
    seeds: Sequence[int | None],
    policies: Sequence[Mapping[str, Any]],
    generator: Mapping[str, Any],
    evaluation: Mapping[str, Any],
) -> dict[str, Any]:
    """Assemble the versioned ``metrics.json`` document and validate it.

    The document is a pure function of its inputs: no timestamp, no wall time
    (``flexmas-eval`` writes those into ``manifest.json``), so the same command
    gives the same file.

    Raises
    ------
    baselines.schema.SchemaError
        If the result does not validate (a bug, never the user's input).
    """
    doc = json_safe(
        {
            "schema": METRICS_SCHEMA_ID,
            "schema_version": METRICS_SCHEMA_VERSION,
            "generator": dict(generator),
            "scenario": dict(scenario),
            "evaluation": dict(evaluation),
            "seeds": list(seeds),
            "definitions": definitions(),
            "policies": list(policies),
        }
    )
    validate(doc, METRICS_SCHEMA)
    return doc
