"""``flexmas-eval --backend ray [--address ADDR]``: the chunks of a sweep as Ray tasks.

Every :class:`baselines.tasks.Task` (one policy on one chunk of seeds, or one
Table 1 run) becomes one Ray task that calls :func:`baselines.tasks.run_task`,
the function a local run (``--jobs``) calls: same chunks (``--batch``), same code,
so ``metrics.json`` is bit-identical to a local run of the same sweep (only
``generator.argv`` differs; ``manifest.json`` records the backend).

* Without ``--address`` a local Ray is started (all CPUs) and stopped at the end;
  with it, :func:`ray.init` connects to that cluster (``ray start --head`` prints
  the address; ``auto`` finds a local one). A Ray already initialized in the
  process (a test, a notebook) is used as it is and left running.
* A task is never retried (``max_retries=0``): a failure is reported, not hidden.
  A failed task (an exception, or its worker killed) is returned as a failure
  naming its policy and chunk; the other tasks still complete.
* The figures of a chunk are drawn on the worker into a folder of its own and sent
  back as bytes (a worker on another node does not see the driver's folders).
* Every node needs this package installed (the same version), as the driver has.

Ray is imported only here, and only when the backend runs.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from baselines.tasks import run_task

__all__ = ["available", "MISSING", "run_tasks_ray", "TaskFailure"]

#: The one-line message when Ray is not installed.
MISSING = (
    "--backend ray needs Ray, which is not installed here (pip install -e '.[ray]' in a "
    "virtualenv of its own, as `make test-ray` builds .venv-ray)"
)


def available() -> bool:
    """Whether ``ray`` can be imported (checked without importing it)."""
    try:
        return importlib.util.find_spec("ray") is not None
    except (ImportError, ValueError):
        return False


class TaskFailure:
    """A task that failed: its task (``title`` names the policy and seeds) and why."""

    def __init__(self, task: Any, reason: str) -> None:
        self.task = task
        self.reason = reason

    @property
    def message(self) -> str:
        return f"{self.task.title} failed on Ray: {self.reason}"

    def __repr__(self) -> str:
        return f"TaskFailure({self.message!r})"


def _remote_task(task: Any) -> tuple[Any, dict[str, bytes]]:
    """Run one task on a worker; the figures come back as bytes (name -> PNG)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if task.figures_dir is None:
        return run_task(task), {}
    with tempfile.TemporaryDirectory(prefix="flexmas-eval-ray-") as tmp:
        res = run_task(replace(task, figures_dir=tmp))
        files = {name: (Path(tmp) / name).read_bytes() for name in res.figures}
    return res, files


def _reason(exc: BaseException) -> str:
    """One line: the task's own exception where Ray carries it, else Ray's error."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        text = " ".join(str(cause).split())
        return f"{type(cause).__name__}: {text}" if text else type(cause).__name__
    text = " ".join(str(exc).split())
    first = text.split(". ")[0] if text else ""
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def _progress(total: int, quiet: bool) -> Any:
    return tqdm(
        total=total,
        desc="ray tasks",
        unit="task",
        disable=quiet or not sys.stderr.isatty(),
        file=sys.stderr,
        leave=False,
        dynamic_ncols=True,
    )


def _init(address: str | None) -> bool:
    """Connect to ``address`` or start a local Ray, unless one runs; whether started here."""
    import ray

    if ray.is_initialized():
        return False
    os.environ.setdefault("RAY_DISABLE_USAGE_STATS", "1")
    kwargs: dict[str, Any] = {"configure_logging": False, "log_to_driver": False}
    if address:
        ray.init(address=address, **kwargs)
    else:
        ray.init(num_cpus=os.cpu_count() or 1, include_dashboard=False, **kwargs)
    return True


def run_tasks_ray(
    tasks: Sequence[Any], quiet: bool = False, address: str | None = None
) -> tuple[dict[tuple[Any, ...], Any], list[TaskFailure]]:
    """Run every task as a Ray task (``max_retries=0``); the results and the failures.

    The results are keyed by ``task.key`` as :func:`baselines.runner.run_local`
    returns them (figures written into each task's ``figures_dir``); a failed task
    has no result and one :class:`TaskFailure`, in task order. Ctrl-C (or SIGTERM)
    cancels the tasks still running and re-raises.
    """
    results: dict[tuple[Any, ...], Any] = {}
    failures: list[TaskFailure] = []
    if not tasks:
        return results, failures
    import ray

    started = _init(address)
    bar = _progress(len(tasks), quiet)
    refs: dict[Any, Any] = {}
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_remote_task)
        for t in tasks:
            # a task's figures go into the driver's folder: the worker draws them elsewhere
            refs[remote.remote(t)] = t
        pending = list(refs)
        failed: dict[tuple[Any, ...], TaskFailure] = {}
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                task = refs[ref]
                try:
                    res, files = ray.get(ref)
                except (KeyboardInterrupt, SystemExit):
                    raise
                except Exception as exc:  # RayTaskError, WorkerCrashedError, ...
                    failed[task.key] = TaskFailure(task, _reason(exc))
                else:
                    if task.figures_dir is not None:
                        for name, data in files.items():
                            (Path(task.figures_dir) / name).write_bytes(data)
                    results[res.key] = res
                bar.set_postfix_str(task.title, refresh=False)
                bar.update(1)
        failures = [failed[t.key] for t in tasks if t.key in failed]
    except BaseException:
        for ref in refs:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished
                pass
        raise
    finally:
        bar.close()
        if started:
            ray.shutdown()
    return results, failures
