"""The hold limit cycle: how many of a policy's events the zero-order hold makes, not the command.

For any policy ``flexmas-eval`` can name (default ``send-on-delta-practical``), on the
randomized scenario (:data:`flexmas_env.core.env_config.RANDOMIZED`, every seed a copy
of one batched vector env), this prints

(a) the policy's closed-loop events per input;
(b) the offline count: the policy's trigger rule replayed on the command sequence of the
    time-triggered controller of the same command law on the same seeds (the events
    the rule would need if the hold did not feed back into the command), and its ratio
    to (a). The replay supports send-on-delta rules only (a policy whose ``trigger`` is a
    :class:`flexmas_env.reference.triggers.SendOnDeltaETC`, with that trigger's
    thresholds); for every other policy (b) is refused in one line. As a check of the
    replay, the rule replayed on the policy's own closed-loop commands must give the
    closed-loop events exactly;
(c) the sign alternation: the fraction of consecutive transmitted jumps
    ``vartheta_k - vartheta_{k-1}`` (at the events after the first sample, per agent and
    input) that alternate in sign, and (send-on-delta rules) the mean ``|jump|`` over the
    mean threshold ``c S + r |vartheta_{k-1}|`` at the same events; the alternation also
    from 5 s on (the events after the saturated start) and the same alternation
    of the time-triggered command's sample-to-sample increments beside it;
(d) the events per second of one episode (summed over agents) in the windows
    0-1, 1-5, 5-10 and 10-20 s, closed loop and offline.

The transmitted values are the policy's ``held_command`` (raw and unclipped, what a
reference controller's trigger compares) when it has one, else the env's held command
(clipped to the action scale). The time-triggered controller is the built-in
``time-triggered`` policy of the policy's command law (``-practical`` unless the policy
is a faithful reference controller). A copy that terminates stops the script (every
episode must run to its horizon).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/hold_limit_cycle.py [--policy send-on-delta-practical] \\
        [--seeds 1000-1009] [--horizon 20] [--json PATH]

docs/learning.md ("The hold limit cycle") has the numbers of the default run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `benchmarks` as a package

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from baselines.policies import check_policy, make_policy  # noqa: E402
from baselines.policy_builtins import (  # noqa: E402
    BUILTIN_POLICIES,
    REFERENCE_VARIANTS,
    reference_policy_name,
)
from baselines.policy_specs import PolicyError, PolicySpec, parse_policy  # noqa: E402
from benchmarks.seed_args import seeds_arg  # noqa: E402
from flexmas_env.analysis.rollout import _reset_batch, is_batched_policy  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.reference.controller import PaperETCController  # noqa: E402
from flexmas_env.reference.triggers import SendOnDeltaETC, send_on_delta  # noqa: E402

#: The time windows of (d) [s]: ``[start, end)``, cut at the horizon.
WINDOWS: tuple[tuple[float, float], ...] = ((0.0, 1.0), (1.0, 5.0), (5.0, 10.0), (10.0, 20.0))
#: The rules the offline replay supports, for the messages.
#: The start of the steady part [s] (the alternation is also given from there on).
STEADY_FROM = 5.0
REPLAYED = "send-on-delta rules (a policy whose trigger is a SendOnDeltaETC)"


# --------------------------------------------------------------------------- arithmetic
def replay_send_on_delta(v: np.ndarray, c_abs: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The events of the send-on-delta rule on a given command sequence (no feedback).

    The first sample transmits every input; at sample ``k >= 1`` input ``m`` transmits
    when ``|vartheta_{k-1} - v_k| >= c_abs + r |vartheta_{k-1}|``
    (:func:`flexmas_env.reference.triggers.send_on_delta`, the controller's arithmetic),
    and then ``vartheta_k = v_k``, else ``vartheta_k = vartheta_{k-1}``.

    Parameters
    ----------
    v : ndarray, shape (T, ...)
        The raw commands ``v_k`` at the samples, e.g. (T, N, 2) or (T, B, N, 2) [N, N m].
    c_abs : ndarray, broadcastable to ``v.shape[1:]``
        The absolute thresholds ``c S`` [N, N m].
    r : ndarray, broadcastable to ``v.shape[1:]``
        The relative thresholds (dimensionless).

    Returns
    -------
    ndarray of bool, shape (T, ...)
        True where the rule transmits.
    """
    v = np.asarray(v, dtype=float)
    flags = np.zeros(v.shape, dtype=bool)
    if v.shape[0] == 0:
        return flags
    flags[0] = True
    held = v[0].copy()
    for k in range(1, v.shape[0]):
        trig = send_on_delta(held - v[k], held, c_abs, r)
        flags[k] = trig
        np.copyto(held, v[k], where=trig)
    return flags


