"""``flexmas-eval``: run policies side by side on one scenario; metrics, figures and Table 1.

Usage (``python -m baselines.evaluate`` is the same command)::

    flexmas-eval --policy zero --policy paper-etc --horizon 20 --seed 0 --out DIR
    flexmas-eval --policy sb3:runs/ppo/model.zip --episodes 5 --format json
    flexmas-eval table1 --out DIR
    flexmas-eval --list-policies

``--out DIR`` receives ``metrics.json`` (versioned schema, ``metrics.schema.json``
beside it), ``metrics.csv``, ``summary.md``, the figures and ``manifest.json``;
with ``--table1`` (or the ``table1`` command) also ``table1.md``,
``table1.json``, ``table1.csv`` and ``table1.png``. Everything is written into
a temporary sibling folder and renamed into ``DIR`` only when the run has
succeeded, so an interrupted or failed run leaves ``DIR`` as it was.

Exit status: 0 on success, 2 on a bad argument (one line on stderr), 1 when a
policy or the simulation fails at run time, 130 when interrupted.
``docs/evaluation.md`` documents the options, the metrics and the schema.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import datetime as _dt
import io
import json
import math
import os
import platform
import shutil
import sys
import time
import traceback
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.metrics import (
    episode_metrics,
    json_safe,
    metrics_document,
    scenario_info,
    summarize,
)
from baselines.policies import (
    BUILTIN_POLICIES,
    PolicyError,
    PolicySpec,
    check_policy,
    make_policy,
    parse_policy,
    policy_names_help,
    unique_labels,
)
from baselines.schema import AGENT_FIELDS, METRICS_SCHEMA, TABLE1_SCHEMA

__all__ = ["main", "UsageError", "AtomicOutputDir", "build_parser", "build_table1_parser"]

PROG = "flexmas-eval"
FORMATS = ("table", "json", "csv", "markdown")
MANIFEST = "manifest.json"
#: Env kwargs of an evaluation unless a model's config or an option says otherwise: run
#: through constraint violations so every policy is measured over the whole horizon.
EVAL_DEFAULTS: Mapping[str, Any] = {"terminate_on_violation": False}
#: Default number of deflection profiles kept per episode (for the heat maps).
MAX_PROFILES = 1000


class UsageError(Exception):
    """A bad argument: reported as one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise :class:`UsageError` (one line, no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(" ".join(str(message).split()) + f" (see {self.prog} --help)")


# --------------------------------------------------------------------------------------
# argument types
# --------------------------------------------------------------------------------------


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return v


def _positive_float(text: str) -> float:
    v = _number(text, "a number > 0")
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return v


def _nonneg_float(text: str) -> float:
    v = _number(text, "a number >= 0")
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return v


def _int_at_least(minimum: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be an integer >= {minimum}, got {text!r}"
            ) from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return v

    parse.__name__ = f"int>={minimum}"
    return parse


def _spread(text: str) -> float:
    v = _number(text, "a number in [0, 100)")
    if not 0 <= v < 100:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 100) [%], got {text!r}")
    return v


def _weights(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    allowed = ("alpha1", "alpha2", "vibration", "trigger")
    for part in text.split(","):
        key, sep, val = part.partition("=")
        key = key.strip()
        if not sep or key not in allowed:
            raise argparse.ArgumentTypeError(
                f"expected NAME=VALUE pairs with NAME in {', '.join(allowed)}, got {text!r}"
            )
        out[key] = _nonneg_float(val.strip())
    return out


def _seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.replace(" ", "").split(","):
        a, dash, b = part.partition("-") if not part.startswith("-") else (part, "", "")
        try:
            if dash:
                lo, hi = int(a), int(b)
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected integers or ranges like 0,1,5-9, got {text!r}"
            ) from None
    return seeds


# --------------------------------------------------------------------------------------
# parsers
# --------------------------------------------------------------------------------------

