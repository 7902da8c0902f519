"""No module of the package, the benchmarks or the examples imports a private scmarl name.

A name that starts with one underscore belongs to its module: other modules use public
accessors (``IrrigationEnv.get_rng_state``, ``IrrigationEnv.u_max_m``, ...) or a public home
(``scmarl.rng``). Checked here, statically (``ast``), over ``scmarl/``, ``benchmarks/`` and
``examples/``:

* ``from scmarl.x import _y`` (a private function, class, constant or module),
* ``import scmarl.x._y`` / ``from scmarl.x._y import z`` (a private module),
* deferred imports by name: ``lazy_handler("scmarl.x", "_y")`` from another module than
  ``scmarl.x``, and module strings such as ``importlib.import_module("scmarl.x._y")``.

Tests themselves may use private names. What cannot be fixed yet goes into ``ALLOWED`` with a
one-line reason; an entry that is no longer needed fails the test, so the list only shrinks.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHECKED = ("scmarl", "benchmarks", "examples")

#: (file relative to the repository root, "module:name" or "module") -> why it is still there.
ALLOWED: dict[tuple[str, str], str] = {}

_MODULE_STRING = re.compile(r"^scmarl(\.[A-Za-z_][A-Za-z0-9_]*)+$")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _package(path: Path) -> str:
    mod = _module_name(path)
    return mod if path.name == "__init__.py" else mod.rpartition(".")[0]


def _absolute(node: ast.ImportFrom, path: Path) -> str:
    if not node.level:
        return node.module or ""
    base = _package(path).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def private_uses(path: Path, source: str | None = None) -> list[tuple[int, str, str]]:
    """(line, "module:name" or "module", what) of every private scmarl import in ``path``."""
    tree = ast.parse(path.read_text() if source is None else source)
    own = _module_name(path)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = _absolute(node, path)
            if mod.split(".")[0] != "scmarl":
                continue
            if any(_private(p) for p in mod.split(".")):
                found.append((node.lineno, mod, "import from a private module"))
            for alias in node.names:
                if _private(alias.name):
                    found.append((node.lineno, f"{mod}:{alias.name}", "import of a private name"))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "scmarl" and any(_private(p) for p in parts):
                    found.append((node.lineno, alias.name, "import of a private module"))
        elif isinstance(node, ast.Call):
            args = [a.value if isinstance(a, ast.Constant) else None for a in node.args[:2]]
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if (
                fname == "lazy_handler"
                and len(args) == 2
                and all(isinstance(a, str) for a in args)
                and _private(args[1])
                and args[0] != own
            ):
                found.append((node.lineno, f"{args[0]}:{args[1]}", "deferred private handler"))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = node.value.split(":")[0]
            if _MODULE_STRING.match(text) and any(_private(p) for p in text.split(".")):
                found.append((node.lineno, text, "private module named in a string"))
    return sorted(set(found))


def _files() -> list[Path]:
    return sorted(p for d in CHECKED for p in (ROOT / d).rglob("*.py"))


def test_no_private_scmarl_imports_outside_their_module():
    bad = []
    for path in _files():
        rel = path.relative_to(ROOT).as_posix()
        for line, target, what in private_uses(path):
            if (rel, target) not in ALLOWED:
                bad.append(f"{rel}:{line}: {what}: {target}")
    assert not bad, (
        "private scmarl names used from another module (add a public accessor or name, or an "
        "ALLOWED entry with a reason):\n" + "\n".join(bad)
    )


def test_allow_list_entries_are_still_needed():
    used = {
        (path.relative_to(ROOT).as_posix(), target)
        for path in _files()
        for _, target, _ in private_uses(path)
    }
    stale = sorted(set(ALLOWED) - used)
    assert not stale, f"remove these ALLOWED entries, they are fixed: {stale}"
    assert all(reason.strip() for reason in ALLOWED.values())


def test_the_check_finds_each_kind_of_private_import():
    path = ROOT / "scmarl" / "evaluation" / "example.py"
    source = "\n".join(
        [
            "from scmarl.weather import _random",
            "from scmarl.schedulers.base import Decision, _zeros",
            "from ..weather._random import rand",
            "import scmarl.weather._random",
            "from torchrl.envs.utils import _update_during_reset",
            "from scmarl.rng import randn",
            'h = lazy_handler("scmarl.evaluation.cli", "_evaluate")',
            'own = lazy_handler("scmarl.evaluation.example", "_helper")',
            'm = importlib.import_module("scmarl.weather._random")',
        ]
    )
    got = [(line, target) for line, target, _ in private_uses(path, source)]
    assert got == [
        (1, "scmarl.weather:_random"),
        (2, "scmarl.schedulers.base:_zeros"),
        (3, "scmarl.weather._random"),
        (4, "scmarl.weather._random"),
        (7, "scmarl.evaluation.cli:_evaluate"),
        (9, "scmarl.weather._random"),
    ]
