"""The package's shape, checked on its source with ``ast``: no import cycle, sim/ needs no function-local imports
to dodge one, only the robot registry tells robots apart by name, and the task's parts (suction, outcomes,
workspace, interlock, the cell's parts) and the per-pick state they read never reach back to the task, in any
form."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "pharmapick"
ROBOT_NAMES = {"gantry", "panda"}
REGISTRY = "pharmapick.sim.robots"  # the registry package and its per-robot modules may name robots
TASK = "pharmapick.sim.task"
CELL_PARTS = tuple(f"pharmapick.sim.cell.{m}" for m in ("config", "model", "seeds", "placement", "sensing", "stock"))
"""The cell's parts the task composes (``pharmapick.sim.cell``)."""
BELOW_TASK = (
    *(f"pharmapick.sim.{m}" for m in ("suction", "outcomes", "workspace", "interlock", "state", "criteria")),
    "pharmapick.sim.cell",
    *CELL_PARTS,
)
"""Modules the task hands plain state down to: none may import the task, directly or through another module."""
LEAVES = {
    "pharmapick.sim.state": {"pharmapick.sim.catalogue", "pharmapick.sim.criteria"},
    "pharmapick.sim.cell.seeds": set(),
}
"""Leaf modules and the only pharmapick modules they may import (in any form)."""
LAYERS: tuple[tuple[str, ...], ...] = (
    ("pharmapick",),
    ("seeding", "gs1", "validation", "resources", "devices", "stats"),
    ("sim",),
    ("perception", "exploration", "recording", "objectives"),
    ("agents", "envs"),
    ("training",),
    ("analysis", "gym", "calibrate", "catalogue", "detector_data"),
    ("benchmark", "deploy", "compare", "evaluate", "replay"),
    ("export",),
    ("bench",),
)
"""The package's layers, lowest first; each holds units: a subpackage or a top-level module (``pharmapick`` is the
package's own ``__init__``, run before any of its modules). A module imports, in any form, only its own unit and the
units of lower layers: never a peer in its layer, never a unit above. The package root; the helpers every layer uses
(seeds, GS1 codes, config validation, resources, devices, statistics); the simulator;
what reads its renders and its actions' effects (perception, exploration noise, recording, the value objectives);
the agents and the TorchRL envs; training; the commands over a training run (analysis, the Gymnasium envs, camera
calibration, catalogue checks, the detector's renders); the benchmark, deployment and the short -m paths to
analysis; the export; the speed benchmarks."""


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


def _dynamic_import_names(tree: ast.Module):
    """Module names given as string constants to ``importlib.import_module(...)`` or ``__import__(...)``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            fn = node.func
            name = fn.id if isinstance(fn, ast.Name) else fn.attr if isinstance(fn, ast.Attribute) else ""
            if name in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                yield node.args[0].value


def any_form_graph(modules: dict[str, tuple[Path, ast.Module]]) -> dict[str, set[str]]:
    """Module -> the pharmapick modules it imports in any form: module level, in a function, under
    ``if TYPE_CHECKING:``, or by name through ``importlib.import_module`` / ``__import__``."""
    known = set(modules)
    graph = {}
    for name, (path, tree) in modules.items():
        is_package = path.name == "__init__.py"
        edges: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                edges |= _targets(node, name, is_package, known)
        edges |= set(_dynamic_import_names(tree)) & known
        graph[name] = edges - {name}
    return graph


def reaches(graph: dict[str, set[str]], start: str, goal: str) -> list[str] | None:
    """An import path [start, ..., goal] through the graph, or None."""
    parent: dict[str, str | None] = {start: None}
    frontier = [start]
    while frontier:
        here = frontier.pop()
        for nxt in sorted(graph.get(here, ())):
            if nxt in parent:
                continue
            parent[nxt] = here
            if nxt == goal:
                path = [goal]
                while parent[path[-1]] is not None:
                    path.append(parent[path[-1]])
                return path[::-1]
            frontier.append(nxt)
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


def unit_of(module: str) -> str:
    """A module's unit: its subpackage or top-level module under pharmapick (``pharmapick`` for the root itself)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def imports_not_pointing_down(graph: dict[str, set[str]], layers: tuple[tuple[str, ...], ...]) -> list[str]:
    """Each import from one unit into a unit of the same or a higher layer, as ``a -> b (unit layer i, unit layer j)``;
    modules whose unit no layer holds are reported as such."""
    layer = {unit: i for i, units in enumerate(layers) for unit in units}
    found = [f"{m}: unit {unit_of(m)!r} is in no layer" for m in sorted(graph) if unit_of(m) not in layer]
    for module in sorted(graph):
        here = unit_of(module)
        for target in sorted(graph[module]):
            there = unit_of(target)
            if here != there and here in layer and there in layer and layer[there] >= layer[here]:
                found.append(f"{module} -> {target} ({here} layer {layer[here]}, {there} layer {layer[there]})")
    return found


