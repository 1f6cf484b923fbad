"""``flexmas-eval``: run policies side by side on one scenario; metrics, figures and Table 1.

Usage (``python -m baselines.evaluate`` is the same command)::

    flexmas-eval --policy zero --policy paper-etc --horizon 20 --seed 0 --out DIR
    flexmas-eval --policy sb3:runs/ppo/model.zip --episodes 5 --format json
    flexmas-eval --policy paper-etc --seeds 0-999 --init-angle 0.2 --batch 32 --jobs 2
    flexmas-eval --policy paper-etc --seeds 0-999 --backend ray --address HOST:6379
    flexmas-eval --policy rllib:runs/ppo_rllib --episodes 5
    flexmas-eval table1 --out DIR
    flexmas-eval --list-policies

A sweep over seeds runs, per policy that acts on a batch (the built-ins, SB3
models), as chunks of ``--batch`` seeds on one vector env each
(:func:`flexmas_env.rollout.rollout_batch`); ``--jobs`` spreads the chunks over
processes, ``--backend ray`` over Ray tasks (:mod:`baselines.ray_backend`, the same
chunks and results); other policies run one episode at a time. Each policy runs at its
own sampling (``--sampling native``, the default) on the same physics ``dt``.
``metrics.json`` records both and carries no timestamp: the same command gives
the same file.

``--out DIR`` receives ``metrics.json`` (versioned schema, ``metrics.schema.json``
beside it), ``metrics.csv``, ``summary.md``, the figures and ``manifest.json``;
with ``--table1`` (or the ``table1`` command) also ``table1.md``,
``table1.json``, ``table1.csv`` and ``table1.png``. Everything is written into
a temporary sibling folder and renamed into ``DIR`` only when the run has
succeeded, so an interrupted or failed run leaves ``DIR`` as it was.

Exit status: 0 on success, 2 on a bad argument or a run that cannot fit in memory
(one line on stderr), 1 when a policy or the simulation fails at run time, a
``--jobs`` worker dies (named with its policy and seeds) or stdout cannot be written
(locally the first failure stops the
run and nothing is written; with ``--backend ray`` the other tasks complete, each
failed task is reported by name and the policies that did not fail are written),
128 + the signal number when
interrupted or terminated (130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP; the
output is cleaned up as for a failure), 141 when stdout is a closed pipe (the
``--out`` files are complete; nothing more is printed). Every argument, the
output location and a first ``reset`` of the env are checked before any episode
runs; SB3 model files and RLlib checkpoints (pickles: loading one runs its code)
are loaded last.
``docs/evaluation.md`` documents the options, the metrics and the schema.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import datetime as _dt
import errno
import io
import json
import math
import os
import platform
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from baselines.metrics import (
    DEFLECTION_AFTER,
    episode_metrics,
    events_markdown,
    json_safe,
    metrics_document,
    scenario_info,
    summarize,
)
from baselines.policies import (
    BUILTIN_POLICIES,
    REFERENCE_FRAME_SKIP,
    REFERENCE_POLICIES,
    PolicyError,
    PolicySpec,
    acts_on_batches,
    check_policy,
    make_policy,
    native_frame_skip,
    one_prefix,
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
#: Default bound on the episodes per policy of one run (``--max-episodes`` raises it).
MAX_EPISODES = 10000
#: Exit status when stdout is a closed pipe (128 + SIGPIPE, what a shell reports for a
#: Unix tool killed by SIGPIPE).
EXIT_BROKEN_PIPE = 141
#: Default ``--batch``: episodes of one policy run together as copies of one vector env.
#: A recorded 20 s episode at 1 ms (6 agents) takes about 20 MB of recording buffers
#: while its chunk runs (plus 23 MB for its trajectory while it is measured), so a chunk
#: of 32 needs about 0.7 GB per worker process; larger batches gain little speed.
DEFAULT_BATCH = 32
#: ``--sampling`` modes.
SAMPLING_MODES = ("native", "common")
#: ``--backend`` choices (:mod:`baselines.ray_backend` for ``ray``).
BACKENDS = ("local", "ray")


class UsageError(Exception):
    """A bad argument: reported as one line on stderr, exit status 2."""


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP during a run: handled like Ctrl-C, exit 128 + signum."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)


# Signals arriving inside a critical section (creating or renaming the output folders,
# cleaning up) are held back and raised when it ends, so the folders stay consistent.
_CRITICAL = 0
_PENDING: int | None = None


def _on_signal(signum: int, frame: Any) -> None:
    global _PENDING
    if _CRITICAL:
        if _PENDING is None:
            _PENDING = signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def _critical() -> Any:
    """Hold back the signals handled by :func:`_handle_signals` until the block ends."""
    global _CRITICAL, _PENDING
    _CRITICAL += 1
    try:
        yield
    finally:
        _CRITICAL -= 1
        if _CRITICAL == 0 and _PENDING is not None:
            signum, _PENDING = _PENDING, None
            raise Interrupted(signum)


@contextlib.contextmanager
def _handle_signals() -> Any:
    """SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` (main thread only).

    A signal that is ignored when we start (``nohup``, a background job) stays ignored;
    the previous handlers are restored at the end.
    """
    global _PENDING
    installed: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGINT", "SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            if sig is None:
                continue
            try:
                if signal.getsignal(sig) == signal.SIG_IGN:
                    continue
                installed[sig] = signal.signal(sig, _on_signal)
            except (ValueError, OSError):  # pragma: no cover - not settable here
                continue
    _PENDING = None
    try:
        yield
    finally:
        for sig, old in installed.items():
            signal.signal(sig, signal.SIG_DFL if old is None else old)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise :class:`UsageError` (one line, no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(" ".join(str(message).split()) + f" (see {self.prog} --help)")

    def print_help(self, file: Any = None) -> None:
        """As argparse's, but a closed stdout raises (argparse would swallow the error)
        and every byte's write is checked (:func:`_write_all`)."""
        if file is not None and file is not sys.stdout:
            file.write(self.format_help())
            file.flush()
            return
        try:
            _write_all(self.format_help())
            sys.stdout.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutError(exc) from None


class _StdoutError(Exception):
    """Writing to stdout failed (not a closed pipe): one line, exit status 1."""

    def __init__(self, exc: OSError) -> None:
        super().__init__(f"cannot write to stdout: {exc.strerror or exc}")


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


def _seeds(text: str) -> tuple[range, ...]:
    """``0,1,5-9`` as ranges: a huge range is counted (:func:`_n_seeds`), never listed."""
    ranges: list[range] = []
    for part in text.replace(" ", "").split(","):
        a, dash, b = part.partition("-")
        try:
            lo = int(a)  # a leading '-' leaves a = '': negative seeds are refused
            hi = int(b) if dash else lo
            if lo < 0 or hi < lo:
                raise ValueError
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected integers >= 0 or ranges like 0,1,5-9, got {text!r}"
            ) from None
        ranges.append(range(lo, hi + 1))
    return tuple(ranges)


def _n_seeds(ranges: Sequence[range]) -> int:
    return sum(r.stop - r.start for r in ranges)  # not len(): it overflows past sys.maxsize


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
        "--frame-skip",
        type=_int_at_least(1),
        metavar="K",
        help="physics steps per env step (1); with --sampling native, the sampling of the "
        "policies that have none of their own (zero, random, module:callable)",
    )
    g.add_argument(
        "--sampling",
        choices=SAMPLING_MODES,
        default=None,
        help="native: each policy at the sampling it was designed or trained for (the "
        "reference controllers every physics step, frame_skip 1; an SB3 model its "
        "training frame_skip), on the same physics dt; common: one frame_skip for every "
        "policy (--frame-skip K, else the models' config.json value, else 1). Default: "
        "native, or common when --frame-skip is given",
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
        type=_int_at_least(0),
        default=None,
        metavar="S",
        help="first seed, an integer >= 0 (0); episodes use S, S+1, ...",
    )
    g.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write the results into DIR (replaced atomically on success; a symbolic "
        "link is refused: give the folder it points to)",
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
        help="run the chunks of episodes (--batch) in N worker processes (1); the results "
        "do not depend on N",
    )
    g.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="where the chunks run: 'local' (this machine, --jobs processes) or 'ray' "
        "(one Ray task per chunk, the same results; needs Ray: pip install -e '.[ray]')",
    )
    g.add_argument(
        "--address",
        metavar="ADDR",
        help="--backend ray: the Ray cluster to connect to (ray start --head prints it; "
        "'auto' finds a local one); without it a local Ray is started",
    )
    g.add_argument(
        "--batch",
        type=_int_at_least(1),
        default=DEFAULT_BATCH,
        metavar="B",
        help=f"run up to B seeds of a policy together as the copies of one vector env "
        f"(default {DEFAULT_BATCH}; about 20 MB per copy for a 20 s episode at 1 ms); the "
        "seeds are cut into chunks of B in order, recorded in metrics.json. Policies "
        "that only take one network, and --batch 1, run one episode at a time",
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
        epilog=f"Policies: {policy_names_help()}. Exit status: 0 on success, 2 on a bad "
        "argument (checked before any episode runs), 1 when a policy or the simulation "
        "fails, 128+N on signal N (SIGINT 130, SIGTERM 143, SIGHUP 129; nothing is left "
        "behind), 141 when stdout is a closed pipe.",
    )
    p.add_argument(
        "--policy",
        "-p",
        action="append",
        default=[],
        metavar="NAME",
        help="a policy to run (repeat for several): " + policy_names_help() + ". "
        "SECURITY: an sb3: model file holds pickles and loading it runs any code it "
        "carries, and so does an rllib: checkpoint; evaluate only models you trust (they "
        "are loaded after every other argument has been checked, and only from the path "
        "you name)",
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
        help="explicit seeds >= 0, e.g. 0,1,5-9 (instead of --seed/--episodes)",
    )
    p.add_argument(
        "--max-episodes",
        type=_int_at_least(1),
        default=MAX_EPISODES,
        metavar="N",
        help=f"refuse a run of more than N episodes per policy ({MAX_EPISODES})",
    )
    p.add_argument(
        "--deflection-after",
        type=_nonneg_float,
        default=DEFLECTION_AFTER,
        metavar="SECONDS",
        help=f"T0 of the metric max_deflection_after_t0, the largest |y| over t >= T0 "
        f"({DEFLECTION_AFTER:g})",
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
    sampling: str = "native"
    batch: int = DEFAULT_BATCH
    deflection_after: float = DEFLECTION_AFTER
    #: per policy: the sampling block of metrics.json (its env kwargs included)
    policy_sampling: list[dict[str, Any]] = field(default_factory=list)
    #: per policy: whether it acts on a batch
    batched: list[bool] = field(default_factory=list)
    #: Table 1's env kwargs (the reference controllers' sampling) and scenario block
    table1_env_kwargs: dict[str, Any] = field(default_factory=dict)
    table1_scenario: dict[str, Any] = field(default_factory=dict)
    #: ``--backend`` and ``--address``
    backend: str = "local"
    address: str | None = None

    def policy_env_kwargs(self, k: int) -> dict[str, Any]:
        """The env kwargs of policy ``k``'s episodes."""
        if not self.policy_sampling:
            return dict(self.env_kwargs)
        return dict(self.policy_sampling[k]["env_kwargs"])


def _explicit_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in _SCENARIO_DESTS if getattr(args, k, None) is not None}


def _merge_env_kwargs(
    explicit: Mapping[str, Any], policies: Sequence[PolicySpec], sampling: str = "common"
) -> tuple[dict[str, Any], list[str]]:
    """Defaults < the SB3 models' config.json env_kwargs < explicit options.

    With ``sampling="native"`` a model's ``frame_skip`` is its own sampling
    (:func:`_sampling`), not a kwarg of the run.
    """
    kwargs = dict(EVAL_DEFAULTS)
    notes: list[str] = []
    from_model: dict[str, tuple[Any, str]] = {}
    for sp in policies:
        for key, val in _model_kwargs(sp, sampling).items():
            if sampling == "native" and key == "frame_skip":
                continue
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
            if sampling == "native" and key == "frame_skip":
                continue
            if key in explicit and explicit[key] != val:
                notes.append(
                    f"{sp.spec}: trained with {key}={val!r}, evaluated with {explicit[key]!r}"
                )
        if sp.model_env_kwargs is None:  # no config.json: what it was trained with is unknown
            continue
        for key, val in explicit.items():  # an option the run left at the env's default
            if key in sp.model_env_kwargs or key in ("horizon", "max_cycles"):
                continue
            if sampling == "native" and key == "frame_skip":
                continue
            default = _ENV_DEFAULTS.get(key, val)
            if val != default:
                notes.append(
                    f"{sp.spec}: trained with {key}={default!r} (the env's default), "
                    f"evaluated with {val!r}"
                )
    if "horizon" in explicit or "max_cycles" in explicit:
        kwargs.pop("horizon", None)
        kwargs.pop("max_cycles", None)
    kwargs.update(explicit)
    if "horizon" in kwargs and "max_cycles" in kwargs:
        raise UsageError("give --horizon or --max-cycles, not both")
    return kwargs, notes


def _env_defaults() -> dict[str, Any]:
    import inspect

    from flexmas_env.config import make_config

    params = inspect.signature(make_config).parameters
    return {k: p.default for k, p in params.items() if p.default is not inspect.Parameter.empty}


#: The env's defaults (``flexmas_env.config.make_config``): what a run that did not set
#: an option was trained with.
_ENV_DEFAULTS = _env_defaults()


def _model_kwargs(sp: PolicySpec, sampling: str) -> dict[str, Any]:
    """A model's config.json env_kwargs as the run takes them.

    With native sampling the model's ``frame_skip`` is its own, not the run's: a
    ``max_cycles`` (steps at that frame_skip) becomes the horizon it means in seconds.
    """
    kw = dict(sp.model_env_kwargs or {})
    if sampling == "native" and "max_cycles" in kw and "horizon" not in kw:
        try:
            fs = int(kw.get("frame_skip", 1))
            kw["horizon"] = int(kw.pop("max_cycles")) * float(kw.get("dt", 1e-3)) * fs
        except (TypeError, ValueError):
            pass  # left as it is: the env names the bad value
    return kw


def _make_env(env_kwargs: Mapping[str, Any]) -> Any:
    import flexmas_env

    return flexmas_env.parallel_env(**env_kwargs)


def _sample_text(sample_time: float) -> str:
    """``1 ms`` / ``10 ms`` / ``0.5 s``: a sample time for people."""
    if sample_time < 1.0:
        return f"{sample_time * 1e3:g} ms"
    return f"{sample_time:g} s"


def _sampled_kwargs(
    env_kwargs: Mapping[str, Any], frame_skip: int, run_frame_skip: int, dt: float
) -> dict[str, Any]:
    """``env_kwargs`` at ``frame_skip``, the same horizon in seconds.

    ``--max-cycles N`` counts steps at the run's frame_skip: at another frame_skip it
    becomes the horizon ``N * dt * run_frame_skip`` (seconds).
    """
    out = dict(env_kwargs)
    if frame_skip == run_frame_skip:
        return out
    if frame_skip == 1:
        out.pop("frame_skip", None)  # the env's default
    else:
        out["frame_skip"] = int(frame_skip)
    if "max_cycles" in out:
        out["horizon"] = int(out.pop("max_cycles")) * dt * run_frame_skip
    return out


def _sampling(
    mode: str,
    explicit: Mapping[str, Any],
    env_kwargs: Mapping[str, Any],
    specs: Sequence[PolicySpec],
    dt: float,
) -> tuple[list[tuple[int, int | None, str, dict[str, Any]]], list[str]]:
    """Each policy's frame_skip, native frame_skip, reason (text) and env kwargs; notes."""
    run_fs = int(env_kwargs.get("frame_skip", 1))
    if "frame_skip" in explicit:
        common_why = f"--frame-skip {run_fs}"
    elif any("frame_skip" in (sp.model_env_kwargs or {}) for sp in specs) and mode == "common":
        common_why = "the models' config.json"
    else:
        common_why = "the env's default"
    out = []
    notes: list[str] = []
    for sp in specs:
        nat = native_frame_skip(sp)
        if mode == "common":
            fs = run_fs
            why = f"common (--sampling common): frame_skip {fs} from {common_why}"
            if nat is not None and nat != fs:
                notes.append(
                    f"{sp.spec} runs at frame_skip {fs} ({_sample_text(fs * dt)}), not at its "
                    f"{'design' if sp.kind == 'builtin' else 'training'} sampling {nat} "
                    f"({_sample_text(nat * dt)}): --sampling common"
                )
        elif nat is not None:
            fs = nat
            why = (
                "native: the reference controller's design rate, every physics step"
                if sp.kind == "builtin"
                else "native: the model's training frame_skip (config.json)"
            )
        else:
            fs = run_fs
            if sp.kind == "sb3":
                why = (
                    f"the run's frame_skip ({common_why}): the model has no config.json, "
                    "so its training sampling is unknown"
                )
            else:
                why = f"the run's frame_skip ({common_why}): no sampling of its own"
        out.append((fs, nat, why, _sampled_kwargs(env_kwargs, fs, run_fs, dt)))
    if mode == "native" and len({o[0] for o in out}) > 1:
        shown = ", ".join(
            f"{sp.spec} frame_skip {o[0]} ({_sample_text(o[0] * dt)})"
            for sp, o in zip(specs, out, strict=True)
        )
        notes.append(
            f"each policy runs at its own sampling (--sampling native; --sampling common "
            f"forces one): {shown}"
        )
    if mode == "native" and "frame_skip" in explicit:
        ignored = [sp.spec for sp, o in zip(specs, out, strict=True) if o[0] != run_fs]
        if ignored:
            notes.append(
                f"--frame-skip {run_fs} does not apply to {', '.join(ignored)} "
                "(--sampling native: they run at their own sampling)"
            )
    return out, notes


def _option_text(key: str, val: Any) -> str:
    opt = "--" + key.replace("_", "-")
    if isinstance(val, bool):
        return opt if val else opt.replace("--", "--no-", 1)
    return f"{opt} {val!r}"


#: env kwargs that shape the initial state (named when the first reset fails).
_INITIAL_STATE_KWARGS = ("init_angle", "init_deflection", "param_spread")


def _scenario_error(exc: BaseException, env_kwargs: Mapping[str, Any], when: str) -> UsageError:
    """One line naming the options the env's message names (or, for a failed reset,
    the options that shape the initial state)."""
    msg = " ".join(str(exc).split()) or type(exc).__name__
    named = [k for k in env_kwargs if re.search(rf"\b{re.escape(k)}\b", msg)]
    if not named and when:
        named = [k for k in _INITIAL_STATE_KWARGS if env_kwargs.get(k)]
    opts = ", ".join(_option_text(k, env_kwargs[k]) for k in named)
    return UsageError(f"bad scenario{f' ({opts})' if opts else ''}: {when}{msg}")


def _check_env(env_kwargs: Mapping[str, Any], first_seed: int) -> Any:
    """Build the env and reset it once with the first seed: what it refuses is a UsageError."""
    try:
        env = _make_env(env_kwargs)
    except (ValueError, TypeError, ArithmeticError) as exc:
        raise _scenario_error(exc, env_kwargs, "") from None
    try:
        env.reset(seed=first_seed)
    except (ValueError, TypeError, ArithmeticError) as exc:
        env.close()
        raise _scenario_error(
            exc, env_kwargs, f"the env refuses its first reset (seed {first_seed}): "
        ) from None
    return env


def _check_out(out: Path | None) -> None:
    """Refuse an ``--out`` we could not (or must not) replace, before any episode runs."""
    if out is None:
        return
    if out.is_symlink():
        raise UsageError(
            f"--out {out}: a symbolic link (to {os.readlink(out)}); give a real folder, "
            "e.g. the link's target (the output folder is replaced, never a link)"
        )
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    if out.is_dir():
        try:
            non_empty = any(out.iterdir())
        except OSError as exc:
            raise UsageError(f"--out {out}: cannot read it ({exc.strerror or exc})") from None
        if non_empty and not (out / MANIFEST).is_file():
            raise UsageError(
                f"--out {out}: a non-empty directory that is not a {PROG} output "
                f"(no {MANIFEST}); choose a new or empty directory"
            )
    anc = out.absolute().parent
    while not os.path.lexists(anc):
        anc = anc.parent
    if not anc.is_dir():
        raise UsageError(f"--out {out}: {anc} is not a directory")
    # the only sure test of writability: create (and remove) a folder where ours will go
    try:
        with _critical():
            probe = tempfile.mkdtemp(prefix=f".{out.name or 'out'}.probe-", dir=anc)
            os.rmdir(probe)
    except OSError as exc:
        raise UsageError(
            f"--out {out}: cannot create folders in {anc} ({exc.strerror or exc})"
        ) from None


def _check_backend(args: argparse.Namespace) -> None:
    """``--backend ray`` needs Ray (checked without importing it); ``--address`` needs it."""
    if args.address is not None and args.backend != "ray":
        raise UsageError("--address is the Ray cluster of --backend ray; add --backend ray")
    if args.address is not None and not args.address.strip():
        raise UsageError("--address: give the cluster's address, e.g. 10.0.0.1:6379 or auto")
    if args.backend == "ray":
        if args.jobs != 1:
            raise UsageError("--jobs is for --backend local; Ray runs one task per chunk")
        from baselines.ray_backend import MISSING, available

        if not available():
            raise UsageError(MISSING)


def _profile_every(args: argparse.Namespace, env: Any) -> int:
    if args.profile_every is not None:
        return int(args.profile_every)
    return max(1, math.ceil(int(env.max_cycles) / MAX_PROFILES))


def _seed_list(args: argparse.Namespace) -> list[int]:
    """The seeds of the main command, refused beyond ``--max-episodes`` before listing."""
    if args.seeds is not None and (args.seed is not None or args.episodes is not None):
        raise UsageError("give --seeds, or --seed and --episodes, not both")
    limit = int(args.max_episodes)
    if args.seeds is not None:
        n, what = _n_seeds(args.seeds), "--seeds"
    else:
        n, what = (args.episodes or 1), "--episodes"
    if n > limit:
        raise UsageError(
            f"{what}: {n} episodes per policy, more than --max-episodes {limit} allows "
            f"(give --max-episodes N to raise the bound)"
        )
    if args.seeds is not None:
        seeds = [s for r in args.seeds for s in r]
        seen: set[int] = set()
        for s in seeds:
            if s in seen:
                raise UsageError(
                    f"--seeds: seed {s} is given twice (its episode would count twice in "
                    "the metrics); give each seed once"
                )
            seen.add(s)
        return seeds
    first = 0 if args.seed is None else args.seed
    return list(range(first, first + n))


def configure(argv: Sequence[str]) -> Config:
    """Parse and validate the arguments of the main command or of ``table1``.

    Everything is checked before anything runs: the options, the seeds (at most
    ``--max-episodes``), the policies (without loading SB3 models), ``--out``,
    the env (built, and reset once with the first seed). The SB3 models are
    loaded last, once everything else has passed: loading one runs the code
    its pickles carry.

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
        seeds = _seed_list(args)
        if not args.policy:
            raise UsageError(f"give at least one --policy ({policy_names_help()})")
        try:
            specs = unique_labels([parse_policy(s) for s in args.policy])
        except PolicyError as exc:
            raise UsageError(str(exc)) from None
    _check_backend(args)
    _check_out(args.out)
    explicit = _explicit_kwargs(args)
    if "horizon" in explicit and "max_cycles" in explicit:
        raise UsageError("give --horizon or --max-cycles, not both")
    mode = args.sampling or ("common" if "frame_skip" in explicit else "native")
    env_kwargs, notes = _merge_env_kwargs(explicit, specs, mode)
    env = _check_env(env_kwargs, seeds[0])
    dt = float(env.dt)
    run_fs = int(env_kwargs.get("frame_skip", 1))
    per_policy, sampling_notes = _sampling(mode, explicit, env_kwargs, specs, dt)
    notes += sampling_notes
    t1_fs = REFERENCE_FRAME_SKIP if mode == "native" else run_fs
    t1_kwargs = _sampled_kwargs(env_kwargs, t1_fs, run_fs, dt)
    checked: dict[str, Any] = {json.dumps(json_safe(env_kwargs), sort_keys=True): env}
    envs: list[Any] = []
    try:
        for kw in [o[3] for o in per_policy] + ([t1_kwargs] if is_table1 or args.table1 else []):
            key = json.dumps(json_safe(kw), sort_keys=True)
            if key not in checked:
                checked[key] = _check_env(kw, seeds[0])
            envs.append(checked[key])
        policy_sampling = []
        for (fs, nat, why, kw), penv in zip(per_policy, envs, strict=False):
            policy_sampling.append(
                json_safe(
                    {
                        "frame_skip": fs,
                        "dt": dt,
                        "sample_time": float(penv.sample_time),
                        "n_steps": int(penv.max_cycles),
                        "horizon": float(penv.max_cycles * penv.sample_time),
                        "native_frame_skip": nat,
                        "source": why,
                        "env_kwargs": kw,
                    }
                )
            )
        t1_env = (
            checked[json.dumps(json_safe(t1_kwargs), sort_keys=True)]
            if (is_table1 or args.table1)
            else None
        )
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
            sampling=mode,
            batch=int(args.batch),
            deflection_after=float(getattr(args, "deflection_after", DEFLECTION_AFTER)),
            policy_sampling=policy_sampling,
            batched=[acts_on_batches(sp) for sp in specs],
            table1_env_kwargs=t1_kwargs,
            table1_scenario=scenario_info(t1_env, t1_kwargs) if t1_env is not None else {},
            backend=args.backend,
            address=args.address,
        )
        if cfg.backend == "local":  # a Ray cluster's memory is not this machine's
            _check_memory(cfg)
        # Last, once every other argument has passed: loading an SB3 model runs its pickles.
        for sp, penv in zip(specs, envs, strict=False):
            try:
                check_policy(sp, penv)
            except PolicyError as exc:
                raise UsageError(str(exc)) from None
    finally:
        for e in checked.values():
            e.close()
    return cfg


def _check_memory(cfg: Config) -> None:
    """Refuse a run whose largest chunk (times the ``--jobs`` running at once) cannot fit
    in the available memory (:func:`flexmas_env.memory.check_memory`), before any work."""
    from flexmas_env.memory import check_memory, estimate_memory

    tasks, _ = _plan(cfg)
    worst = None
    for t in tasks:
        copies = len(t.seeds) if (t.batched and len(t.seeds) > 1) else 1
        est = estimate_memory(t.env_kwargs, copies, recorded_copies=copies)
        if worst is None or est.total > worst[0].total:
            worst = (est, t)
    if worst is None:
        return
    est, task = worst
    at_once = min(cfg.jobs, len(tasks))
    try:
        check_memory(est.times(at_once, "--jobs"))
    except ValueError as exc:
        raise UsageError(f"{task.title}: {exc}") from None


# --------------------------------------------------------------------------------------
# running episodes
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """A chunk of episodes: a policy (a spec, or a (variant, trigger) of Table 1) on seeds.

    ``seeds`` are run as the copies of one vector env when ``batched`` and there are
    several, else one at a time on ``parallel_env`` (a fresh policy per episode).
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


class TasksFailed(RuntimeError):
    """Every task of a ``--backend ray`` run that mattered failed: nothing to write."""

    def __init__(self, failures: Sequence[Any], written: bool = False) -> None:
        super().__init__("; ".join(f.message for f in failures))
        self.failures = list(failures)
        self.written = written


def _schema_kind(kind: str) -> str:
    """The ``kind`` of metrics.json: ``rllib`` where the schema knows it, else ``module``
    (an RLlib checkpoint is then told apart by its ``model.framework``)."""
    from baselines.schema import METRICS_SCHEMA

    enum = METRICS_SCHEMA["$defs"]["policy"]["properties"]["kind"]["enum"]
    return kind if kind in enum else "module"


def _build_policy(task: Task, env: Any) -> Any:
    if task.spec is not None:
        return make_policy(task.spec, env)  # PolicyError naming it if the factory fails
    from flexmas_env.reference.controller import PaperETCController

    variant, trigger = task.controller  # type: ignore[misc]
    return PaperETCController(env, trigger=trigger, variant=variant)


def _episodes(task: Task, env: Any) -> Any:
    """Yield ``(copy, trajectory)`` of the chunk, and the mode first."""
    from flexmas_env.rollout import is_batched_policy, rollout, rollout_batch_iter

    policy = _build_policy(task, env)
    if task.batched and len(task.seeds) > 1 and is_batched_policy(policy):
        import flexmas_env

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
    env = _make_env(task.env_kwargs)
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
                    from baselines.table1 import table1_cell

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


def _run_marked(task: Task, marks: str) -> TaskResult:
    """:func:`run_task` in a worker, leaving ``marks/<pid>`` (the task's title) while it
    runs: if the worker dies, the parent names what it was running."""
    mark = Path(marks) / str(os.getpid())
    with contextlib.suppress(OSError):
        mark.write_text(task.title, encoding="utf-8")
    try:
        return run_task(task)
    finally:
        with contextlib.suppress(OSError):
            mark.unlink()


def _dead_worker(workers: Mapping[int, Any], marks: str) -> str:
    """One line on a worker that died (killed, out of memory, ``os._exit``): the chunk it
    ran (policy and seeds) and how it ended."""
    died: list[tuple[str, str]] = []
    for pid, proc in workers.items():
        with contextlib.suppress(Exception):
            proc.join(timeout=5)
        code = getattr(proc, "exitcode", None)
        try:
            title = (Path(marks) / str(pid)).read_text(encoding="utf-8")
        except OSError:
            continue  # idle, or done: not what was lost
        if code is None or code == 0:
            continue
        if code < 0:
            try:
                how = f"killed by {signal.Signals(-code).name}"
            except ValueError:
                how = f"killed by signal {-code}"
        else:
            how = f"exit status {code}"
        died.append((title, how))
    # the pool terminates the other workers (SIGTERM) once one has died: name the first
    first = [d for d in died if d[1] != "killed by SIGTERM"] or died
    if not first:
        return "a --jobs worker process died (it was not running a chunk)"
    shown = "; ".join(f"{title}: its worker process died ({how})" for title, how in first)
    return f"{shown} (a worker killed by the system may have run out of memory)"


def run_tasks(tasks: Sequence[Task], jobs: int, quiet: bool) -> dict[tuple[Any, ...], TaskResult]:
    """Run every task (serially, or in ``jobs`` spawned worker processes) with a progress bar
    over the episodes (a chunk's episodes count when the chunk is done)."""
    results: dict[tuple[Any, ...], TaskResult] = {}
    if not tasks:
        return results
    bar = _progress(sum(len(t.seeds) for t in tasks), quiet, "episodes")
    try:
        if jobs <= 1 or len(tasks) == 1:
            for task in tasks:
                bar.set_postfix_str(task.title, refresh=True)
                results[task.key] = run_task(task)
                bar.update(len(task.seeds))
        else:
            import concurrent.futures as cf
            import multiprocessing as mp

            ctx = mp.get_context("spawn")
            before = set(mp.active_children())
            marks = tempfile.mkdtemp(prefix=f".{PROG}-workers-")
            workers: dict[int, Any] = {}
            try:
                with cf.ProcessPoolExecutor(
                    max_workers=min(jobs, len(tasks)), mp_context=ctx
                ) as ex:
                    try:
                        futures: dict[Any, Task] = {}
                        for t in tasks:  # inside the try: a signal may come while submitting
                            futures[ex.submit(_run_marked, t, marks)] = t
                            workers.update(getattr(ex, "_processes", None) or {})
                        for fut in cf.as_completed(futures):
                            res = fut.result()
                            results[res.key] = res
                            bar.set_postfix_str(futures[fut].title, refresh=False)
                            bar.update(len(futures[fut].seeds))
                    except BaseException as exc:
                        if isinstance(exc, KeyboardInterrupt):
                            # SIGTERM reaches this process only: stop the workers now rather
                            # than wait for their episodes (they write into the tmp folder)
                            for proc in set(mp.active_children()) - before:
                                proc.terminate()
                        ex.shutdown(wait=True, cancel_futures=True)
                        if isinstance(exc, cf.process.BrokenProcessPool):
                            raise PolicyRuntimeError(_dead_worker(workers, marks)) from None
                        raise
            finally:
                shutil.rmtree(marks, ignore_errors=True)
    finally:
        bar.close()
    return results


# --------------------------------------------------------------------------------------
# atomic output
# --------------------------------------------------------------------------------------


class AtomicOutputDir:
    """Write into a temporary sibling of ``target``; rename it into place on success.

    On success an existing ``target`` is replaced (renamed aside, then removed);
    on any exception (``KeyboardInterrupt`` and the signals of ``flexmas-eval``
    included) the temporary folder and any parent folders this created are
    removed and ``target`` is untouched. A ``target`` that is a symbolic link is
    refused (``ValueError``): replacing it would replace the link, not its folder.
    Creating, renaming and removing the folders are critical sections: a signal
    handled by ``flexmas-eval`` is raised only when they are done.

    Parameters
    ----------
    target : Path
        The output folder.
    """

    def __init__(self, target: Path) -> None:
        self.target = Path(target)
        self.tmp: Path | None = None
        self.committed = False
        self._created: list[Path] = []  # deepest first

    def _refuse_link(self, target: Path) -> None:
        if target.is_symlink():
            raise ValueError(f"{self.target}: a symbolic link; give the folder it points to")

    def __enter__(self) -> Path:
        target = self.target.absolute()
        self._refuse_link(target)
        try:
            with _critical():
                parent = target.parent
                missing = []
                p = parent
                while not os.path.lexists(p):
                    missing.append(p)
                    p = p.parent
                for d in reversed(missing):  # shallowest first
                    try:
                        d.mkdir()
                    except FileExistsError:  # made by someone else meanwhile: not ours
                        continue
                    self._created.insert(0, d)
                tmp = parent / f".{target.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
                tmp.mkdir()
                self.tmp = tmp
        except BaseException:
            self._cleanup()
            raise
        return self.tmp

    def _cleanup(self) -> None:
        with _critical():
            if self.tmp is not None:
                shutil.rmtree(self.tmp, ignore_errors=True)
                self.tmp = None
            for p in self._created:
                try:
                    p.rmdir()
                except OSError:
                    break
            self._created = []

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool:
        if exc_type is not None:
            self._cleanup()
            return False
        assert self.tmp is not None
        target = self.target.absolute()
        try:
            with _critical():
                self._refuse_link(target)  # made a link while we ran
                old = None
                try:
                    if os.path.lexists(target):
                        old = target.parent / (
                            f".{target.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
                        )
                        os.rename(target, old)
                    os.rename(self.tmp, target)
                except BaseException:
                    if old is not None and not os.path.lexists(target):
                        os.rename(old, target)
                    raise
                self.committed = True
                self.tmp = None
                self._created = []
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            if not self.committed:
                self._cleanup()
            raise
        return False


# --------------------------------------------------------------------------------------
# reports
# --------------------------------------------------------------------------------------

#: (field, label, unit, factor, source): the rows of the comparison table. ``source`` is
#: 'summary' (mean over episodes of the aggregate), 'episode' (mean of an episode field),
#: 'sampling' (the policy's sample time) or 'summary_max' (the largest over episodes).
_ROWS: tuple[tuple[str, str, str, float, str], ...] = (
    ("sample_time", "sampling (env step)", "ms", 1e3, "sampling"),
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
    ("max_deflection_after_t0", "max |y| after T0 (worst agent and seed)", "m", 1.0, "summary_max"),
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
    if source == "sampling":
        smp = pol["sampling"]
        return f"{_fmt(smp['sample_time'] * fac)} (frame_skip {smp['frame_skip']})"
    if source == "episode":
        vals = [ep[key] for ep in pol["episodes"]]
        return _fmt(sum(vals) / len(vals) * fac, key)
    st = pol["summary"][key]
    n_ep = len(pol["episodes"])
    if source == "summary_max":
        if st["max"] is None:
            return _fmt(None, key)
        txt = _fmt(st["max"] * fac, key)
        return txt + (f" (n={st['n']})" if st["n"] < n_ep else "")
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
    ("max_deflection_after_t0", "max abs y after T0 [m]", 1.0),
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


def _sampling_paragraph(doc: Mapping[str, Any]) -> str:
    """Each policy's sampling and batch layout, in one paragraph."""
    ev = doc["evaluation"]
    mode = (
        "each policy at the sampling it was designed or trained for"
        if ev["sampling"] == "native"
        else "one sampling for every policy"
    )
    parts = []
    for p in doc["policies"]:
        smp, ex = p["sampling"], p["execution"]
        how = (
            f"batched in chunks of {ex['chunks'][0]}"
            + (
                f" (last {ex['chunks'][-1]})"
                if len(ex["chunks"]) > 1 and ex["chunks"][-1] != ex["chunks"][0]
                else ""
            )
            if ex["mode"] == "batched"
            else "one episode at a time"
        )
        parts.append(
            f"`{p['name']}` every {_sample_text(smp['sample_time'])} (frame_skip "
            f"{smp['frame_skip']}, {smp['n_steps']} steps; {smp['source']}; {how})"
        )
    return (
        f"Sampling: {ev['sampling']} ({mode}), physics dt "
        f"{_sample_text(doc['policies'][0]['sampling']['dt'])}: " + "; ".join(parts) + "."
    )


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
        f"Scenario: {sc['n_agents']} agents, horizon {sc['horizon']:g} s, "
        f"theta_d = {sc['theta_d']:g} rad; env kwargs: {kw}. "
        f"Seeds: {doc['seeds']} ({n_ep} episode{'s' if n_ep > 1 else ''} per policy).",
        "",
        f"Command: `{' '.join(doc['generator']['argv'])}`.",
        "",
        _sampling_paragraph(doc),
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
        + " (max |y| after T0: the largest over the agents and episodes). Settling: the "
        "first time after which |theta_i - a_i theta_d| stays within 5 % (2 %) of "
        "|theta_d| to the end of the episode; 'never' if it is outside at the end. "
        f"T0 = {doc['evaluation']['deflection_after']:g} s (--deflection-after).",
        "",
        _markdown_table(head, rows, n_left=2),
        "",
        "## Events per agent and input",
        "",
        "Summed over the episodes; a silent input is an (agent, input, episode) with at "
        "most one event (the first sample's): an input the policy switched off.",
        "",
        events_markdown(doc["policies"]),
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
            f"{pol['description']}; sampled every "
            f"{_sample_text(pol['sampling']['sample_time'])}. Episode {end}.",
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
    w.writerow(["policy", "seed", "agent", "sample_time", "n_steps", "terminated", *AGENT_FIELDS])
    for pol in doc["policies"]:
        st = pol["sampling"]["sample_time"]
        for ep in pol["episodes"]:
            rows = [*ep["agents"].items(), ("aggregate", ep["aggregate"])]
            for agent, row in rows:
                w.writerow(
                    [pol["name"], ep["seed"], agent, st, ep["n_steps"], ep["terminated"]]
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


def _timing_note(cfg: Config, timing: Mapping[str, Any]) -> None:
    """The wall times on stderr (they are not in metrics.json, which is reproducible)."""
    parts = []
    for p in timing["policies"]:
        how = (
            f"batched in chunks of up to {max(p['chunks'])}"
            if p["mode"] == "batched"
            else "one at a time"
        )
        n = p["episodes"]
        parts.append(f"{p['name']} {p['wall_time']:.1f} s ({n} seed{'s' * (n != 1)}, {how})")
    if "table1_wall_time" in timing:
        parts.append(f"table1 {timing['table1_wall_time']:.1f} s (its runs added up)")
    _note(cfg, f"wall time {timing['wall_time']:.1f} s: " + "; ".join(parts))


def chunks(seeds: Sequence[int], batch: int) -> list[tuple[int, ...]]:
    """The seeds cut into consecutive chunks of ``batch`` (the last may be shorter)."""
    return [tuple(seeds[i : i + batch]) for i in range(0, len(seeds), batch)]


def _sampling_label(cfg: Config, k: int) -> str:
    st = cfg.policy_sampling[k]
    return f"{cfg.policies[k].spec}, sampled every {_sample_text(st['sample_time'])}"


def _plan(
    cfg: Config, figures_dir: Path | None = None
) -> tuple[list[Task], dict[tuple[str, str], tuple[Any, ...]]]:
    """The tasks (chunks) of a run, and for each Table 1 entry the key of the task it reads.

    A policy that acts on a batch gets chunks of ``cfg.batch`` seeds, in order; any
    other one chunk per seed (so ``--jobs`` spreads its episodes). The chunk holding
    a policy's first seed draws its figures into ``figures_dir`` (if given) and, when
    the policy is one of Table 1's on Table 1's sampling, gives Table 1 its cell.
    """
    from baselines.table1 import TABLE1_TRIGGERS, policy_for, table1_tasks

    tasks: list[Task] = []
    first = cfg.seeds[0]
    table_src: dict[tuple[str, str], tuple[Any, ...]] = {}
    reuse: dict[str, tuple[Any, ...]] = {}
    for k, sp in enumerate(cfg.policies):
        batched = bool(cfg.batched[k]) if cfg.batched else False
        env_kwargs = cfg.policy_env_kwargs(k)
        in_table = (
            cfg.table1
            and sp.kind == "builtin"
            and sp.spec not in reuse
            and sp.spec in REFERENCE_POLICIES
            and REFERENCE_POLICIES[sp.spec][0] in TABLE1_TRIGGERS
            and env_kwargs == cfg.table1_env_kwargs
        )
        parts = chunks(cfg.seeds, cfg.batch if batched else 1)
        for c, part in enumerate(parts):
            key = ("policy", k, c)
            if in_table and c == 0:
                reuse[sp.spec] = key
            tasks.append(
                Task(
                    key,
                    part,
                    env_kwargs,
                    cfg.profile_every,
                    spec=sp,
                    figures_dir=str(figures_dir) if (c == 0 and figures_dir) else None,
                    figures_name=_sampling_label(cfg, k) if cfg.policy_sampling else None,
                    want_table1=bool(in_table and c == 0),
                    batched=batched,
                    chunk=c,
                    deflection_after=cfg.deflection_after,
                )
            )
    if cfg.table1:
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
                    (first,),
                    cfg.table1_env_kwargs or cfg.env_kwargs,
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
    try:
        with out_ctx as tmp:
            res = _execute(cfg, tmp, t0)
    except KeyboardInterrupt as exc:  # a signal after the output was renamed into place
        exc.committed = bool(getattr(out_ctx, "committed", False))  # type: ignore[attr-defined]
        raise
    return res


def _execute(cfg: Config, tmp: Path | None, t0: float) -> dict[str, Any]:
    figures = cfg.figures and tmp is not None
    tasks, table_src = _plan(cfg, tmp if figures else None)
    failures: list[Any] = []
    if cfg.backend == "ray":
        from baselines.ray_backend import run_tasks_ray

        results, failures = run_tasks_ray(tasks, cfg.quiet, cfg.address)
    else:
        results = run_tasks(tasks, cfg.jobs, cfg.quiet)
    generated_at = _now()
    # A failed task (Ray only: locally the first failure stops the run) takes its policy
    # out of the results (a policy is measured on all its seeds or not at all), and
    # Table 1 if one of its cells is lost; what remains is written, the status is 1.
    failed_policies = {f.task.key[1] for f in failures if f.task.key[0] == "policy"}
    failed_keys = {f.task.key for f in failures}
    table1_failed = cfg.table1 and any(
        key in failed_keys or (key[0] == "policy" and key[1] in failed_policies)
        for key in table_src.values()
    )
    kept = [k for k in range(len(cfg.policies)) if k not in failed_policies]
    if failures and not kept and (not cfg.table1 or table1_failed):
        raise TasksFailed(failures, written=False)
    failure_notes = [f"not measured: {f.message}" for f in failures]
    if table1_failed:
        failure_notes.append("Table 1 not written: one of its runs failed")

    table1_doc = table1_md = None
    if cfg.table1 and not table1_failed:
        from baselines.table1 import table1_document, table1_markdown

        cells = {vt: results[key].table1_cell for vt, key in table_src.items()}
        table1_doc = table1_document(
            cells,  # type: ignore[arg-type]
            scenario=cfg.table1_scenario or cfg.scenario,
            seed=cfg.seeds[0],
        )
        table1_md = table1_markdown(table1_doc)

    policies_out: list[dict[str, Any]] = []
    all_figures: list[str] = []
    timing: dict[str, Any] = {"policies": []}
    by_policy: dict[int, list[TaskResult]] = {}
    for task in tasks:
        if task.key[0] == "policy" and task.key[1] not in failed_policies:
            by_policy.setdefault(task.key[1], []).append(results[task.key])
    for k, sp in enumerate(cfg.policies):
        if k in failed_policies:
            continue
        res_k = by_policy[k]  # in chunk order
        eps = [m for r in res_k for m in r.metrics]
        figs_k = list(res_k[0].figures)
        all_figures += figs_k
        mode = "batched" if any(r.mode == "batched" for r in res_k) else "single"
        execution = {
            "mode": mode,
            "batch_size": cfg.batch if cfg.batched and cfg.batched[k] else 1,
            "chunks": [len(r.metrics) for r in res_k] if mode == "batched" else [1] * len(eps),
        }
        if mode == "single":  # one episode per chunk
            for c, ep in enumerate(eps):
                ep["batch"] = {"chunk": c, "copy": 0, "size": 1}  # type: ignore[index]
        policies_out.append(
            {
                "name": sp.spec,
                "label": sp.label,
                "kind": _schema_kind(sp.kind),
                "description": sp.description,
                "model": sp.model_info(),
                "sampling": cfg.policy_sampling[k],
                "execution": execution,
                "episodes": eps,
                "summary": summarize(eps),  # type: ignore[arg-type]
                "figures": figs_k,
            }
        )
        timing["policies"].append(
            {
                "name": sp.spec,
                "wall_time": sum(r.wall_time for r in res_k),
                "episodes": len(eps),
                "mode": mode,
                "chunks": execution["chunks"],
            }
        )
    t1_time = sum(
        results[key].wall_time
        for key in set(table_src.values())
        if key[0] == "table1" and key in results
    )
    timing["backend"] = cfg.backend
    if cfg.backend == "ray":
        timing["ray_address"] = cfg.address
        timing["ray_tasks"] = len(tasks)
    if failures:
        timing["failed"] = [f.message for f in failures]
    if cfg.table1:
        timing["table1_wall_time"] = t1_time
    metrics_doc = None
    if policies_out:
        metrics_doc = metrics_document(
            scenario=cfg.scenario,
            seeds=cfg.seeds,
            policies=policies_out,
            generator=_generator(cfg.argv),
            evaluation={
                "sampling": cfg.sampling,
                "batch_size": cfg.batch,
                "deflection_after": cfg.deflection_after,
            },
        )
    timing["wall_time"] = time.perf_counter() - t0
    _timing_note(cfg, timing)
    summary_md = None
    files: list[str] = []
    notes = [*cfg.notes, *failure_notes]
    if tmp is None:
        if metrics_doc is not None:
            summary_md = summary_markdown(metrics_doc, table1_md, [], notes)
        return {
            "metrics": metrics_doc,
            "table1": table1_doc,
            "files": files,
            "summary_md": summary_md,
            "table1_md": table1_md,
            "failures": failures,
        }

    if metrics_doc is not None:
        if figures:
            from baselines import figures as figs

            figs.summary_figure(
                [
                    {**p, "name": f"{p['name']} ({_sample_text(p['sampling']['sample_time'])})"}
                    for p in metrics_doc["policies"]
                ],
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
        summary_md = summary_markdown(metrics_doc, table1_md, all_figures, notes)
        (tmp / "summary.md").write_text(summary_md)
    files = sorted([*(p.name for p in tmp.iterdir()), MANIFEST])
    timing["wall_time"] = time.perf_counter() - t0
    _write_json(
        tmp / MANIFEST,
        {
            "generator": _generator(cfg.argv),
            "generated_at": generated_at,
            "files": files,
            "timing": timing,
        },
    )
    return {
        "metrics": metrics_doc,
        "table1": table1_doc,
        "files": files,
        "summary_md": summary_md,
        "table1_md": table1_md,
        "failures": failures,
    }


def _stdout_text(cfg: Config, res: Mapping[str, Any]) -> str:
    doc, t1 = res["metrics"], res["table1"]
    if doc is None and t1 is None:  # every policy failed but Table 1 was not asked for
        return ""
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
        f"{'rllib:DIR'.ljust(w)}  an RLlib PPO run (flexmas-train --backend rllib) or its "
        "checkpoint"
    )
    lines.append(
        f"{'module:callable'.ljust(w)}  callable(env) -> policy, e.g. "
        "flexmas_env.reference.controller:PaperETCController"
    )
    return "\n".join(lines) + "\n"


def _silence_stdout() -> None:
    """Point stdout at devnull (the Python docs' recipe for a closed pipe)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _write_all(text: str) -> None:
    """Write ``text`` to stdout, every byte: the count of each write is checked.

    An unbuffered stdout (``PYTHONUNBUFFERED=1``, ``python -u``) writes through to the
    raw file, whose ``write`` may be short (a pipe whose reader went away) without
    raising: the rest is written again, so the closed pipe shows as ``EPIPE``.
    """
    out = sys.stdout
    buf = getattr(out, "buffer", None)
    if buf is None:  # a text stream without bytes below (e.g. io.StringIO)
        out.write(text)
        return
    out.flush()
    data = memoryview(text.encode(getattr(out, "encoding", None) or "utf-8"))
    while data:
        n = buf.write(data)
        if not n:  # nothing taken (a raw write of 0 bytes, or None: it would block)
            raise BrokenPipeError(errno.EPIPE, "stdout took no bytes")
        data = data[n:]
    buf.flush()


def _write_stdout(text: str = "") -> int:
    """Write and flush stdout; a closed pipe gives :data:`EXIT_BROKEN_PIPE`, quietly;
    another write error (a full disk, ``> /dev/full``) one line and exit status 1."""
    try:
        if text:
            _write_all(text)
        sys.stdout.flush()
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        _silence_stdout()
        print(f"{PROG}: error: cannot write to stdout: {exc.strerror or exc}", file=sys.stderr)
        return 1
    return 0


def _interrupted(exc: KeyboardInterrupt, cfg: Config | None) -> int:
    signum = getattr(exc, "signum", None)
    what = "interrupted" if signum is None else f"interrupted by {signal.Signals(signum).name}"
    out = cfg.out if cfg is not None else None
    if getattr(exc, "committed", False):
        tail = f"; {out} was written"
    else:
        tail = "; nothing written" + (f" to {out}" if out else "")
    print(f"{PROG}: {what}{tail}", file=sys.stderr)
    return 128 + (int(signal.SIGINT) if signum is None else signum)


def _main(argv: list[str]) -> int:
    try:
        if "--list-policies" in argv and (not argv or argv[0] != "table1"):
            build_parser().parse_args(argv)
            return _write_stdout(_list_policies())
        cfg = configure(argv)
    except UsageError as exc:
        print(f"{PROG}: error: {one_prefix(str(exc))}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except BrokenPipeError:  # --help into a closed pipe
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except _StdoutError as exc:  # --help into a full disk
        _silence_stdout()
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        return _interrupted(exc, None)
    try:
        res = execute(cfg)
    except KeyboardInterrupt as exc:
        return _interrupted(exc, cfg)
    except TasksFailed as exc:  # --backend ray: every task failed
        for f in exc.failures:
            print(f"{PROG}: error: {f.message}", file=sys.stderr)
        left = f"; {cfg.out} left unchanged" if cfg.out else ""
        print(f"{PROG}: error: every run failed on Ray{left}", file=sys.stderr)
        return 1
    except PolicyError as exc:  # a module:callable factory that fails when built
        if exc.__cause__ is not None:
            traceback.print_exception(exc.__cause__, file=sys.stderr)
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except BaseException as exc:  # Exception, or a SystemExit that is not policy code's
        traceback.print_exc(file=sys.stderr)
        left = f"; {cfg.out} left unchanged" if cfg.out else ""
        msg = one_prefix(" ".join(str(exc).split()))
        if not isinstance(exc, PolicyRuntimeError):  # ours names the policy and the cause
            msg = f"{type(exc).__name__}: {msg}"
        print(f"{PROG}: error: {msg}{left}", file=sys.stderr)
        return 1
    code = _write_stdout(_stdout_text(cfg, res))
    if cfg.out is not None:
        _note(cfg, f"wrote {len(res['files'])} files to {cfg.out}")
    failures = res.get("failures") or []
    if failures:
        for f in failures:
            print(f"{PROG}: error: {f.message}", file=sys.stderr)
        done = f"; the others were written to {cfg.out}" if cfg.out else "; the others completed"
        print(f"{PROG}: error: {len(failures)} Ray task(s) failed{done}", file=sys.stderr)
        return code or 1
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """The ``flexmas-eval`` command; returns the exit status.

    SIGINT, SIGTERM and SIGHUP are handled alike while it runs: the output is
    cleaned up and the status is 128 + the signal number. A closed stdout pipe
    gives 141 without a traceback.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    with _handle_signals():
        try:
            code = _main(argv)
        except KeyboardInterrupt as exc:  # a second signal while reporting the first
            code = 128 + int(getattr(exc, "signum", signal.SIGINT))
    flushed = _write_stdout()  # --help, or what a closed pipe still holds
    return code if code != 0 else flushed


if __name__ == "__main__":
    raise SystemExit(main())
