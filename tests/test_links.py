"""Every relative link and file reference in the tracked docs and docstrings resolves.

A user who clones the repository has exactly its files under version control, so a
reference must point at one of them: the tracked files (``git ls-files``) and the new
ones not ignored by ``.gitignore`` (``--others --exclude-standard``: what the next commit
adds), minus those deleted from the working tree. Checked:

* in every Markdown file (the README, ``CHANGELOG.md``, every page of ``docs/``; the
  tests assert that these are among the files read): each relative link ``[text](target)`` and
  image ``![alt](target)`` (resolved against the file's folder, as GitHub does;
  an anchor ``#...`` must be the slug of a heading of the target page), and
  every file reference in the text, code spans and code blocks included;
* in every Python file: every file reference in the docstrings (any
  bare string statement) and in the comments; other string literals (error
  messages, defaults) are code, not documentation, and are not read.

A *file reference* is a token that ends in a known file extension (``.md``,
``.py``, ``.json``, ...), or a folder path ending in ``/`` whose first part is a
top-level folder of the repository. It resolves when it names a file or folder of
the repository relative to the repository root or to the referring file's folder;
a bare name without a folder (``gains.py``) also resolves when some tracked
file has exactly that name (case-sensitive). Finally, ``docs/model.md section
N`` must name a section that the model specification has, the README's index links
every page of ``docs/``, and ``docs/architecture.md`` lists every module of the package,
the command lines, ``tools/`` and ``benchmarks/``.

Generated, git-ignored outputs (and placeholders such as ``PATH``) are exempt
through the commented allow-list :data:`GENERATED` below. In the files of
:data:`HISTORY` (the changelog) a code span followed by ``->`` names what a file was
called before (``old`` -> ``new``): it is not checked; what follows the arrow is.
"""

from __future__ import annotations

import ast
import io
import re
import subprocess
import tokenize
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path, PurePosixPath

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: References that name generated outputs (see ``.gitignore``) or placeholders, not
#: tracked files. A reference equal to an entry, or starting with an entry that ends in
#: "/", is exempt.
GENERATED: tuple[str, ...] = (
    # `make bench` (benchmarks/bench.py and its parts) writes them; results/* is git-ignored
    "results/bench.json",
    "results/bench_growth.png",
    "results/bench_ppo.json",
    "OUT/bench_ppo.json",
    # python benchmarks/closed_loop_tolerance.py writes it
    "results/closed_loop_tolerance.json",
    # `python benchmarks/reference_report.py --json FILE`, the example in its docstring
    "results/reference_report.json",
    # `python -m training.train --out runs/...` writes its models there; git-ignored
    "runs/",
    # BenchMARL's own entry point (in its package, not this repository)
    "run.py",
    # what training.train writes into its --out folder, beside each other
    "model.zip",
    "config.json",
    # placeholders for a path the user gives (`sb3:PATH`): PATH/model.zip, and SB3's
    # fallback name PATH.zip (baselines/policies.py, docs/evaluation.md)
    "PATH/",
    "PATH.zip",
    # placeholders for a run folder or an output folder the user names (training/, benchmarks/)
    "DIR/",
    "OUT/",
    "out/",
    # benchmarks/sweep_triggers.py writes it into its --out folder
    "sweep.md",
    # the two runs compared in the example of docs/evaluation.md ("diff two runs")
    "old/metrics.json",
    "new/metrics.json",
)

#: Files that record history: in them a code span followed by "->" is an old name.
HISTORY = ("CHANGELOG.md",)
_OLD_NAME_RE = re.compile(r"`[^`\n]+`(?=\s*->)")

#: Extensions that make a token a file reference.
EXTENSIONS = (
    "md", "py", "toml", "json", "csv", "png", "txt", "zip", "cfg", "ini", "yml", "yaml", "pdf",
)  # fmt: skip

#: The model specification whose numbered sections the code cites.
MODEL_SPEC = "docs/model.md"

