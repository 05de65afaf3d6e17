"""Imports inside robust_rl run down the floors, form no circle, and take no private name from another package.

Every module of the package is read with ``ast`` (nothing is imported): top-level imports and imports inside
functions alike, ``import x`` and ``from x import y``, relative imports resolved against the importing module.
An import names the module it reaches: ``from pkg import sub`` reaches ``pkg.sub`` when ``sub`` is a submodule
that ``pkg/__init__.py`` does not bind itself, and ``pkg`` (its ``__init__``) otherwise.

Three rules, each a test:

- **no circles**: the module graph has no cycle, and neither has the graph of packages (a package is
  ``robust_rl.<name>``; the top-level modules together are ``robust_rl``) once the upward imports, which the
  floor rule reports, are left out: two packages of one floor may not import each other;
- **down the floors**: a module never imports a package on a higher floor than its own (``FLOORS``);
- **private stays home**: a name or module spelled ``_x`` is imported only from inside the package that owns it.

``KNOWN_VIOLATIONS`` lists what cannot be fixed yet, each with its reason; a listed violation that no longer
occurs fails the test too, so the list only shrinks.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = "robust_rl"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE

#: Floors, bottom to top. A module may import its own floor and the floors below it, never one above.
#: ``robust_rl`` stands for the top-level modules (``errors``, ``platform_info``, ``io``, ``_portable`` and the
#: package ``__init__``); ``specs`` (finding the shipped YAML by name) is a dependency-free helper beside them.
FLOORS: tuple[tuple[str, ...], ...] = (
    ("robust_rl", "specs"),
    ("envs", "attacks", "stats", "algos"),
    ("agents",),
    ("security", "eval"),
    ("train", "report", "leaderboard"),
    ("cli",),
)

#: (rule, what, reason). ``what`` is, per rule: "cycle" -> the modules (or "package <name>"s) of a strongly
#: connected component, sorted and joined by " <-> "; "floor" -> "importer -> imported module"; "private" ->
#: "importer -> module.name". Empty: every package keeps to its floor.
KNOWN_VIOLATIONS: tuple[tuple[str, str, str], ...] = (
    ("floor", "robust_rl.agents -> robust_rl.security",
     "robust_rl.agents.load_untrusted and .convert_stats, documented before the safe loader moved to "
     "robust_rl.security, still resolve (lazily, on first use)"),
)


@dataclass(frozen=True)
class Import:
    importer: str  # the importing module
    target: str  # the module the import reaches
    line: int
    name: str | None = None  # for ``from target import name``: the name taken (None when it is a submodule)


def _module_name(path: Path, root: Path, package: str) -> str:
    parts = [package, *path.relative_to(root).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _bound_names(tree: ast.Module) -> set[str]:
    """The names a module binds at its top level (imports, assignments, functions, classes)."""
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
    return names


def collect_imports(root: Path = ROOT, package: str = PACKAGE) -> tuple[set[str], list[Import]]:
    """(every module of the package, every import of one of its modules by another), read with ``ast``."""
    paths = {_module_name(p, root, package): p for p in sorted(root.rglob("*.py"))}
    trees = {m: ast.parse(p.read_text(), filename=str(p)) for m, p in paths.items()}
    is_pkg = {m: p.name == "__init__.py" for m, p in paths.items()}
    bound = {m: _bound_names(t) for m, t in trees.items() if is_pkg[m]}

    def owner(name: str) -> str | None:  # the longest prefix of a dotted name that is a module of ours
        while name and name not in paths:
            name = name.rpartition(".")[0]
        return name or None

    found: list[Import] = []
    for mod, tree in trees.items():
        here = mod if is_pkg[mod] else mod.rpartition(".")[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    target = owner(alias.name)
                    if target and alias.name.split(".")[0] == package:
                        found.append(Import(mod, target, node.lineno))
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                if source.split(".")[0] != package or owner(source) is None:
                    continue
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    if sub in paths and alias.name not in bound.get(source, set()):
                        found.append(Import(mod, sub, node.lineno))
                    else:
                        found.append(Import(mod, owner(source), node.lineno, alias.name))
    return set(paths), [i for i in found if i.target != i.importer]


def _package_of(module: str, root: Path = ROOT) -> str:
    """``<name>`` for a module inside the subpackage ``robust_rl.<name>``, ``robust_rl`` for a top-level module."""
    parts = module.split(".")
    if len(parts) > 1 and (root / parts[1]).is_dir():
        return parts[1]
    return PACKAGE


def _floor(package: str) -> int:
    for level, names in enumerate(FLOORS):
        if package in names:
            return level
    raise KeyError(package)


def find_cycles(graph: dict[str, set[str]]) -> list[tuple[list[str], list[str]]]:
    """(its nodes sorted, one cycle through them with the first node repeated at the end) for every strongly
    connected component of more than one node."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    nodes = sorted(set(graph) | {w for ws in graph.values() for w in ws})

    for start in nodes:  # Tarjan's algorithm, iterative
        if start in index:
            continue
        work = [(start, iter(sorted(graph.get(start, ()))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        components.append(sorted(comp))

    cycles = []
    for comp in components:  # a shortest way back to the component's first node, through the component
        members, first = set(comp), comp[0]
        paths = {first: [first]}
        frontier = [first]
        cycle = None
        while frontier and cycle is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph.get(v, ())):
                    if w == first:
                        cycle = [*paths[v], first]
                        break
                    if w in members and w not in paths:
                        paths[w] = [*paths[v], w]
                        nxt.append(w)
                if cycle:
                    break
            frontier = nxt
        cycles.append((comp, cycle))
    return cycles


def _graph(imports: list[Import], key=lambda m: m) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for i in imports:
        a, b = key(i.importer), key(i.target)
        if a != b:
            graph.setdefault(a, set()).add(b)
    return graph


def _where(imports: list[Import], a: str, b: str, key=lambda m: m) -> str:
    lines = [f"{i.importer}:{i.line}" for i in imports if key(i.importer) == a and key(i.target) == b]
    return ", ".join(lines[:3])


def violations(root: Path = ROOT, package: str = PACKAGE) -> dict[str, dict[str, str]]:
    """{rule: {what: explanation}} for the three rules, over the package at ``root``."""
    _modules, imports = collect_imports(root, package)
    found: dict[str, dict[str, str]] = {"cycle": {}, "floor": {}, "private": {}}

    def package_of(module: str) -> str:
        return _package_of(module, root)

    for comp, cycle in find_cycles(_graph(imports)):
        steps = [f"{a} -> {b} ({_where(imports, a, b)})" for a, b in zip(cycle, cycle[1:])]
        found["cycle"][" <-> ".join(comp)] = "; ".join(steps)
    # Packages: an upward import is reported by the floor rule, so only the imports that keep to the floors
    # count here; what is left can only circle between packages of one floor.
    level = [i for i in imports if _floor(package_of(i.target)) <= _floor(package_of(i.importer))]
    for comp, cycle in find_cycles(_graph(level, package_of)):
        steps = [f"{a} -> {b} ({_where(level, a, b, package_of)})" for a, b in zip(cycle, cycle[1:])]
        found["cycle"][" <-> ".join(f"package {p}" for p in comp)] = "; ".join(steps)

    for i in imports:
        low, high = package_of(i.target), package_of(i.importer)
        if _floor(low) > _floor(high):
            found["floor"].setdefault(f"{i.importer} -> {i.target}",
                                      f"line {i.line}: {high} (floor {_floor(high)}) imports {low} "
                                      f"(floor {_floor(low)})")

        dotted = i.target.split(".") + ([i.name] if i.name else [])
        for k, part in enumerate(dotted):
            if part.startswith("_") and not part.startswith("__"):
                home = ".".join(dotted[:k])
                if k == len(dotted) - 1 and i.name and not _is_package(i.target, root, package):
                    home = i.target.rpartition(".")[0]  # a private name of a module belongs to its package
                if i.importer != home and not i.importer.startswith(home + "."):
                    what = f"{i.importer} -> {i.target}" + (f".{i.name}" if i.name else "")
                    found["private"].setdefault(what, f"line {i.line}: {'.'.join(dotted[:k + 1])} is private "
                                                      f"to {home}")
                break
    return found


def _is_package(module: str, root: Path, package: str) -> bool:
    rel = module.split(".")[1:]
    return root.joinpath(*rel, "__init__.py").is_file()


def _check(rule: str):
    found = violations()[rule]
    known = {what for r, what, _reason in KNOWN_VIOLATIONS if r == rule}
    new = {what: why for what, why in found.items() if what not in known}
    assert not new, f"{len(new)} {rule} violation(s):\n" + "\n".join(f"  {w}: {why}" for w, why in sorted(new.items()))


def test_every_package_has_a_floor():
    packages = {_package_of(m) for m in collect_imports()[0]}
    placed = {name for floor in FLOORS for name in floor}
    assert packages <= placed, f"put these in FLOORS: {sorted(packages - placed)}"
    assert placed <= packages, f"FLOORS names packages that do not exist: {sorted(placed - packages)}"


def test_no_import_cycles():
    _check("cycle")


def test_imports_run_down_the_floors():
    _check("floor")


def test_no_private_names_across_packages():
    _check("private")


def test_known_violations_still_occur():
    """A fixed violation must leave KNOWN_VIOLATIONS, so the list only shrinks."""
    found = violations()
    stale = [(rule, what) for rule, what, _reason in KNOWN_VIOLATIONS if what not in found[rule]]
    assert not stale, f"these no longer occur; delete them from KNOWN_VIOLATIONS: {stale}"
    assert all(reason.strip() for _r, _w, reason in KNOWN_VIOLATIONS)


# --- the checker itself, on a small package written for the purpose -------------------------------------------

def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / "robust_rl" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "robust_rl"


@pytest.fixture
def toy(tmp_path):
    """A fake robust_rl with one violation of each rule, all hidden inside functions or relative imports."""
    root = _write(tmp_path, {
        "__init__.py": "",
        "errors.py": "",
        "specs/__init__.py": "",
        "envs/__init__.py": "from robust_rl.envs.make import make_env\n",
        "envs/make.py": "def make_env():\n    from .helpers import go\n",
        "envs/helpers.py": "def go():\n    import robust_rl.envs.make\n",  # cycle make <-> helpers
        "attacks/__init__.py": "",
        "attacks/base.py": "def f():\n    from robust_rl.eval.run import _secret\n",  # up a floor + private
        "security/__init__.py": "",
        "security/victim.py": "def load():\n    from robust_rl.eval import score\n",  # floor 3 <-> floor 3 ...
        "eval/__init__.py": "",
        "eval/score.py": "",
        "eval/run.py": "from ..attacks import base\nfrom ..security import victim\n_secret = 1\n",  # ... via run
        "train/__init__.py": "",
        "leaderboard/__init__.py": "",
        "cli/__init__.py": "from robust_rl.envs import make_env\n",
    })
    return root


def test_checker_finds_each_kind_of_violation(toy):
    found = violations(toy, PACKAGE)
    assert set(found["cycle"]) == {"robust_rl.envs.helpers <-> robust_rl.envs.make",
                                   "robust_rl.attacks.base <-> robust_rl.eval.run",
                                   "package eval <-> package security"}
    assert "robust_rl.envs.make -> robust_rl.envs.helpers (robust_rl.envs.make:2)" in \
        found["cycle"]["robust_rl.envs.helpers <-> robust_rl.envs.make"]
    assert set(found["floor"]) == {"robust_rl.attacks.base -> robust_rl.eval.run"}
    assert set(found["private"]) == {"robust_rl.attacks.base -> robust_rl.eval.run._secret"}


def test_checker_resolves_from_package_imports(toy):
    _modules, imports = collect_imports(toy, PACKAGE)
    # ``from robust_rl.envs import make_env`` takes a name the package's __init__ binds: it reaches the __init__
    assert Import("robust_rl.cli", "robust_rl.envs", 1, "make_env") in imports
    # ``from ..attacks import base``: a submodule the __init__ does not bind, reached directly
    assert Import("robust_rl.eval.run", "robust_rl.attacks.base", 1) in imports


def test_private_module_of_a_package_is_private_to_it(tmp_path):
    root = _write(tmp_path, {
        "__init__.py": "", "_portable.py": "", "errors.py": "from robust_rl import _portable\n",
        "specs/__init__.py": "", "envs/__init__.py": "", "attacks/__init__.py": "", "agents/__init__.py": "",
        "train/__init__.py": "", "leaderboard/__init__.py": "",
        "eval/__init__.py": "", "eval/_doc.py": "", "eval/report.py": "from robust_rl.eval._doc import x\n",
        "cli/__init__.py": "from robust_rl.eval._doc import x\nfrom robust_rl._portable import p\n",
    })
    assert set(violations(root, PACKAGE)["private"]) == {"robust_rl.cli -> robust_rl.eval._doc.x"}


if __name__ == "__main__":  # print today's violations
    for rule, items in violations().items():
        for what, why in sorted(items.items()):
            print(f"{rule}: {what}\n    {why}")
