"""The import graph of our four packages: no cycles, no private reach-ins, the layers.

(In a folder of its own: a test module directly in tests/ puts tests/ on sys.path, and
spawned workers then import tests/rasterizer — a folder without __init__ — as the
rasterizer package.)

Every `.py` file under rasterizer/, scenes/, reports/ and harness/ is parsed with `ast`
(nothing is imported); every import statement counts, at module level or inside a
function, and relative imports are resolved against the file's package. The rules:

(a) **No cycle** between modules: module A imports B when it names B (`import B`,
    `from B import name`, or `from P import b` where b is the module B = P.b), and no
    chain of such edges leads from B back to A. A package is its `__init__`: importing
    it (`from rasterizer.techniques import get`) is an edge to the `__init__`; importing
    one of its modules is not (Python runs the parent `__init__` first, but counting that
    would make every re-exporting `__init__` a cycle with its own modules). A failure
    names one cycle per group of modules that import each other, module by module.
(b) **No private reach-in**: a private name (one leading underscore; dunder names like
    `__version__` are public) is used only inside the module that defines it. So
    `from .cli import _cache` and `shadow_map._unit` (an attribute of a name bound to
    one of our modules) fail. A *module* bound to an underscore alias
    (`from . import clip as _clip`) is fine: the alias is the importer's own name, the
    module is public. A private *module* (a file named `_x.py`) is private to its
    package: the modules of that package (and of its sub-packages) may import it
    (`from . import _helpers`), no module outside may.
(c) **Layers**: `scenes` imports none of the other three; `rasterizer` imports `scenes`
    only; `reports` imports none of ours; `harness` may import all three.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("rasterizer", "scenes", "reports", "harness")
#: package → the other packages of ours it may import.
ALLOWED = {"scenes": set(), "rasterizer": {"scenes"}, "reports": set(),
           "harness": {"rasterizer", "scenes", "reports"}}


def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


@dataclass
class Module:
    name: str  # dotted: harness.cli, rasterizer.techniques (its __init__)
    path: Path
    is_package: bool
    tree: ast.Module = field(repr=False)

    @property
    def package(self) -> str:
        """The package relative imports start from."""
        return self.name if self.is_package else self.name.rpartition(".")[0]


@cache
def modules() -> dict[str, Module]:
    found = {}
    for top in PACKAGES:
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            package = parts[-1] == "__init__"
            if package:
                parts.pop()
            name = ".".join(parts)
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            _link_parents(tree)
            found[name] = Module(name, path, package, tree)
    return found


def where(module: Module, node: ast.AST) -> str:
    return f"{module.path.relative_to(ROOT)}:{node.lineno}"


def resolve_from(module: Module, node: ast.ImportFrom) -> str:
    """The dotted module a `from X import …` reads from."""
    if not node.level:
        return node.module or ""
    base = module.package.split(".")
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def private_module_allowed(importer: str, target: str) -> bool:
    """A module whose own name is private (`_x.py`) may be imported from inside its package."""
    parent, _, last = target.rpartition(".")
    return not is_private(last) or importer == parent or importer.startswith(parent + ".")


@dataclass(frozen=True)
class Imports:
    edges: tuple  # ((target module, "file:line"), …)
    private: tuple  # ("file:line: what", …)
    bindings: dict = field(hash=False)  # local name → our module it is bound to


@cache
def imports_of(name: str) -> Imports:
    mods = modules()
    module = mods[name]
    edges, private, bindings = [], [], {}
    for node in ast.walk(module.tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] not in PACKAGES:
                    continue
                target = alias.name
                if target in mods:
                    edges.append((target, where(module, node)))
                    if not private_module_allowed(name, target):
                        private.append(f"{where(module, node)}: import {target} (a private module of another package)")
                if alias.asname:
                    bindings[alias.asname] = target
                else:
                    bindings[target.split(".")[0]] = target.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            source = resolve_from(module, node)
            if source.split(".")[0] not in PACKAGES:
                continue
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                if sub in mods:  # a module: `from . import clip [as _clip]`
                    edges.append((sub, where(module, node)))
                    bindings[alias.asname or alias.name] = sub
                    if not private_module_allowed(name, sub):
                        private.append(f"{where(module, node)}: from {source} import {alias.name} "
                                       "(a private module of another package)")
                    continue
                if source in mods:
                    edges.append((source, where(module, node)))
                if alias.name != "*" and is_private(alias.name) and source != name:
                    private.append(f"{where(module, node)}: from {source} import {alias.name}")
    private += attribute_reach_ins(module, bindings)
    private.sort(key=lambda text: int(text.split(":")[1]))
    return Imports(tuple(edges), tuple(private), bindings)


def dotted(node: ast.AST) -> list[str] | None:
    """`a.b.c` → ["a", "b", "c"]; None for anything but a chain of names."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return [node.id] + parts[::-1]


