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
(:func:`flexmas_env.analysis.rollout.rollout_batch`); ``--jobs`` spreads the chunks over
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

import contextlib
import datetime as _dt
import errno
import platform
import signal
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines import runner
from baselines.cli import (
    EXIT_BROKEN_PIPE,
    AtomicOutputDir,
    StdoutError,
    UsageError,
    critical,
    handle_signals,
    silence_stdout,
    write_json,
    write_stdout,
)
from baselines.eval_args import build_parser
from baselines.eval_config import Config, configure, plan
from baselines.metrics import metrics_document, summarize
from baselines.policy_specs import PolicyError, one_prefix
from baselines.reports import (
    list_policies,
    metrics_csv,
    sample_text,
    stdout_text,
    summary_markdown,
)
from baselines.schema import METRICS_SCHEMA, TABLE1_SCHEMA
from baselines.settings import MANIFEST, PROG
from baselines.table1 import table1_csv, table1_document, table1_markdown
from baselines.tasks import PolicyRuntimeError, Task, TaskResult, schema_kind
from flexmas_env import __version__
from flexmas_env.analysis.warmup import warm

__all__ = [
    "main",
    "execute",
]


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


def _generator(argv: Sequence[str]) -> dict[str, Any]:
    return {
        "name": PROG,
        "package_version": __version__,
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
    load_kernels()
    out_ctx: Any = AtomicOutputDir(cfg.out) if cfg.out is not None else contextlib.nullcontext()
    try:
        with out_ctx as tmp:
            res = _execute(cfg, tmp, t0)
    except KeyboardInterrupt as exc:  # a signal after the output was renamed into place
        exc.committed = bool(getattr(out_ctx, "committed", False))  # type: ignore[attr-defined]
        raise
    return res


_KERNELS_LOADED = False


def load_kernels() -> None:
    """Load (or compile) the compiled kernels once per process, with the signals held back
    (:func:`baselines.cli.critical`): numba's loading of a cached kernel is not safe against
    an exception raised inside it (a signal's :class:`~baselines.cli.Interrupted` there
    crashed the process with SIGSEGV, 2 runs in 15 on a loaded machine), so a run becomes
    interruptible once its kernels are in (:func:`flexmas_env.analysis.warmup.warm`: about
    0.4 s from a filled cache; the compile itself, once, from an empty one)."""
    global _KERNELS_LOADED
    if not _KERNELS_LOADED:
        with critical():
            warm()
        _KERNELS_LOADED = True


def _execute(cfg: Config, tmp: Path | None, t0: float) -> dict[str, Any]:
    """Plan and run the tasks, assemble the documents, write them into ``tmp`` (if any)."""
    figures = cfg.figures and tmp is not None
    tasks, table_src = plan(cfg, tmp if figures else None)
    results, failures = runner.run_tasks(tasks, cfg.jobs, cfg.quiet, cfg.backend, cfg.address)
    generated_at = _now()
    failed_policies, table1_failed, failure_notes = _failures(cfg, table_src, failures)
    table1_doc = table1_md = None
    if cfg.table1 and not table1_failed:
        cells = {vt: results[key].table1_cell for vt, key in table_src.items()}
        table1_doc = table1_document(
            cells,  # type: ignore[arg-type]
            scenario=cfg.table1_scenario or cfg.scenario,
            seed=cfg.seeds[0],
        )
        table1_md = table1_markdown(table1_doc)
    policies_out, all_figures, timing = _policy_blocks(cfg, tasks, results, failed_policies)
    _add_timing(cfg, timing, tasks, table_src, results, failures)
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
    notes = [*cfg.notes, *failure_notes]
    summary_md = None
    files: list[str] = []
    if tmp is None:
        if metrics_doc is not None:
            summary_md = summary_markdown(metrics_doc, table1_md, [], notes)
    else:
        summary_md = _write_outputs(
            cfg, tmp, metrics_doc, table1_doc, table1_md, all_figures, notes, figures
        )
        files = sorted([*(p.name for p in tmp.iterdir()), MANIFEST])
        timing["wall_time"] = time.perf_counter() - t0
        write_json(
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


def _failures(
    cfg: Config, table_src: Mapping[Any, tuple], failures: Sequence[Any]
) -> tuple[set[int], bool, list[str]]:
    """(failed policies' indices, whether Table 1 lost a cell, the notes saying so).

    A failed task (Ray only: locally the first failure stops the run) takes its policy out
    of the results (a policy is measured on all its seeds or not at all), and Table 1 if
    one of its cells is lost; what remains is written, the status is 1.

    Raises
    ------
    runner.TasksFailed
        Nothing is left to write.
    """
    failed_policies = {f.task.key[1] for f in failures if f.task.key[0] == "policy"}
    failed_keys = {f.task.key for f in failures}
    table1_failed = cfg.table1 and any(
        key in failed_keys or (key[0] == "policy" and key[1] in failed_policies)
        for key in table_src.values()
    )
    kept = [k for k in range(len(cfg.policies)) if k not in failed_policies]
    if failures and not kept and (not cfg.table1 or table1_failed):
        raise runner.TasksFailed(list(failures), written=False)
    notes = [f"not measured: {f.message}" for f in failures]
    if table1_failed:
        notes.append("Table 1 not written: one of its runs failed")
    return failed_policies, bool(table1_failed), notes


def _policy_blocks(
    cfg: Config,
    tasks: Sequence[Task],
    results: Mapping[Any, TaskResult],
    failed_policies: set[int],
) -> tuple[list[dict[str, Any]], list[str], dict[str, Any]]:
    """The ``policies`` blocks of metrics.json, their figures and the per-policy timing
    (``{"policies": [...]}``), for every policy that did not fail."""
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
                "kind": schema_kind(sp.kind),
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
    return policies_out, all_figures, timing


def _add_timing(
    cfg: Config,
    timing: dict[str, Any],
    tasks: Sequence[Task],
    table_src: Mapping[Any, tuple],
    results: Mapping[Any, TaskResult],
    failures: Sequence[Any],
) -> None:
    """The run-wide entries of the manifest's ``timing`` (backend, failures, Table 1)."""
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


def _write_outputs(
    cfg: Config,
    tmp: Path,
    metrics_doc: dict[str, Any] | None,
    table1_doc: dict[str, Any] | None,
    table1_md: str | None,
    all_figures: list[str],
    notes: list[str],
    figures: bool,
) -> str | None:
    """metrics.json and its schema, metrics.csv, Table 1's files, the figures and
    summary.md into ``tmp`` (the manifest follows); returns summary.md's text."""
    if metrics_doc is not None:
        if figures:
            from baselines import figures as figs

            figs.summary_figure(
                [
                    {**p, "name": f"{p['name']} ({sample_text(p['sampling']['sample_time'])})"}
                    for p in metrics_doc["policies"]
                ],
                tmp / "summary.png",
                f"{PROG}: key metrics, {cfg.scenario['horizon']:g} s, "
                f"{len(cfg.seeds)} episode(s) per policy",
            )
            all_figures.insert(0, "summary.png")
        write_json(tmp / "metrics.json", metrics_doc)
        write_json(tmp / "metrics.schema.json", METRICS_SCHEMA)
        (tmp / "metrics.csv").write_text(metrics_csv(metrics_doc))
    if table1_doc is not None:
        write_json(tmp / "table1.json", table1_doc)
        write_json(tmp / "table1.schema.json", TABLE1_SCHEMA)
        (tmp / "table1.md").write_text(table1_md or "")
        (tmp / "table1.csv").write_text(table1_csv(table1_doc))
        if figures:
            from baselines import figures as figs

            figs.table1_figure(table1_doc, tmp / "table1.png")
            all_figures.append("table1.png")
    if metrics_doc is None:
        return None
    summary_md = summary_markdown(metrics_doc, table1_md, all_figures, notes)
    (tmp / "summary.md").write_text(summary_md)
    return summary_md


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
            return write_stdout(PROG, list_policies())
        cfg = configure(argv)
    except UsageError as exc:
        print(f"{PROG}: error: {one_prefix(str(exc))}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except BrokenPipeError:  # --help into a closed pipe
        silence_stdout()
        return EXIT_BROKEN_PIPE
    except StdoutError as exc:  # --help into a full disk
        silence_stdout()
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        return _interrupted(exc, None)
    try:
        res = execute(cfg)
    except KeyboardInterrupt as exc:
        return _interrupted(exc, cfg)
    except runner.TasksFailed as exc:  # --backend ray: every task failed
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
        if not _out_of_space(exc):  # a full disk is the disk's, not a bug: one line
            traceback.print_exc(file=sys.stderr)
        left = f"; {cfg.out} left unchanged" if cfg.out else ""
        msg = one_prefix(" ".join(str(exc).split()))
        if not isinstance(exc, PolicyRuntimeError):  # ours names the policy and the cause
            msg = f"{type(exc).__name__}: {msg}"
        print(f"{PROG}: error: {msg}{left}", file=sys.stderr)
        return 1
    code = write_stdout(PROG, stdout_text(cfg, res))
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


#: The write errors that say where the output goes is full (or read-only), not that the
#: code is wrong: reported in one line, without a traceback.
_DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG})


def _out_of_space(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in _DISK_ERRNOS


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
    with handle_signals():
        try:
            code = _main(argv)
        except KeyboardInterrupt as exc:  # a second signal while reporting the first
            code = 128 + int(getattr(exc, "signum", signal.SIGINT))
    flushed = write_stdout(PROG)  # --help, or what a closed pipe still holds
    return code if code != 0 else flushed


if __name__ == "__main__":
    raise SystemExit(main())