_EXT = "|".join(EXTENSIONS)
_FILE_RE = re.compile(
    rf"(?<![\w/.\-])((?:\.\.?/)*(?:[\w\-]+/)*[\w\-]+(?:\.[\w\-]+)*\.(?:{_EXT}))(?![\w/\-])"
)
_DIR_RE = re.compile(r"(?<![\w/.\-])((?:\.\.?/)*(?:[\w\-]+/)+)(?![\w\-])")
_LINK_RE = re.compile(r"!?\[[^\]\n]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_SCHEME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*:")
_SECTION_RE = re.compile(
    re.escape(MODEL_SPEC) + r"[`*]*,?\s+(?:sections?|s\.)\s*(\d+)(?:\s*(?:-|–|and|,|/)\s*(\d+))?"
)
_HEADING_RE = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_SPEC_SECTION_RE = re.compile(r"^##\s+(\d+)\.\s")


@dataclass(frozen=True)
class Problem:
    """One reference that does not resolve."""

    where: str  # "path:line"
    ref: str
    why: str

    def __str__(self) -> str:
        return f"{self.where}: {self.ref!r}: {self.why}"


# ------------------------------------------------------------------------ the repository
@dataclass(frozen=True)
class Repo:
    """The tracked files of a repository, as POSIX paths relative to its root."""

    root: Path
    files: frozenset[str]

    @cached_property
    def folders(self) -> frozenset[str]:
        out = set()
        for f in self.files:
            parts = PurePosixPath(f).parts[:-1]
            for k in range(1, len(parts) + 1):
                out.add("/".join(parts[:k]))
        return frozenset(out)

    @cached_property
    def basenames(self) -> frozenset[str]:
        return frozenset(PurePosixPath(f).name for f in self.files)

    @cached_property
    def top_level(self) -> frozenset[str]:
        return frozenset(PurePosixPath(f).parts[0] for f in self.files)

    def read(self, path: str) -> str:
        return (self.root / path).read_text(encoding="utf-8")


#: ``git ls-files`` arguments: the tracked files and the untracked ones not ignored.
LS_FILES = ("git", "ls-files", "-z", "--cached", "--others", "--exclude-standard")


@lru_cache(maxsize=1)
def tracked_repo() -> Repo:
    try:
        out = subprocess.run(LS_FILES, cwd=ROOT, capture_output=True, check=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the files under version control are unknown")
    files = frozenset(f for f in out.split("\0") if f and (ROOT / f).is_file())
    return Repo(ROOT, files)


def _normalise(path: PurePosixPath) -> str | None:
    """``a/./b/../c`` -> ``a/c``; None if it leaves the root."""
    parts: list[str] = []
    for p in path.parts:
        if p in ("", "."):
            continue
        if p == "..":
            if not parts:
                return None
            parts.pop()
        else:
            parts.append(p)
    return "/".join(parts)


#: A bare file name (no folder) with one of these extensions names an output a command
#: writes (``evaluation.json``, ``learning_curve.png``, ``model.zip``), not a file of the
#: repository: exempt. Paths with a folder, and bare ``.md``/``.py``/``.toml`` names, are checked.
OUTPUT_EXTENSIONS = ("json", "csv", "png", "zip", "npz", "txt", "pdf")


def _generated(ref: str) -> bool:
    ref = ref.removeprefix("./")
    if "/" not in ref and ref.rsplit(".", 1)[-1] in OUTPUT_EXTENSIONS:
        return True
    return any(ref == g or (g.endswith("/") and ref.startswith(g)) for g in GENERATED)


def _resolve(repo: Repo, ref: str, source: str, *, bare_anywhere: bool = True) -> str | None:
    """The tracked file or folder ``ref`` names, or None."""
    ref = ref.rstrip("/")
    if not ref:
        return None
    here = PurePosixPath(source).parent
    for base in (here, PurePosixPath(".")):
        cand = _normalise(base / ref)
        if cand is not None and (cand in repo.files or cand in repo.folders):
            return cand
    if bare_anywhere and "/" not in ref and ref in repo.basenames:
        return ref
    return None


# --------------------------------------------------------------------------- headings
def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link: its text
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())  # drops `, *, :, ., ...
    return text.replace(" ", "-")


