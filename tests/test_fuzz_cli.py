"""Property-based tests of the ``scmarl`` command line (hypothesis): no argument vector gives a
traceback.

The argument vectors are drawn from the parsers themselves: :func:`scmarl.cli.build_parser` is
walked for every sub-command and, per command, its flags (option strings, ``nargs``, ``choices``
and ``type``); a vector is the command, then random flags, each with a valid value (one of its
choices, a number of its type, a prepared file of the right kind) or an invalid one (another
number type, a negative, zero, a huge integer, NaN / inf, a random string, a missing value, the
wrong number of values, ``--flag=value`` on a switch), plus now and then an unknown flag or a
stray positional. ``scmarl.cli.main(argv)`` runs in this process (``--debug`` is never drawn)
and must either succeed or print exactly one line ``scmarl: error: ...`` to stderr and exit 2.

Nothing expensive runs: the entry points that compute (:data:`COMPUTE`: training, the seasons,
the benchmarks, the surrogate, the comparison's input training, the alignment) are replaced by a
function that raises :class:`Reached`, which counts as success: every check the command makes
before computing has passed. Everything runs in a scratch folder holding the prepared files
(:data:`PREPARED`).

A second property: every float flag (:data:`FLOAT_FLAGS`) refuses NaN and ±inf.

Example counts: :data:`EXAMPLES_PER_COMMAND` argument vectors per command (10 commands), and
:data:`EXAMPLES_GLOBAL` for the global flags and for the non-finite floats, a few seconds in all.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from tiny import TINY_TRAIN

from scmarl.cli import EXIT_USAGE, build_parser, main
from scmarl.field import Field
from scmarl.training.config import TrainConfig

#: Argument vectors per command.
EXAMPLES_PER_COMMAND = 100
#: Argument vectors for the global flags (``--threads``) and the sub-command level.
EXAMPLES_GLOBAL = 40
#: Most flags drawn for one vector.
MAX_FLAGS = 6
#: The entry points that compute, replaced by :func:`_reached` (module, attribute).
COMPUTE = (
    ("scmarl.training.trainer", "train"),
    ("scmarl.training.imitation", "imitate"),
    ("scmarl.training.sweep.ray", "run_sweep"),
    ("scmarl.evaluation.cli", "run_evaluation"),
    ("scmarl.evaluation.alignment", "evaluate_alignment"),
    ("scmarl.evaluation.compare", "ensure_inputs"),
    ("scmarl.evaluation.compare", "run_comparison"),
    ("scmarl.surrogate.train", "train_surrogate"),
    ("scmarl.bench.solver", "run_solver_benchmark"),
    ("scmarl.bench.env", "run_env_benchmark"),
    ("scmarl.advice.advisor.Advisor", "advise"),
    ("scmarl.web.cli", "run_server"),
)
#: Files prepared in the scratch folder: name → content (``None``: a folder).
PREPARED: dict[str, str | bytes | None] = {
    "tiny.json": json.dumps(TINY_TRAIN),
    "bad.json": "{not json",
    "list.json": "[1, 2, 3]",
    "unknown_field.json": json.dumps({"lrr": 1e-3}),
    "nan.json": '{"lr": NaN}',
    "empty.txt": "",
    "garbage.bin": bytes(range(256)) * 4,
    "weather.csv": "date,tavg_c,precip_mm,et0_mm\n"
    + "".join(f"2022-05-{d:02d},12.0,0.0,4.0\n" for d in range(1, 32)),
    "weather_bad.csv": "date,tavg_c,precip_mm,et0_mm\n2022-05-01,12.0,x,4.0\n",
    "folder": None,
}
#: Further prepared paths, written by the fixture: a field CSV and a run folder holding only
#: its config.json (no checkpoint).
PREPARED_BY_FIXTURE = ("field.csv", "run")
#: Paths that do not exist or cannot be used.
MISSING_PATHS = ("none.json", "no/such/dir/file.csv", "", "folder/", "garbage.bin/x", "a\x00b")
#: Strings that are neither numbers nor paths.
WORDS = ("none", "null", "true", "false", "nan", "NaN", "inf", "-inf", "1e309", "0x10", "abc")
#: Values of ``--device`` flags (this machine may have no GPU).
DEVICES = ("cpu", "cpu", "cpu:0", "cuda", "cuda:7", "mps", "meta", "tpu", "gpu", "", "cuda:x")
#: Tokens no command takes (an unknown flag, a stray positional, ...).
JUNK = ("--no-such-flag", "stray", "-x", "--", "-", "--help", "--print-config=1")
#: Values of a JSON-object flag (``--env-kwargs``).
JSON_VALUES = (
    "{}",
    '{"process_noise_std": 0}',
    '{"no_such_setting": 1}',
    "[]",
    "{",
    '"text"',
    "[" * 100_000,
    '{"a": ' * 50_000,
)
#: Values of ``--set FIELD=V1,V2`` (sweep).
SET_VALUES = (
    "lr=1e-5,3e-4",
    "hidden=64x64,128x128",
    "max_grad_norm=none,1.0",
    "normalize_advantage=true,false",
    "lr=",
    "=1",
    "nosuchfield=1",
    "lr=abc",
    "episodes=0",
    "seed=1,2",
    "lr=nan",
    "hidden=64xx",
)

#: Bugs tolerated by the property (command → exception types); each had a strict ``xfail`` test
#: until its module was fixed. Empty: every one found so far is fixed.
KNOWN_BUGS: dict[tuple[str, ...], tuple[str, ...]] = {}

FUZZ = settings(
    max_examples=EXAMPLES_PER_COMMAND,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)


class Reached(BaseException):
    """Raised by a compute entry point: every check before it passed (a ``BaseException``, so
    that no ``except Exception`` of a handler can take it for an error)."""


def _reached(*args, **kwargs):
    raise Reached


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(command path, its parser) for every leaf sub-command."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
    for action in subs:
        for name, sub in action.choices.items():
            yield from _commands(sub, (*path, name))


COMMANDS = dict(_commands(build_parser()))


# ----------------------------------------------------------------------------- value strategies
INTS = st.one_of(
    st.integers(-3, 12),
    st.integers(-(2**31), 2**31),
    st.sampled_from((2**63, -(2**63) - 1, 2**70, 10**30)),
)
FLOATS = st.one_of(
    st.floats(-1e3, 1e3, allow_nan=False).map(repr),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(("0", "-0.0", "1e-300", "1e300", "nan", "inf", "-inf", "1e309")),
)
TEXT = st.text(max_size=8)
PATHS = st.sampled_from((*PREPARED, *PREPARED_BY_FIXTURE, *MISSING_PATHS))
ANY_VALUE = st.one_of(INTS.map(str), FLOATS, st.sampled_from(WORDS), TEXT, PATHS)

#: The ``type`` names of the parsers' actions and their valid-looking values.
TYPED = {
    "int": INTS.map(str),
    "integer >= 1": INTS.map(str),
    "positive_int_or_none": st.one_of(INTS.map(str), st.just("none")),
    "INT (or none)": st.one_of(INTS.map(str), st.just("none")),
    "float": FLOATS,
    "FLOAT (or none)": st.one_of(FLOATS, st.just("none")),
    "MM-DD date": st.one_of(
        st.builds("{:02d}-{:02d}".format, st.integers(1, 12), st.integers(1, 31)),
        st.sampled_from(("02-29", "13-01", "00-10", "5-15", "05-15-01", "99999999999999999999-01")),
    ),
    "tolerance": st.one_of(st.just("u_min"), FLOATS),
    "parse_seeds": st.one_of(
        INTS.filter(lambda v: abs(v) < 1000).map(str),
        st.builds("{}-{}".format, st.integers(0, 5), st.integers(-2, 8)),
        st.sampled_from(("0,3,7", "0-2,5", "", ",", "1-", "-1", "a-b", "3-1", "0-2-4")),
    ),
    "_override": st.sampled_from(SET_VALUES),
    "JSON object": st.sampled_from(JSON_VALUES),
}
#: Flags whose size is not bounded by the command yet, drawn small: ``train --field-zones N
#: --print-config`` builds the N-zone field first (about 1 ms per zone, no upper bound), so a
#: huge N hangs (reported, in scmarl/training/config.py).
BOUNDED = {"--field-zones": st.integers(-3, 40).map(str)}
BOUNDED_ANY = st.one_of(*BOUNDED.values(), FLOATS, st.sampled_from(WORDS), TEXT)
#: Flags whose value is a file or folder.
PATH_FLAGS = {
    "--config",
    "--train-config",
    "--weather",
    "--checkpoint",
    "--runs",
    "--surrogate",
    "--model",
    "--out",
    "--out-dir",
    "--field-csv",
}


def _own_value(action: argparse.Action) -> st.SearchStrategy[str]:
    """A token of the flag's own kind: one of its choices, a number of its type (any sign or
    size), a prepared path."""
    flag = action.option_strings[0]
    name = getattr(action.type, "__name__", None)
    if flag in BOUNDED:
        return BOUNDED[flag]
    if action.choices:
        return st.sampled_from([("none" if c is None else str(c)) for c in action.choices])
    if flag in PATH_FLAGS:
        return PATHS
    if name in TYPED:
        return TYPED[name]
    if action.dest == "device":
        return st.sampled_from(DEVICES)
    return TEXT


def _count(action: argparse.Action) -> st.SearchStrategy[int]:
    """How many values the flag takes."""
    nargs = action.nargs
    if nargs is None:
        return st.just(1)
    if nargs == "+":
        return st.integers(1, 3)
    if nargs == "*":
        return st.integers(0, 3)
    if nargs == "?":
        return st.integers(0, 1)
    return st.just(nargs)


@st.composite
def _flag(draw, action: argparse.Action, broken: bool) -> list[str]:
    """The tokens of one flag: the option and values of its kind, or (``broken``) any values,
    a wrong number of them, or ``--switch=value``."""
    option = draw(st.sampled_from(action.option_strings))
    if action.nargs == 0:  # a switch
        return [f"{option}={draw(ANY_VALUE)}"] if broken else [option]
    if not broken:
        return [option, *(draw(_own_value(action)) for _ in range(draw(_count(action))))]
    n = draw(st.one_of(_count(action), st.integers(0, 4)))
    anything = BOUNDED_ANY if option in BOUNDED else ANY_VALUE
    values = [draw(st.one_of(anything, _own_value(action))) for _ in range(n)]
    if n == 1 and draw(st.booleans()):
        return [f"{option}={values[0]}"]
    return [option, *values]


@st.composite
def argvs(draw, command: tuple[str, ...]) -> list[str]:
    """The command and random flags: all of their kind, or one broken (half of the vectors),
    now and then with a junk token."""
    parser = COMMANDS[command]
    actions = [
        a for a in parser._actions if a.option_strings and not isinstance(a, argparse._HelpAction)
    ]
    valid = draw(st.booleans())
    n = draw(st.integers(0 if valid else 1, MAX_FLAGS))
    broken = None if valid else draw(st.integers(0, n - 1))
    argv = list(command)
    for k in range(n):
        argv += draw(_flag(draw(st.sampled_from(actions)), broken=k == broken))
    if any(a.dest == "print_config" for a in actions) and draw(st.booleans()):
        argv.append("--print-config")
    if not valid and draw(st.integers(0, 3)) == 0:
        at = draw(st.integers(len(command), len(argv)))
        argv.insert(at, draw(st.sampled_from(JUNK)))
    return argv


# ----------------------------------------------------------------------------- the property
@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    """A folder with the prepared files (the commands run in it)."""
    root = tmp_path_factory.mktemp("fuzz_cli")
    for name, content in PREPARED.items():
        path = root / name
        if content is None:
            path.mkdir(parents=True, exist_ok=True)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    (root / "run").mkdir()
    config = TrainConfig(**TINY_TRAIN, out_dir=str(root), run_name="run")
    (root / "run" / "config.json").write_text(json.dumps(dataclasses.asdict(config)))
    Field.lethbridge().to_csv(root / "field.csv")
    return root


@pytest.fixture
def no_compute(monkeypatch, scratch):
    for module, name in COMPUTE:
        monkeypatch.setattr(f"{module}.{name}", _reached)
    monkeypatch.chdir(scratch)
    # a command may set the torch threads (--threads, --num-threads): restore them
    import torch

    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def run_cli(argv: list[str]) -> tuple[str, int | None, str]:
    """Run ``main(argv)``: ("ok" | "reached" | "exit", exit status, stderr)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except Reached:
            return "reached", None, err.getvalue()
        except SystemExit as exc:
            return "exit", exc.code, err.getvalue()
    return "ok", rc, err.getvalue()


