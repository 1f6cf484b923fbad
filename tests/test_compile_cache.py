"""numba's cache folder: a read-only checkout with a read-only home still imports."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from flexmas_env.compile_cache import COMPILED_PACKAGES, can_write, fallback_needed

ROOT = Path(__file__).resolve().parents[1]


def test_the_fallback_is_needed_only_when_no_place_takes_a_file(tmp_path):
    pkg = tmp_path / "pkg"
    env = {"HOME": str(tmp_path / "home")}
    assert not fallback_needed(pkg, env, writable=lambda p: True)
    assert not fallback_needed(pkg, env, writable=lambda p: "home" in str(p))  # user cache
    assert not fallback_needed(pkg, env, writable=lambda p: "pkg" in str(p))  # in the tree
    assert fallback_needed(pkg, env, writable=lambda p: False)
    assert not fallback_needed(pkg, {**env, "NUMBA_CACHE_DIR": "/x"}, writable=lambda p: False)


def test_a_folder_under_a_regular_file_is_not_writable(tmp_path):
    (tmp_path / "f").write_text("")
    assert can_write(tmp_path / "new" / "sub")
    assert not can_write(tmp_path / "f" / "sub")


def test_a_tree_and_a_home_that_take_no_file_still_import_and_step(tmp_path):
    """Each compiled subpackage's ``__pycache__`` and the home are paths no one (not even
    root) can create a file in: numba alone raises 'no locator available'; the package
    warns once and caches in a temporary folder."""
    tree = tmp_path / "tree"
    shutil.copytree(
        ROOT / "flexmas_env", tree / "flexmas_env", ignore=shutil.ignore_patterns("__pycache__")
    )
    for p in COMPILED_PACKAGES:
        (tree / "flexmas_env" / p / "__pycache__").write_text("not a folder")
    (tmp_path / "afile").write_text("")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME=str(tmp_path / "afile" / "home"), PYTHONPATH=str(tree))
    code = (
        "import flexmas_env, numpy as np;"
        "e = flexmas_env.vector_env(1, horizon=0.01); e.reset_arrays(seed=[0]);"
        "e.step_arrays(np.zeros((1, 6, 4), np.float32)); print(flexmas_env.__file__)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == str(tree / "flexmas_env" / "__init__.py")
    warnings = [ln for ln in out.stderr.splitlines() if "RuntimeWarning" in ln]
    assert len(warnings) == 1 and "set NUMBA_CACHE_DIR" in warnings[0], out.stderr
