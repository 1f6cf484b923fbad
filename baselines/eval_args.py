"""``flexmas-eval``'s command line: the argument types and the two parsers."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from baselines.cli import Parser, add_env_arguments, ascii_int, int_at_least, nonneg_float
from baselines.metrics import (
    DEFLECTION_AFTER,
)
from baselines.policy_builtins import policy_names_help
from baselines.settings import (
    BACKENDS,
    DEFAULT_BATCH,
    FORMATS,
    MAX_EPISODES,
    MAX_PROFILES,
    PROG,
    SAMPLING_MODES,
)
from flexmas_env.core.options import OPTIONS


def seeds_arg(text: str) -> tuple[range, ...]:
    """``0,1,5-9`` as ranges: a huge range is counted (:func:`n_seeds`), never listed."""
    ranges: list[range] = []
    for part in text.replace(" ", "").split(","):
        a, dash, b = part.partition("-")
        try:
            lo = ascii_int(a)  # a leading '-' leaves a = '': negative seeds are refused
            hi = ascii_int(b) if dash else lo
            if lo < 0 or hi < lo:
                raise ValueError
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected integers >= 0 or ranges like 0,1,5-9, got {text!r}"
            ) from None
        ranges.append(range(lo, hi + 1))
    return tuple(ranges)


def n_seeds(ranges: Sequence[range]) -> int:
    return sum(r.stop - r.start for r in ranges)  # not len(): it overflows past sys.maxsize


#: The env options that are flags of ``flexmas-eval`` (their dest is the env kwarg), in the
#: order of their declarations (:mod:`flexmas_env.core.options`).
SCENARIO_DESTS: tuple[str, ...] = tuple(o.name for o in OPTIONS if o.cli)
#: What ``flexmas-eval`` adds to the help of some env options.
_NOTES = {
    "frame_skip": "with --sampling native, the sampling of the policies that have none of "
    "their own (zero, random, module:callable)",
}
#: Where ``flexmas-eval``'s default is not the env's (:data:`EVAL_DEFAULTS`).
_DEFAULT_WORDS = {
    "terminate_on_violation": "off here, unlike the env's default: every policy runs the "
    "whole horizon and violations are reported",
}


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    """The env options (:data:`SCENARIO_DESTS`, from their declarations) and ``--sampling``."""
    g = p.add_argument_group(
        "scenario (flexmas_env.parallel_env keyword arguments; default: the paper scenario)"
    )
    k = SCENARIO_DESTS.index("n_segments")
    add_env_arguments(g, SCENARIO_DESTS[:k], default_words=_DEFAULT_WORDS, notes=_NOTES)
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
    add_env_arguments(g, SCENARIO_DESTS[k:], default_words=_DEFAULT_WORDS, notes=_NOTES)


def _add_run_args(p: argparse.ArgumentParser, default_format: str) -> None:
    g = p.add_argument_group("run and output")
    g.add_argument(
        "--seed",
        type=int_at_least(0),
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
        type=int_at_least(1),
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
        type=int_at_least(1),
        default=DEFAULT_BATCH,
        metavar="B",
        help=f"run up to B seeds of a policy together as the copies of one vector env "
        f"(default {DEFAULT_BATCH}; about 20 MB per copy for a 20 s episode at 1 ms); the "
        "seeds are cut into chunks of B in order, recorded in metrics.json. Policies "
        "that only take one network, and --batch 1, run one episode at a time",
    )
    g.add_argument(
        "--profile-every",
        type=int_at_least(1),
        metavar="K",
        help=f"keep a deflection profile every K steps (default: at most "
        f"{MAX_PROFILES} per episode)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of the main command."""
    p = Parser(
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
        type=int_at_least(1),
        default=None,
        metavar="E",
        help="episodes per policy (1), seeds S..S+E-1",
    )
    p.add_argument(
        "--seeds",
        type=seeds_arg,
        default=None,
        metavar="LIST",
        help="explicit seeds >= 0, e.g. 0,1,5-9 (instead of --seed/--episodes)",
    )
    p.add_argument(
        "--max-episodes",
        type=int_at_least(1),
        default=MAX_EPISODES,
        metavar="N",
        help=f"refuse a run of more than N episodes per policy ({MAX_EPISODES})",
    )
    p.add_argument(
        "--deflection-after",
        type=nonneg_float,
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
    p = Parser(
        prog=f"{PROG} table1",
        description="The paper's Table 1 beside ours: the reference controller (faithful and "
        "practical) with the triggers [39], [43] and the paper's, events of agent 1.",
    )
    _add_scenario_args(p)
    _add_run_args(p, "markdown")
    return p
