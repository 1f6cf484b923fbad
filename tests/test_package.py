"""Package-level promises: the import is light, the public names exist, the version is one,
and the README's quickstart runs as written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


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


def test_the_version_is_the_projects_and_the_changelogs():
    import flexmas_env

    # the [project] table's version line (tomllib is Python 3.11+; the project runs on 3.10)
    found = re.search(r'^version = "([^"]+)"$', (ROOT / "pyproject.toml").read_text(), re.M)
    assert found is not None
    version = found.group(1)
    assert flexmas_env.__version__ == version
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert re.search(rf"^## {re.escape(version)} \(", changelog, re.M), (
        f"CHANGELOG.md has no section for version {version}"
    )


#: The README's Python examples (its quickstart), in order.
README_EXAMPLES = re.findall(
    r"^```python\n(.*?)^```", (ROOT / "README.md").read_text(), re.S | re.M
)


def test_the_readme_has_its_quickstart():
    assert len(README_EXAMPLES) >= 3


@pytest.mark.parametrize("k", range(len(README_EXAMPLES)))
def test_each_readme_example_runs_as_written(k):
    """Each example in a fresh interpreter: it imports what it uses from the homes the
    README names, and runs to its end."""
    out = subprocess.run(
        [sys.executable, "-c", README_EXAMPLES[k]], capture_output=True, text=True, cwd=ROOT
    )
    assert out.returncode == 0, f"README example {k + 1} fails:\n{out.stderr[-3000:]}"