#: option dest -> env kwarg
_SCENARIO_DESTS = (
    "horizon",
    "max_cycles",
    "dt",
    "frame_skip",
    "n_segments",
    "actuator_nonlinearity",
    "disturbances",
    "uncertainties",
    "reward_weights",
    "shared_reward",
    "terminate_on_violation",
    "init_angle",
    "init_deflection",
    "param_spread",
    "randomize_disturbance_phase",
    "observation_mode",
)


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "scenario (flexmas_env.parallel_env keyword arguments; default: the paper scenario)"
    )
    g.add_argument(
        "--horizon",
        type=_positive_float,
        metavar="S",
        help="episode length [s] (default 20, the paper's 20000 samples)",
    )
    g.add_argument(
        "--max-cycles",
        type=_int_at_least(1),
        metavar="N",
        help="episode length in env steps (instead of --horizon)",
    )
    g.add_argument("--dt", type=_positive_float, metavar="S", help="physics step [s] (1e-3)")
    g.add_argument(
        "--frame-skip", type=_int_at_least(1), metavar="K", help="physics steps per env step (1)"
    )
    g.add_argument(
        "--n-segments",
        type=_int_at_least(4),
        metavar="N",
        help="finite-difference segments per beam (20)",
    )
    bool_opt = argparse.BooleanOptionalAction
    g.add_argument(
        "--actuator-nonlinearity",
        action=bool_opt,
        default=None,
        help="backlash and saturation (on)",
    )
    g.add_argument("--disturbances", action=bool_opt, default=None, help="d(t) (on)")
    g.add_argument("--uncertainties", action=bool_opt, default=None, help="f(state) (on)")
    g.add_argument(
        "--reward-weights",
        type=_weights,
        metavar="alpha1=W,...",
        help="reward weights alpha1, alpha2, vibration, trigger",
    )
    g.add_argument(
        "--shared-reward",
        action=bool_opt,
        default=None,
        help="every agent gets the team mean (off)",
    )
    g.add_argument(
        "--terminate-on-violation",
        action=bool_opt,
        default=None,
        help="end an episode when (8) breaks (off here, unlike the env's default: "
        "every policy runs the whole horizon and violations are reported)",
    )
    g.add_argument(
        "--init-angle",
        type=_nonneg_float,
        metavar="RAD",
        help="random initial hub angles in +-RAD (0)",
    )
    g.add_argument(
        "--init-deflection",
        type=_nonneg_float,
        metavar="M",
        help="random initial tip deflection in +-M (0)",
    )
    g.add_argument(
        "--param-spread", type=_spread, metavar="PCT", help="random beam-parameter spread [%%] (0)"
    )
    g.add_argument(
        "--randomize-disturbance-phase",
        action=bool_opt,
        default=None,
        help="random disturbance phases (off)",
    )
    g.add_argument(
        "--observation-mode", choices=("boundary", "profile"), help="observation layout (boundary)"
    )


def _add_run_args(p: argparse.ArgumentParser, default_format: str) -> None:
    g = p.add_argument_group("run and output")
    g.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="S",
        help="first seed (0); episodes use S, S+1, ...",
    )
    g.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write the results into DIR (replaced atomically on success)",
    )
    g.add_argument(
        "--format",
        choices=FORMATS,
        default=default_format,
        help=f"what to print on stdout ({default_format})",
    )
    g.add_argument("--quiet", "-q", action="store_true", help="no progress bar, no notes")
    g.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    g.add_argument(
        "--jobs",
        "-j",
        type=_int_at_least(1),
        default=1,
        metavar="N",
        help="episodes run in N worker processes (1)",
    )
    g.add_argument(
        "--profile-every",
        type=_int_at_least(1),
        metavar="K",
        help=f"keep a deflection profile every K steps (default: at most "
        f"{MAX_PROFILES} per episode)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of the main command."""
    p = _Parser(
        prog=PROG,
        description="Run policies side by side on one flexmas_env scenario and seeds: "
        "metrics (versioned JSON), figures (the paper's Figs. 4-15) and a markdown summary. "
        f"'{PROG} table1 --help' for the paper's Table 1.",
        epilog=f"Policies: {policy_names_help()}. Exit status 2 on a bad argument.",
    )
    p.add_argument(
        "--policy",
        "-p",
        action="append",
        default=[],
        metavar="NAME",
        help="a policy to run (repeat for several): " + policy_names_help(),
    )
    p.add_argument("--list-policies", action="store_true", help="list the policies and exit")
    p.add_argument(
        "--episodes",
        type=_int_at_least(1),
        default=None,
        metavar="E",
        help="episodes per policy (1), seeds S..S+E-1",
    )
    p.add_argument(
        "--seeds",
        type=_seeds,
        default=None,
        metavar="LIST",
        help="explicit seeds, e.g. 0,1,5-9 (instead of --seed/--episodes)",
    )
    p.add_argument(
        "--table1",
        action="store_true",
        help="also run the paper's Table 1 on the same scenario (first seed)",
    )
    _add_scenario_args(p)
    _add_run_args(p, "table")
    return p


def build_table1_parser() -> argparse.ArgumentParser:
    """The parser of ``flexmas-eval table1``."""
    p = _Parser(
        prog=f"{PROG} table1",
        description="The paper's Table 1 beside ours: the reference controller (faithful and "
        "practical) with the triggers [39], [43] and the paper's, events of agent 1.",
    )
    _add_scenario_args(p)
    _add_run_args(p, "markdown")
    return p


# --------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------


@dataclass
class Config:
    """Everything a run needs, validated."""

    policies: list[PolicySpec]
    seeds: list[int]
    env_kwargs: dict[str, Any]
    out: Path | None
    fmt: str
    quiet: bool
    figures: bool
    jobs: int
    profile_every: int
    table1: bool
    argv: list[str]
    notes: list[str] = field(default_factory=list)
    scenario: dict[str, Any] = field(default_factory=dict)


def _explicit_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in _SCENARIO_DESTS if getattr(args, k, None) is not None}


