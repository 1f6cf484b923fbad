"""The engine's threads: the copies split into fixed spans, the spans across threads.

A step of ``B`` copies is, copy by copy, independent arithmetic (the compiled passes of
:mod:`flexmas_env.core.passes` and the physics' matrix product of
:meth:`flexmas_env.core.simulator.NetworkSimulator.step`). :class:`CopySpans` cuts the
copies into *spans* of :data:`SPAN` consecutive copies (the last one shorter) and runs a
function of a span, ``fn(b0, b1)``, on every span: on the calling thread alone, or with
``num_threads - 1`` worker threads, each thread taking a fixed run of consecutive spans.
The compiled passes release the GIL (``nogil``) and so does NumPy's matrix product, so
the threads run the spans at the same time.

Every output is **bit-identical for any number of threads**: the spans do not depend on
the thread count (only which thread runs them does), each span's arithmetic is done by one
thread in a fixed order, and the matrix product is one BLAS call per span and agent of the
same shape whatever the threads. (A product's rows may round differently in a call of
another shape: the spans, not the threads, fix the shapes; batches of at most
:data:`SPAN` copies do exactly the calls they did before spans existed.)

How many threads: the option ``num_threads`` of :func:`flexmas_env.parallel_env` /
:func:`flexmas_env.vector_env`; without it (``None``) the environment variable
``FLEXMAS_NUM_THREADS``, else 1 (:func:`resolve_threads`). ``OMP_NUM_THREADS`` is not read:
it sets BLAS's own threads, and each of the engine's threads wants a single-threaded BLAS
(BLAS threads inside them would only compete for the same cores). A run uses at most one
thread per span: a batch of up to :data:`SPAN` copies runs on the caller's thread whatever
the option says.
"""

from __future__ import annotations

import os
import queue
import threading
import weakref
from collections.abc import Callable, Mapping

import numpy as np

__all__ = ["SPAN", "THREAD_VARIABLES", "CopySpans", "resolve_threads", "spans_of"]

#: Copies per span: the rows of one BLAS call per agent, and the unit a thread takes. At
#: 128 copies of the paper network (n = 20) a span's two row buffers (6 agents x 128 x 53
#: doubles each, about 0.65 MB together) fit in a core's 1 MiB L2 cache between the
#: physics and the end-of-step pass.
SPAN = 128
#: The environment variables read, in this order, when ``num_threads`` is not given.
THREAD_VARIABLES = ("FLEXMAS_NUM_THREADS",)
#: The most threads an engine takes (a bound on a typo, not on the machine).
MAX_THREADS = 1024

SpanFn = Callable[[int, int], "int | None"]


def resolve_threads(num_threads: int | None, environ: Mapping[str, str] | None = None) -> int:
    """The engine's thread count: ``num_threads``, or the first of :data:`THREAD_VARIABLES`
    that is set (a whole number in ``[1, MAX_THREADS]``), or 1.

    Raises
    ------
    ValueError
        If the variable holds anything but a whole number in range (its name and value
        are in the message).
    """
    if num_threads is not None:
        return int(num_threads)
    env = os.environ if environ is None else environ
    for name in THREAD_VARIABLES:
        text = env.get(name, "").strip()
        if not text:
            continue
        if not (text.isascii() and text.isdigit()) or not 1 <= int(text) <= MAX_THREADS:
            raise ValueError(
                f"flexmas_v0: num_threads: the environment variable {name} must be a whole "
                f"number in [1, {MAX_THREADS}], got {text!r}"
            )
        return int(text)
    return 1


def spans_of(n_copies: int, span: int = SPAN) -> tuple[tuple[int, int], ...]:
    """The spans ``(b0, b1)`` of ``n_copies`` copies: ``[0, span), [span, 2 span), ...``."""
    return tuple((b0, min(b0 + span, n_copies)) for b0 in range(0, n_copies, span))