def _strip_fences(text: str) -> list[tuple[int, str, bool]]:
    """Lines of a Markdown text as ``(line number, line, inside a code block)``."""
    out = []
    fence: str | None = None
    for k, line in enumerate(text.splitlines(), start=1):
        m = re.match(r"^\s*(```+|~~~+)", line)
        if m:
            if fence is None:
                fence = m.group(1)[:3]
            elif m.group(1).startswith(fence):
                fence = None
            out.append((k, line, True))
            continue
        out.append((k, line, fence is not None))
    return out


def anchors(text: str) -> frozenset[str]:
    """The anchors of a Markdown text's headings (duplicates get ``-1``, ``-2``, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for _, line, code in _strip_fences(text):
        m = None if code else _HEADING_RE.match(line)
        if m:
            base = slug(m.group(2))
            n = seen.get(base, 0)
            out.add(base if n == 0 else f"{base}-{n}")
            seen[base] = n + 1
    return frozenset(out)


def spec_sections(text: str) -> frozenset[int]:
    """The numbers of the ``## N. Title`` sections of the model specification."""
    return frozenset(
        int(m.group(1)) for line in text.splitlines() if (m := _SPEC_SECTION_RE.match(line))
    )


# ------------------------------------------------------------------------------ checks
def check_text(repo: Repo, source: str, text: str, first_line: int = 1) -> list[Problem]:
    """File references and ``docs/model.md section N`` in a piece of prose or code."""
    problems: list[Problem] = []
    lines = text.splitlines()
    for k, line in enumerate(lines):
        where = f"{source}:{first_line + k}"
        for m in _FILE_RE.finditer(line):
            ref = m.group(1)
            if not _generated(ref) and _resolve(repo, ref, source) is None:
                problems.append(Problem(where, ref, "no such file in the repository"))
        for m in _DIR_RE.finditer(line):
            ref = m.group(1)
            first = PurePosixPath(ref).parts[0]
            if first not in repo.top_level and first not in ("..", "."):
                continue  # e.g. "m/s/": not a repository path
            if not _generated(ref) and _resolve(repo, ref, source) is None:
                problems.append(Problem(where, ref, "no such folder in the repository"))
    if MODEL_SPEC in repo.files:
        have = spec_sections(repo.read(MODEL_SPEC))
        for m in _SECTION_RE.finditer(text):
            lo = int(m.group(1))
            hi = int(m.group(2)) if m.group(2) else lo
            at = first_line + text.count("\n", 0, m.start())
            for n in range(lo, max(lo, hi) + 1):
                if n not in have:
                    problems.append(
                        Problem(f"{source}:{at}", m.group(0), f"{MODEL_SPEC} has no section {n}")
                    )
    return problems


def check_markdown(repo: Repo, source: str, text: str) -> list[Problem]:
    """Links, anchors and file references of one Markdown file."""
    problems: list[Problem] = []
    prose: list[str] = []
    own = anchors(text)
    for k, line, code in _strip_fences(text):
        where = f"{source}:{k}"
        if not code:
            for m in _LINK_RE.finditer(line):
                target = m.group(1)
                if _SCHEME_RE.match(target):
                    continue  # http:, https:, mailto: ...
                path, _, anchor = target.partition("#")
                if path:
                    found = _resolve(repo, path, source, bare_anywhere=False)
                    if found is None:
                        if not _generated(path):
                            problems.append(Problem(where, target, "link target not found"))
                        continue
                    page = found
                else:
                    page = source
                if anchor and page.endswith(".md"):
                    names = own if page == source else anchors(repo.read(page))
                    if anchor.lower() not in names:
                        problems.append(Problem(where, target, f"no heading #{anchor} in {page}"))
            # the links are checked: blank their targets out of the prose
            line = _LINK_RE.sub(lambda m: m.group(0).replace(m.group(1), ""), line)
        if source in HISTORY:
            line = _OLD_NAME_RE.sub("``", line)  # `old` -> `new`: the old name is history
        prose.append(line)
    problems += check_text(repo, source, "\n".join(prose))
    return problems