def _merge_env_kwargs(
    explicit: Mapping[str, Any], policies: Sequence[PolicySpec]
) -> tuple[dict[str, Any], list[str]]:
    """Defaults < the SB3 models' config.json env_kwargs < explicit options."""
    kwargs = dict(EVAL_DEFAULTS)
    notes: list[str] = []
    from_model: dict[str, tuple[Any, str]] = {}
    for sp in policies:
        for key, val in (sp.model_env_kwargs or {}).items():
            if key in explicit or (
                key in ("horizon", "max_cycles")
                and ("horizon" in explicit or "max_cycles" in explicit)
            ):
                continue
            if key in from_model and from_model[key][0] != val:
                other = from_model[key][1]
                opt = "--" + key.replace("_", "-")
                raise UsageError(
                    f"policies {other!r} and {sp.spec!r} were trained with different "
                    f"{key} ({from_model[key][0]!r} vs {val!r}); give {opt} explicitly"
                )
            from_model[key] = (val, sp.spec)
    if from_model:
        kwargs.update({k: v for k, (v, _) in from_model.items()})
        shown = ", ".join(f"{k}={v!r}" for k, (v, _) in sorted(from_model.items()))
        notes.append(f"env kwargs from the models' config.json, applied to every policy: {shown}")
    for sp in policies:
        for key, val in (sp.model_env_kwargs or {}).items():
            if key in explicit and explicit[key] != val:
                notes.append(
                    f"{sp.spec}: trained with {key}={val!r}, evaluated with {explicit[key]!r}"
                )
    if "horizon" in explicit or "max_cycles" in explicit:
        kwargs.pop("horizon", None)
        kwargs.pop("max_cycles", None)
    kwargs.update(explicit)
    if "horizon" in kwargs and "max_cycles" in kwargs:
        raise UsageError("give --horizon or --max-cycles, not both")
    return kwargs, notes


def _make_env(env_kwargs: Mapping[str, Any]) -> Any:
    import flexmas_env

    return flexmas_env.parallel_env(**env_kwargs)


def _check_env(env_kwargs: Mapping[str, Any]) -> Any:
    try:
        return _make_env(env_kwargs)
    except (ValueError, TypeError) as exc:
        msg = " ".join(str(exc).split())
        raise UsageError(f"bad scenario: {msg}") from None


def _check_out(out: Path | None) -> None:
    if out is None:
        return
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / MANIFEST).is_file():
        raise UsageError(
            f"--out {out}: a non-empty directory that is not a {PROG} output (no {MANIFEST}); "
            "choose a new or empty directory"
        )
    anc = out.parent
    while not anc.exists():
        anc = anc.parent
    if not os.access(anc, os.W_OK):
        raise UsageError(f"--out {out}: cannot write into {anc}")


def _profile_every(args: argparse.Namespace, env: Any) -> int:
    if args.profile_every is not None:
        return int(args.profile_every)
    return max(1, math.ceil(int(env.max_cycles) / MAX_PROFILES))


def configure(argv: Sequence[str]) -> Config:
    """Parse and validate the arguments of the main command or of ``table1``.

    Raises
    ------
    UsageError
        Any bad argument (the message is one line).
    """
    argv = list(argv)
    is_table1 = bool(argv) and argv[0] == "table1"
    if is_table1:
        args = build_table1_parser().parse_args(argv[1:])
    else:
        args = build_parser().parse_args(argv)
    if is_table1:
        seeds = [0 if args.seed is None else args.seed]
        specs: list[PolicySpec] = []
    else:
        if args.seeds is not None and (args.seed is not None or args.episodes is not None):
            raise UsageError("give --seeds, or --seed and --episodes, not both")
        if args.seeds is not None:
            seeds = list(args.seeds)
        else:
            first = 0 if args.seed is None else args.seed
            seeds = list(range(first, first + (args.episodes or 1)))
        if not args.policy:
            raise UsageError(f"give at least one --policy ({policy_names_help()})")
        try:
            specs = unique_labels([parse_policy(s) for s in args.policy])
        except PolicyError as exc:
            raise UsageError(str(exc)) from None
    _check_out(args.out)
    explicit = _explicit_kwargs(args)
    if "horizon" in explicit and "max_cycles" in explicit:
        raise UsageError("give --horizon or --max-cycles, not both")
    env_kwargs, notes = _merge_env_kwargs(explicit, specs)
    env = _check_env(env_kwargs)
    for sp in specs:
        try:
            check_policy(sp, env)
        except PolicyError as exc:
            raise UsageError(str(exc)) from None
    cfg = Config(
        policies=specs,
        seeds=seeds,
        env_kwargs=env_kwargs,
        out=args.out,
        fmt=args.format,
        quiet=bool(args.quiet),
        figures=not args.no_figures,
        jobs=int(args.jobs),
        profile_every=_profile_every(args, env),
        table1=is_table1 or bool(getattr(args, "table1", False)),
        argv=[PROG, *argv],
        notes=notes,
        scenario=scenario_info(env, env_kwargs),
    )
    return cfg


