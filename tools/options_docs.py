"""The texts generated from the option declarations (:mod:`flexmas_env.core.options`).

* :func:`docstring_block`: the code block of :mod:`flexmas_env.envs.parallel`'s docstring,
  section Arguments;
* :func:`readme_table`: the README's option table, between :data:`README_START` and
  :data:`README_END`.

``python -m tools.options_docs [docstring|readme]`` prints them (both without an
argument); ``--write`` replaces them in ``flexmas_env/envs/parallel.py`` and ``README.md``.
``tests/core/test_options.py`` checks that both files hold exactly this text.
"""

from __future__ import annotations

import sys
from pathlib import Path

from flexmas_env.core.options import OPTIONS

__all__ = ["docstring_block", "readme_table", "README_START", "README_END", "write", "main"]

ROOT = Path(__file__).resolve().parent.parent
#: The files that hold the generated texts.
DOCSTRING_FILE = ROOT / "flexmas_env" / "envs" / "parallel.py"
README_FILE = ROOT / "README.md"
#: What precedes the docstring's block.
DOCSTRING_START = "## Arguments\n\n"


def docstring_block() -> str:
    """The code block of :mod:`flexmas_env.envs.parallel`'s docstring, section Arguments."""
    lines = ["```python", "import flexmas_env", "env = flexmas_env.parallel_env("]
    for o in OPTIONS:
        head = f"    {o.name}={o.literal()},"
        lines.append(f"{head.ljust(35) if len(head) < 35 else head + ' '}# {o.line_help()}")
    lines += [")", "```"]
    return "\n".join(lines)


#: The markers around the README's option table.
README_START = "<!-- options:start (python -m tools.options_docs --write) -->"
README_END = "<!-- options:end -->"


def readme_table() -> str:
    """The README's option table (between :data:`README_START` and :data:`README_END`)."""
    rows = [
        "| option | default | takes | unit | what |",
        "|---|---|---|---|---|",
    ]
    for o in OPTIONS:
        default = f"`{o.literal()}`"
        if o.default is None and o.default_text:
            default += f" ({o.default_text})"
        rows.append(f"| `{o.name}` | {default} | {o.allowed_text()} | {o.unit} | {o.help} |")
    return "\n".join(rows)


def _replace(text: str, start: str, end: str, new: str, where: Path) -> str:
    i = text.find(start)
    j = text.find(end, i + len(start))
    if i < 0 or j < 0:
        raise ValueError(f"{where}: cannot find the generated block ({start!r} ... {end!r})")
    return text[: i + len(start)] + new + text[j:]


def docstring_in_file(text: str) -> str:
    """The docstring block as it stands in ``envs/parallel.py``'s text."""
    i = text.index(DOCSTRING_START) + len(DOCSTRING_START)
    j = text.index("\n```\n", i) + len("\n```")
    return text[i:j]


def readme_in_file(text: str) -> str:
    """The option table as it stands in the README's text."""
    i = text.index(README_START) + len(README_START)
    return text[i : text.index(README_END, i)].strip("\n")


def write() -> None:
    """Put the generated texts in place in ``envs/parallel.py`` and ``README.md``."""
    text = DOCSTRING_FILE.read_text()
    old = docstring_in_file(text)
    DOCSTRING_FILE.write_text(
        text.replace(DOCSTRING_START + old, DOCSTRING_START + docstring_block(), 1)
    )
    text = README_FILE.read_text()
    README_FILE.write_text(
        _replace(text, README_START, README_END, "\n" + readme_table() + "\n", README_FILE)
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.options_docs [docstring|readme] [--write]``."""
    args = sys.argv[1:] if argv is None else list(argv)
    if args == ["--write"]:
        write()
        return 0
    texts = {"docstring": docstring_block, "readme": readme_table}
    if len(args) > 1 or (args and args[0] not in texts):
        print(
            "usage: python -m tools.options_docs [docstring|readme|--write]", file=sys.stderr
        )
        return 2
    for name in args or list(texts):
        print(texts[name]())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
