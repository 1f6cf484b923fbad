"""The runner of ``flexmas-eval``: every task of a run, here (serially or in ``--jobs``
worker processes) or as Ray tasks (:mod:`baselines.ray_backend`), with a progress bar.
It knows nothing of the command line: :func:`run_tasks` takes the tasks and where to run
them."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from baselines import ray_backend
from baselines.settings import PROG
from baselines.tasks import PolicyRuntimeError, Task, TaskResult, run_task


class TasksFailed(RuntimeError):
    """Every task of a ``--backend ray`` run that mattered failed: nothing to write."""

    def __init__(self, failures: Sequence[Any], written: bool = False) -> None:
        super().__init__("; ".join(f.message for f in failures))
        self.failures = list(failures)
        self.written = written


def _progress(total: int, quiet: bool, desc: str) -> Any:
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


def run_tasks(
    tasks: Sequence[Task],
    jobs: int = 1,
    quiet: bool = True,
    backend: str = "local",
    address: str | None = None,
) -> tuple[dict[tuple[Any, ...], TaskResult], list[Any]]:
    """Run every task where ``backend`` says: the results by task key, and the failures.

    ``"local"``: serially, or in ``jobs`` spawned worker processes (the first failure
    raises, so the failures are empty); ``"ray"``: one Ray task per task on the cluster at
    ``address`` (:func:`baselines.ray_backend.run_tasks_ray`: the other tasks complete,
    each failure is a :class:`~baselines.ray_backend.TaskFailure`). Each calls
    :func:`~baselines.tasks.run_task`, so the results do not depend on where they ran.
    """
    if backend == "ray":
        return ray_backend.run_tasks_ray(tasks, quiet, address)
    return run_local(tasks, jobs, quiet), []


def run_local(tasks: Sequence[Task], jobs: int, quiet: bool) -> dict[tuple[Any, ...], TaskResult]:
    """Run every task (serially, or in ``jobs`` spawned worker processes) with a progress bar
    over the episodes (a chunk's episodes count when the chunk is done).

    Longer than 80 lines for a reason: the pool's set-up, its error paths (a signal while
    submitting, a dead worker named by the chunk it ran) and the clean-up are one
    ``try`` structure, and splitting it would scatter which handler covers what.
    """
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