def assert_no_traceback(argv: list[str]) -> str:
    """Success, or one ``scmarl: error:`` line and exit 2; the outcome's kind."""
    try:
        kind, code, err = run_cli(argv)
    except Exception as exc:  # noqa: BLE001 - any exception escaping main is the failure
        command = next((c for c in KNOWN_BUGS if list(c) == argv[: len(c)]), None)
        if command is not None and type(exc).__name__ in KNOWN_BUGS[command]:
            return "known bug"
        raise AssertionError(f"scmarl {argv!r} raised {type(exc).__name__}: {exc}") from exc
    lines = err.strip().splitlines()
    assert "Traceback (most recent call last)" not in err, (argv, err)
    if kind == "exit" and code not in (0, None):
        assert code == EXIT_USAGE, (argv, code, err)
        errors = [line for line in lines if line.startswith("scmarl: error: ")]
        assert len(errors) == 1 and lines[-1] == errors[0], (argv, lines)
    elif kind == "ok":
        assert code == 0, (argv, code, err)
    return kind


@pytest.mark.parametrize("command", sorted(COMMANDS), ids=" ".join)
def test_random_argument_vectors_never_give_a_traceback(no_compute, command):
    @FUZZ
    @given(argv=argvs(command))
    def check(argv):
        event(f"outcome: {assert_no_traceback(argv)}")

    check()