# ------------------------------------------------------------------------------------------- the checker itself
def test_cycle_finder_on_a_hand_made_graph():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "d"}, "b": set(), "d": {"e"}, "e": {"d"}}) == ["d", "e", "d"]


def _planted_package(root: Path, files: dict[str, str]) -> Path:
    """A package ``pharmapick`` under ``root`` holding ``files`` (path -> source), each folder with an empty
    ``__init__.py``."""
    pkg = root / "pharmapick"
    for name, source in files.items():
        path = pkg / name
        for folder in (pkg, *reversed(path.parents[: len(path.relative_to(pkg).parents) - 1])):
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "__init__.py").touch()
        path.write_text(source)
    return pkg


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


def test_the_any_form_check_sees_every_form(tmp_path):
    """An import of the task at module level, in a function, under TYPE_CHECKING, relative, by name, or through
    another module: each is seen; a docstring naming the task is not an import."""
    pkg = tmp_path / "pharmapick"
    (pkg / "sim").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sim" / "__init__.py").write_text("")
    (pkg / "sim" / "task.py").write_text("")
    (pkg / "sim" / "leaf.py").write_text('"""Filled by :class:`pharmapick.sim.task.PharmacyPick`."""\nimport numpy\n')
    forms = {
        "top": "import pharmapick.sim.task\n",
        "local": "def f():\n    from pharmapick.sim.task import PharmacyPick\n",
        "typing": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pharmapick.sim.task import X\n",
        "relative": "from . import task\n",
        "dynamic": "import importlib\ndef f():\n    return importlib.import_module('pharmapick.sim.task')\n",
        "through": "from pharmapick.sim import local\n",
    }
    for name, text in forms.items():
        (pkg / "sim" / f"{name}.py").write_text(text)
    graph = any_form_graph(_modules(pkg))
    for name in forms:
        assert reaches(graph, f"pharmapick.sim.{name}", "pharmapick.sim.task"), name
    assert reaches(graph, "pharmapick.sim.through", "pharmapick.sim.task") == [
        "pharmapick.sim.through",
        "pharmapick.sim.local",
        "pharmapick.sim.task",
    ]
    assert reaches(graph, "pharmapick.sim.leaf", "pharmapick.sim.task") is None
    assert graph["pharmapick.sim.leaf"] == set()


def test_the_layer_check_flags_imports_up_and_sideways_in_any_form(tmp_path):
    """Up (in a function), sideways to a peer (under TYPE_CHECKING, by importlib name) and into an undeclared unit
    are flagged; down (module level, relative, to the root) and within a unit are not."""
    pkg = _planted_package(
        tmp_path,
        {
            "base.py": "import pharmapick\n",
            "low/x.py": "from . import y\ndef f():\n    from pharmapick.top import t\n",
            "low/y.py": "from pharmapick import base\n",
            "mid_a/a.py": "import importlib\nfrom typing import TYPE_CHECKING\nfrom pharmapick.low import x\n"
            "if TYPE_CHECKING:\n    from pharmapick.mid_b import b\n"
            "def g():\n    return importlib.import_module('pharmapick.mid_b.b')\n",
            "mid_b/b.py": "from ..low import y\n",
            "top/t.py": "import pharmapick.mid_a.a\nfrom pharmapick.mid_b import b\n",
            "stray/s.py": "",
        },
    )
    layers = (("pharmapick",), ("base",), ("low",), ("mid_a", "mid_b"), ("top",))
    assert imports_not_pointing_down(any_form_graph(_modules(pkg)), layers) == [
        "pharmapick.stray: unit 'stray' is in no layer",
        "pharmapick.stray.s: unit 'stray' is in no layer",
        "pharmapick.low.x -> pharmapick.top.t (low layer 2, top layer 4)",
        "pharmapick.mid_a.a -> pharmapick.mid_b.b (mid_a layer 3, mid_b layer 3)",
    ]
    assert unit_of("pharmapick") == "pharmapick" and unit_of("pharmapick.sim.robots.panda") == "sim"


# ------------------------------------------------------------------------------------------- the package
def test_no_import_cycle():
    graph = import_graph(_modules())
    assert len(graph) > 50  # the whole package was parsed
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_no_import_cycle_in_any_form():
    """Not even through a function-local import, an import under TYPE_CHECKING or importlib: dependencies run
    one way (the task drives the robots through the executor's PickTask protocol, not its own class)."""
    graph = any_form_graph(_modules())
    assert len(graph) > 50
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle (any form): " + " -> ".join(cycle)


def _module_map() -> str:
    """The module map of docs/developing.md (its ``## Layout`` section)."""
    text = (ROOT.parent / "docs" / "developing.md").read_text()
    start = text.index("## Layout")
    return text[start : text.index("\n## ", start + 1)]


