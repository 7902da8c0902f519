"""The package's layering (docs/architecture.md, "The rooms"): every import in ``scmarl/``,
module-level or deferred inside a function, points at the importing module's own room or a
lower one, and no modules import each other in a circle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "scmarl"

#: The rooms, lowest first; a module may import its own room and the rooms before it. Room 0
#: holds what imports nothing heavy of scmarl: the utilities, the settings and the light
#: defaults (the CLI's parsers are built from them).
ROOMS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "utilities and settings",
        (
            "scmarl.rng",
            "scmarl.io",
            "scmarl.devices",
            "scmarl.flags",
            "scmarl.cli_support",
            "scmarl.locks",
            "scmarl.provenance",
            "scmarl.estimates",
            "scmarl.physics.units",
            "scmarl.settings",
            "scmarl.losses.defaults",
            "scmarl.bench.defaults",
        ),
    ),
    ("physics", ("scmarl.physics",)),
    ("field", ("scmarl.field", "scmarl.dynamics")),
    ("crop, weather, estimation", ("scmarl.crop", "scmarl.weather", "scmarl.estimation")),
    ("envs, surrogate", ("scmarl.envs", "scmarl.surrogate")),
    ("modules, losses, control", ("scmarl.modules", "scmarl.losses", "scmarl.control")),
    ("algorithms", ("scmarl.algorithms",)),
    ("tracking", ("scmarl.tracking",)),
    (
        "training, schedulers, evaluation",
        ("scmarl.training", "scmarl.schedulers", "scmarl.evaluation"),
    ),
    ("reproduction", ("scmarl.reproduction",)),
    ("advice", ("scmarl.advice",)),
    ("web", ("scmarl.web",)),
    ("bench", ("scmarl.bench",)),
)
#: The command line sits on top and may import anything.
CLI = ("scmarl.cli", "scmarl.evaluation.parsers")


def room(module: str) -> int | None:
    """The room index of ``module`` (``len(ROOMS)`` for the CLI, ``None`` for the root)."""
    if module in CLI or module.endswith((".cli", "_cli")):
        return len(ROOMS)
    for i, (_, prefixes) in enumerate(ROOMS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return i
    return None


def import_graph() -> dict[str, list[tuple[str, int]]]:
    """Module → the ``scmarl`` modules it names in an import (with the line), all of them."""
    graph: dict[str, list[tuple[str, int]]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        module = ".".join(parts).removesuffix(".__init__")
        out = graph.setdefault(module, [])
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            else:
                continue
            out += [(n, node.lineno) for n in names if n.startswith("scmarl.")]
    return graph


def cycles(graph: dict[str, list[tuple[str, int]]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan)."""
    edges = {m: {n for n, _ in targets if n != m} for m, targets in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_every_module_has_a_room():
    assert [m for m in import_graph() if m != "scmarl" and room(m) is None] == []


def test_no_import_points_at_a_higher_room():
    upward = [
        f"{module} -> {target} (line {line})"
        for module, targets in import_graph().items()
        for target, line in targets
        if None not in (room(module), room(target)) and room(target) > room(module)
    ]
    assert upward == []


def test_no_import_circle():
    assert cycles(import_graph()) == []


@pytest.mark.parametrize(
    "graph, expected",
    [
        ({"a": [("b", 1)], "b": [("a", 2)], "c": [("a", 3)]}, [["a", "b"]]),
        ({"a": [("b", 1)], "b": [("c", 2)]}, []),
    ],
)
def test_the_circle_check_finds_a_circle(graph, expected):
    assert cycles(graph) == expected
