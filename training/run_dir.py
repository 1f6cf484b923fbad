"""The output folder of a ``flexmas-train`` run: its layout, checks, checkpoints and state.

Layout (``DIR`` is ``--out``)::

    DIR/config.json              the resolved config (what the run was started with)
    DIR/run_state.json           status (running / interrupted / finished / failed),
                                 agent-steps done, the latest checkpoint, times
    DIR/model.zip                the final model (SB3 zip)
    DIR/vecnormalize.npz         its observation/reward normalization (training.normalize)
    DIR/best_model.zip           the best model of the evaluation callback, and
    DIR/best_vecnormalize.npz    its statistics (only with eval.every > 0)
    DIR/evaluation.json          the final evaluation on the held-out seeds
    DIR/progress.csv             the learning curve's data (one row per rollout)
    DIR/evaluations.csv          the evaluation callback's results (one row per evaluation)
    DIR/learning_curve.png       both, drawn
    DIR/tb/                      TensorBoard logs (SB3's logger: tb/<algo>_1/)
    DIR/checkpoints/step_<agent-steps>_model.zip and step_<agent-steps>_vecnormalize.npz
    DIR/checkpoints/latest.json  the newest complete checkpoint (written last)
    DIR/checkpoints/replay_buffer.npz   SAC: the replay buffer of the newest checkpoint
    DIR/flexmas_run.json         the marker: this folder was made by flexmas-train
                                 (``{"format": "flexmas-train-run", "version": 1,
                                 "package": "flexmas_env", ...}``)
    DIR/flexmas_run.lock         the lock, while a flexmas-train works in the folder
                                 (``{"pid": ..., "host": ..., "since": ...}``)

Every file is written to a temporary name and renamed into place, so a file that
exists is complete; a checkpoint is listed in ``latest.json`` only once its model
and statistics are on disk. Files get the modes of ``open()`` under the umask
(``0644`` under the usual ``022``), all of them alike.

``--force`` replaces only a folder that holds the marker, and removes only the
names above (and ``--backend rllib``'s ``checkpoint/`` and ``progress.json``, and
the temporaries of interrupted writes); anything else in the folder stays. A run
folder without the marker (one of an older flexmas-train) is still evaluated and
resumed, but ``--force`` refuses it.

**The lock.** A run (new, ``--force`` or ``--resume``; SB3 or ``--backend rllib``) holds
``flexmas_run.lock``
from before the folder is checked or cleared until it ends: an exclusive
``fcntl.flock`` on that file, which names the holder (pid, host, start time). A
second ``flexmas-train`` on the folder is refused in one line naming the holder
(exit 2, nothing touched). The file is removed on every exit path (done, refused,
failed, interrupted); a process that was killed (``SIGKILL``, a crash of the machine)
leaves the file but not the ``flock``, and the next run takes such a **stale** lock
over with a one-line note: its pid no longer runs on this host. A lock naming a live
process of this host, or one of another host (its process cannot be checked from
here), is never taken over: remove the file yourself once that process is gone.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import fnmatch
import json
import os
import shutil
import socket
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from training.normalize import save_stats, stats_path

__all__ = [
    "RunDir",
    "RunDirError",
    "STATE_NAME",
    "MARKER_NAME",
    "MARKER_FORMAT",
    "MARKER_VERSION",
    "LOCK_NAME",
]

STATE_NAME = "run_state.json"
#: The marker file: only flexmas-train writes it, when it starts a run in a folder.
MARKER_NAME = "flexmas_run.json"
MARKER_FORMAT = "flexmas-train-run"
#: The newest marker version this code reads (a newer one is refused by ``--force``).
MARKER_VERSION = 1
#: The lock of a run folder while a flexmas-train works in it.
LOCK_NAME = "flexmas_run.lock"
#: Files whose presence makes a folder a run (one of any version; ``--resume`` needs
#: ``config.json``).
_RUN_FILES = ("config.json", STATE_NAME)
#: What a run writes at the top of its folder: ``--force`` removes these and nothing else.
_OWNED_FILES = (
    MARKER_NAME,
    "config.json",
    STATE_NAME,
    "model.zip",
    "vecnormalize.npz",
    "best_model.zip",
    "best_vecnormalize.npz",
    "evaluation.json",
    "progress.csv",
    "evaluations.csv",
    "learning_curve.png",
    "progress.json",  # --backend rllib
)
_OWNED_FOLDERS = ("tb", "checkpoints", "checkpoint")  # checkpoint/: --backend rllib
#: The temporaries of writes that were cut short (write_json, save_model, save_stats,
#: plot_learning_curve, truncate_csv, the write probe).
_OWNED_TEMPORARIES = (
    ".*.tmp",
    ".*.tmp.zip",
    ".*.tmp.png",
    "*.npz.tmp.npz",
    "*.csv.tmp",
    ".write-test-*",
)


class RunDirError(ValueError):
    """A bad output folder (one line)."""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _file_mode() -> int:
    """The mode ``open()`` gives a new file: ``0o666`` under the process's umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_json(path: Path, doc: Any) -> None:
    """Write JSON atomically (a temporary file in the same folder, renamed).

    The file gets the mode of an ordinary ``open()`` (``mkstemp``'s ``0600`` would
    make the JSON files of a run private and its other files not).
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _file_mode())
        with os.fdopen(fd, "w") as fh:
            json.dump(doc, fh, indent=2, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


class RunDir:
    """One run's output folder (module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path).expanduser()
        self.created = False
        self.marked = False
        self._lock_fd: int | None = None
        #: The note of :meth:`prepare` when it took a stale lock over (else None).
        self.lock_note: str | None = None

    # ------------------------------------------------------------------ names
    @property
    def config(self) -> Path:
        return self.path / "config.json"

    @property
    def state(self) -> Path:
        return self.path / STATE_NAME

    @property
    def model(self) -> Path:
        return self.path / "model.zip"

    @property
    def stats(self) -> Path:
        return stats_path(self.model)

    @property
    def best_model(self) -> Path:
        return self.path / "best_model.zip"

    @property
    def evaluation(self) -> Path:
        return self.path / "evaluation.json"

    @property
    def progress(self) -> Path:
        return self.path / "progress.csv"

    @property
    def evaluations(self) -> Path:
        return self.path / "evaluations.csv"

    @property
    def curve(self) -> Path:
        return self.path / "learning_curve.png"

    @property
    def tensorboard(self) -> Path:
        return self.path / "tb"

    @property
    def checkpoints(self) -> Path:
        return self.path / "checkpoints"

    @property
    def latest(self) -> Path:
        return self.checkpoints / "latest.json"

    @property
    def replay_buffer(self) -> Path:
        return self.checkpoints / "replay_buffer.npz"

    @property
    def marker(self) -> Path:
        return self.path / MARKER_NAME

    @property
    def lock_file(self) -> Path:
        return self.path / LOCK_NAME

    # ----------------------------------------------------------------- checks
    def is_run(self) -> bool:
        """A run folder of any flexmas-train (marked or not): ``config.json`` or the state."""
        return any((self.path / m).exists() for m in _RUN_FILES)

    def marker_problem(self) -> str | None:
        """None if the folder holds a valid marker, else why not (a phrase)."""
        m = self.marker
        if not m.is_file() or m.is_symlink():
            return f"no {MARKER_NAME} marker"
        try:
            doc = json.loads(m.read_text())
        except (OSError, UnicodeDecodeError, ValueError):
            return f"{MARKER_NAME} is not a flexmas-train marker"
        if (
            not isinstance(doc, dict)
            or doc.get("format") != MARKER_FORMAT
            or doc.get("package") != "flexmas_env"
        ):
            return f"{MARKER_NAME} is not a flexmas-train marker"
        version = doc.get("version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            return f"{MARKER_NAME} has no valid version"
        if version > MARKER_VERSION:
            return (
                f"{MARKER_NAME} version {version} is newer than this flexmas-train knows "
                f"({MARKER_VERSION})"
            )
        return None

    def is_marked(self) -> bool:
        """The folder holds a valid marker: flexmas-train made it (``--force`` may clear it)."""
        return self.marker_problem() is None

    def write_marker(self) -> None:
        from importlib import metadata

        try:
            version = metadata.version("flexmas_env")
        except metadata.PackageNotFoundError:  # pragma: no cover - a source tree
            version = None
        write_json(
            self.marker,
            {
                "format": MARKER_FORMAT,
                "version": MARKER_VERSION,
                "package": "flexmas_env",
                "package_version": version,
                "written_by": "flexmas-train",
                "created_at": _now(),
            },
        )

    def _owned(self, child: Path) -> bool:
        name = child.name
        if name in _OWNED_FILES or name in _OWNED_FOLDERS:
            return True
        return any(fnmatch.fnmatchcase(name, pat) for pat in _OWNED_TEMPORARIES)

    def clear(self) -> list[str]:
        """Remove what a run writes (module docstring) and nothing else; the names kept."""
        kept = []
        for child in sorted(self.path.iterdir()):
            if not self._owned(child):
                kept.append(child.name)
            elif child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
        return kept

    def prepare(self, force: bool = False, resume: bool = False, lock: bool = False) -> None:
        """Create the folder (or check the existing one) and prove it writable.

        A new or empty folder is used as it is (and marked). An existing non-empty
        folder is refused unless ``resume`` (it must be a run folder: marked or not)
        or ``force`` (it must hold flexmas-train's marker; what a run writes is then
        removed, anything else stays); a folder without the marker is never cleared.
        With ``lock`` the folder's lock is taken first (module docstring) and held
        until :meth:`unlock` (released again here if the folder is refused).

        Raises
        ------
        RunDirError
            One line naming the folder.
        """
        p = self.path
        if p.exists() and not p.is_dir():
            raise RunDirError(f"--out {p}: exists and is not a folder")
        if resume and not p.is_dir():
            raise RunDirError(f"--resume: no run folder {p}")
        self.created = not p.exists()
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunDirError(f"--out {p}: not writable: {exc.strerror or exc}") from None
        try:
            if lock:
                self.lock_note = self.lock()
            self._check(force, resume)
            fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=p)
            os.write(fd, b"ok")
            os.close(fd)
            os.unlink(probe)
            if not resume:
                self.write_marker()
                self.marked = True
        except OSError as exc:
            self.discard_if_empty()
            raise RunDirError(f"--out {p}: not writable: {exc.strerror or exc}") from None
        except BaseException:
            self.discard_if_empty()
            raise

    def _check(self, force: bool, resume: bool) -> None:
        """:meth:`prepare`'s refusals (one-line RunDirError); ``force`` clears the run."""
        p = self.path
        busy = any(c.name != LOCK_NAME for c in p.iterdir())
        if resume:
            if not self.config.is_file():
                raise RunDirError(f"--resume: {p} holds no run (no config.json)")
        elif busy:
            if not force:
                raise RunDirError(
                    f"--out {p}: the folder exists and is not empty; pass --force to replace "
                    "the run in it, --resume to continue it, or choose another folder"
                )
            problem = self.marker_problem()
            if problem is not None:
                what = (
                    "a run folder of an older flexmas-train"
                    if self.is_run()
                    else "not a flexmas-train run folder"
                )
                raise RunDirError(
                    f"--out {p}: {what} ({problem}); --force clears only folders "
                    "flexmas-train marked: remove it yourself or choose another folder"
                )
            self.clear()

    def discard_if_empty(self) -> None:
        """Undo :meth:`prepare` when nothing else was written: the lock, the marker, and the
        folder if :meth:`prepare` created it."""
        self.unlock()
        if self.marked:
            others = [c for c in self.path.iterdir() if c.name not in (MARKER_NAME, LOCK_NAME)]
            if not others:
                with contextlib.suppress(OSError):
                    self.marker.unlink()
                self.marked = False
        if self.created:
            with contextlib.suppress(OSError):
                self.path.rmdir()

    # ------------------------------------------------------------------- lock
    def lock(self) -> str | None:
        """Take the folder's lock (module docstring); the note of a stale lock taken over.

        Raises
        ------
        RunDirError
            The folder is in use (one line naming the holder's pid and host), or the lock
            cannot be taken on this file system.
        """
        if self._lock_fd is not None:
            return None
        path = self.lock_file
        for _ in range(100):  # the holder may remove the file between open and flock
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, _file_mode())
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder_text(_read_holder(fd))
                os.close(fd)
                raise RunDirError(
                    f"--out {self.path}: in use by {holder} ({path}); wait for it to end, "
                    "or choose another folder"
                ) from None
            except OSError as exc:
                os.close(fd)
                raise RunDirError(
                    f"--out {self.path}: cannot lock {path}: {exc.strerror or exc}"
                ) from None
            if _same_file(fd, path):
                break
            os.close(fd)
        else:  # pragma: no cover - another process removing it 100 times in a row
            raise RunDirError(f"--out {self.path}: cannot lock {path}: it keeps disappearing")
        try:
            note = self._stale_note(_read_holder(fd))
        except RunDirError:
            os.close(fd)
            raise
        doc = {"pid": os.getpid(), "host": socket.gethostname(), "since": _now()}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(doc) + "\n").encode(), 0)
        self._lock_fd = fd
        return note

    def _stale_note(self, holder: dict[str, Any] | None) -> str | None:
        """None (no holder, or this process), the note of a stale lock, or RunDirError:
        the file names a live process of this host or a process of another host."""
        if holder is None or (holder["pid"] == os.getpid() and holder["host"] == _host()):
            return None
        text = _holder_text(holder)
        if holder["host"] != _host():
            raise RunDirError(
                f"--out {self.path}: locked by {text}, which cannot be checked from this host "
                f"({_host()}); if it is gone, remove {self.lock_file}"
            )
        if _pid_alive(holder["pid"]):  # a file system without flock: the pid decides
            raise RunDirError(
                f"--out {self.path}: in use by {text} ({self.lock_file}); wait for it to end, "
                "or choose another folder"
            )
        return f"{self.lock_file}: a stale lock of {text}, which no longer runs; taking it over"

    def unlock(self) -> None:
        """Release the lock of :meth:`lock` (its file removed first); no-op if not held."""
        fd, self._lock_fd = self._lock_fd, None
        if fd is None:
            return
        try:
            if _same_file(fd, self.lock_file):
                self.lock_file.unlink()
        except OSError:
            pass
        finally:
            os.close(fd)

    # ----------------------------------------------------------------- writes
    def write_config(self, config: dict[str, Any]) -> None:
        write_json(self.config, config)

    def read_state(self) -> dict[str, Any]:
        try:
            doc = json.loads(self.state.read_text())
        except (OSError, ValueError):
            return {}
        return doc if isinstance(doc, dict) else {}

    def write_state(self, drop: tuple[str, ...] = (), **fields: Any) -> dict[str, Any]:
        """Update ``run_state.json`` with ``fields`` (and ``updated_at``), without ``drop``."""
        doc = {k: v for k, v in self.read_state().items() if k not in drop}
        doc.update(fields)
        doc["updated_at"] = _now()
        write_json(self.state, doc)
        return doc

    def save_model(self, model: Any, vec_normalize: Any, path: Path) -> None:
        """``model`` to ``path`` (atomically) and its statistics beside it."""
        tmp = path.with_name(f".{path.stem}.tmp.zip")
        model.save(tmp)
        os.replace(tmp, path)
        save_stats(vec_normalize, stats_path(path))

    def save_checkpoint(
        self, model: Any, vec_normalize: Any, keep: int = 0, replay_buffer: bool = False
    ) -> dict[str, Any]:
        """A checkpoint at ``model.num_timesteps``; ``latest.json`` last. Returns its entry."""
        n = int(model.num_timesteps)
        self.checkpoints.mkdir(exist_ok=True)
        path = self.checkpoints / f"step_{n:012d}_model.zip"
        self.save_model(model, vec_normalize, path)
        entry = {
            "num_timesteps": n,
            "model": path.name,
            "normalization": stats_path(path).name,
            "saved_at": _now(),
        }
        if replay_buffer and getattr(model, "replay_buffer", None) is not None:
            save_replay_buffer(model.replay_buffer, self.replay_buffer)
            entry["replay_buffer"] = self.replay_buffer.name
        write_json(self.latest, entry)
        if keep > 0:
            old = sorted(self.checkpoints.glob("step_*_model.zip"))[:-keep]
            for p in old:
                if p != path:
                    p.unlink(missing_ok=True)
                    stats_path(p).unlink(missing_ok=True)
        return entry

    def latest_checkpoint(self) -> dict[str, Any] | None:
        """The newest complete checkpoint, with absolute paths; None if the run saved none.

        ``latest.json`` names it; if the checkpoint it names is incomplete (its model or
        statistics missing), the newest complete ``step_<N>_model.zip`` with its
        statistics is taken instead, and the entry's ``note`` says so (its
        ``replay_buffer`` then is not used: it belongs to the newer checkpoint).
        Nothing outside ``checkpoints/`` is ever named in the result.

        Raises
        ------
        RunDirError
            One line naming ``latest.json``: unreadable, of the wrong types, or naming a
            file outside ``checkpoints/``; or no complete checkpoint is left.
        """
        entry = self._read_latest() if (self.latest.exists() or self.latest.is_symlink()) else None
        note = None
        if entry is not None:
            model = entry["model"]
            missing = [p.name for p in (model, stats_path(model)) if not _regular(p)]
            if not missing:
                return entry
            note = f"checkpoint {model.name} of {self.latest} is incomplete ({missing[0]} missing)"
        found = []
        if self.checkpoints.is_dir():
            for p in self.checkpoints.glob("step_*_model.zip"):
                n = _step_of(p.name)
                if n is not None and _regular(p) and _regular(stats_path(p)):
                    found.append((n, p))
        if not found:
            if note is not None:
                raise RunDirError(f"{note} and no other complete checkpoint is left")
            return None
        n, model = max(found)
        note = (note or f"{self.latest} is missing") + f"; resuming from {model.name}"
        if self.replay_buffer.is_file():
            note += " (SAC: with an empty replay buffer; the saved one is of another checkpoint)"
        return {
            "num_timesteps": n,
            "model": model,
            "normalization": stats_path(model),
            "note": note,
        }

    def _read_latest(self) -> dict[str, Any]:
        where = self.latest
        if self.latest.is_symlink():
            raise RunDirError(f"{where}: a symbolic link; refusing to follow it")
        try:
            entry = json.loads(self.latest.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            msg = exc.strerror if isinstance(exc, OSError) else str(exc).splitlines()[0]
            raise RunDirError(f"{where}: cannot read it ({msg})") from None
        if not isinstance(entry, dict):
            raise RunDirError(f"{where}: must hold a JSON object, got {type(entry).__name__}")
        n = entry.get("num_timesteps")
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise RunDirError(f"{where}: num_timesteps must be an integer >= 0, got {n!r}")
        name = entry.get("model")
        if not isinstance(name, str) or _step_of(name) is None:
            raise RunDirError(
                f"{where}: model must be the name of a checkpoint step_<N>_model.zip in "
                f"{self.checkpoints}, got {name!r}; refusing to follow it"
            )
        if _step_of(name) != n:
            raise RunDirError(f"{where}: model {name} does not match num_timesteps {n}")
        out = dict(entry, model=self._inside(name, "model"))
        out["normalization"] = stats_path(out["model"])
        if "replay_buffer" in entry:
            rb = entry["replay_buffer"]
            if rb != self.replay_buffer.name:
                raise RunDirError(
                    f"{where}: replay_buffer must be {self.replay_buffer.name!r}, got {rb!r}; "
                    "refusing to follow it"
                )
            out["replay_buffer"] = self._inside(rb, "replay_buffer")
        return out

    def _inside(self, name: str, key: str) -> Path:
        """``checkpoints/name``, refused unless it is (or would be) a plain file there."""
        p = self.checkpoints / name
        if p.is_symlink() or p.resolve().parent != self.checkpoints.resolve():
            raise RunDirError(
                f"{self.latest}: {key} {name!r} is not a file in {self.checkpoints}; "
                "refusing to follow it"
            )
        return p


def _host() -> str:
    return socket.gethostname()


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this host (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _same_file(fd: int, path: Path) -> bool:
    """Whether the open file ``fd`` is still the file at ``path``."""
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _read_holder(fd: int) -> dict[str, Any] | None:
    """The holder a lock file names (``pid``, ``host``, ``since``), or None if it names none."""
    try:
        doc = json.loads(os.pread(fd, 4096, 0).decode() or "null")
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(doc, dict):
        return None
    pid, host = doc.get("pid"), doc.get("host")
    if isinstance(pid, bool) or not isinstance(pid, int) or pid < 1 or not isinstance(host, str):
        return None
    since = doc.get("since")
    return {"pid": pid, "host": host, "since": since if isinstance(since, str) else None}


def _holder_text(holder: dict[str, Any] | None) -> str:
    if holder is None:
        return "another flexmas-train (starting; its lock names no process yet)"
    since = f", since {holder['since']}" if holder["since"] else ""
    return f"flexmas-train process {holder['pid']} on {holder['host']}{since}"


def _step_of(name: str) -> int | None:
    """``N`` of a checkpoint name ``step_<N>_model.zip`` (digits only), else None."""
    prefix, suffix = "step_", "_model.zip"
    if not (name.startswith(prefix) and name.endswith(suffix)):
        return None
    digits = name[len(prefix) : -len(suffix)]
    return int(digits) if digits.isascii() and digits.isdigit() else None


def _regular(p: Path) -> bool:
    return p.is_file() and not p.is_symlink()


# ------------------------------------------------------------------ replay buffer
_RB_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def save_replay_buffer(buffer: Any, path: Path) -> None:
    """The filled part of an SB3 ``ReplayBuffer`` as a ``.npz`` of arrays (no pickle)."""
    n = buffer.buffer_size if buffer.full else buffer.pos
    arrays: dict[str, Any] = {"pos": np.int64(buffer.pos), "full": np.bool_(buffer.full)}
    for name in _RB_ARRAYS:
        arr = getattr(buffer, name, None)
        if arr is not None:
            arrays[name] = arr[:n]
    tmp = path.with_name(path.name + ".tmp.npz")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    os.replace(tmp, path)


def load_replay_buffer(buffer: Any, path: Path) -> int:
    """Fill an SB3 ``ReplayBuffer`` (same size and slots) from :func:`save_replay_buffer`'s
    file; returns the transitions restored (per slot)."""
    with np.load(path, allow_pickle=False) as data:
        n = None
        for name in _RB_ARRAYS:
            if name not in data.files or getattr(buffer, name, None) is None:
                continue
            arr = data[name]
            dst = getattr(buffer, name)
            if arr.shape[1:] != dst.shape[1:] or arr.shape[0] > dst.shape[0]:
                raise ValueError(f"{path}: replay buffer of another shape ({name})")
            dst[: arr.shape[0]] = arr
            n = arr.shape[0]
        buffer.pos = int(data["pos"])
        buffer.full = bool(data["full"])
    return int(n or 0)
