"""The package's shape: no two modules import each other, and the layers stay apart.

Imports are read from the source (every ``import`` statement, inside functions too), so a cycle
hidden behind a function-level import is caught as well.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "synthgen"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in PACKAGE.rglob("*.py")}


def imports_of(path: Path, known: set[str]) -> set[str]:
    """The synthgen modules ``path`` imports: ``from a import b`` means module a.b when there is one."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "synthgen")
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "synthgen":
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in known else node.module)
    return out & known


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: imports_of(path, set(mods)) - {name} for name, path in mods.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def reaches(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for w in graph[todo.pop()]:
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def test_the_cycle_finder_finds_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_two_modules_import_each_other():
    graph = import_graph()
    assert "synthgen.job.run" in graph and "synthgen.blender.worker" in graph
    assert cycles(graph) == []


# The rooms, from the ground up: a module imports only from its own room or the rooms below it.
# Blender's process (synthgen.blender: its launcher and the script it runs) is the ground, with the plain
# helpers; the config builds the job's camera, sensors and rig from its settings, so it stands above them.
ROOMS = [
    (
        "ground",
        (
            "synthgen.errors",
            "synthgen.files",
            "synthgen.yamlfile",
            "synthgen.rigid",
            "synthgen.settings",
            "synthgen.blender",
        ),
    ),
    ("mesh", ("synthgen.mesh",)),
    ("camera", ("synthgen.camera",)),
    ("dataset", ("synthgen.dataset",)),
    ("render", ("synthgen.render",)),
    ("sensors", ("synthgen.sensors",)),
    ("config", ("synthgen.config",)),
    ("poses", ("synthgen.poses",)),
    ("job", ("synthgen.job",)),
    ("train", ("synthgen.train",)),  # the model and its data loading: read datasets, render none
    ("commands", ("synthgen.commands",)),
    ("face", ("synthgen.cli", "synthgen.__main__", "synthgen")),
]


def room_of(module: str) -> int:
    """The floor of ``module``'s room: the longest prefix that names it wins."""
    best, floor = -1, -1
    for i, (_, prefixes) in enumerate(ROOMS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, floor = len(prefix), i
    assert floor >= 0, f"{module} is in no room"
    return floor


def test_every_module_has_a_room_and_the_top_level_is_small():
    graph = import_graph()
    for name in graph:
        room_of(name)
    top = list(PACKAGE.glob("*.py"))
    assert len(top) <= 12, sorted(p.name for p in top)


def test_no_import_runs_back_up():
    graph = import_graph()
    back_up = sorted(
        f"{a} ({ROOMS[room_of(a)][0]}) imports {b} ({ROOMS[room_of(b)][0]})"
        for a, imported in graph.items()
        for b in imported
        if room_of(b) > room_of(a)
    )
    assert back_up == []


def test_the_room_finder_places_modules():
    assert ROOMS[room_of("synthgen.sensors.rig")][0] == "sensors"
    assert ROOMS[room_of("synthgen.sensors.lidar")][0] == "sensors"
    assert ROOMS[room_of("synthgen.blender.process")][0] == "ground"
    assert ROOMS[room_of("synthgen.render.session")][0] == "render"
    assert ROOMS[room_of("synthgen")][0] == "face"


def test_layers():
    graph = import_graph()
    for reader in [m for m in graph if m.startswith("synthgen.mesh")]:  # the mesh: no camera, no render session
        below = reaches(graph, reader)
        assert "synthgen.render.session" not in below, f"{reader} reaches the render session"
        assert "synthgen.camera.visibility" not in below, f"{reader} reaches the pose checks"
    for reader in [m for m in graph if m.startswith("synthgen.poses.sfm")]:  # pose sources: pure file readers
        below = reaches(graph, reader)
        for far in ("synthgen.render.session", "synthgen.blender.worker", "synthgen.poses.stills", "synthgen.job.run"):
            assert far not in below, f"{reader} reaches {far}"
    assert "synthgen.mesh.load" not in reaches(graph, "synthgen.dataset.writer")
    assert "synthgen.train.model" not in reaches(graph, "synthgen.train.data")  # transformers, for a constant
    # bpy in one place only
    for name, path in modules().items():
        tree = ast.parse(path.read_text())
        uses_bpy = any(
            isinstance(n, (ast.Import, ast.ImportFrom))
            and any((getattr(n, "module", None) or a.name).split(".")[0] == "bpy" for a in n.names)
            for n in ast.walk(tree)
        )
        assert uses_bpy == (name == "synthgen.blender.worker"), name