def python_documentation(source: str) -> list[tuple[int, str]]:
    """The docstrings (bare string statements) and comments of a Python source, with lines."""
    pieces: list[tuple[int, str]] = []
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str)
        ):
            segment = ast.get_source_segment(source, node.value)
            if segment is not None:
                pieces.append((node.value.lineno, segment))
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            pieces.append((tok.start[0], tok.string))
    return sorted(pieces)


def check_python(repo: Repo, source: str, text: str) -> list[Problem]:
    """File references in the docstrings and comments of one Python file."""
    problems: list[Problem] = []
    for line, piece in python_documentation(text):
        problems += check_text(repo, source, piece, first_line=line)
    return problems


def _report(problems: list[Problem]) -> str:
    return f"{len(problems)} unresolved reference(s):\n" + "\n".join(map(str, problems))


# ------------------------------------------------------------------------------- tests
# The checker on synthetic texts. The bad references are built in string literals (which
# the checker does not read in Python files), so this file itself stays clean.
OLD_SPEC = "MODEL" + ".md"
SYNTHETIC_REPO_FILES = frozenset(
    {"README.md", "docs/model.md", "docs/other.md", "benchmarks/bench.py", "pkg/gains.py"}
)
SYNTHETIC_SPEC = "# Model\n\n## 1. One follower\n\n## 3. The graph\n\n### Sub heading\n"


class _FakeRepo(Repo):
    def read(self, path: str) -> str:
        return {"docs/model.md": SYNTHETIC_SPEC, "docs/other.md": "# Other page\n"}[path]


def _fake() -> Repo:
    return _FakeRepo(Path("/nonexistent"), SYNTHETIC_REPO_FILES)


def test_checker_catches_the_old_specification_name():
    md = (
        f"The model is in `{OLD_SPEC}` in the shared folder.\n"
        "See docs/model.md section 3 and `benchmarks/bench.py`; `make bench` writes "
        "`results/bench.json` and training writes `runs/ppo/model.zip`.\n"
    )
    problems = check_markdown(_fake(), "README.md", md)
    assert [(p.where, p.ref) for p in problems] == [("README.md:1", OLD_SPEC)]
    py = f'"""Spec: {OLD_SPEC} section 2."""\n\nx = "{OLD_SPEC} in a plain string: code"\n'
    py += f"# and {OLD_SPEC} s.3 in a comment\n"
    problems = check_python(_fake(), "pkg/gains.py", py)
    assert [(p.where, p.ref) for p in problems] == [
        ("pkg/gains.py:1", OLD_SPEC),
        ("pkg/gains.py:4", OLD_SPEC),
    ]


def test_checker_resolves_relative_paths_links_and_anchors():
    repo = _fake()
    md = (
        "[spec](model.md#3-the-graph) [up](../README.md) [sub](model.md#sub-heading)\n"
        "[bad anchor](model.md#4-errors) [gone](missing.md) [web](https://example.org/x.md)\n"
        "[self](#see-also) [img](../results/paper/tip.png)\n"
        "`gains.py` is found by name, `pkg/` is a folder, `docs/nothing/` is not.\n"
        "See docs/model.md section 4, docs/model.md sections 1-3.\n"
        "## See also\n"
    )
    problems = check_markdown(repo, "docs/other.md", md)
    got = [(p.where, p.ref) for p in problems]
    assert got == [
        ("docs/other.md:2", "model.md#4-errors"),
        ("docs/other.md:2", "missing.md"),
        ("docs/other.md:3", "../results/paper/tip.png"),
        ("docs/other.md:4", "docs/nothing/"),
        ("docs/other.md:5", "docs/model.md section 4"),
        ("docs/other.md:5", "docs/model.md sections 1-3"),  # no section 2
    ]
    # code blocks are read for file references too, and their headings are no anchors
    md = "```bash\npython benchmarks/nope.py\n# not a heading\n```\n[x](#not-a-heading)\n"
    got = [(p.where, p.ref) for p in check_markdown(repo, "README.md", md)]
    assert got == [("README.md:5", "#not-a-heading"), ("README.md:2", "benchmarks/nope.py")]


