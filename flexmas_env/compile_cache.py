"""Where numba caches the compiled passes, and a fallback when it has nowhere to write.

The compiled functions of :mod:`flexmas_env.physics.pointwise`, :mod:`flexmas_env.core`
and :mod:`flexmas_env.reference.compiled` are cached on disk (``cache=True``). numba
writes the cache beside the sources (``__pycache__``) or, when that is not writable, in
the user's cache folder (``~/.cache/numba``); with neither (a read-only checkout and a
read-only home) it raises ``cannot cache function ...: no locator available`` at import.
:func:`ensure_cache_dir` runs before any of those modules is imported (from
``flexmas_env/__init__.py``): when neither place takes a file and ``NUMBA_CACHE_DIR`` is
not set, it points numba at a fresh temporary folder and warns once (the cache then
lasts as long as that folder). Set ``NUMBA_CACHE_DIR`` to a writable folder to keep the
cache across runs.

The lowest layer with :mod:`flexmas_env.validation`: it imports no other module of the
package.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

#: The subpackages whose modules compile with ``cache=True`` (their ``__pycache__``).
COMPILED_PACKAGES = ("physics", "core", "reference")


def can_write(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (made if missing): a real probe, not
    ``os.access`` (which says yes to root on a read-only mount)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def user_cache_dir(environ: Mapping[str, str]) -> Path:
    """numba's user-wide cache folder: ``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``."""
    base = environ.get("XDG_CACHE_HOME") or os.path.join(
        environ.get("HOME", os.path.expanduser("~")), ".cache"
    )
    return Path(base) / "numba"


def fallback_needed(
    package_dir: Path,
    environ: Mapping[str, str],
    writable: Callable[[Path], bool] = can_write,
    packages: Sequence[str] = COMPILED_PACKAGES,
) -> bool:
    """True when numba would find no cache locator: ``NUMBA_CACHE_DIR`` unset, a
    compiled subpackage's ``__pycache__`` not writable and the user cache not either."""
    if environ.get("NUMBA_CACHE_DIR"):
        return False
    if all(writable(package_dir / p / "__pycache__") for p in packages):
        return False
    return not writable(user_cache_dir(environ))


def ensure_cache_dir(package_dir: Path | None = None) -> str | None:
    """Give numba a writable cache folder if it has none; returns the folder set, or None.

    Sets ``numba.core.config.CACHE_DIR`` (read when a function is decorated, so this works
    whether or not numba was imported first) and ``NUMBA_CACHE_DIR`` for subprocesses.
    """
    here = Path(__file__).resolve().parent if package_dir is None else package_dir
    if not fallback_needed(here, os.environ):
        return None
    from numba.core import config

    folder = tempfile.mkdtemp(prefix="flexmas_env-numba-")
    setattr(config, "CACHE_DIR", folder)  # noqa: B010  (numba sets its config attributes at run time)
    os.environ["NUMBA_CACHE_DIR"] = folder
    warnings.warn(
        f"flexmas_env: neither {here} nor {user_cache_dir(os.environ)} is writable: numba "
        f"caches the compiled passes in {folder} for this run (set NUMBA_CACHE_DIR to a "
        "writable folder to keep them)",
        RuntimeWarning,
        stacklevel=2,
    )
    return folder


ensure_cache_dir()  # on import: ``flexmas_env/__init__.py`` imports this module first