def _layout_entries(layout: str) -> dict[str, str]:
    """The module map's text per package of pharmapick (``  sim/  ...`` up to the next entry), and under ""
    the lines for its top-level modules."""
    entries: dict[str, str] = {"": ""}
    current = None
    for line in layout.splitlines():
        top = re.match(r"^  (\S+)", line)
        if re.match(r"^\S", line):
            current = None  # train.py, conf/, tests/, docs/: outside the package
        elif top:
            name = top.group(1)
            current = name[:-1] if name.endswith("/") else ""
            entries[current] = entries.get(current, "") + line + "\n"
        elif current is not None:
            entries[current] += line + "\n"
    return entries


def test_the_module_map_matches_the_tree():
    """Each package's entry in docs/developing.md's module map names every module of that package (its subpackages'
    too), and every module an entry names exists there."""
    entries = _layout_entries(_module_map())
    packages = sorted(
        p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists() or p.name == "training"
    )
    assert set(packages) <= set(entries), f"packages without a layout entry: {sorted(set(packages) - set(entries))}"
    problems = []
    for package in ["", *packages]:
        folder = ROOT / package
        files = folder.glob("*.py") if not package else folder.rglob("*.py")
        stems = {p.stem for p in files if p.name != "__init__.py"}
        text = entries.get(package, "")
        problems += [
            f"{package or 'pharmapick'}/: {s}.py not named" for s in sorted(stems) if not re.search(rf"\b{s}\b", text)
        ]
        named = set(re.findall(r"\b(\w+)\.py\b", text)) | set(re.findall(r"\{([\w,]+)\}\.py", text))
        named = {n for group in named for n in group.split(",")}
        problems += [f"{package or 'pharmapick'}/: names {n}.py, which is not there" for n in sorted(named - stems)]
    assert not problems, "docs/developing.md's module map and the tree disagree:\n" + "\n".join(problems)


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


def test_the_tasks_parts_and_the_pick_state_never_reach_the_task():
    """Dependencies run task -> {suction, outcomes, workspace, interlock} -> state: no path back, in any form."""
    graph = any_form_graph(_modules())
    found = [f"{m}: no such module" for m in (TASK, *BELOW_TASK) if m not in graph]
    found += [" -> ".join(path) for m in BELOW_TASK if (path := reaches(graph, m, TASK))]
    assert not found, "these reach back to the task:\n" + "\n".join(found)


def test_the_pick_state_is_a_leaf():
    graph = any_form_graph(_modules())
    for leaf, allowed in LEAVES.items():
        assert leaf in graph, f"{leaf}: no such module"
        assert graph[leaf] <= allowed, f"{leaf} imports {sorted(graph[leaf] - allowed)}; a leaf may import {allowed}"
        for dep in allowed:  # and what it imports imports no pharmapick.sim module but the allowed ones
            beyond = {m for m in graph[dep] if m.startswith("pharmapick.sim")} - allowed
            assert not beyond, f"{leaf} -> {dep} imports {sorted(beyond)}"


def test_every_unit_is_in_exactly_one_layer():
    units = [unit for layer in LAYERS for unit in layer]
    assert len(units) == len(set(units)), "a unit in two layers"
    present = {unit_of(m) for m in _modules()}
    assert present == set(units), f"undeclared: {sorted(present - set(units))}; gone: {sorted(set(units) - present)}"


def test_imports_point_only_down_the_layers():
    """No module imports a unit of its own layer or above: not at module level, in a function, under
    TYPE_CHECKING, relatively or by importlib name (no exceptions)."""
    graph = any_form_graph(_modules())
    assert len(graph) > 50
    found = imports_not_pointing_down(graph, LAYERS)
    assert not found, "imports that do not point down the layers (tests/test_architecture.py LAYERS):\n" + "\n".join(
        found
    )


def test_the_usage_page_lists_every_config_group_and_option():
    """docs/usage.md's group list is the conf/ folder: every group, and exactly its options (subfolders as
    ``folder/option``), so the page cannot fall behind a new option."""
    conf = ROOT.parent / "conf"
    text = (ROOT.parent / "docs" / "usage.md").read_text()
    listed = dict(re.findall(r"^- `(\w+)`: (.+(?:\n  .+)*)", text, flags=re.M))
    groups = sorted(p.name for p in conf.iterdir() if p.is_dir() and p.name != "hydra")
    assert sorted(listed) == groups
    for group in groups:
        options = {str(p.relative_to(conf / group).with_suffix("")) for p in (conf / group).rglob("*.yaml")}
        named = set(re.findall(r"\b[\w/]+\b", re.sub(r"\([^)]*\)", "", listed[group])))
        assert named == options, f"{group}: the page lists {sorted(named)}, conf/ holds {sorted(options)}"