def _work(tasks: queue.SimpleQueue, done: queue.SimpleQueue) -> None:
    """A worker thread: run ``fn`` on each span of a task under the caller's floating-point
    error settings (NumPy's are per thread), report the flags (or the error)."""
    while True:
        task = tasks.get()
        if task is None:
            return
        fn, spans, err = task
        try:
            flags = 0
            with np.errstate(**err):
                for b0, b1 in spans:
                    flags |= fn(b0, b1) or 0
            done.put((flags, None))
        except BaseException as exc:  # reported to the caller, which raises it
            done.put((0, exc))


def _stop(tasks: list[queue.SimpleQueue]) -> None:
    for q in tasks:
        q.put(None)


class CopySpans:
    """``n_copies`` copies in spans of :data:`SPAN`, run on ``num_threads`` threads.

    Parameters
    ----------
    n_copies : int
        ``B >= 1``.
    num_threads : int
        Threads to use, ``>= 1`` (the caller's included); at most one per span is used.
    span : int
        Copies per span (tests use small spans).

    Attributes
    ----------
    spans : tuple of (int, int)
        The spans ``(b0, b1)``, in copy order.
    threads : int
        The threads a run uses: ``min(num_threads, len(spans))``.

    Worker threads start on the first run that needs them and stop when the object is
    collected (or :meth:`close`); a pickled or copied ``CopySpans`` starts its own.
    """

    def __init__(self, n_copies: int, num_threads: int = 1, span: int = SPAN) -> None:
        if num_threads < 1 or span < 1 or n_copies < 1:
            raise ValueError(
                f"threads: need n_copies, num_threads and span >= 1, got {n_copies}, "
                f"{num_threads}, {span}"
            )
        self.n_copies = int(n_copies)
        self.num_threads = int(num_threads)
        self.span = int(span)
        self.spans = spans_of(self.n_copies, self.span)
        T = self.threads = min(self.num_threads, len(self.spans))
        n = len(self.spans)
        self._parts = tuple(self.spans[t * n // T : (t + 1) * n // T] for t in range(T))
        self._tasks: list[queue.SimpleQueue] = []
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._finalizer: weakref.finalize | None = None

    def run(self, fn: SpanFn) -> int:
        """``fn(b0, b1)`` on every span; the bitwise or of the ints it returns (None: 0).

        With one thread the spans run in order on the caller's thread. Otherwise thread
        ``t`` runs its run of spans in order (the caller takes the first run), under the
        caller's NumPy floating-point error settings; an error raised by ``fn`` on any
        thread is raised here, after every thread finished.
        """
        if self.threads == 1:
            flags = 0
            for b0, b1 in self.spans:
                flags |= fn(b0, b1) or 0
            return flags
        with self._lock:  # one run at a time per engine
            if not self._tasks:
                self._start()
            err = np.geterr()
            for q, part in zip(self._tasks, self._parts[1:], strict=True):
                q.put((fn, part, err))
            flags, error = 0, None
            try:
                for b0, b1 in self._parts[0]:
                    flags |= fn(b0, b1) or 0
            except BaseException as exc:
                error = exc
            for _ in self._tasks:  # wait for every worker, even after an error here
                f, raised = self._done.get()
                flags |= f
                error = error or raised
            if error is not None:
                raise error
            return flags

    def _start(self) -> None:
        self._tasks = [queue.SimpleQueue() for _ in range(self.threads - 1)]
        for k, q in enumerate(self._tasks):
            threading.Thread(
                target=_work, args=(q, self._done), name=f"flexmas-engine-{k + 1}", daemon=True
            ).start()
        self._finalizer = weakref.finalize(self, _stop, list(self._tasks))

    def close(self) -> None:
        """Stop the worker threads (a later run starts them again)."""
        if self._finalizer is not None:
            self._finalizer()
            self._finalizer = None
        self._tasks = []

    def __getstate__(self) -> dict:
        return {"n_copies": self.n_copies, "num_threads": self.num_threads, "span": self.span}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["n_copies"], state["num_threads"], state["span"])  # type: ignore[misc]

    def __repr__(self) -> str:
        return (
            f"CopySpans(n_copies={self.n_copies}, num_threads={self.num_threads}, "
            f"span={self.span}: {len(self.spans)} spans on {self.threads} threads)"
        )
