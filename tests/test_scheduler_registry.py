"""The one scheduler registry: every name builds or says what it needs, every command takes its
names, it imports no torch, and the library imports no command-line module."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from scmarl.schedulers import registry
from scmarl.schedulers.context import SchedulerContext
from scmarl.schedulers.registry import (
    AGENTS,
    FORECAST,
    RULE,
    SCHEDULER_KINDS,
    SCHEDULERS,
    SURROGATE,
    UNTRAINED_KINDS,
    SchedulerEntry,
    build_scheduler,
    register_scheduler,
    scheduler_entry,
    scheduler_names,
)

NAMES = scheduler_names()
PACKAGE = Path(registry.__file__).parents[1]
#: Command-line modules (``scmarl --help`` and the handlers); the library imports none of them.
CLI_MODULES = ("scmarl.cli", "scmarl.evaluation.cli", "scmarl.training.cli", "scmarl.surrogate.cli")
#: Library modules that still import a command-line module, and why (none may be added).
TRANSITIONAL_CLI_IMPORTS: set[tuple[str, str]] = set()


def _is_cli_module(module: str) -> bool:
    return module in CLI_MODULES or module.rsplit(".", 1)[-1].endswith("_cli")


def _is_cli_file(path: Path) -> bool:
    return path.name == "cli.py" or path.name.endswith("_cli.py")


@pytest.fixture(scope="module")
def runs_dir(tiny_runs, tmp_path_factory) -> Path:
    """A runs folder with the tiny trained runs of every algorithm and no surrogate."""
    root = tmp_path_factory.mktemp("registry_runs")
    for algo, run in tiny_runs.items():
        (root / algo).symlink_to(run)
    return root


def test_the_registry_imports_no_torch():
    probe = (
        "import sys, scmarl.schedulers.registry as r, scmarl.schedulers.context; "
        "print(len(r.SCHEDULERS), 'torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == [str(len(NAMES)), "False"]


@pytest.mark.parametrize("name", NAMES)
def test_every_entry_says_what_it_needs(name):
    entry = scheduler_entry(name)
    assert entry.name == name and entry.kind in SCHEDULER_KINDS and entry.description
    assert entry.needs == entry.runs + ((SURROGATE,) if entry.surrogate else ())
    assert (entry.kind in UNTRAINED_KINDS) == (not entry.needs)
    assert (entry.kind == RULE) == (entry.requirements() == "nothing")
    assert ("weather forecast" in entry.requirements()) == (entry.kind == FORECAST)
    for algo in entry.runs:
        assert repr(algo) in entry.requirements()
    assert ("surrogate" in entry.requirements()) == entry.surrogate
    assert ("MPC settings" in entry.requirements()) == entry.uses_mpc
    assert isinstance(entry.builder, str) and entry.builder_function()  # declarative, importable


@pytest.mark.parametrize("name", NAMES)
def test_every_name_builds_or_names_what_is_missing(name, runs_dir, tmp_path):
    entry = scheduler_entry(name)
    ctx = SchedulerContext(runs_dir=runs_dir)
    if entry.surrogate:  # no surrogate in runs_dir: the error names its file
        with pytest.raises(FileNotFoundError, match="surrogate"):
            build_scheduler(name, ctx)
    else:
        assert build_scheduler(name, ctx).name == name
    if entry.runs and not entry.surrogate:  # an empty runs folder: the error names the run
        with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / entry.runs[0]))):
            build_scheduler(name, SchedulerContext(runs_dir=tmp_path))


def test_unknown_names_and_bad_entries_are_refused():
    with pytest.raises(ValueError, match="unknown scheduler 'magic'; known: triggered, never"):
        scheduler_entry("magic")
    with pytest.raises(ValueError, match="kind 'oracle'"):
        SchedulerEntry("x", "oracle", "", "m:f")
    with pytest.raises(ValueError, match="give runs"):
        SchedulerEntry("x", AGENTS, "", "m:f")
    with pytest.raises(ValueError, match="already registered"):
        register_scheduler(SCHEDULERS["never"])


def test_a_registered_scheduler_is_known_everywhere():
    from scmarl.schedulers.rules import FixedSchedule

    def build(ctx, *, amount):
        return FixedSchedule(days=(0, 1), amount_mm=amount)

    register_scheduler(SchedulerEntry("fixed", RULE, "5 mm a day", build, options={"amount": 5}))
    try:
        assert "fixed" in scheduler_names(RULE) and build_scheduler("fixed").name == "fixed"
    finally:
        SCHEDULERS.pop("fixed")


def test_the_commands_take_the_registry_names():
    from scmarl.cli import build_parser
    from scmarl.evaluation import parsers
    from scmarl.schedulers import context

    sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and a.choices)
    for command in ("evaluate", "compare"):
        option = next(a for a in sub.choices[command]._actions if "--scheduler" in a.option_strings)
        assert option.choices is None or tuple(option.choices) == NAMES, command
    compare = sub.choices["compare"].format_help()
    assert all(name in compare for name in NAMES)  # ``compare --help`` lists the registry
    assert set(parsers.DEFAULT_COMPARE_SCHEDULERS) <= set(NAMES)
    assert parsers.DEFAULT_RUNS_DIR == context.DEFAULT_RUNS_DIR


@pytest.mark.parametrize("name", [n for n in NAMES if scheduler_entry(n).runs])
def test_evaluate_says_what_a_trained_scheduler_needs(name, runs_dir, tmp_path):
    from scmarl.cli import main

    entry = scheduler_entry(name)
    argv = ["evaluate", "--scheduler", name, "--days", "1", "--out", str(tmp_path / "out")]
    needs = re.escape(entry.requirements())
    with pytest.raises(SystemExit, match=f"needs --checkpoint DIR.*{needs}"):
        main(argv)
    if entry.kind != AGENTS:  # more than one run can give: compare runs it
        checkpoint = str(runs_dir / entry.runs[0])
        with pytest.raises(SystemExit, match=re.escape(f"scmarl compare --scheduler {name}")):
            main([*argv, "--checkpoint", checkpoint])


def test_the_old_names_are_re_exports_of_the_registry():
    from scmarl.evaluation import cli, compare, compare_inputs, compare_tables

    assert compare.COMPARE_SCHEDULERS is SCHEDULERS
    assert compare.CompareContext is SchedulerContext and compare.SchedulerSpec is SchedulerEntry
    assert compare.build_scheduler is build_scheduler
    assert compare.ensure_inputs is compare_inputs.ensure_inputs
    assert compare.write_comparison is compare_tables.write_comparison
    assert tuple(cli.RULE_SCHEDULERS) == scheduler_names(RULE)
    assert tuple(cli.CHECKPOINT_SCHEDULERS) == cli.RL_SCHEDULER_NAMES == scheduler_names(AGENTS)
    assert cli.RULE_SCHEDULERS["triggered"]().name == "triggered"


def _imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports (at the top or inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    return found


def test_the_library_imports_no_command_line_module():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if _is_cli_file(path):
            continue
        rel = path.relative_to(PACKAGE.parent).as_posix()
        for module in sorted(_imported_modules(path)):
            if _is_cli_module(module) and (rel, module) not in TRANSITIONAL_CLI_IMPORTS:
                offenders.append(f"{rel} imports {module}")
    assert not offenders, json.dumps(offenders, indent=2)