@settings(FUZZ, max_examples=EXAMPLES_GLOBAL)
@given(
    head=st.one_of(
        st.one_of(INTS.map(str), FLOATS, TEXT).map(lambda v: ["--threads", v]),
        st.one_of(INTS.map(str), FLOATS, TEXT).map(lambda v: [f"--threads={v}"]),
        st.lists(st.sampled_from(("--threads", *JUNK)), max_size=2),
    ),
    command=st.sampled_from([*sorted(COMMANDS), ("bench",), ("surrogate",), ("nonsense",), ()]),
)
def test_global_flags_and_sub_commands_never_give_a_traceback(no_compute, head, command):
    argv = [*head, *command]
    if command in COMMANDS and "--print-config" in {
        s for a in COMMANDS[command]._actions for s in a.option_strings
    }:
        argv.append("--print-config")
    assert_no_traceback(argv)


#: Every float flag of every command: (command, option, number of values it takes).
FLOAT_FLAGS = sorted(
    (command, action.option_strings[0], action.nargs if isinstance(action.nargs, int) else 1)
    for command, parser in COMMANDS.items()
    for action in parser._actions
    if getattr(action.type, "__name__", None) in ("float", "FLOAT (or none)")
)


@settings(FUZZ, max_examples=EXAMPLES_GLOBAL)
@given(
    flag=st.sampled_from(FLOAT_FLAGS),
    value=st.sampled_from(("nan", "NaN", "inf", "-inf", "Infinity", "1e309", "-1e400")),
)
def test_non_finite_float_flags_are_refused(no_compute, flag, value):
    """Found by fuzzing: ``train --lr nan`` (and ``inf``, and ``--gamma``, ``--clip-epsilon``,
    ..., ``evaluate --initial-theta-offset nan``, ``--solver.newton-tol inf``) printed a config
    and would have trained with it."""
    command, option, n = flag
    if n == 1:
        args = [f"{option}={value}"]  # "-inf" alone looks like a flag
    else:  # several values: the bad one first, the others fine ("-inf" would read as a flag)
        args = [option, value.lstrip("-"), *["1.0"] * (n - 1)]
    kind, code, err = run_cli([*command, *args])
    assert (kind, code) == ("exit", EXIT_USAGE), (flag, value, err)
    assert option in err and "finite" in err, err


