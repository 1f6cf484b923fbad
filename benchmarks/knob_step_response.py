"""How the events and the deflection answer a step in the co-design's knobs.

Twin copies of each seed, unchanged and stepped at a switch time, compared in windows after
the switch. Two measurements:

* **The long-term response** (the default): ``send-on-delta-codesign`` runs to ``--switch``
  seconds; then, in a twin copy of each seed, the derivative gains ``k_m`` of (26) are
  multiplied by ``--factor`` (what mode ``schedule``'s ``b_m`` does:
  ``k_scale = 0.25 * 2.5**b_m``; 0.63 is ``b_m = -0.5``), through
  :meth:`flexmas_env.reference.law.CommandLaw.set_copy_knobs`. The table gives, in windows
  after the switch (means over the seeds), the event rate of the unchanged and of the stepped
  copies and the largest tip deflection ``max |y(l)|`` over the agents. A scheduling policy
  sees the short-term effect of a decision first: this is how long the long-term one takes
  to show, and which way it goes (docs/learning.md).
* **How fast a decision shows** (``--onset``; the measurement behind mode ``schedule``'s
  default ``decision_interval``): in mode ``schedule`` (one sample per decision) from action
  0, which is the co-design bit for bit, each knob of
  :data:`~flexmas_env.learning.schedule.SCHEDULE_KNOBS` is stepped by ``+b`` and by ``-b``
  (``--b``, default 0.5: ``k`` times ``2.5**b``, ``phi_floor`` times ``10**b``, the
  thresholds times ``10**b``; the same on every agent and input) at each switch time of
  ``--switch`` (default 4, 6, 8, 10 s: after the transient) of each training seed (>= 100000,
  disjoint from the evaluation seeds 1000-1009 and 2000-2003), one copy per
  (step, switch time) beside one unchanged copy per seed. Per window ``[0, w)`` after the
  switch (a decision held for ``w``) a table gives the events (all agents and inputs) and
  the largest tip deflection, unchanged, and stepped minus unchanged with its spread (the
  standard deviation over the (seed, switch time) pairs). The step *shows* in the first
  window where the mean difference exceeds that spread (:func:`onset`); the last table lists
  those windows.

The statistics, shared with ``benchmarks/threshold_step_response.py`` (with the arguments
:func:`add_step_arguments`, :func:`parse_seeds`):

* :func:`window_means`: per window of :data:`WINDOWS` (seconds after the switch), the rate or
  the maximum of a series, averaged over the copies (the long-term response);
* :func:`paired_onset`: per window ``[0, w)`` of :data:`ONSET_WINDOWS` after the switch, the
  stepped copy's sum or maximum minus its unchanged twin's, its mean and its spread
  (standard deviation) over the pairs (:class:`Paired`).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/knob_step_response.py [--factor 0.63] \\
        [--seeds 100000-100003] [--switch 8] [--horizon 16]
    OMP_NUM_THREADS=1 python benchmarks/knob_step_response.py --onset [--b 0.5] \\
        [--seeds 100000-100003] [--switch 4,6,8,10]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `benchmarks` as a package

import numpy as np  # noqa: E402

import flexmas_env  # noqa: E402
from baselines.policy_builtins import codesign_controller  # noqa: E402
from benchmarks.seed_args import seeds_arg  # noqa: E402
from flexmas_env.core.env_config import RANDOMIZED  # noqa: E402
from flexmas_env.learning.modes import ModeVectorEnv  # noqa: E402
from flexmas_env.learning.schedule import (  # noqa: E402
    K_RANGE,
    PHI_RANGE,
    SCHEDULE_ACTION,
    SCHEDULE_KNOBS,
)

__all__ = [
    "WINDOWS",
    "ONSET_WINDOWS",
    "KNOB_BASE",
    "Paired",
    "add_step_arguments",
    "parse_seeds",
    "window_means",
    "paired_onset",
    "onset",
    "factor_step",
    "run_onset",
    "print_onset",
    "main",
]

#: Windows after the switch [s] of the long-term tables (the first is before it).
WINDOWS = ((-1.0, 0.0), (0.0, 0.1), (0.1, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0))
#: Lengths ``w`` [s] of the onset windows ``[0, w)`` after the switch.
ONSET_WINDOWS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)


def add_step_arguments(
    ap: argparse.ArgumentParser,
    factor: float,
    seeds: str,
    switch: str | None,
    horizon: float | None,
) -> None:
    """The shared options: ``--factor``, ``--seeds`` (``"a-b"`` or ``"a"``), ``--switch`` [s]
    and ``--horizon`` [s], with these defaults."""
    ap.add_argument("--factor", type=float, default=factor)
    ap.add_argument(
        "--seeds", default=seeds, type=_seed_text, help="a-b (inclusive) or a single seed"
    )
    ap.add_argument("--switch", default=switch, help="the switch time [s]")
    ap.add_argument("--horizon", type=float, default=horizon, help="the episode length [s]")


def _seed_text(text: str) -> str:
    """``--seeds`` checked (argparse's error on a bad range), kept as written."""
    seeds_arg()(text)
    return text


def parse_seeds(text: str) -> list[int]:
    """``"a-b"`` -> ``[a, ..., b]``; ``"a"`` -> ``[a]`` (:func:`benchmarks.seed_args.seeds_arg`)."""
    return seeds_arg()(text)


def window_means(series: np.ndarray, k_switch: int, dt: float, reduce: str) -> list[tuple]:
    """Per window of :data:`WINDOWS` after the switch: the rate (``reduce="rate"``: sum per
    second) or the maximum (``"max"``) of ``series (T, copies)``, averaged over the copies;
    ``(a, b, value)`` per window, cut at the series' end (a window past it is left out)."""
    out = []
    for a, b in WINDOWS:
        ka = k_switch + round(a / dt)
        kb = min(k_switch + round(b / dt), series.shape[0])
        if kb <= ka:
            continue
        part = series[ka:kb]
        v = part.sum(axis=0) / ((kb - ka) * dt) if reduce == "rate" else part.max(axis=0)
        out.append((a, b, float(v.mean())))
    return out


@dataclass(frozen=True)
class Paired:
    """One onset window ``[0, w)`` after the switch, over ``n`` pairs of copies.

    Attributes
    ----------
    window : float
        ``w`` [s].
    unchanged : float
        The unchanged copies' value (sum or maximum in the window), mean over the pairs.
    diff, spread : float
        Stepped minus unchanged: mean and standard deviation (``ddof=1``) over the pairs.
    n : int
    """

    window: float
    unchanged: float
    diff: float
    spread: float
    n: int

    @property
    def shown(self) -> bool:
        """``|diff| > spread``: the step moves the pairs more than they scatter."""
        return abs(self.diff) > self.spread

    @property
    def ratio(self) -> float:
        """``diff / spread`` (inf when every pair moves alike, nan when none moves)."""
        if self.spread > 0.0:
            return self.diff / self.spread
        return math.nan if self.diff == 0.0 else math.copysign(math.inf, self.diff)


def paired_onset(
    stepped: np.ndarray,
    unchanged: np.ndarray,
    k_switch: np.ndarray,
    dt: float,
    reduce: str,
    windows: tuple[float, ...] = ONSET_WINDOWS,
) -> list[Paired]:
    """Stepped copies against their unchanged twins in the windows ``[0, w)`` after each
    pair's switch.

    Parameters
    ----------
    stepped, unchanged : ndarray, shape (T, P)
        Per sample the pairs' series (column ``p`` of both is pair ``p``).
    k_switch : ndarray of int, shape (P,)
        Each pair's switch sample: the first sample with the step.
    dt : float
        The sample time [s].
    reduce : {"sum", "max"}
        The window's value: the sum (events) or the maximum (the deflection).
    windows : tuple of float
        The lengths ``w`` [s] (each a whole number of samples, at least one).

    Returns
    -------
    list of Paired
        One per window that ends inside the series for every pair (at least 2 pairs).
    """
    if reduce not in ("sum", "max"):
        raise ValueError(f"paired_onset: reduce must be 'sum' or 'max', got {reduce!r}")
    T, P = stepped.shape
    if unchanged.shape != (T, P) or np.shape(k_switch) != (P,) or P < 2:
        raise ValueError(
            f"paired_onset: stepped and unchanged of one shape (T, P >= 2) and k_switch (P,), "
            f"got {stepped.shape}, {unchanged.shape}, {np.shape(k_switch)}"
        )
    fn = np.sum if reduce == "sum" else np.max
    out = []
    for w in windows:
        n = max(1, round(w / dt))
        if int(np.max(k_switch)) + n > T:
            continue
        one = np.array([fn(stepped[k : k + n, p]) for p, k in enumerate(k_switch)])
        two = np.array([fn(unchanged[k : k + n, p]) for p, k in enumerate(k_switch)])
        d = one - two
        out.append(Paired(w, float(two.mean()), float(d.mean()), float(d.std(ddof=1)), P))
    return out


def onset(rows: list[Paired]) -> float | None:
    """The first window ``w`` [s] whose step shows (:attr:`Paired.shown`), or None."""
    return next((r.window for r in rows if r.shown), None)



#: Per knob of SCHEDULE_KNOBS: the base ``q`` of its factor ``q**b`` (the thresholds': 10, as
#: :func:`flexmas_env.learning.decisions.decide`'s ``10**a``) and what it multiplies.
KNOB_BASE = {
    "k": (K_RANGE, "k"),
    "phi": (PHI_RANGE, "phi_floor"),
    "thresholds": (10.0, "thresholds"),
}


def _tip(obs: np.ndarray, venv) -> np.ndarray:
    """``max_i |y_i(l)|`` [m] per copy of the observations ``(B, N, D...)``."""
    iy = venv.layout.names.index("y_tip")
    return np.abs(obs[:, :, iy] * venv.layout.scale[iy]).max(axis=1)  # scaled = raw / scale


def factor_step(seeds: list[int], factor: float, switch: float, horizon: float) -> None:
    """The long-term response to ``k`` times ``factor`` at ``switch`` s: print its table."""
    S = len(seeds)
    B = 2 * S  # copies 0..S-1 keep the co-design, S..2S-1 get the factor
    venv = flexmas_env.vector_env(B, horizon=horizon, **RANDOMIZED)
    ctl = codesign_controller(venv)
    ctl.reset_batch(B)
    obs, _ = venv.reset_arrays(seed=seeds + seeds)
    N = venv.n_agents
    k_in_force = ctl.law.gains.k  # the co-design's gains in force (k_scale applied), (N, 2)
    f = np.where(np.arange(B) < S, 1.0, factor)[:, None, None]
    k_step = np.broadcast_to(k_in_force, (B, N, 2)) * f
    dt = venv.sample_time
    k_switch = round(switch / dt)
    events = np.zeros((venv.max_cycles, B))
    tip = np.zeros((venv.max_cycles, B))
    for k in range(venv.max_cycles):
        if k == k_switch:
            ctl.law.set_copy_knobs(k=k_step)
        obs, _, _, _, info = venv.step_arrays(ctl.act(obs))
        events[k] = info["triggered"].sum(axis=(1, 2))
        tip[k] = _tip(obs, venv)  # y(l) of the worst agent [m]
    base_ev = window_means(events[:, :S], k_switch, dt, "rate")
    step_ev = window_means(events[:, S:], k_switch, dt, "rate")
    base_y = window_means(tip[:, :S], k_switch, dt, "max")
    step_y = window_means(tip[:, S:], k_switch, dt, "max")
    print(f"seeds {seeds[0]}-{seeds[-1]}; k x {factor:g} from t = {switch:g} s")
    print("| window after the switch [s] | events/s, co-design | events/s, k stepped | ratio "
          "| max abs(y(l)) [m], co-design | k stepped | ratio |")
    print("|---|---|---|---|---|---|---|")
    for (a, b, e0), (_, _, e1), (_, _, y0), (_, _, y1) in zip(
        base_ev, step_ev, base_y, step_y, strict=True
    ):
        print(f"| {a:g} to {b:g} | {e0:.0f} | {e1:.0f} | {e1 / e0:.3f} | {y0:.4g} | {y1:.4g} "
              f"| {y1 / y0:.3f} |")  # fmt: skip


def run_onset(
    seeds: list[int], switches: list[float], b: float, horizon: float
) -> tuple[dict[tuple[str, float], dict[str, list[Paired]]], int]:
    """The onset measurement: per step ``(knob, +-b)`` its :func:`paired_onset` rows of the
    events (``"events"``) and of the largest tip deflection (``"deflection"``, [m]), and the
    number of copies run."""
    steps = [(knob, sign * b) for knob in SCHEDULE_KNOBS for sign in (1.0, -1.0)]
    copies: list[tuple[int, tuple[str, float] | None, float]] = []  # (seed, step, switch)
    for seed in seeds:
        copies.append((seed, None, 0.0))
        copies += [(seed, st, sw) for st in steps for sw in switches]
    B = len(copies)
    venv = flexmas_env.vector_env(B, horizon=horizon, **RANDOMIZED)
    env = ModeVectorEnv(venv, "schedule", decision_interval=venv.sample_time)
    obs, _ = env.reset_arrays(seed=[c[0] for c in copies])
    dt, T = venv.sample_time, venv.max_cycles
    k_of = np.array([round(sw / dt) if st else T for _, st, sw in copies])
    step_action = np.zeros((B, env.n_agents, len(SCHEDULE_ACTION)), dtype=np.float32)
    for j, (_, st, _) in enumerate(copies):
        if st is not None:
            cols = [SCHEDULE_ACTION.index(e) for e in SCHEDULE_KNOBS[st[0]]]
            step_action[j][:, cols] = st[1]
    events, tip = np.zeros((T, B)), np.zeros((T, B))
    for k in range(T):
        act = np.where((k >= k_of)[:, None, None], step_action, np.float32(0.0))
        obs, _, _, _, info = env.step_arrays(act)
        events[k] = info["triggered"].sum(axis=(1, 2))
        tip[k] = _tip(obs, venv)
    base = {seed: j for j, (seed, st, _) in enumerate(copies) if st is None}
    out = {}
    for st in steps:
        cols = [j for j, c in enumerate(copies) if c[1] == st]
        twins = [base[copies[j][0]] for j in cols]
        ks = k_of[cols]
        out[st] = {
            "events": paired_onset(events[:, cols], events[:, twins], ks, dt, "sum"),
            "deflection": paired_onset(tip[:, cols], tip[:, twins], ks, dt, "max"),
        }
    return out, B


def _step_name(knob: str, x: float) -> str:
    q, what = KNOB_BASE[knob]
    entries = " = ".join(SCHEDULE_KNOBS[knob])
    return f"{what} x {q**x:.3g} ({entries} = {x:+g})"


def _ratio(r: Paired) -> str:
    return "-" if r.ratio != r.ratio else f"{r.ratio:+.2f}"  # nan: no pair moves


def _shows(rows: list[Paired]) -> str:
    """The first window where the step shows, and in how many of the windows it does."""
    w = onset(rows)
    if w is None:
        return f"not within {rows[-1].window * 1e3:g} ms" if rows else "-"
    r = next(r for r in rows if r.window == w)
    n = sum(r.shown for r in rows)
    return f"{w * 1e3:g} ms ({_ratio(r)}); in {n} of {len(rows)} windows"


def print_onset(results: dict[tuple[str, float], dict[str, list[Paired]]], head: str) -> None:
    """The onset tables: one per step, then the windows where each step shows."""
    print(head)
    for (knob, x), res in results.items():
        ev, y = res["events"], res["deflection"]
        print(f"\n{_step_name(knob, x)}\n")
        print("| decision held for [ms] | events, unchanged | stepped - unchanged | spread "
              "| diff / spread | max abs(y(l)) [mm], unchanged | stepped - unchanged [mm] "
              "| spread [mm] | diff / spread |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|---|")
        for e, d in zip(ev, y, strict=True):
            print(f"| {e.window * 1e3:g} | {e.unchanged:.2f} | {e.diff:+.2f} | {e.spread:.2f} "
                  f"| {_ratio(e)} | {d.unchanged * 1e3:.3f} | {d.diff * 1e3:+.4f} "
                  f"| {d.spread * 1e3:.4f} | {_ratio(d)} |")  # fmt: skip
    print("\nThe first window where the step shows (|mean difference| > its spread; in "
          "parentheses diff / spread), and in how many windows it does:\n")  # fmt: skip
    print("| step | in the events | in the deflection |")
    print("|---|---|---|")
    for (knob, x), res in results.items():
        print(f"| {_step_name(knob, x)} | {_shows(res['events'])} | {_shows(res['deflection'])} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_step_arguments(ap, factor=0.63, seeds="100000-100003", switch=None, horizon=None)
    ap.add_argument("--onset", action="store_true", help="how fast a step in each knob shows")
    ap.add_argument("--b", type=float, default=0.5, help="--onset: the action step, in (0, 1]")
    args = ap.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    if not args.onset:
        switch = float(args.switch or 8.0)
        factor_step(seeds, args.factor, switch, args.horizon or 16.0)
        return 0
    if not 0.0 < args.b <= 1.0:
        ap.error(f"--b must be in (0, 1] (the action's range), got {args.b}")
    if min(seeds) < 100000:  # the default decision interval is chosen on training seeds only
        ap.error(f"--onset: --seeds must be training seeds (>= 100000), got {args.seeds}")
    switches = [float(x) for x in (args.switch or "4,6,8,10").split(",")]
    horizon = args.horizon or max(switches) + max(ONSET_WINDOWS)
    results, B = run_onset(seeds, switches, args.b, horizon)
    pairs = len(seeds) * len(switches)
    print_onset(results, f"seeds {args.seeds}, switches at {args.switch or '4,6,8,10'} s: "
                f"{pairs} (seed, switch time) pairs per step, {B} copies; mode schedule from "
                f"action 0 (send-on-delta-codesign), one knob stepped by +-{args.b:g}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