def attribute_reach_ins(module: Module, bindings: dict) -> list[str]:
    """`x._y` where x is bound to one of our modules (following sub-modules: `a.b._c`)."""
    mods, found = modules(), []
    for node in ast.walk(module.tree):
        if not isinstance(node, ast.Attribute) or isinstance(getattr(node, "parent", None), ast.Attribute):
            continue
        parts = dotted(node)
        if not parts or parts[0] not in bindings:
            continue
        target = bindings[parts[0]]
        for attr in parts[1:]:
            if is_private(attr) and target != module.name:
                found.append(f"{where(module, node)}: {'.'.join(parts)} ({target}.{attr} is private)")
                break
            if f"{target}.{attr}" not in mods:
                break
            target = f"{target}.{attr}"
    return found


def _link_parents(tree: ast.AST) -> None:
    for parent in ast.walk(tree):
        for child in ast.iter_child_nodes(parent):
            child.parent = parent


def graph() -> dict[str, set[str]]:
    return {name: {t for t, _ in imports_of(name).edges if t != name} for name in modules()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (as a module path that returns to its start) per strongly connected
    component of more than one module (Tarjan's algorithm, iteratively)."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []
    counter = [0]

    def strongconnect(start):
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    component = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        component.append(w)
                        if w == v:
                            break
                    if len(component) > 1:
                        components.append(set(component))

    for v in sorted(edges):
        if v not in index:
            strongconnect(v)
    return [cycle_in(edges, c) for c in components]


def cycle_in(edges: dict[str, set[str]], component: set[str]) -> list[str]:
    """A shortest cycle through the component's first module (breadth-first)."""
    start = min(component)
    previous = {start: None}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(edges[v] & component):
            if w == start:
                path = [v]
                while previous[path[-1]] is not None:
                    path.append(previous[path[-1]])
                return path[::-1] + [start]
            if w not in previous:
                previous[w] = v
                queue.append(w)
    return sorted(component)  # unreachable for a strongly connected component


# --------------------------------------------------------------------------- the rules


def test_the_packages_are_found():
    names = modules()
    assert {"harness.cli", "rasterizer", "scenes.loader", "reports"} <= set(names)


def test_no_import_cycles():
    found = cycles(graph())
    assert not found, "import cycles:\n" + "\n".join(" → ".join(c) for c in found)


def test_no_private_names_across_modules():
    found = [p for name in sorted(modules()) for p in imports_of(name).private]
    assert not found, "private names used outside their module:\n" + "\n".join(found)


def test_layers():
    found = []
    for name in sorted(modules()):
        mine = name.split(".")[0]
        for target, at in imports_of(name).edges:
            theirs = target.split(".")[0]
            if theirs != mine and theirs not in ALLOWED[mine]:
                found.append(f"{at}: {mine} imports {target}")
    assert not found, "layer violations:\n" + "\n".join(found)


# --------------------------------------------------------------------------- the checker itself


def _tree_of(text: str, name: str, package: bool = False) -> Module:
    tree = ast.parse(text)
    _link_parents(tree)
    return Module(name, ROOT / (name.replace(".", "/") + ".py"), package, tree)


def test_the_cycle_finder_reports_a_cycle_and_only_cycles():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_relative_imports_resolve_against_the_package():
    mod = _tree_of("from ..passes import x\nfrom . import y\nfrom .z import w\n", "rasterizer.techniques.mirror")
    froms = [n for n in ast.walk(mod.tree) if isinstance(n, ast.ImportFrom)]
    assert [resolve_from(mod, n) for n in froms] == ["rasterizer.passes", "rasterizer.techniques",
                                                      "rasterizer.techniques.z"]
    package = _tree_of("from . import y\n", "rasterizer.techniques", package=True)
    (node,) = [n for n in ast.walk(package.tree) if isinstance(n, ast.ImportFrom)]
    assert resolve_from(package, node) == "rasterizer.techniques"


def test_private_attribute_of_a_module_is_found_and_an_underscore_alias_is_not():
    mod = _tree_of("from rasterizer import clip as _clip\nimport harness.cli\n"
                   "def f():\n    _clip.clip_polygon\n    harness.cli._cache()\n    _clip.__name__\n",
                   "rasterizer.example")
    found = attribute_reach_ins(mod, {"_clip": "rasterizer.clip", "harness": "harness"})
    assert len(found) == 1 and "harness.cli._cache" in found[0]


def test_a_private_module_is_private_to_its_package():
    assert private_module_allowed("scenes.loader", "scenes._validate")
    assert not private_module_allowed("harness.cli", "scenes._validate")
    assert private_module_allowed("harness.cli", "harness.tune")
