"""The package's architecture: subpackages by concept, no import cycles, no reaching into privates."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from helpers import REPO

PACKAGE = REPO / "fleet"
SUBPACKAGES = ("mathematics", "robot", "plant", "controller", "loop", "io", "cli", "bench", "bodies", "plots",
               "sweep", "viewer")


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = list(p.relative_to(REPO).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _resolve(module: str, is_pkg: bool, node: ast.ImportFrom) -> list[str]:
    """The fleet modules an ImportFrom names (the module itself, and imported submodules)."""
    if node.level:
        base = module.split(".") if is_pkg else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join([*base, node.module] if node.module else base)
    else:
        target = node.module or ""
    if not target.startswith("fleet"):
        return []
    out = [target] if target in MODULES else []
    out += [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in MODULES]
    return out


def _graph() -> dict[str, set[str]]:
    """module -> fleet modules it imports at run time (at module level or inside functions)."""
    graph: dict[str, set[str]] = {}
    for mod, path in MODULES.items():
        deps: set[str] = set()
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):  # imports for type checkers only are not run: drop them
            if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
                node.body = []
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                deps.update(_resolve(mod, path.name == "__init__.py", node))
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name in MODULES)
        graph[mod] = {d for d in deps if d != mod}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_every_module_lives_in_a_concept_subpackage():
    top = sorted(p.stem for p in PACKAGE.glob("*.py"))
    # package-wide infrastructure only: the array helpers, the errors, and where Numba caches the kernels
    assert top == ["__init__", "__main__", "arrays", "errors", "kernel_cache"], top
    for name in SUBPACKAGES:
        init = PACKAGE / name / "__init__.py"
        assert init.is_file() and ast.get_docstring(ast.parse(init.read_text())), name


def test_no_import_cycles_between_modules():
    graph = _graph()
    # a package's __init__ re-exports its own modules: those edges are not dependencies of the modules
    for mod, deps in graph.items():
        if MODULES[mod].name == "__init__.py":
            graph[mod] = {d for d in deps if not d.startswith(mod + ".")}
    assert graph["fleet.cli.run"] and "fleet.cli.main" not in graph["fleet.cli.run"]
    assert _cycles(graph) == []


@pytest.mark.parametrize("sub", ["mathematics", "robot", "plant", "controller", "loop", "io", "cli", "sweep", "bench"])
def test_no_module_reads_another_objects_private_attributes(sub):
    """``x._name`` only on ``self``/``cls``, and no ``from m import _name`` (a class's own other
    instances, e.g. ``other._model`` inside Robot, are its own business)."""
    bad = []
    for path in (PACKAGE / sub).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls", "other")):
                    bad.append(f"{path.relative_to(REPO)}:{node.lineno}: {ast.unparse(node)}")
            if isinstance(node, ast.ImportFrom):
                bad += [f"{path.relative_to(REPO)}:{node.lineno}: import {a.name}" for a in node.names
                        if a.name.startswith("_") and not a.name.startswith("__")]
    assert bad == [], bad


def _module_level_closure(graph_top: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo += graph_top.get(m, ())
        parts = m.split(".")  # importing a.b.c runs a and a.b first
        todo += [".".join(parts[:k]) for k in range(1, len(parts)) if ".".join(parts[:k]) in MODULES]
    return seen


def _top_level_graph() -> dict[str, set[str]]:
    """module -> fleet modules it imports when it is imported (module level, not inside functions)."""
    graph: dict[str, set[str]] = {}
    for mod, path in MODULES.items():
        deps: set[str] = set()
        tree = ast.parse(path.read_text())
        body = [n for n in tree.body if not (isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test))]
        for node in (n for top in body if not isinstance(top, ast.FunctionDef | ast.ClassDef)
                     for n in ast.walk(top)):
            if isinstance(node, ast.ImportFrom):
                deps.update(_resolve(mod, path.name == "__init__.py", node))
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name in MODULES)
        graph[mod] = {d for d in deps if d != mod}
    return graph


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("fleet.controller")))
def test_the_controller_imports_nothing_of_the_plant_or_the_loop(module):
    """The controller is built from the fleet alone: no module of fleet.controller reaches
    fleet.plant or fleet.loop when imported (an AST walk of the module-level imports)."""
    reached = _module_level_closure(_top_level_graph(), module)
    assert sorted(m for m in reached if m.startswith(("fleet.plant", "fleet.loop"))) == []


def test_importing_and_building_the_controller_loads_no_plant_or_loop_module(tmp_path):
    """The same at run time, in a fresh interpreter: import, then build a controller from a scenario
    with no disturbance and no plant section, and run one tick."""
    import subprocess
    import sys

    path = tmp_path / "cell.toml"
    path.write_text(
        'name = "cell"\n[formation]\nspace = "task"\nsensing_radius = 0.3\navoidance_radius = 0.1\n'
        'target = [0.4, 0.0, 0.4]\n[control]\nb = 5.0\nk = 20.0\n[observer]\ntype = "advanced"\nL = 5.0\n'
        '[[agents]]\nname = "a"\nrobot = "ur5"\nbase = { position = [0.0, 0.0, 0.0] }\n'
        '[[agents]]\nname = "b"\nrobot = "ur5"\nbase = { position = [1.0, 0.0, 0.0] }\noffset = [0.5, 0.0, 0.0]\n'
    )
    code = (
        "import sys\n"
        "import fleet.controller, fleet.controller.controller\n"
        "bad = lambda: sorted(m for m in sys.modules if m.startswith(('fleet.plant', 'fleet.loop')))\n"
        "print(bad())\n"
        "from fleet.controller.controller import FleetController\n"
        f"ctrl = FleetController.from_scenario({str(path)!r})\n"
        "q, v = ctrl.initial_state\n"
        "ctrl.reset(q, v)\n"
        "tau = ctrl(0.0, q, v)\n"
        "print(bad())\n"
        "print(len(tau), tau[0].shape, all(abs(t).max() < 1e6 for t in tau))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True,
                         env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "[]", lines[0]
    # the scenario's (absent) disturbances design the observer bounds: only their description is read
    assert [m for m in eval(lines[1]) if m != "fleet.plant" and m != "fleet.plant.disturbances"] == [], lines[1]
    assert lines[2] == "2 (6,) True", lines[2]
