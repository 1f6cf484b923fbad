"""Package-level promises: the import is light and the public names exist."""

from __future__ import annotations

import subprocess
import sys


def test_import_does_not_pull_torch_sb3_or_matplotlib():
    code = (
        "import sys, flexmas_env; "
        "heavy = [m for m in ('torch', 'stable_baselines3', 'matplotlib') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_public_names():
    import flexmas_env

    for name in ("parallel_env", "env", "raw_env", "paper_scenario", "NetworkSimulator"):
        assert hasattr(flexmas_env, name)
    assert flexmas_env.parallel_env().possible_agents == [f"manipulator_{i}" for i in range(1, 7)]