# ----------------------------------------------------------------------------- regressions
@pytest.mark.parametrize("threads", ["0", "-1", "-100"])
def test_threads_below_one_is_a_one_line_error(no_compute, threads):
    """Found by fuzzing: ``--threads 0`` reached ``torch.set_num_threads`` (RuntimeError)."""
    kind, code, err = run_cli(["--threads", threads, "train", "--print-config"])
    assert (kind, code) == ("exit", EXIT_USAGE) and "--threads" in err, err


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--start", "99999999999999999999-01", "--print-config"],
        ["compare", "--end", "01-99999999999999999999", "--print-config"],
    ],
)
def test_month_day_beyond_a_c_int_is_a_one_line_error(no_compute, argv):
    """Found by fuzzing: ``MM-DD`` with a huge number raised OverflowError from ``date``."""
    kind, code, err = run_cli(argv)
    assert (kind, code) == ("exit", EXIT_USAGE) and "expected MM-DD" in err, err


@pytest.mark.parametrize("value", ["[" * 100_000, '{"a": ' * 50_000])
def test_deeply_nested_json_flag_is_a_one_line_error(no_compute, value):
    """Found by fuzzing: ``--env-kwargs`` of deeply nested JSON raised RecursionError."""
    kind, code, err = run_cli(["train", "--env-kwargs", value, "--print-config"])
    assert (kind, code) == ("exit", EXIT_USAGE) and "--env-kwargs" in err, err