def _jumps(held: np.ndarray, triggered: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per channel (the trailing entries, flattened in C order): the transmitted jumps
    ``held[k] - held[k - 1]`` at the events ``k >= 1`` and the held values ``held[k - 1]``
    before them."""
    T, C = held.shape[0], int(np.prod(held.shape[1:]))
    h = np.asarray(held, dtype=float).reshape(T, C)
    f = np.asarray(triggered, dtype=bool).reshape(T, C)
    out = []
    for c in range(h.shape[1]):
        k = np.flatnonzero(f[1:, c]) + 1
        out.append((h[k, c] - h[k - 1, c], h[k - 1, c]))
    return out


def sign_alternation(held: np.ndarray, triggered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Alternating pairs of consecutive transmitted jumps, per channel.

    The jumps of a channel are ``held[k] - held[k - 1]`` at its events ``k >= 1`` (the
    first sample's event, from the initial held value, is left out); two consecutive
    jumps alternate when their product is negative (a zero jump alternates with nothing).

    Parameters
    ----------
    held : ndarray, shape (T, ...)
        The held command ``vartheta_k`` after the decision at sample ``k``.
    triggered : ndarray of bool, shape (T, ...)
        The events.

    Returns
    -------
    alternating, pairs : ndarray of int, shape ``held.shape[1:]``
        The alternating pairs and all pairs of consecutive jumps (``max(jumps - 1, 0)``).
    """
    shape = np.shape(held)[1:]
    alt = np.zeros(int(np.prod(shape)), dtype=np.int64)
    pairs = np.zeros_like(alt)
    for c, (j, _) in enumerate(_jumps(held, triggered)):
        alt[c] = int(np.count_nonzero(j[1:] * j[:-1] < 0.0))
        pairs[c] = max(j.size - 1, 0)
    return alt.reshape(shape), pairs.reshape(shape)


def jump_over_threshold(
    held: np.ndarray, triggered: np.ndarray, c_abs: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The transmitted jumps against the send-on-delta threshold at the same events.

    Parameters
    ----------
    held, triggered : ndarray, shape (T, ...)
        As in :func:`sign_alternation`.
    c_abs, r : ndarray, broadcastable to ``held.shape[1:]``
        The thresholds (:func:`replay_send_on_delta`).

    Returns
    -------
    sum_jump, sum_threshold, count : ndarray, shape ``held.shape[1:]``
        Per channel over its events ``k >= 1``: the sum of ``|held[k] - held[k - 1]|``
        [N, N m], the sum of ``c_abs + r |held[k - 1]|`` [N, N m] and the number of events.
    """
    shape = np.shape(held)[1:]
    ca = np.broadcast_to(np.asarray(c_abs, dtype=float), shape).ravel()
    rr = np.broadcast_to(np.asarray(r, dtype=float), shape).ravel()
    sj = np.zeros(ca.size)
    st = np.zeros(ca.size)
    n = np.zeros(ca.size, dtype=np.int64)
    for c, (j, before) in enumerate(_jumps(held, triggered)):
        sj[c] = np.abs(j).sum()
        st[c] = (ca[c] + rr[c] * np.abs(before)).sum()
        n[c] = j.size
    return sj.reshape(shape), st.reshape(shape), n.reshape(shape)


def windowed_rates(
    events: np.ndarray, dt: float, windows: Sequence[tuple[float, float]]
) -> np.ndarray:
    """Events per second in time windows.

    Sample ``k`` (time ``k dt``) lies in the window ``[a, b)`` when ``a <= k dt < b``; the
    rate is the window's events over its samples times ``dt``. A window without samples
    (beyond the horizon) is NaN; one that reaches beyond it is cut there.

    Parameters
    ----------
    events : ndarray, shape (T, ...)
        Events (or counts) per sample.
    dt : float
        The sample time [s].
    windows : sequence of (float, float)
        ``(a, b)`` [s].

    Returns
    -------
    ndarray, shape (len(windows), ...)
        [1/s].
    """
    ev = np.asarray(events, dtype=float)
    T = ev.shape[0]
    out = np.full((len(windows), *ev.shape[1:]), np.nan)
    for w, (a, b) in enumerate(windows):
        k0 = max(0, math.ceil(a / dt - 1e-9))
        k1 = min(T, math.ceil(b / dt - 1e-9))
        if k1 > k0:
            out[w] = ev[k0:k1].sum(axis=0) / ((k1 - k0) * dt)
    return out


# --------------------------------------------------------------------------- the runs
class _Copies:
    """A per-episode policy (the dict API) as a batch: one fresh policy per copy."""

    def __init__(self, policies: list[Any], agents: Sequence[str]) -> None:
        self.policies = policies
        self.agents = tuple(agents)

    def reset_batch(self, batch_size: int, seeds: Sequence[int]) -> None:
        for p, s in zip(self.policies, seeds, strict=True):
            if callable(getattr(p, "reset", None)):
                p.reset(s)

    def act(self, obs: np.ndarray) -> np.ndarray:
        rows = []
        for b, p in enumerate(self.policies):
            a = p({name: obs[b, i] for i, name in enumerate(self.agents)})
            rows.append(np.stack([np.asarray(a[name]) for name in self.agents]))
        return np.stack(rows).astype(np.float32)

    def read(self, name: str) -> np.ndarray | None:
        if not all(hasattr(p, name) for p in self.policies):
            return None
        return np.stack([np.asarray(getattr(p, name)) for p in self.policies])


def _reader(policy: Any) -> Callable[[str], np.ndarray | None]:
    if isinstance(policy, _Copies):
        return policy.read
    return lambda name: None if not hasattr(policy, name) else np.asarray(getattr(policy, name))


def _inner(policy: Any) -> list[Any]:
    """The policy objects behind a batch (a wrapper's ``policy`` read through)."""
    inner = policy.policies if isinstance(policy, _Copies) else [policy]
    return [getattr(p, "policy", p) for p in inner]


def _trigger_thresholds(policy: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """``(c_abs, r)`` of the policy's send-on-delta trigger (after its reset), or None:
    (N, 2) arrays, or (S, N, 2) for one policy per copy."""
    trigs: list[SendOnDeltaETC] = []
    for p in _inner(policy):
        t = getattr(p, "trigger", None)
        if not isinstance(t, SendOnDeltaETC):
            return None
        trigs.append(t)
    c_abs = [np.asarray(t.c_abs, dtype=float) for t in trigs]
    r = [np.broadcast_to(np.asarray(t.r, dtype=float), np.shape(t.c_abs)) for t in trigs]
    return (c_abs[0], r[0]) if len(trigs) == 1 else (np.stack(c_abs), np.stack(r))


@dataclass
class Run:
    """One policy's closed loop on the seeds (time-major arrays, ``S`` copies).

    Attributes
    ----------
    triggered : ndarray of bool, shape (T, S, N, 2)
    held : ndarray, shape (T, S, N, 2)
        The held command after each decision [N, N m] (see ``values``).
    command : ndarray or None, shape (T, S, N, 2)
        The policy's ``continuous_command`` ``v_k`` [N, N m], if it has one.
    values : str
        Where ``held`` comes from.
    thresholds : (ndarray, ndarray) or None
        ``(c_abs, r)`` of a send-on-delta trigger.
    sample_time : float
        [s].
    """

    triggered: np.ndarray
    held: np.ndarray
    command: np.ndarray | None
    values: str
    thresholds: tuple[np.ndarray, np.ndarray] | None
    sample_time: float


def env_kwargs_for(spec: PolicySpec, horizon: float) -> dict[str, Any]:
    """The env: a model's ``config.json`` env kwargs, then the randomized scenario, then
    the horizon."""
    kw = {
        k: v for k, v in (spec.model_env_kwargs or {}).items() if k not in ("horizon", "max_cycles")
    }
    return {**kw, **RANDOMIZED, "horizon": horizon}


def build_policy(spec: PolicySpec, env_kwargs: Mapping[str, Any], n: int) -> Any:
    """The policy as flexmas-eval builds it, batched (a per-episode one as ``n`` copies)."""
    penv = flexmas_env.parallel_env(**env_kwargs)
    try:
        check_policy(spec, penv)
        policy = make_policy(spec, penv)
        if is_batched_policy(policy):
            return policy
        return _Copies(
            [policy] + [make_policy(spec, penv) for _ in range(n - 1)], penv.possible_agents
        )
    finally:
        penv.close()


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except ValueError:  # fields that are arrays
        return False


def time_triggered(policy: Any, env_kwargs: Mapping[str, Any]) -> tuple[str, Any]:
    """The time-triggered controller of the policy's command law: its name and the policy.

    The built-in ``time-triggered`` / ``time-triggered-practical`` whose options equal the
    policy's (a reference controller's :class:`ControllerOptions`); for other options a
    :class:`PaperETCController` with trigger ``"time"`` and those options (default gains);
    for a policy without options ``time-triggered-practical``.
    """
    opts = getattr(_inner(policy)[0], "options", None)
    penv = flexmas_env.parallel_env(**env_kwargs)
    try:
        for variant in REFERENCE_VARIANTS:
            name = reference_policy_name("time", variant)
            cand = BUILTIN_POLICIES[name][1](penv)
            if _same(cand.options, opts):
                return name, cand
        if opts is None or not callable(getattr(opts, "changes", None)):
            name = reference_policy_name("time", "practical")
            return f"{name} (the policy has no command-law options)", (
                BUILTIN_POLICIES[name][1](penv)
            )
        changes = opts.changes()
        text = ", ".join(f"{k}={v!r}" for k, v in changes.items())
        ctl = PaperETCController(penv, trigger="time", variant="faithful", **changes)
        return f"time-triggered with the policy's command law ({text})", ctl
    finally:
        penv.close()


def closed_loop(policy: Any, seeds: list[int], env_kwargs: Mapping[str, Any]) -> Run:
    """Run a (batched) policy on every seed as the copies of one vector env and record it."""
    S = len(seeds)
    venv = flexmas_env.vector_env(S, autoreset_mode="next_step", **env_kwargs)
    try:
        obs, infos = venv.reset_arrays(seed=seeds)
        _reset_batch(policy, seeds)
        read = _reader(policy)
        T, N = int(venv.max_cycles), int(venv.n_agents)
        trig = np.empty((T, S, N, 2), dtype=bool)
        held = np.empty((T, S, N, 2))
        own = read("held_command") is not None
        cmd = np.empty((T, S, N, 2)) if read("continuous_command") is not None else None
        for k in range(T):
            act = np.asarray(policy.act(obs))
            if own:
                held[k] = read("held_command")
            if cmd is not None:
                cmd[k] = read("continuous_command")
            obs, _, term, _, infos = venv.step_arrays(act)
            trig[k] = infos["triggered"]
            if not own:
                held[k] = infos["command"]
            if term.any():
                b = int(np.flatnonzero(term)[0])
                raise RuntimeError(
                    f"the episode of seed {seeds[b]} terminated at step {k + 1}: "
                    f"{venv.termination_message(b)}"
                )
        dt = float(venv.sample_time)
    finally:
        venv.close()
    values = "the policy's held_command (raw)" if own else "the env's held command (clipped)"
    return Run(trig, held, cmd, values, _trigger_thresholds(policy), dt)


# --------------------------------------------------------------------------- the summary
def _per_input(a: np.ndarray) -> list[float]:
    """Sum over every axis but the last (inputs)."""
    return [float(x) for x in np.asarray(a).reshape(-1, 2).sum(axis=0)]


def _ratio(num: Sequence[float], den: Sequence[float]) -> list[float | None]:
    return [None if d == 0 else float(n) / float(d) for n, d in zip(num, den, strict=True)]


def _rates(triggered: np.ndarray, dt: float, windows: Sequence[tuple[float, float]]) -> list:
    """Events per second of one episode (summed over agents), per window: [input 1, 2, total]."""
    per = windowed_rates(triggered.sum(axis=2), dt, windows).mean(axis=1)  # (W, 2)
    return [[float(x[0]), float(x[1]), float(x.sum())] for x in per]


def _steady_alternation(run: Run, t0: float) -> list[float | None]:
    """The alternation of the jumps at the events from ``t0`` on (the sample before ``t0``
    gives the first jump's held value; its own event is left out as a first sample's)."""
    k0 = max(0, math.ceil(t0 / run.sample_time - 1e-9) - 1)
    alt, pairs = sign_alternation(run.held[k0:], run.triggered[k0:])
    return _ratio(_per_input(alt), _per_input(pairs))


def summarize(run: Run, tt: Run | None, windows: Sequence[tuple[float, float]]) -> dict:
    """(a)-(d) of the module docstring as a JSON-ready dict (``tt``: the time-triggered
    run, None when the offline replay is refused)."""
    events = _per_input(run.triggered)
    alt, pairs = sign_alternation(run.held, run.triggered)
    out: dict[str, Any] = {
        "values": run.values,
        "closed_loop_events": events,
        "alternating_pairs": _per_input(alt),
        "jump_pairs": _per_input(pairs),
        "alternation": _ratio(_per_input(alt), _per_input(pairs)),
        "steady_from": STEADY_FROM,
        "alternation_steady": _steady_alternation(run, STEADY_FROM),
        "windows": [list(w) for w in windows],
        "closed_loop_rates": _rates(run.triggered, run.sample_time, windows),
    }
    if run.thresholds is not None:
        sj, st, n = jump_over_threshold(run.held, run.triggered, *run.thresholds)
        out["mean_jump"] = _ratio(_per_input(sj), _per_input(n))
        out["mean_threshold"] = _ratio(_per_input(st), _per_input(n))
        out["jump_over_threshold"] = _ratio(_per_input(sj), _per_input(st))
        if run.command is not None:
            own = replay_send_on_delta(run.command, *run.thresholds)
            out["replay_of_closed_loop_events"] = _per_input(own)
            out["replay_of_closed_loop_equal"] = bool(np.array_equal(own, run.triggered))
    if tt is not None and run.thresholds is not None:
        v = tt.held if tt.command is None else tt.command  # equal: it transmits every sample
        offline = replay_send_on_delta(v, *run.thresholds)
        out["offline_events"] = _per_input(offline)
        out["offline_over_closed_loop"] = _ratio(out["offline_events"], events)
        out["offline_total_ratio"] = sum(out["offline_events"]) / sum(events)
        out["offline_rates"] = _rates(offline, tt.sample_time, windows)
    if tt is not None:
        a2, p2 = sign_alternation(tt.held, tt.triggered)
        out["time_triggered_alternation"] = _ratio(_per_input(a2), _per_input(p2))
    return out


def _f(x: float | None, fmt: str) -> str:
    return "n/a" if x is None or not math.isfinite(x) else format(x, fmt)


def report(doc: Mapping[str, Any]) -> str:
    """The table of :func:`summarize`'s dict (with the run's header fields)."""
    s = doc["summary"]
    ev = s["closed_loop_events"]
    lines = [
        f"{doc['policy']} on seeds {doc['seeds'][0]}-{doc['seeds'][-1]}, {doc['horizon']:g} s, "
        f"randomized scenario; jumps from {s['values']}",
        "",
        "| | input 1 | input 2 | total |",
        "|---|---|---|---|",
        f"| (a) closed-loop events | {ev[0]:.0f} | {ev[1]:.0f} | {sum(ev):.0f} |",
    ]
    if "offline_events" in s:
        off, q = s["offline_events"], s["offline_over_closed_loop"]
        lines += [
            f"| (b) offline: the rule on the commands of {doc['time_triggered']} | {off[0]:.0f} "
            f"| {off[1]:.0f} | {sum(off):.0f} |",
            f"| (b) offline / closed loop | {_f(q[0], '.3f')} | {_f(q[1], '.3f')} "
            f"| {s['offline_total_ratio']:.3f} |",
        ]
    if "replay_of_closed_loop_events" in s:
        own = s["replay_of_closed_loop_events"]
        lines.append(
            f"| check: the rule on the closed loop's own commands | {own[0]:.0f} | {own[1]:.0f} "
            f"| {sum(own):.0f} ({'equal' if s['replay_of_closed_loop_equal'] else 'DIFFERENT'}) |"
        )
    alt = s["alternation"]
    lines.append(
        f"| (c) consecutive jumps alternating in sign | {_f(alt[0], '.1%')} "
        f"| {_f(alt[1], '.1%')} | |"
    )
    st = s["alternation_steady"]
    lines.append(
        f"| (c) the same from {s['steady_from']:g} s on | {_f(st[0], '.1%')} "
        f"| {_f(st[1], '.1%')} | |"
    )
    if "jump_over_threshold" in s:
        j, m, th = s["jump_over_threshold"], s["mean_jump"], s["mean_threshold"]
        lines.append(
            f"| (c) mean abs(jump) / mean threshold | {_f(j[0], '.3f')} | {_f(j[1], '.3f')} | |"
        )
        lines.append(
            f"| (c) mean abs(jump), mean threshold [N, N m] | {_f(m[0], '.3f')}, "
            f"{_f(th[0], '.3f')} | {_f(m[1], '.3f')}, {_f(th[1], '.3f')} | |"
        )
    if "time_triggered_alternation" in s:
        a2 = s["time_triggered_alternation"]
        lines.append(
            f"| (c) {doc['time_triggered']}: increments alternating in sign "
            f"| {_f(a2[0], '.1%')} | {_f(a2[1], '.1%')} | |"
        )
    if "offline_refused" in doc:
        lines += ["", f"(b) refused: {doc['offline_refused']}"]
    heads = [f"{a:g}-{b:g} s" for a, b in s["windows"]]
    lines += [
        "",
        "(d) events per second of one episode (six agents), input 1 / input 2 / total",
        "",
        "| | " + " | ".join(heads) + " |",
        "|---" * (len(heads) + 1) + "|",
    ]
    for label, key in (("closed loop", "closed_loop_rates"), ("offline", "offline_rates")):
        if key in s:
            cells = [f"{_f(r[0], '.0f')} / {_f(r[1], '.0f')} / {_f(r[2], '.0f')}" for r in s[key]]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument(
        "--policy",
        default="send-on-delta-practical",
        help="any policy flexmas-eval names (default send-on-delta-practical)",
    )
    ap.add_argument("--seeds", type=seeds_arg(), default="1000-1009")
    ap.add_argument("--horizon", type=float, default=20.0, help="[s]")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        spec = parse_policy(args.policy)
        env_kwargs = env_kwargs_for(spec, args.horizon)
        policy = build_policy(spec, env_kwargs, len(args.seeds))
    except PolicyError as exc:
        print(f"hold_limit_cycle: {exc}", file=sys.stderr)
        return 2
    doc: dict[str, Any] = {
        "policy": args.policy,
        "seeds": args.seeds,
        "horizon": args.horizon,
        "env_kwargs": env_kwargs,
    }
    run = closed_loop(policy, args.seeds, env_kwargs)
    tt = None
    if run.thresholds is None:
        doc["offline_refused"] = f"the offline replay supports {REPLAYED} only, not {args.policy!r}"
    else:
        doc["time_triggered"], tt_policy = time_triggered(policy, env_kwargs)
        tt = closed_loop(tt_policy, args.seeds, env_kwargs)
    doc["summary"] = summarize(run, tt, [w for w in WINDOWS if w[0] < args.horizon])
    doc["wall_time"] = time.perf_counter() - t0
    print(report(doc))
    print(f"\n({doc['wall_time']:.0f} s)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