# --------------------------------------------------------------------------------------
# running episodes
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """One episode: a policy (a spec, or a (variant, trigger) of Table 1) on one seed."""

    key: tuple[Any, ...]
    seed: int
    env_kwargs: dict[str, Any]
    profile_every: int
    spec: PolicySpec | None = None
    controller: tuple[str, str] | None = None
    figures_dir: str | None = None
    want_metrics: bool = True
    want_table1: bool = False

    @property
    def title(self) -> str:
        if self.spec is not None:
            return f"{self.spec.spec} (seed {self.seed})"
        v, t = self.controller or ("", "")
        return f"table1 {v}/{t} (seed {self.seed})"


@dataclass
class TaskResult:
    """What a worker sends back."""

    key: tuple[Any, ...]
    metrics: dict[str, Any] | None
    table1_cell: dict[str, Any] | None
    figures: list[str]


class PolicyRuntimeError(RuntimeError):
    """A policy or the simulation failed during an episode."""


def run_task(task: Task) -> TaskResult:
    """Run one episode (in this process or a worker), measure it, draw its figures.

    The figures are drawn where the episode ran (so ``--jobs`` parallelizes them
    too) into ``task.figures_dir`` (the run's temporary output folder).
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from flexmas_env.rollout import rollout

    env = _make_env(task.env_kwargs)
    if task.spec is not None:
        policy = make_policy(task.spec, env)
    else:
        from flexmas_env.reference.controller import PaperETCController

        variant, trigger = task.controller  # type: ignore[misc]
        policy = PaperETCController(env, trigger=trigger, variant=variant)
    try:
        traj = rollout(env, policy, seed=task.seed, profile_every=task.profile_every)
    except Exception as exc:
        raise PolicyRuntimeError(f"{task.title} failed: {type(exc).__name__}: {exc}") from exc
    finally:
        env.close()
    metrics = episode_metrics(traj, seed=task.seed) if task.want_metrics else None
    cell = None
    if task.want_table1:
        from baselines.table1 import table1_cell

        cell = table1_cell(traj)
    figures: list[str] = []
    if task.figures_dir is not None and task.spec is not None:
        from baselines import figures as figs

        figures = figs.policy_figures(traj, task.spec.label, task.figures_dir, name=task.spec.spec)
    return TaskResult(task.key, metrics, cell, figures)


def _progress(total: int, quiet: bool, desc: str) -> Any:
    from tqdm import tqdm

    disable = quiet or not sys.stdout.isatty()
    return tqdm(
        total=total,
        desc=desc,
        unit="episode",
        disable=disable,
        file=sys.stderr,
        leave=False,
        dynamic_ncols=True,
    )


def run_tasks(tasks: Sequence[Task], jobs: int, quiet: bool) -> dict[tuple[Any, ...], TaskResult]:
    """Run every task (serially, or in ``jobs`` spawned worker processes) with a progress bar."""
    results: dict[tuple[Any, ...], TaskResult] = {}
    if not tasks:
        return results
    bar = _progress(len(tasks), quiet, "episodes")
    try:
        if jobs <= 1 or len(tasks) == 1:
            for task in tasks:
                bar.set_postfix_str(task.title, refresh=True)
                results[task.key] = run_task(task)
                bar.update(1)
        else:
            import concurrent.futures as cf
            import multiprocessing as mp

            ctx = mp.get_context("spawn")
            with cf.ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx) as ex:
                futures = {ex.submit(run_task, t): t for t in tasks}
                try:
                    for fut in cf.as_completed(futures):
                        res = fut.result()
                        results[res.key] = res
                        bar.set_postfix_str(futures[fut].title, refresh=False)
                        bar.update(1)
                except BaseException:
                    ex.shutdown(wait=True, cancel_futures=True)
                    raise
    finally:
        bar.close()
    return results


# --------------------------------------------------------------------------------------
# atomic output
# --------------------------------------------------------------------------------------


class AtomicOutputDir:
    """Write into a temporary sibling of ``target``; rename it into place on success.

    On success an existing ``target`` is replaced (renamed aside, then removed);
    on any exception (``KeyboardInterrupt`` included) the temporary folder and
    any parent folders this created are removed and ``target`` is untouched.

    Parameters
    ----------
    target : Path
        The output folder.
    """

    def __init__(self, target: Path) -> None:
        self.target = Path(target)
        self.tmp: Path | None = None
        self._created: list[Path] = []

    def __enter__(self) -> Path:
        parent = self.target.absolute().parent
        missing = []
        p = parent
        while not p.exists():
            missing.append(p)
            p = p.parent
        parent.mkdir(parents=True, exist_ok=True)
        self._created = missing  # deepest first
        self.tmp = parent / f".{self.target.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.tmp.mkdir()
        return self.tmp

    def _cleanup(self) -> None:
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
        for p in self._created:
            try:
                p.rmdir()
            except OSError:
                break

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool:
        if exc_type is not None:
            self._cleanup()
            return False
        assert self.tmp is not None
        target = self.target.absolute()
        old = None
        try:
            if target.exists():
                old = target.parent / f".{target.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
                os.rename(target, old)
            os.rename(self.tmp, target)
        except BaseException:
            if old is not None and not target.exists():
                os.rename(old, target)
            self._cleanup()
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False


# --------------------------------------------------------------------------------------
# reports
# --------------------------------------------------------------------------------------

#: (field, label, unit, factor, source): the rows of the comparison table. ``source`` is
#: 'summary' (mean over episodes of the aggregate) or 'episode' (mean of an episode field).
_ROWS: tuple[tuple[str, str, str, float, str], ...] = (
    ("return", "episode return (mean over agents)", "-", 1.0, "summary"),
    ("iae_alpha1", "int |alpha1| dt (mean over agents)", "m s", 1.0, "summary"),
    ("iae_alpha2", "int |alpha2| dt (mean over agents)", "rad s", 1.0, "summary"),
    ("settling_time_5pct", "settling time 5 % (last agent)", "s", 1.0, "summary"),
    ("settling_time_2pct", "settling time 2 % (last agent)", "s", 1.0, "summary"),
    ("tip_settling_time_5pct", "tip settling time 5 % (last agent)", "s", 1.0, "summary"),
    ("final_abs_alpha1", "final |alpha1| (worst agent)", "m", 1.0, "summary"),
    ("final_abs_alpha2", "final |alpha2| (worst agent)", "rad", 1.0, "summary"),
    ("max_vibration", "max |y| (worst agent)", "m", 1.0, "summary"),
    ("max_vibration_after_settling", "max |y| after 5 % settling", "m", 1.0, "summary"),
    ("vibration_energy_integral", "int E_vib dt (mean over agents)", "J s", 1.0, "summary"),
    ("events_input1", "events, input 1 (all agents)", "count", 1.0, "summary"),
    ("events_input2", "events, input 2 (all agents)", "count", 1.0, "summary"),
    ("event_rate_input1", "max event rate, input 1", "%", 100.0, "summary"),
    ("event_rate_input2", "max event rate, input 2", "%", 100.0, "summary"),
    ("min_inter_event_time_input1", "min inter-event time, input 1", "ms", 1e3, "summary"),
    ("min_inter_event_time_input2", "min inter-event time, input 2", "ms", 1e3, "summary"),
    ("mean_inter_event_time_input1", "mean inter-event time, input 1", "ms", 1e3, "summary"),
    ("mean_inter_event_time_input2", "mean inter-event time, input 2", "ms", 1e3, "summary"),
    ("max_beta_ratio_input1", "max |beta1| / h1", "-", 1.0, "summary"),
    ("max_beta_ratio_input2", "max |beta2| / h2", "-", 1.0, "summary"),
    ("constraint_violated", "constraint (8) broken (episodes)", "-", 1.0, "summary"),
    ("wall_time", "wall time per episode", "s", 1.0, "episode"),
)


def _fmt(v: Any, key: str = "") -> str:
    if v is None:
        return "never" if "settling" in key else "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v == 0:
            return "0"
        if v.is_integer() and abs(v) < 1e12:
            return str(int(v))
        return f"{v:.4g}"
    return str(v)


def _cell(pol: Mapping[str, Any], key: str, fac: float, source: str) -> str:
    if source == "episode":
        vals = [ep[key] for ep in pol["episodes"]]
        return _fmt(sum(vals) / len(vals) * fac, key)
    st = pol["summary"][key]
    n_ep = len(pol["episodes"])
    if "count_true" in st:
        return f"{st['count_true']}/{st['n']}"
    if st["mean"] is None:
        return _fmt(None, key)
    txt = _fmt(st["mean"] * fac if not isinstance(st["mean"], bool) else st["mean"], key)
    if n_ep > 1 and st.get("std"):
        txt += f" ± {_fmt(st['std'] * fac)}"
    if st["n"] < n_ep:
        txt += f" ({n_ep - st['n']} never)" if "settling" in key else f" (n={st['n']})"
    return txt


def comparison_rows(doc: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the policy comparison (metric x policy)."""
    pols = doc["policies"]
    head = ["metric", "unit", *[p["name"] for p in pols]]
    rows = [
        [label, unit, *[_cell(p, key, fac, src) for p in pols]]
        for key, label, unit, fac, src in _ROWS
    ]
    return head, rows