def test_the_old_names_of_the_changelog_are_history():
    md = (
        "- `flexmas_env/kernels.py` -> `pkg/gains.py`, `old/a.py` -> `new/b.py`\n"
        "- `old/c.py` is gone\n"
    )
    got = [(p.where, p.ref) for p in check_markdown(_fake(), "CHANGELOG.md", md)]
    assert got == [("CHANGELOG.md:1", "new/b.py"), ("CHANGELOG.md:2", "old/c.py")]
    refs = [p.ref for p in check_markdown(_fake(), "README.md", md)]  # only in HISTORY
    assert refs == ["flexmas_env/kernels.py", "old/a.py", "new/b.py", "old/c.py"]


def test_slug_follows_github():
    assert slug("4. Errors and the local interaction protocol") == (
        "4-errors-and-the-local-interaction-protocol"
    )
    assert slug("`flexmas-eval` and `raw_env`: the API") == "flexmas-eval-and-raw_env-the-api"
    assert anchors("# A\n## A\n") == {"a", "a-1"}


def markdown_files(repo: Repo) -> list[str]:
    """The Markdown files whose references are checked: every one of the repository."""
    return sorted(f for f in repo.files if f.endswith(".md"))


def test_markdown_references_resolve():
    repo = tracked_repo()
    problems: list[Problem] = []
    for path in markdown_files(repo):
        problems += check_markdown(repo, path, repo.read(path))
    assert not problems, _report(problems)


def test_every_documentation_page_is_checked():
    """The README, the changelog and every page of ``docs/`` on disk are among the checked
    files (a page that is not under version control, or ignored, would escape the check)."""
    checked = set(markdown_files(tracked_repo()))
    pages = {f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")}
    assert pages and {"README.md", "CHANGELOG.md"} | pages <= checked, sorted(
        ({"README.md", "CHANGELOG.md"} | pages) - checked
    )


def test_the_readme_indexes_every_documentation_page():
    readme = tracked_repo().read("README.md")
    linked = {m.group(1).partition("#")[0] for m in _LINK_RE.finditer(readme)}
    pages = {f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")}
    assert not pages - linked, f"the README links no {sorted(pages - linked)}"


#: The folders whose modules ``docs/architecture.md`` lists, one line each.
LISTED = ("flexmas_env", "baselines", "training", "tools", "benchmarks")


def test_the_architecture_page_lists_every_module():
    """Every module on disk (an empty ``__init__.py`` aside) is named on the page as a code
    span of its path; that every path named exists, the checks above see to."""
    text = tracked_repo().read("docs/architecture.md")
    named = set(re.findall(r"`([\w/]+\.py)`", text))
    modules = {
        p.relative_to(ROOT).as_posix()
        for top in LISTED
        for p in (ROOT / top).rglob("*.py")
        if p.name != "__init__.py" or p.read_text().strip()
    }
    assert not modules - named, f"docs/architecture.md does not list {sorted(modules - named)}"


def test_python_docstring_and_comment_references_resolve():
    repo = tracked_repo()
    problems: list[Problem] = []
    for path in sorted(f for f in repo.files if f.endswith(".py")):
        problems += check_python(repo, path, repo.read(path))
    assert not problems, _report(problems)


def test_model_specification_keeps_the_cited_section_numbers():
    repo = tracked_repo()
    if MODEL_SPEC not in repo.files:
        pytest.fail(f"{MODEL_SPEC} is not tracked")
    assert spec_sections(repo.read(MODEL_SPEC)) >= set(range(1, 9))
