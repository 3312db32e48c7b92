"""The package's shape, checked on its source with ``ast``: no import cycle, sim/ needs no function-local imports
to dodge one, and only the robot registry tells robots apart by name."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "pharmapick"
ROBOT_NAMES = {"gantry", "panda"}
REGISTRY = "pharmapick.sim.robots"  # the registry package and its per-robot modules may name robots


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules(root: Path = ROOT) -> dict[str, tuple[Path, ast.Module]]:
    """Every module of the package: dotted name -> (file, parsed tree)."""
    return {_module_name(p, root): (p, ast.parse(p.read_text(), str(p))) for p in sorted(root.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _module_level_imports(body: list[ast.stmt]):
    """Import statements run when the module is imported: not in functions, not under ``if TYPE_CHECKING:``."""
    for node in body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                yield from _module_level_imports(node.body)
            yield from _module_level_imports(node.orelse)
        elif isinstance(node, ast.ClassDef | ast.With | ast.For | ast.While):
            yield from _module_level_imports(node.body)
            yield from _module_level_imports(getattr(node, "orelse", []))
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                yield from _module_level_imports(block)


def _targets(node: ast.Import | ast.ImportFrom, importer: str, is_package: bool, known: set[str]) -> set[str]:
    """The pharmapick modules an import statement loads (``from pkg import sub`` loads the submodule)."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name in known}
    base = node.module or ""
    if node.level:
        package = importer.split(".") if is_package else importer.split(".")[:-1]
        package = package[: len(package) - (node.level - 1)]
        base = ".".join(package + ([base] if base else []))
    subs = {f"{base}.{a.name}" for a in node.names}
    # ``from pkg import sub`` loads the submodule; any other name comes from the module ``base`` itself
    return (subs & known) | ({base} & known if subs - known else set())


def import_graph(modules: dict[str, tuple[Path, ast.Module]]) -> dict[str, set[str]]:
    """Module -> the pharmapick modules its module-level imports load."""
    known = set(modules)
    graph = {}
    for name, (path, tree) in modules.items():
        is_package = path.name == "__init__.py"
        edges: set[str] = set()
        for node in _module_level_imports(tree.body):
            edges |= _targets(node, name, is_package, known)
        graph[name] = edges - {name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as [a, b, ..., a], or None (iterative depth-first search)."""
    state = dict.fromkeys(graph, 0)  # 0 unseen, 1 on the current path, 2 done
    for start in sorted(graph):
        if state[start]:
            continue
        path, stack = [start], [iter(sorted(graph[start]))]
        state[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state[nxt] == 1:
                return path[path.index(nxt) :] + [nxt]
            elif state[nxt] == 0:
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


def _function_local_imports(tree: ast.Module):
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import | ast.ImportFrom):
                    yield node


def _robot_names_compared(tree: ast.Module):
    """(line, name) for each comparison against a robot name: ``x == "panda"``, ``x in ("gantry", ...)``."""

    def names(expr: ast.expr) -> set[str]:
        if isinstance(expr, ast.Constant) and isinstance(expr.value, str):
            return {expr.value.lower()} & ROBOT_NAMES
        if isinstance(expr, ast.Tuple | ast.List | ast.Set):
            return set().union(*(names(e) for e in expr.elts)) if expr.elts else set()
        return set()

    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for side in (node.left, *node.comparators):
                for name in sorted(names(side)):
                    yield node.lineno, name


# ------------------------------------------------------------------------------------------- the checker itself
def test_cycle_finder_on_a_hand_made_graph():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "d"}, "b": set(), "d": {"e"}, "e": {"d"}}) == ["d", "e", "d"]


def test_the_checks_see_what_they_look_for(tmp_path):
    """Each check flags a planted case and ignores the allowed forms (TYPE_CHECKING, functions, non-robots)."""
    pkg = tmp_path / "pharmapick"
    (pkg / "sim").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sim" / "__init__.py").write_text("")
    (pkg / "sim" / "a.py").write_text("from pharmapick.sim import b\n")
    (pkg / "sim" / "b.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "from . import c\n"
        "if TYPE_CHECKING:\n    from pharmapick.sim import a\n"
        "def f(robot):\n    from pharmapick.sim import a\n    return robot == 'Panda' or robot in ('x', 'gantry')\n"
    )
    (pkg / "sim" / "c.py").write_text("import pharmapick.sim.a\nok = 'ur5' == 'ur5'\n")
    modules = _modules(pkg)
    graph = import_graph(modules)
    assert graph["pharmapick.sim.b"] == {"pharmapick.sim.c"}  # the TYPE_CHECKING and in-function imports are out
    assert find_cycle(graph) == ["pharmapick.sim.a", "pharmapick.sim.b", "pharmapick.sim.c", "pharmapick.sim.a"]
    tree_b = modules["pharmapick.sim.b"][1]
    assert [n.module for n in _function_local_imports(tree_b)] == ["pharmapick.sim"]
    assert list(_robot_names_compared(tree_b)) == [(7, "panda"), (7, "gantry")]
    assert list(_robot_names_compared(modules["pharmapick.sim.c"][1])) == []


# ------------------------------------------------------------------------------------------- the package
def test_no_import_cycle():
    graph = import_graph(_modules())
    assert len(graph) > 50  # the whole package was parsed
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_sim_has_no_function_local_imports_of_sim():
    found = []
    for name, (path, tree) in _modules().items():
        if not name.startswith("pharmapick.sim"):
            continue
        for node in _function_local_imports(tree):
            targets = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or "."]
            if node.level or any(t.startswith("pharmapick.sim") for t in targets):
                found.append(f"{path.relative_to(ROOT.parent)}:{node.lineno} imports {', '.join(targets)}")
    assert not found, "function-local imports in pharmapick/sim:\n" + "\n".join(found)


def test_robot_names_are_compared_only_in_the_registry():
    found = []
    for name, (path, tree) in _modules().items():
        if name == REGISTRY or name.startswith(REGISTRY + "."):
            continue
        found += [f"{path.relative_to(ROOT.parent)}:{line} compares {r!r}" for line, r in _robot_names_compared(tree)]
    assert not found, "robot names compared outside pharmapick/sim/robots:\n" + "\n".join(found)