def _markdown_table(head: Sequence[str], rows: Sequence[Sequence[str]], n_left: int = 1) -> str:
    def esc(s: str) -> str:
        return str(s).replace("|", "\\|")

    lines = ["| " + " | ".join(esc(h) for h in head) + " |"]
    lines.append("|" + "|".join("---" if k < n_left else "---:" for k in range(len(head))) + "|")
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _text_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(r[k])) for r in [head, *rows]) for k in range(len(head))]

    def line(r: Sequence[str]) -> str:
        return "  ".join(
            str(c).ljust(w) if k < 2 else str(c).rjust(w)
            for k, (c, w) in enumerate(zip(r, widths, strict=True))
        )

    return "\n".join([line(head), "  ".join("-" * w for w in widths), *map(line, rows)])


_AGENT_COLS: tuple[tuple[str, str, float], ...] = (
    ("settling_time_5pct", "settle 5 % [s]", 1.0),
    ("settling_time_2pct", "settle 2 % [s]", 1.0),
    ("final_abs_alpha1", "final abs alpha1 [m]", 1.0),
    ("final_abs_alpha2", "final abs alpha2 [rad]", 1.0),
    ("max_vibration_after_settling", "max abs y after settling [m]", 1.0),
    ("events_input1", "events 1", 1.0),
    ("events_input2", "events 2", 1.0),
    ("min_inter_event_time_input1", "min gap 1 [ms]", 1e3),
    ("min_inter_event_time_input2", "min gap 2 [ms]", 1e3),
    ("max_beta_ratio_input1", "max abs beta1 / h1", 1.0),
    ("max_beta_ratio_input2", "max abs beta2 / h2", 1.0),
    ("return", "return", 1.0),
)


