"""The texts generated from the env's declarations and documentation.

* :func:`docstring_block`: the code block of :mod:`flexmas_env.envs.parallel`'s docstring,
  section Arguments, from the option declarations (:mod:`flexmas_env.core.options`);
* :func:`options_table`: the option table of ``docs/environment.md``, between
  :data:`TABLE_START` and :data:`TABLE_END`, from the same declarations;
* :func:`environment_reference`: that module docstring itself (spaces, rewards, starting
  state, episode end, arguments, examples) as Markdown, between :data:`REFERENCE_START`
  and :data:`REFERENCE_END` of ``docs/environment.md``: the same text for readers of the
  repository as for ``help(flexmas_env.flexmas_v0)``.

``python -m tools.options_docs [docstring|table|reference]`` prints them (all three
without an argument); ``--write`` puts them in place, the docstring block first (the
reference is made from the docstring as written). ``tests/core/test_options.py`` checks
that both files hold exactly these texts.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

from flexmas_env.core.options import OPTIONS

__all__ = [
    "DOCSTRING_FILE",
    "ENVIRONMENT_PAGE",
    "REFERENCE_END",
    "REFERENCE_START",
    "TABLE_END",
    "TABLE_START",
    "docstring_block",
    "docstring_in_file",
    "environment_reference",
    "main",
    "markdown_from_docstring",
    "options_table",
    "reference_in_file",
    "table_in_file",
    "write",
]

ROOT = Path(__file__).resolve().parent.parent
#: The module whose docstring documents the env (and holds the generated Arguments block).
DOCSTRING_FILE = ROOT / "flexmas_env" / "envs" / "parallel.py"
#: The documentation page that holds the option table and the docstring as Markdown.
ENVIRONMENT_PAGE = ROOT / "docs" / "environment.md"
#: What precedes the docstring's block.
DOCSTRING_START = "## Arguments\n\n"
#: The markers around the option table of :data:`ENVIRONMENT_PAGE`.
TABLE_START = "<!-- options:start (python -m tools.options_docs --write) -->"
TABLE_END = "<!-- options:end -->"
#: The markers around the docstring of :data:`DOCSTRING_FILE` in :data:`ENVIRONMENT_PAGE`.
REFERENCE_START = "<!-- env-docstring:start (python -m tools.options_docs --write) -->"
REFERENCE_END = "<!-- env-docstring:end -->"

#: A Sphinx cross-reference such as :class:`~flexmas_env.core.engine.NetworkEngine`.
_ROLE = re.compile(r":(?:mod|class|func|data|meth|attr|obj|exc):`(~?)([^`\n]+)`")
#: An inline literal of reStructuredText, ``text`` (on one line).
_LITERAL = re.compile(r"``([^`\n]+)``")


def docstring_block() -> str:
    """The code block of :mod:`flexmas_env.envs.parallel`'s docstring, section Arguments."""
    lines = ["```python", "import flexmas_env", "env = flexmas_env.parallel_env("]
    for o in OPTIONS:
        head = f"    {o.name}={o.literal()},"
        lines.append(f"{head.ljust(35) if len(head) < 35 else head + ' '}# {o.line_help()}")
    lines += [")", "```"]
    return "\n".join(lines)


def options_table() -> str:
    """The option table of ``docs/environment.md`` (between the table markers)."""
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


def _role(match: re.Match[str]) -> str:
    target = match.group(2)
    return f"`{target.rsplit('.', 1)[-1] if match.group(1) else target}`"


def _markdown_line(line: str) -> str:
    """One prose line: cross-references and literals as code spans, headings one level down."""
    if line.startswith("#"):
        return "#" + line
    line = _LITERAL.sub(r"`\1`", _ROLE.sub(_role, line))
    return line[:-1] if line.endswith("::") else line


def markdown_from_docstring(doc: str) -> str:
    """A module docstring (reStructuredText-flavoured Markdown) as Markdown.

    The first line becomes the lead sentence, ``## Section`` headings become ``###``
    (the page has its own ``##`` heading above them), ``:role:`target``` and ``literal``
    become code spans, and a paragraph ending in ``::`` ends in ``:`` (its indented block
    is a code block in Markdown as well). Fenced code blocks are copied unchanged.
    """
    out, fenced = [], False
    for line in doc.strip("\n").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            out.append(line)
        else:
            out.append(line if fenced else _markdown_line(line))
    return "\n".join(out)


def environment_reference(source: str | None = None) -> str:
    """The docstring of :data:`DOCSTRING_FILE` (or of ``source``, its text) as Markdown."""
    text = DOCSTRING_FILE.read_text() if source is None else source
    doc = ast.get_docstring(ast.parse(text), clean=True)
    if doc is None:
        raise ValueError(f"{DOCSTRING_FILE}: no module docstring")
    return markdown_from_docstring(doc)


def _between(text: str, start: str, end: str) -> tuple[int, int]:
    i = text.find(start)
    j = text.find(end, i + len(start)) if i >= 0 else -1
    if i < 0 or j < 0:
        raise ValueError(f"cannot find the generated block ({start!r} ... {end!r})")
    return i + len(start), j


def _replace(text: str, start: str, end: str, new: str) -> str:
    i, j = _between(text, start, end)
    return text[:i] + "\n" + new + "\n" + text[j:]


def docstring_in_file(text: str) -> str:
    """The docstring block as it stands in ``flexmas_env/envs/parallel.py``'s text."""
    i = text.index(DOCSTRING_START) + len(DOCSTRING_START)
    j = text.index("\n```\n", i) + len("\n```")
    return text[i:j]


def table_in_file(text: str) -> str:
    """The option table as it stands in ``docs/environment.md``'s text."""
    i, j = _between(text, TABLE_START, TABLE_END)
    return text[i:j].strip("\n")


def reference_in_file(text: str) -> str:
    """The docstring's Markdown as it stands in ``docs/environment.md``'s text."""
    i, j = _between(text, REFERENCE_START, REFERENCE_END)
    return text[i:j].strip("\n")


def write() -> None:
    """Put the generated texts in ``flexmas_env/envs/parallel.py`` and ``docs/environment.md``."""
    text = DOCSTRING_FILE.read_text()
    old = docstring_in_file(text)
    DOCSTRING_FILE.write_text(
        text.replace(DOCSTRING_START + old, DOCSTRING_START + docstring_block(), 1)
    )
    page = ENVIRONMENT_PAGE.read_text()
    page = _replace(page, TABLE_START, TABLE_END, options_table())
    page = _replace(page, REFERENCE_START, REFERENCE_END, environment_reference())
    ENVIRONMENT_PAGE.write_text(page)


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.options_docs [docstring|table|reference] [--write]``."""
    args = sys.argv[1:] if argv is None else list(argv)
    if args == ["--write"]:
        write()
        return 0
    texts = {"docstring": docstring_block, "table": options_table,
             "reference": environment_reference}  # fmt: skip
    if len(args) > 1 or (args and args[0] not in texts):
        print(
            "usage: python -m tools.options_docs [docstring|table|reference|--write]",
            file=sys.stderr,
        )
        return 2
    for name in args or list(texts):
        print(texts[name]())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
