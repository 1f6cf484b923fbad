"""The project's modules import in one direction: no import cycle, and in-function imports
of project modules only where they keep an optional or heavy dependency out of an import.

The rule (docs/architecture.md): the graph is built from every ``import`` statement
(``ast``), at module level and inside functions alike, so a cycle dodged with an
in-function import is still a cycle. ``if TYPE_CHECKING:`` blocks are not imports. An
in-function import of a project module is allowed when that module's module-level
imports reach torch, stable-baselines3, Ray, TorchRL, BenchMARL, tensorboard or
matplotlib (it keeps them optional, or out of a light import); :data:`PENDING` lists
any other one still there (none now; an entry that is gone fails the test too).
"""

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("flexmas_env", "baselines", "training")
HEAVY = ("torch", "stable_baselines3", "ray", "torchrl", "benchmarl", "tensorboard", "matplotlib")
#: In-function imports of light project modules that remain, (importer, imported).
PENDING: set[tuple[str, str]] = set()


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*.py"):
            name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = p
    return out


MODULES = _modules()


def _target(mod: str) -> str | None:
    while mod not in MODULES and "." in mod:
        mod = mod.rsplit(".", 1)[0]
    return mod if mod in MODULES else None


def _imports(name: str) -> tuple[set[str], set[str], set[str]]:
    """(project modules imported at module level, in functions, external top names)."""
    path = MODULES[name]
    is_pkg = path.name == "__init__.py"
    top, inner, ext = set(), set(), set()

    def add(targets: list[str], in_fn: bool) -> None:
        for t in targets:
            mod = _target(t) if t.split(".")[0] in PACKAGES else None
            if mod is None:
                if not in_fn:
                    ext.add(t.split(".")[0])
            elif mod != name:
                (inner if in_fn else top).add(mod)

    def walk(node: ast.AST, in_fn: bool) -> None:
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, ast.If) and "TYPE_CHECKING" in ast.unparse(ch.test):
                continue
            if isinstance(ch, ast.Import):
                add([a.name for a in ch.names], in_fn)
            elif isinstance(ch, ast.ImportFrom):
                base = ch.module or ""
                if ch.level:
                    parts = name.split(".")[: len(name.split(".")) - ch.level + is_pkg]
                    base = ".".join([*parts, *([ch.module] if ch.module else [])])
                subs = [f"{base}.{a.name}" for a in ch.names]
                add([s if s in MODULES else base for s in subs], in_fn)
            elif isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef)):
                walk(ch, True)
            else:
                walk(ch, in_fn)

    walk(ast.parse(path.read_text()), False)
    return top, inner, ext


GRAPH = {m: _imports(m) for m in MODULES}


def _heavy(mod: str, seen: set[str] | None = None) -> bool:
    seen = set() if seen is None else seen
    if mod in seen:
        return False
    seen.add(mod)
    top, _, ext = GRAPH[mod]
    return bool(ext & set(HEAVY)) or any(_heavy(m, seen) for m in top)


def test_no_import_cycle_among_the_projects_modules():
    edges = {m: top | inner for m, (top, inner, _) in GRAPH.items()}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n) :] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m)
    known = [c for c in cycles if any((a, b) in PENDING for a, b in zip(c, c[1:]))]
    new = [c for c in cycles if c not in known]
    assert not new, "import cycles: " + "; ".join(" -> ".join(c) for c in new)


def test_in_function_imports_only_keep_heavy_dependencies_optional():
    bad = sorted(
        (m, n)
        for m, (_, inner, _) in GRAPH.items()
        for n in inner
        if not _heavy(n) and (m, n) not in PENDING
    )
    assert not bad, f"in-function imports of light project modules: {bad}"
    stale = sorted(p for p in PENDING if p[1] not in GRAPH.get(p[0], ((), (), ()))[1])
    assert not stale, f"PENDING lists imports that are gone: {stale}"


def _light(name: str) -> bool:
    parts = name.split(".")
    return not any(
        _heavy(".".join(parts[:k]))
        for k in range(1, len(parts) + 1)
        if ".".join(parts[:k]) in MODULES
    )


@pytest.mark.parametrize("name", sorted(m for m in MODULES if _light(m)))
def test_every_light_module_imports(name):
    importlib.import_module(name)


def test_baselines_never_imports_training():
    """``training/`` imports ``baselines/``'s shared pieces, never the reverse: the loaders of
    trained models reach ``baselines`` through the entry-point registry
    (:mod:`baselines.policy_loaders`)."""
    bad = sorted(
        (m, n)
        for m, (top, inner, _) in GRAPH.items()
        if m.split(".")[0] == "baselines"
        for n in top | inner
        if n.split(".")[0] == "training"
    )
    assert not bad, f"baselines imports training: {bad}"
