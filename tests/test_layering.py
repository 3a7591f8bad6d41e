"""The layering the design promises: the rooms of app/ import only the rooms their __init__ names,
hisar/ never imports viser or app, the loop never imports viser, and no module has an import circle.

Read from the source (every ``import`` and ``from ... import``, also inside functions), so that a
circle or a forbidden import hidden behind a lazy import counts too.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hisar", "app")

# Each room and the project's packages it may import besides itself (the rule; each room's __init__
# says the same in its "May import:" line, and test_each_room_says_what_it_may_import holds them
# together). The rooms form a ladder, so that no two rooms can import each other.
MAY_IMPORT: dict[str, frozenset[str]] = {
    "hisar": frozenset(),  # the library: never app
    "app.edge": frozenset({"hisar"}),
    "app.loop": frozenset({"hisar"}),
    "app.scene": frozenset({"hisar"}),
    "app.input": frozenset({"app.edge", "hisar"}),
    "app.monitor": frozenset({"app.edge", "app.scene", "hisar"}),  # (edge: the latency stamps of its pictures)
    "app.panel": frozenset({"app.edge", "app.input", "app.loop", "app.scene", "app.monitor", "hisar"}),
}
# On app's own floor only the entry points, which may import every room.
ENTRY_POINTS = frozenset({"app", "app.cli", "app.runs", "app.server", "app.export"})
# Packages that must not import viser: the library, and the loop (it runs in a process of its own).
VISER_FREE = ("hisar", "app.loop")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, known: set[str]) -> set[str]:
    """The project modules ``path`` imports (a ``from pkg import mod`` of a module counts as ``pkg.mod``)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return {name for name in found if name in known}


def graph() -> dict[str, set[str]]:
    paths = [p for package in PACKAGES for p in (ROOT / package).rglob("*.py")]
    known = {module_name(p) for p in paths}
    edges = {module_name(p): imports_of(p, known) for p in paths}
    for name in edges:  # importing a package's module runs the package's __init__, not the other way
        edges[name].discard(name)
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected group of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in edges.get(node, ()):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            group = []
            while True:
                member = stack.pop()
                group.append(member)
                if member == node:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return found


def test_no_import_circles() -> None:
    edges = graph()
    # Packages import their own modules in __init__ (the public API); a module importing its package
    # is not a circle of modules, so the package nodes are left out.
    modules = {name: {o for o in others if o not in PACKAGES} for name, others in edges.items() if name not in PACKAGES}
    assert cycles(modules) == []


def test_the_circle_finder_finds_a_circle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def room_of(module: str) -> str | None:
    """The room a module lives in (the longest rule that contains it), or None for app's own floor."""
    rooms = [room for room in MAY_IMPORT if module == room or module.startswith(room + ".")]
    return max(rooms, key=len) if rooms else None


def violations(edges: dict[str, set[str]], rules: dict[str, frozenset[str]] = MAY_IMPORT) -> list[str]:
    """Every import of a module that its room may not make, as "importer -> imported"."""
    found = []
    for importer, imported in sorted(edges.items()):
        room = room_of(importer)
        if room is None:
            continue  # the entry points (test_app_s_own_floor_holds_only_the_entry_points)
        for other in sorted(imported):
            target = room_of(other) or other  # an entry point is no room: importing one is a violation
            if target != room and target not in rules[room]:
                found.append(f"{importer} -> {other}")
    return found


def test_each_room_imports_only_what_it_may() -> None:
    assert violations(graph()) == []


def test_the_room_check_finds_a_forbidden_import() -> None:
    edges = {
        "app.input.keyboard": {"app.edge.gate", "app.panel.controls"},  # input may not reach up to the panel
        "app.panel.controls": {"app.input.keyboard"},
        "app.scene.overview": {"app.server"},  # nor a room to the entry points
        "hisar.teleop": {"app.loop.control_loop"},  # nor the library to the app
    }
    assert violations(edges) == [
        "app.input.keyboard -> app.panel.controls",
        "app.scene.overview -> app.server",
        "hisar.teleop -> app.loop.control_loop",
    ]


def test_app_s_own_floor_holds_only_the_entry_points() -> None:
    floor = {module_name(p) for p in (ROOT / "app").glob("*.py")}
    assert floor == ENTRY_POINTS
    rooms = {f"app.{p.parent.name}" for p in (ROOT / "app").glob("*/__init__.py")}
    assert rooms == {room for room in MAY_IMPORT if room.startswith("app.")}


def said_may_import(room: str) -> tuple[frozenset[str], bool]:
    """What a room's __init__ says it may import ("May import: ...; ..."): the project's packages and viser."""
    init = ROOT.joinpath(*room.split("."), "__init__.py")
    doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
    said = re.search(r"May import:(.*)", doc, re.S)
    assert said is not None, f"{init} does not say what its room may import"
    allowed = re.sub(r"\([^)]*\)", "", said.group(1)).split(";")[0]
    names = set(re.findall(r"app\.\w+|\bhisar\b|\bviser\b", allowed))
    return frozenset(names - {"viser"}), "viser" in names


@pytest.mark.parametrize("room", [room for room in MAY_IMPORT if room.startswith("app.")])
def test_each_room_says_what_it_may_import(room: str) -> None:
    packages, viser = said_may_import(room)
    assert packages == MAY_IMPORT[room]
    assert viser is (room not in VISER_FREE)


def imported_names(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
    return names


@pytest.mark.parametrize("package", VISER_FREE)
def test_the_library_and_the_loop_never_import_viser(package: str) -> None:
    for path in ROOT.joinpath(*package.split(".")).rglob("*.py"):
        assert not any(n == "viser" or n.startswith("viser.") for n in imported_names(path)), path
