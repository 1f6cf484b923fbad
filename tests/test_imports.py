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


#: The layers of ``flexmas_env``, lowest first (docs/architecture.md). A module imports
#: only modules of its own layer or of a lower one; ``reference`` and ``core`` share a
#: rank and may not import each other; ``reference`` sees only physics and network.
LAYERS = {
    "flexmas_env.validation": 0,
    "flexmas_env.compile_cache": 0,
    "flexmas_env.physics": 1,
    "flexmas_env.network": 2,
    "flexmas_env.reference": 3,
    "flexmas_env.core": 3,
    "flexmas_env.envs": 4,
    "flexmas_env.analysis": 5,
    "flexmas_env.learning": 6,
    "flexmas_env.flexmas_v0": 7,
    "flexmas_env": 8,
}


def _layer(mod: str) -> str:
    parts = mod.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in LAYERS:
            return ".".join(parts[:k])
    raise KeyError(mod)


def test_every_module_of_the_package_belongs_to_a_layer():
    for m in MODULES:
        if m.split(".")[0] == "flexmas_env":
            assert _layer(m) in LAYERS


def test_the_package_imports_downward_by_layer():
    bad = []
    for m, (top, inner, _) in GRAPH.items():
        if m.split(".")[0] != "flexmas_env":
            continue
        lm = _layer(m)
        for n in top | inner:
            if n.split(".")[0] != "flexmas_env":
                bad.append((m, n, "imports baselines/training"))
                continue
            ln = _layer(n)
            if ln == lm:
                continue
            if LAYERS[ln] >= LAYERS[lm]:
                bad.append((m, n, f"{lm} (rank {LAYERS[lm]}) imports {ln} (rank {LAYERS[ln]})"))
    assert not bad, "imports against the layer order:\n" + "\n".join(map(str, bad))


def test_the_reference_controller_sees_only_physics_and_network():
    allowed = {"flexmas_env.validation", "flexmas_env.physics", "flexmas_env.network"}
    bad = sorted(
        (m, n)
        for m, (top, inner, _) in GRAPH.items()
        if m.startswith("flexmas_env.reference")
        for n in top | inner
        if _layer(n) not in allowed | {"flexmas_env.reference"}
    )
    assert not bad, f"reference imports above physics and network: {bad}"


# --- no re-exports ----------------------------------------------------------------------

SCANNED = ("flexmas_env", "baselines", "training", "tests", "benchmarks", "tools")


def _bound_here(tree: ast.Module) -> tuple[set[str], set[str], list[str] | None]:
    """(names a module defines itself, names it binds by import, its ``__all__``)."""
    own, imported, exported = set(), set(), None
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for n in ast.walk(t):
                    if isinstance(n, ast.Name):
                        own.add(n.id)
                        if n.id == "__all__":
                            exported = list(ast.literal_eval(node.value))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            imported |= {(a.asname or a.name).split(".")[0] for a in node.names}
        elif isinstance(node, (ast.If, ast.Try)):
            sub = ast.Module(body=list(ast.iter_child_nodes(node)), type_ignores=[])
            sub.body = [s for s in sub.body if isinstance(s, ast.stmt)]
            o, i, _ = _bound_here(sub)
            own |= o
            imported |= i
    return own, imported, exported


def _package_tree(mod: str) -> tuple[set[str], set[str], list[str] | None]:
    return _bound_here(ast.parse(MODULES[mod].read_text()))


PKG_BINDINGS = {m: _package_tree(m) for m in MODULES}


def _is_package(mod: str) -> bool:
    return MODULES[mod].name == "__init__.py"


def test_no_module_reexports_a_name_it_does_not_define():
    """A module's ``__all__`` lists only what it defines; a package ``__init__`` lists the
    public names of its layer (imported from where they live)."""
    bad = []
    for m, (own, imported, exported) in PKG_BINDINGS.items():
        if exported is None or _is_package(m):
            continue
        bad += [(m, n) for n in exported if n not in own]
    assert not bad, f"__all__ names not defined in the module: {bad}"


def _project_files() -> list[Path]:
    files = []
    for d in SCANNED:
        files += sorted((ROOT / d).rglob("*.py"))
    return files


def test_every_import_of_a_package_name_reaches_its_home():
    """``from flexmas_env.X import n`` (or ``baselines.X``, ``training.X``) names the module
    that defines ``n`` (or a package that exports ``n`` in its ``__all__``, or a submodule
    ``X.n``): no name is reached through a module that only imported it."""
    bad = []
    for path in _project_files():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom) or node.level:
                continue
            mod = node.module or ""
            if mod.split(".")[0] not in PACKAGES:
                continue
            assert mod in PKG_BINDINGS, f"{path.relative_to(ROOT)}: no module {mod}"
            own, _, exported = PKG_BINDINGS[mod]
            for a in node.names:
                if f"{mod}.{a.name}" in MODULES or a.name in own:
                    continue
                if _is_package(mod) and exported is not None and a.name in exported:
                    continue
                bad.append(f"{path.relative_to(ROOT)}: from {mod} import {a.name}")
    assert not bad, "names imported from a module that does not define them:\n" + "\n".join(bad)


def _module_aliases(tree: ast.Module) -> dict[str, str]:
    """Local names bound to project modules: ``import a.b as m``, ``from a import b``."""
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.asname and a.name in MODULES:
                    out[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            for a in node.names:
                if f"{node.module}.{a.name}" in MODULES:
                    out[a.asname or a.name] = f"{node.module}.{a.name}"
    return out


def _project_imports(mod: str) -> set[str]:
    """Names ``mod`` binds at module level by importing them from a project module."""
    out = set()
    for node in ast.parse(MODULES[mod].read_text()).body:
        if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").split(".")[0]
                                                 in PACKAGES):
            out |= {a.asname or a.name for a in node.names}
    return out


def test_attributes_of_project_modules_are_read_where_they_are_defined():
    """``m.n`` on a project module ``m`` (``from baselines import evaluate``;
    ``evaluate.Task``) reads a name ``m`` defines, not one it imported from another project
    module (a name it imported from a library, patched in a test, is its own business)."""
    bad = []
    for path in _project_files():
        tree = ast.parse(path.read_text())
        aliases = _module_aliases(tree)
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)):
                continue
            mod = aliases.get(node.value.id)
            if mod is None or f"{mod}.{node.attr}" in MODULES:
                continue
            own, _, exported = PKG_BINDINGS[mod]
            if node.attr in own or node.attr not in _project_imports(mod):
                continue
            if _is_package(mod) and exported is not None and node.attr in exported:
                continue
            bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value.id}.{node.attr}")
    assert not bad, "attributes read through a module that only imported them:\n" + "\n".join(
        sorted(set(bad))
    )
