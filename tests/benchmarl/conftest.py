"""tests/benchmarl: the BenchMARL tasks, in their own virtualenv (``make test-benchmarl``:
BenchMARL 1.5.2 pins torchrl < 0.12).

The whole folder is skipped where ``benchmarl`` does not import (the main ``.venv``).
"""

from __future__ import annotations

import importlib.util
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

if importlib.util.find_spec("benchmarl") is None:  # the main suite: nothing here is collected
    collect_ignore_glob = ["test_*.py"]