def _agent_table(pol: Mapping[str, Any]) -> str:
    ep = pol["episodes"][0]
    head = ["agent", *[c[1] for c in _AGENT_COLS]]
    rows = []
    for name, row in ep["agents"].items():
        cells = [name]
        for key, _, fac in _AGENT_COLS:
            v = row[key]
            cells.append(_fmt(v * fac if isinstance(v, float) else v, key))
        rows.append(cells)
    return _markdown_table(head, rows)


def summary_markdown(
    doc: Mapping[str, Any], table1_md: str | None, figures: Sequence[str], notes: Sequence[str]
) -> str:
    """The markdown summary (summary.md, and ``--format markdown`` on stdout)."""
    sc = doc["scenario"]
    names = ", ".join(f"`{p['name']}`" for p in doc["policies"])
    kw = ", ".join(f"{k}={v!r}" for k, v in sorted(sc["env_kwargs"].items())) or "defaults"
    n_ep = len(doc["seeds"])
    out = [
        f"# {PROG}: {names}",
        "",
        f"Scenario: {sc['n_agents']} agents, horizon {sc['horizon']:g} s ({sc['n_steps']} steps "
        f"of {sc['sample_time']:g} s), theta_d = {sc['theta_d']:g} rad; env kwargs: {kw}. "
        f"Seeds: {doc['seeds']} ({n_ep} episode{'s' if n_ep > 1 else ''} per policy).",
        "",
        f"Command: `{' '.join(doc['generator']['argv'])}` ({doc['generated_at']}, "
        f"{doc['wall_time']:.1f} s).",
        "",
    ]
    for note in notes:
        out += [f"> Note: {note}", ""]
    head, rows = comparison_rows(doc)
    out += [
        "## Policies side by side",
        "",
        "Aggregate over the agents (the rule is in the metric's name), mean"
        + (" ± std over the episodes" if n_ep > 1 else "")
        + ". Settling: the first time after which |theta_i - a_i theta_d| stays within "
        "5 % (2 %) of |theta_d| to the end of the episode; 'never' if it is outside at the end.",
        "",
        _markdown_table(head, rows, n_left=2),
        "",
    ]
    for pol in doc["policies"]:
        seed = pol["episodes"][0]["seed"]
        ep = pol["episodes"][0]
        end = "truncated at the horizon" if ep["truncated"] else "ended early"
        if ep["terminated"]:
            end = f"terminated: {ep['termination_reason']} ({ep['termination_detail']})"
        out += [
            f"## `{pol['name']}` per agent (seed {seed})",
            "",
            f"{pol['description']}. Episode {end}.",
            "",
            _agent_table(pol),
            "",
        ]
    if table1_md:
        out += ["## Table 1", "", table1_md.replace("### Table 1", "Table 1", 1), ""]
    if figures:
        out += ["## Figures", ""]
        out += [f"- [{f}]({f})" for f in figures]
        out.append("")
    out.append(
        "Metric definitions, units and the JSON schema: `docs/evaluation.md`; "
        "`metrics.json` carries them in its `definitions` block."
    )
    return "\n".join(out) + "\n"