@pytest.mark.parametrize(
    "argv",
    [
        ["bench", "solver", "--batch", "0"],
        ["bench", "solver", "--batch", "4", "-2"],
        ["bench", "solver", "--days", "0"],
        ["bench", "solver", "--baseline-columns", "0"],
        ["bench", "env", "--batch-sizes", "0"],
        ["bench", "env", "--steps", "0"],
        ["bench", "env", "--warmup", "-1"],
    ],
)
def test_benchmark_counts_are_checked_before_any_compute(no_compute, argv):
    """Found by fuzzing: the benchmarks took any integer: ``bench solver --days 0`` and
    ``--baseline-columns 0`` ended in a ZeroDivisionError traceback after the LSODA baseline,
    ``--batch 0`` printed a row of zeros (``bench env`` refused its counts only inside the
    benchmark; now every count is checked by the parser)."""
    kind, code, err = run_cli(argv)
    assert (kind, code) == ("exit", EXIT_USAGE) and argv[2] in err, err


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--device", "abc", "--print-config"],
        ["evaluate", "--device", "tpu", "--print-config"],
        ["compare", "--device", "cuda:99", "--print-config"],
        ["alignment", "--checkpoint", "run", "--device", "gpu"],
        ["bench", "env", "--device", "abc"],
        ["bench", "solver", "--device", "cpu", "meta"],
    ],
)
def test_unknown_or_absent_devices_are_one_line_errors(no_compute, argv):
    """Found by fuzzing: ``--device abc`` (RuntimeError) and, on a machine without CUDA,
    ``--device cuda`` (AssertionError) came from inside torch after the compute had started."""
    kind, code, err = run_cli(argv)
    assert (kind, code) == ("exit", EXIT_USAGE) and "--device" in err, err


def test_cpu_device_is_accepted(no_compute):
    assert run_cli(["evaluate", "--device", "cpu", "--print-config"])[:2] == ("ok", 0)


@pytest.mark.parametrize("seed", ["18446744073709551616", "-9223372036854775809", "1e3"])
def test_seeds_torch_cannot_take_are_one_line_errors(no_compute, seed):
    """Found by fuzzing: ``demo --seed 2**64`` failed as "Overflow when unpacking long long"."""
    for argv in (["demo", "--seed", seed], ["alignment", "--checkpoint", "run", "--seed", seed]):
        kind, code, err = run_cli(argv)
        assert (kind, code) == ("exit", EXIT_USAGE) and "--seed" in err and "a seed" in err, err


# ----------------------------------------------------------------------------- found by fuzzing
# Bugs the fuzzing found in the settings classes and commands (fixed; kept as regressions).
@pytest.mark.parametrize("model", ["garbage.bin", "tiny.json", "empty.txt"])
def test_damaged_surrogate_file_is_a_one_line_error(no_compute, model):
    """``surrogate evaluate --model FILE`` with a file that is not a surrogate."""
    kind, code, err = run_cli(["surrogate", "evaluate", "--model", model])
    assert (kind, code) == ("exit", EXIT_USAGE) and model in err, err


def _gap(argv: list[str], reason: str):
    return pytest.param(argv, id=" ".join(argv))


#: Settings that were accepted (``--print-config`` printed them) but could not train, until the
#: settings dataclasses checked them (scmarl/training/config.py, scmarl/surrogate/model.py).
UNCHECKED_SETTINGS = [
    _gap(["train", "--lr", "-1"], "TrainConfig does not check lr > 0"),
    _gap(["train", "--gamma", "2"], "TrainConfig does not check gamma in [0, 1]"),
    _gap(["train", "--hidden", "0"], "TrainConfig does not check hidden sizes >= 1"),
    _gap(["train", "--num-threads", "0"], "TrainConfig does not check num_threads >= 1"),
    _gap(["train", "--device", "abc"], "TrainConfig does not check the device"),
    _gap(["train", "--env-kwargs", '{"no_such": 1}'], "TrainConfig does not check env_kwargs"),
    _gap(["train", "--config", "nan.json"], "TrainConfig takes lr NaN from a JSON file"),
    _gap(["sweep", "--set", "lr=nan"], "--set values and TrainConfig take NaN"),
    _gap(["surrogate", "train", "--device", "abc"], "SurrogateConfig does not check the device"),
]


@pytest.mark.parametrize("argv", UNCHECKED_SETTINGS)
def test_settings_that_cannot_run_are_refused(no_compute, argv):
    kind, code, err = run_cli([*argv, "--print-config"])
    assert (kind, code) == ("exit", EXIT_USAGE), (kind, code, err)


@pytest.mark.parametrize("weather", ["weather_bad.csv", "garbage.bin", "none.csv"])
def test_compare_checks_the_weather_file_before_training(no_compute, weather):
    kind, code, err = run_cli(["compare", "--weather", weather, "--out", "compare_out"])
    assert (kind, code) == ("exit", EXIT_USAGE) and weather in err, (kind, err)
