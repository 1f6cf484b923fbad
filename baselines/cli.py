"""What both command lines share: the argument parser, the argument types (the env
options' flags from their declarations, :func:`add_env_arguments`), the signals, stdout
and the atomic output folder.

* :class:`Parser`: errors as :class:`UsageError` (one line, exit status 2), a checked
  ``--help``.
* :func:`handle_signals`: SIGINT, SIGTERM and SIGHUP for the length of a command, with
  ``flexmas-eval``'s handler (raise :class:`Interrupted`, held back in :func:`critical`
  sections) or ``flexmas-train``'s (:class:`StopFlag`, stop at the next safe point).
* :func:`write_stdout`: every byte written, a closed pipe as exit status
  :data:`EXIT_BROKEN_PIPE`.
* :class:`AtomicOutputDir`: an output folder replaced only when the run has succeeded.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import math
import os
import shutil
import signal
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from baselines.metrics import json_safe
from flexmas_env.core.options import OPTION, REWARD_WEIGHT_KEYS, Option

__all__ = [
    "UsageError",
    "Interrupted",
    "StdoutError",
    "Parser",
    "StopFlag",
    "critical",
    "handle_signals",
    "number",
    "positive_float",
    "nonneg_float",
    "int_at_least",
    "float_in",
    "weights",
    "add_env_arguments",
    "write_all",
    "write_stdout",
    "silence_stdout",
    "AtomicOutputDir",
    "write_json",
    "EXIT_BROKEN_PIPE",
]

#: Exit status when stdout is a closed pipe (128 + SIGPIPE, what a shell reports for a
#: Unix tool killed by SIGPIPE).
EXIT_BROKEN_PIPE = 141


# Signals arriving inside a critical section (creating or renaming the output folders,
# cleaning up) are held back and raised when it ends, so the folders stay consistent.
class UsageError(Exception):
    """A bad argument: reported as one line on stderr, exit status 2."""


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP during a run: handled like Ctrl-C, exit 128 + signum."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)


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
def critical() -> Any:
    """Hold back the signals handled by :func:`handle_signals` until the block ends."""
    global _CRITICAL, _PENDING
    _CRITICAL += 1
    try:
        yield
    finally:
        _CRITICAL -= 1
        if _CRITICAL == 0 and _PENDING is not None:
            signum, _PENDING = _PENDING, None
            raise Interrupted(signum)


#: Seconds after which a signal swallowed by a finalizer is sent again.
REDELIVERY_DELAY = 0.05


def _redeliver_interrupts(previous: Callable[[Any], None]) -> Callable[[Any], None]:
    """A ``sys.unraisablehook`` that re-sends a signal whose :class:`Interrupted` was raised
    inside a finalizer (``__del__``, e.g. llvmlite's while numba compiles), where Python
    ignores exceptions: the handler then runs again once the finalizer is done, so the
    signal is not lost. Every other unraisable exception goes to ``previous``."""

    def hook(unraisable: Any) -> None:
        exc = getattr(unraisable, "exc_value", None)
        if isinstance(exc, Interrupted):
            # sent again shortly, from a timer thread: the main thread's handler then runs
            # after the finalizer (raised here, it would run inside this hook, where it is
            # ignored too)
            threading.Timer(REDELIVERY_DELAY, os.kill, (os.getpid(), exc.signum)).start()
            return
        previous(unraisable)

    return hook


@contextlib.contextmanager
def handle_signals(handler: Callable[[int, Any], None] | None = None) -> Iterator[Any]:
    """Handle SIGINT, SIGTERM and SIGHUP while the block runs (main thread only).

    The default handler raises :class:`Interrupted` (held back inside :func:`critical`
    sections): ``flexmas-eval``'s; one raised inside a finalizer, where Python would
    ignore it, is raised again after it (:func:`_redeliver_interrupts`).
    ``flexmas-train`` gives a :class:`StopFlag`. A signal that is ignored when we start
    (``nohup``, a background job) stays ignored; the previous handlers are restored at
    the end.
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
                installed[sig] = signal.signal(sig, handler or _on_signal)
            except (ValueError, OSError):  # pragma: no cover - not settable here
                continue
    _PENDING = None
    hook = sys.unraisablehook
    if installed and handler is None:  # the raising handler: keep what a finalizer swallows
        sys.unraisablehook = _redeliver_interrupts(hook)
    try:
        yield handler
    finally:
        sys.unraisablehook = hook
        for sig, old in installed.items():
            signal.signal(sig, signal.SIG_DFL if old is None else old)


class StopFlag:
    """A signal handler that asks a long run to stop at its next safe point.

    The first signal sets :attr:`signum` (:attr:`requested` is the flag the run reads)
    and writes one line saying what happens in the current :attr:`phase` (the
    ``messages`` by phase); a second one raises ``KeyboardInterrupt`` at once. The line
    is written with ``os.write`` (a ``print`` from a handler can hit the stream in the
    middle of another write: "reentrant call").
    """

    def __init__(self, prog: str, messages: Mapping[str, str], phase: str) -> None:
        self.prog = prog
        self.messages = dict(messages)
        self.signum: int | None = None
        self.last: int | None = None
        self.phase = phase

    @property
    def requested(self) -> bool:
        """Whether a signal came."""
        return self.signum is not None

    def __call__(self, signum: int, frame: Any) -> None:
        self.last = signum
        if self.requested:
            raise KeyboardInterrupt(signum)
        self.signum = signum
        what = self.messages.get(self.phase)
        if what:
            name = signal.Signals(signum).name
            line = f"{self.prog}: {name}: {what} (send it again to stop at once)\n"
            with contextlib.suppress(OSError):
                os.write(2, line.encode())


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise :class:`UsageError` (one line, no usage dump).

    Parameters
    ----------
    see_help : bool
        End the message with ``(see PROG --help)`` (``flexmas-eval``'s); without it the
        message is argparse's as it is (``flexmas-train``'s).
    checked_help : bool
        ``--help`` on stdout checks every write (:func:`write_all`): a closed stdout raises
        ``BrokenPipeError``, another write error :class:`StdoutError` (argparse would
        swallow both).
    """

    def __init__(
        self, *args: Any, see_help: bool = True, checked_help: bool = True, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        self.see_help = see_help
        self.checked_help = checked_help

    def error(self, message: str) -> None:  # type: ignore[override]
        if not self.see_help:
            raise UsageError(str(message))
        raise UsageError(" ".join(str(message).split()) + f" (see {self.prog} --help)")

    def print_help(self, file: Any = None) -> None:
        """As argparse's, but (``checked_help``) a closed stdout raises and every byte's
        write is checked (:func:`write_all`)."""
        if not self.checked_help:
            super().print_help(file)
            return
        if file is not None and file is not sys.stdout:
            file.write(self.format_help())
            file.flush()
            return
        try:
            write_all(self.format_help())
            sys.stdout.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise StdoutError(exc) from None


class StdoutError(Exception):
    """Writing to stdout failed (not a closed pipe): one line, exit status 1."""

    def __init__(self, exc: OSError) -> None:
        super().__init__(f"cannot write to stdout: {exc.strerror or exc}")


def number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return v


def positive_float(text: str) -> float:
    v = number(text, "a number > 0")
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return v


def nonneg_float(text: str) -> float:
    v = number(text, "a number >= 0")
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return v


def ascii_int(text: str) -> int:
    """An integer written in ASCII digits with an optional leading ``-``, nothing else.

    Python's ``int`` also takes ``"+1"``, ``" 1 "``, ``"1_000"`` and other scripts' digits
    (``"\uff11"``, a full-width 1); a seed or a count on a command line is ASCII digits.
    Raises ``ValueError`` otherwise.
    """
    digits = text[1:] if text.startswith("-") else text
    if not (digits.isascii() and digits.isdigit()):
        raise ValueError(f"not an integer in ASCII digits: {text!r}")
    return int(text)


def int_at_least(minimum: int):
    def parse(text: str) -> int:
        try:
            v = ascii_int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be an integer >= {minimum}, got {text!r}"
            ) from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return v

    parse.__name__ = f"int>={minimum}"
    return parse


def float_in(opt: Option) -> Callable[[str], float]:
    """The argument type of a number option: a finite number inside its declared bounds."""
    words = f"a number {opt.bounds_text()}"
    unit = f" [{opt.unit}]" if opt.unit and opt.high is not None else ""

    def parse(text: str) -> float:
        v = number(text, words)
        if not opt.in_bounds(v):
            raise argparse.ArgumentTypeError(f"must be {words}{unit}, got {text!r}")
        return v

    parse.__name__ = f"float {opt.bounds_text()}"
    return parse


def weights(text: str) -> dict[str, float]:
    """``alpha1=W,...``: reward weights by name, each a number >= 0."""
    out: dict[str, float] = {}
    for part in text.split(","):
        key, sep, val = part.partition("=")
        key = key.strip()
        if not sep or key not in REWARD_WEIGHT_KEYS:
            raise argparse.ArgumentTypeError(
                f"expected NAME=VALUE pairs with NAME in {', '.join(REWARD_WEIGHT_KEYS)}, "
                f"got {text!r}"
            )
        out[key] = nonneg_float(val.strip())
    return out


def add_env_arguments(
    group: Any,
    names: Sequence[str],
    *,
    default_words: Mapping[str, str] | None = None,
    notes: Mapping[str, str] | None = None,
    help_prefix: str = "",
) -> None:
    """Add one flag per env option of ``names`` to ``group``, from its declaration.

    The flag is the option's name with dashes (``--frame-skip``), its type follows the
    option's kind (integers: at least the lower bound; numbers: inside both bounds;
    bools: ``--x/--no-x``; choices; reward weights ``alpha1=W,...``), its help is the
    declaration's (:meth:`flexmas_env.core.options.Option.cli_help`). A flag's default is None
    (not given: the env's, or the caller's, default applies).

    Parameters
    ----------
    default_words : mapping, optional
        By option, what the help says the default is, instead of the env's.
    notes : mapping, optional
        By option, a note of the command appended to the help.
    help_prefix : str
        Put before each help (``env_kwargs.`` in ``flexmas-train``).
    """
    default_words = default_words or {}
    notes = notes or {}
    for name in names:
        opt = OPTION[name]
        hlp = help_prefix + opt.cli_help(default_words.get(name), notes.get(name, ""))
        kw: dict[str, Any] = {"help": hlp, "default": None}
        if opt.metavar:
            kw["metavar"] = opt.metavar
        if opt.kind == "int":
            kw["type"] = int_at_least(int(opt.low if opt.low is not None else 0))
        elif opt.kind == "float":
            kw["type"] = float_in(opt)
        elif opt.kind == "bool":
            kw["action"] = argparse.BooleanOptionalAction
        elif opt.kind == "choice":
            kw["choices"] = opt.choices
        elif opt.kind == "weights":
            kw["type"] = weights
        else:  # pragma: no cover - a scenario is not a flag
            raise ValueError(f"{name}: a {opt.kind} option has no command-line flag")
        group.add_argument(opt.flag, **kw)


def silence_stdout() -> None:
    """Point stdout at devnull (the Python docs' recipe for a closed pipe)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def write_all(text: str) -> None:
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


def write_stdout(prog: str, text: str = "") -> int:
    """Write and flush stdout; a closed pipe gives :data:`EXIT_BROKEN_PIPE`, quietly;
    another write error (a full disk, ``> /dev/full``) one line naming ``prog`` and exit
    status 1."""
    try:
        if text:
            write_all(text)
        sys.stdout.flush()
    except BrokenPipeError:
        silence_stdout()
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        silence_stdout()
        print(f"{prog}: error: cannot write to stdout: {exc.strerror or exc}", file=sys.stderr)
        return 1
    return 0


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
            with critical():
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
        with critical():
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
            with critical():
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


def write_json(path: Path, doc: Any) -> None:
    path.write_text(json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n")