def metrics_csv(doc: Mapping[str, Any]) -> str:
    """One row per policy, episode and agent (``agent = aggregate`` for the aggregate)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["policy", "seed", "agent", "n_steps", "terminated", *AGENT_FIELDS])
    for pol in doc["policies"]:
        for ep in pol["episodes"]:
            rows = [*ep["agents"].items(), ("aggregate", ep["aggregate"])]
            for agent, row in rows:
                w.writerow(
                    [pol["name"], ep["seed"], agent, ep["n_steps"], ep["terminated"]]
                    + ["" if row[k] is None else row[k] for k in AGENT_FIELDS]
                )
    return buf.getvalue()


def _write_json(path: Path, doc: Any) -> None:
    path.write_text(json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n")


# --------------------------------------------------------------------------------------
# the commands
# --------------------------------------------------------------------------------------


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


def _generator(argv: Sequence[str]) -> dict[str, Any]:
    try:
        from flexmas_env import __version__ as version
    except ImportError:  # pragma: no cover
        version = "unknown"
    return {
        "name": PROG,
        "package_version": version,
        "python": platform.python_version(),
        "argv": list(argv),
    }


def _note(cfg: Config, text: str) -> None:
    if not cfg.quiet:
        print(f"{PROG}: {text}", file=sys.stderr)


def _plan(
    cfg: Config, figures_dir: Path | None = None
) -> tuple[list[Task], dict[tuple[str, str], tuple[Any, ...]]]:
    """The tasks of a run, and for each Table 1 entry the key of the task it reads.

    The first episode of every policy draws its figures into ``figures_dir`` (if given).
    """
    tasks: list[Task] = []
    first = cfg.seeds[0]
    table_src: dict[tuple[str, str], tuple[Any, ...]] = {}
    reuse: dict[str, tuple[Any, ...]] = {}
    for k, sp in enumerate(cfg.policies):
        for j, seed in enumerate(cfg.seeds):
            key = ("policy", k, j)
            from baselines.table1 import TABLE1_TRIGGERS, TABLE1_VARIANTS, policy_for

            in_table = (
                cfg.table1
                and j == 0
                and sp.kind == "builtin"
                and sp.spec not in reuse
                and any(
                    policy_for(v, t) == sp.spec for v in TABLE1_VARIANTS for t in TABLE1_TRIGGERS
                )
            )
            if in_table:
                reuse[sp.spec] = key
            tasks.append(
                Task(
                    key,
                    seed,
                    cfg.env_kwargs,
                    cfg.profile_every,
                    spec=sp,
                    figures_dir=str(figures_dir) if (j == 0 and figures_dir) else None,
                    want_table1=in_table,
                )
            )
    if cfg.table1:
        from baselines.table1 import policy_for, table1_tasks

        for variant, trigger in table1_tasks():
            name = policy_for(variant, trigger)
            if name is not None and name in reuse:
                table_src[(variant, trigger)] = reuse[name]
                continue
            key = ("table1", variant, trigger)
            table_src[(variant, trigger)] = key
            tasks.append(
                Task(
                    key,
                    first,
                    cfg.env_kwargs,
                    cfg.profile_every,
                    controller=(variant, trigger),
                    want_metrics=False,
                    want_table1=True,
                )
            )
    return tasks, table_src


def execute(cfg: Config) -> dict[str, Any]:
    """Run a validated configuration; write ``cfg.out`` atomically; return the documents.

    Returns
    -------
    dict
        ``metrics`` (or None for ``table1`` alone), ``table1`` (or None), ``files``
        (names written), ``summary_md``, ``table1_md``.
    """
    t0 = time.perf_counter()
    for note in cfg.notes:
        _note(cfg, "note: " + note)
    out_ctx: Any = AtomicOutputDir(cfg.out) if cfg.out is not None else contextlib.nullcontext()
    with out_ctx as tmp:
        res = _execute(cfg, tmp, t0)
    return res


def _execute(cfg: Config, tmp: Path | None, t0: float) -> dict[str, Any]:
    figures = cfg.figures and tmp is not None
    tasks, table_src = _plan(cfg, tmp if figures else None)
    results = run_tasks(tasks, cfg.jobs, cfg.quiet)
    generated_at = _now()

    table1_doc = table1_md = None
    if cfg.table1:
        from baselines.table1 import table1_document, table1_markdown

        cells = {vt: results[key].table1_cell for vt, key in table_src.items()}
        table1_doc = table1_document(
            cells,  # type: ignore[arg-type]
            scenario=cfg.scenario,
            seed=cfg.seeds[0],
            generated_at=generated_at,
            wall_time=time.perf_counter() - t0,
        )
        table1_md = table1_markdown(table1_doc)

    policies_out: list[dict[str, Any]] = []
    all_figures: list[str] = []
    for k, sp in enumerate(cfg.policies):
        eps = [results[("policy", k, j)].metrics for j in range(len(cfg.seeds))]
        figs_k = list(results[("policy", k, 0)].figures)
        all_figures += figs_k
        policies_out.append(
            {
                "name": sp.spec,
                "label": sp.label,
                "kind": sp.kind,
                "description": sp.description,
                "model": sp.model_info(),
                "episodes": eps,
                "summary": summarize(eps),  # type: ignore[arg-type]
                "figures": figs_k,
            }
        )
    metrics_doc = None
    if policies_out:
        metrics_doc = metrics_document(
            scenario=cfg.scenario,
            seeds=cfg.seeds,
            policies=policies_out,
            generator=_generator(cfg.argv),
            generated_at=generated_at,
            wall_time=time.perf_counter() - t0,
        )
    summary_md = None
    files: list[str] = []
    if tmp is None:
        if metrics_doc is not None:
            summary_md = summary_markdown(metrics_doc, table1_md, [], cfg.notes)
        return {
            "metrics": metrics_doc,
            "table1": table1_doc,
            "files": files,
            "summary_md": summary_md,
            "table1_md": table1_md,
        }

    if metrics_doc is not None:
        if figures:
            from baselines import figures as figs

            figs.summary_figure(
                metrics_doc["policies"],
                tmp / "summary.png",
                f"{PROG}: key metrics, {cfg.scenario['horizon']:g} s, "
                f"{len(cfg.seeds)} episode(s) per policy",
            )
            all_figures.insert(0, "summary.png")
        _write_json(tmp / "metrics.json", metrics_doc)
        _write_json(tmp / "metrics.schema.json", METRICS_SCHEMA)
        (tmp / "metrics.csv").write_text(metrics_csv(metrics_doc))
    if table1_doc is not None:
        from baselines.table1 import table1_csv

        _write_json(tmp / "table1.json", table1_doc)
        _write_json(tmp / "table1.schema.json", TABLE1_SCHEMA)
        (tmp / "table1.md").write_text(table1_md or "")
        (tmp / "table1.csv").write_text(table1_csv(table1_doc))
        if figures:
            from baselines import figures as figs

            figs.table1_figure(table1_doc, tmp / "table1.png")
            all_figures.append("table1.png")
    if metrics_doc is not None:
        summary_md = summary_markdown(metrics_doc, table1_md, all_figures, cfg.notes)
        (tmp / "summary.md").write_text(summary_md)
    files = sorted([*(p.name for p in tmp.iterdir()), MANIFEST])
    _write_json(
        tmp / MANIFEST,
        {"generator": _generator(cfg.argv), "generated_at": generated_at, "files": files},
    )
    return {
        "metrics": metrics_doc,
        "table1": table1_doc,
        "files": files,
        "summary_md": summary_md,
        "table1_md": table1_md,
    }


def _stdout_text(cfg: Config, res: Mapping[str, Any]) -> str:
    doc, t1 = res["metrics"], res["table1"]
    if doc is None:  # table1 alone
        from baselines.table1 import table1_csv

        if cfg.fmt == "json":
            return json.dumps(t1, indent=2, allow_nan=False) + "\n"
        if cfg.fmt == "csv":
            return table1_csv(t1)
        return res["table1_md"]
    if cfg.fmt == "json":
        return json.dumps(doc, indent=2, allow_nan=False) + "\n"
    if cfg.fmt == "csv":
        return metrics_csv(doc)
    if cfg.fmt == "markdown":
        return res["summary_md"] or summary_markdown(doc, res["table1_md"], [], cfg.notes)
    head, rows = comparison_rows(doc)
    text = _text_table(head, rows) + "\n"
    if res["table1_md"]:
        text += "\n" + res["table1_md"]
    return text


def _list_policies() -> str:
    w = max(len(n) for n in BUILTIN_POLICIES)
    lines = [f"{n.ljust(w)}  {d}" for n, (d, _) in BUILTIN_POLICIES.items()]
    lines.append(f"{'sb3:PATH'.ljust(w)}  a saved stable-baselines3 PPO or SAC model (.zip)")
    lines.append(
        f"{'module:callable'.ljust(w)}  callable(env) -> policy, e.g. "
        "flexmas_env.reference.controller:PaperETCController"
    )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """The ``flexmas-eval`` command; returns the exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if "--list-policies" in argv and (not argv or argv[0] != "table1"):
            build_parser().parse_args(argv)
            sys.stdout.write(_list_policies())
            return 0
        cfg = configure(argv)
    except UsageError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        res = execute(cfg)
    except KeyboardInterrupt:
        print(
            f"{PROG}: interrupted; nothing written" + (f" to {cfg.out}" if cfg.out else ""),
            file=sys.stderr,
        )
        return 130
    except PolicyError as exc:  # a module:callable factory that fails when built
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        traceback.print_exc(file=sys.stderr)
        left = f"; {cfg.out} left unchanged" if cfg.out else ""
        msg = " ".join(str(exc).split())
        print(f"{PROG}: error: {type(exc).__name__}: {msg}{left}", file=sys.stderr)
        return 1
    sys.stdout.write(_stdout_text(cfg, res))
    sys.stdout.flush()
    if cfg.out is not None:
        _note(cfg, f"wrote {len(res['files'])} files to {cfg.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
