"""A user error is one line ``scmarl: error: ...`` on stderr and exit status 2 (``--debug``: the
traceback), raised before any compute. Cheap cases run the real command in a subprocess (what a
user sees, warnings included); cases that import torch anyway call ``main`` in this process."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from tiny import TINY_TRAIN

from scmarl.cli import EXIT_USAGE, main
from scmarl.training.config import TrainConfig
from scmarl.weather.readers import (
    EXTREME_ET0_MM,
    EXTREME_RAIN_MM,
    EXTREME_TEMPERATURE_C,
    read_tidy_csv,
    read_weather_csv,
)

#: Random bytes standing in for a binary file (not UTF-8).
GARBAGE = bytes(range(256)) * 8


def run_cli(argv: list[str], cwd: Path) -> tuple[int, list[str]]:
    """Run ``scmarl ARGV`` in a subprocess: exit status and stderr lines."""
    out = subprocess.run(
        [sys.executable, "-m", "scmarl.cli", *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return out.returncode, out.stderr.strip().splitlines()


def assert_one_line(rc: int, lines: list[str], *needles: str) -> str:
    assert rc == EXIT_USAGE, lines
    assert len(lines) == 1 and lines[0].startswith("scmarl: error: "), lines
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def main_error(capsys, argv: list[str], *needles: str) -> str:
    """``main(argv)`` fails with one ``scmarl: error:`` line naming every needle."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return assert_one_line(exc.value.code, capsys.readouterr().err.strip().splitlines(), *needles)


def write_tiny_config(tmp_path: Path, **kw) -> Path:
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps({**TINY_TRAIN, **kw}))
    return path


# ----------------------------------------------------------------------------- flag values
@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["evaluate", "--days", "0"], ["--days", ">= 1", "'0'"]),
        (["evaluate", "--seeds", "0"], ["--seeds", ">= 1"]),
        (["compare", "--seeds", "0"], ["--seeds", ">= 1"]),
        (["train", "--algo", "magic"], ["--algo", "invalid choice: 'magic'"]),
        (["train", "--profile", "papre"], ["--profile", "invalid choice: 'papre'"]),
        (["sweep", "--algo", "magic"], ["--algo", "invalid choice"]),
        (["train", "--lr", "fast"], ["--lr", "invalid float value: 'fast'"]),
        (["compare", "--mpc.method", "newton"], ["--mpc.method", "invalid choice"]),
        (["train", "--seeds", "0-100000000000"], ["--seeds", "more than 10000 seeds"]),
        (["train", "--field-zones", "2147483648"], ["TrainConfig.field_zones must be <= 4096"]),
        (["train", "--lr", "-1"], ["lr must be a finite number in (0.0, 1.0]"]),
        (["train", "--env-kwargs", '{"q_hj": 1}'], ["unknown IrrigationEnvConfig fields"]),
    ],
)
def test_bad_flag_values_are_one_line(tmp_path, argv, needles):
    assert_one_line(*run_cli(argv, tmp_path), *needles)


@pytest.mark.parametrize(
    ("settings", "needles"),
    [
        ({"checkpoint_every": 0}, ["checkpoint_every must be >= 1, got 0"]),
        ({"lrr": 1e-3}, ["unknown TrainConfig fields ['lrr']"]),
        ({"profile": "papre"}, ["unknown training profile 'papre'"]),
        ({"algo": "magic"}, ["algo must be one of"]),
    ],
)
def test_bad_config_file_is_one_line_before_any_compute(tmp_path, settings, needles):
    cfg = write_tiny_config(tmp_path, **settings)
    rc, lines = run_cli(["train", "--config", str(cfg), "--out", str(tmp_path / "runs")], tmp_path)
    assert_one_line(rc, lines, *needles)
    assert not (tmp_path / "runs").exists()


def test_unreadable_config_file_is_one_line(tmp_path):
    (tmp_path / "bad.json").write_text("{not json")
    assert_one_line(*run_cli(["train", "--config", "bad.json"], tmp_path), "bad.json", "JSON")
    assert_one_line(*run_cli(["train", "--config", "none.json"], tmp_path), "none.json")


def test_debug_shows_the_traceback(tmp_path):
    cfg = write_tiny_config(tmp_path, checkpoint_every=0)
    rc, lines = run_cli(["--debug", "train", "--config", str(cfg)], tmp_path)
    assert rc == EXIT_USAGE
    text = "\n".join(lines)
    assert "Traceback (most recent call last)" in text and "checkpoint_every" in text


def test_unknown_scheduler_and_algo_are_one_line(tmp_path, capsys):
    out = str(tmp_path / "ev")
    main_error(capsys, ["evaluate", "--scheduler", "magic", "--out", out], "unknown scheduler")
    main_error(capsys, ["compare", "--scheduler", "magic", "--out", out], "unknown scheduler")
    argv = ["evaluate", "--runs", str(tmp_path), "--algo", "magic", "--out", out]
    main_error(capsys, argv, "--algo 'magic' is not a trained scheduler")


# ----------------------------------------------------------------------------- output folders
def _unwritable_dir(tmp_path: Path) -> Path:
    """A folder this process cannot write in (a read-only folder; for root, /sys/kernel)."""
    if os.geteuid() != 0:
        d = tmp_path / "read_only"
        d.mkdir()
        d.chmod(0o555)
        return d
    d = Path("/sys/kernel")
    try:
        tempfile.TemporaryFile(dir=d).close()
    except OSError:
        return d
    pytest.skip("no folder that root cannot write in")


#: Each command with its --out value placeholder, and the compute it must not reach.
OUT_COMMANDS = {
    "train": (["train", "--config", "{cfg}", "--out", "{out}"], "scmarl.training.trainer.train"),
    "evaluate": (["evaluate", "--out", "{out}"], "scmarl.evaluation.cli.load_evaluation_weather"),
    "compare": (["compare", "--out", "{out}"], "scmarl.evaluation.compare.ensure_inputs"),
    "sweep": (
        ["sweep", "--config", "{cfg}", "--out", "{out}"],
        "scmarl.training.sweep.ray.run_sweep",
    ),
    "surrogate": (
        ["surrogate", "train", "--out", "{out}"],
        "scmarl.surrogate.train.train_surrogate",
    ),
    "reproduce": (["reproduce", "--out", "{out}"], "scmarl.reproduction.pipeline.reproduce"),
}


@pytest.mark.parametrize("kind", ["file", "unwritable"])
@pytest.mark.parametrize("command", sorted(OUT_COMMANDS))
def test_unusable_out_is_refused_before_any_compute(tmp_path, capsys, monkeypatch, command, kind):
    if kind == "file":
        out = tmp_path / "taken"
        out.write_text("a file")
        needle = "taken"
    else:
        out = _unwritable_dir(tmp_path) / "out"
        needle = "cannot write in"
    argv, compute = OUT_COMMANDS[command]

    def no_compute(*a, **k):
        raise AssertionError(f"{compute} ran before the --out check")

    monkeypatch.setattr(compute, no_compute)
    cfg = write_tiny_config(tmp_path)
    argv = [a.format(cfg=cfg, out=out) for a in argv]
    main_error(capsys, argv, "--out", needle)


def test_train_out_file_in_a_subprocess(tmp_path):
    (tmp_path / "taken").write_text("a file")
    cfg = write_tiny_config(tmp_path)
    rc, lines = run_cli(["train", "--config", str(cfg), "--out", "taken"], tmp_path)
    assert_one_line(rc, lines, "--out", "taken is a file, not a folder")


# ----------------------------------------------------------------------------- damaged files
def _corrupt_run(tmp_path: Path) -> Path:
    """A run folder with a valid config.json and a checkpoint of garbage bytes."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    config = TrainConfig(**TINY_TRAIN, out_dir=str(tmp_path), run_name="run")
    (run / "config.json").write_text(json.dumps(dataclasses.asdict(config)))
    (run / "checkpoints" / "last.pt").write_bytes(GARBAGE)
    return run


def test_corrupt_checkpoint_for_evaluate_names_the_file(tmp_path):
    run = _corrupt_run(tmp_path)
    argv = ["evaluate", "--scheduler", "scmarl", "--checkpoint", str(run), "--days", "1"]
    rc, lines = run_cli([*argv, "--out", str(tmp_path / "ev")], tmp_path)
    assert_one_line(rc, lines, str(run / "checkpoints" / "last.pt"), "not a readable checkpoint")


def test_corrupt_checkpoint_on_resume_names_the_file(tmp_path, capsys):
    run = _corrupt_run(tmp_path)
    cfg = write_tiny_config(tmp_path)
    argv = ["train", "--config", str(cfg), "--out", str(tmp_path), "--name", "run"]
    main_error(capsys, argv, str(run / "checkpoints" / "last.pt"), "not a readable checkpoint")


# ----------------------------------------------------------------------------- weather files
TIDY_HEADER = "date,tavg_c,precip_mm,et0_mm\n"


def write_weather(tmp_path: Path, bad_row: str | None = None, days: int = 31) -> Path:
    """A tidy May file; ``bad_row`` replaces the row of its date (3 May: line 4)."""
    rows = [f"2022-05-{d:02d},12.0,0.0,4.0" for d in range(1, days + 1)]
    if bad_row is not None:
        rows[int(bad_row[8:10]) - 1] = bad_row
    path = tmp_path / "weather.csv"
    path.write_text(TIDY_HEADER + "\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize(
    ("row", "column"),
    [
        (f"2022-05-03,12.0,0.0,{EXTREME_ET0_MM + 5}", "et0_mm"),
        (f"2022-05-03,12.0,{EXTREME_RAIN_MM + 100},4.0", "precip_mm"),
        (f"2022-05-03,{EXTREME_TEMPERATURE_C + 10},0.0,4.0", "tavg_c"),
        (f"2022-05-03,{-EXTREME_TEMPERATURE_C - 5},0.0,4.0", "tavg_c"),
    ],
)
def test_extreme_weather_is_refused_unless_allowed(tmp_path, row, column):
    path = write_weather(tmp_path, row)
    with pytest.raises(ValueError, match="implausible value") as err:
        read_weather_csv(path)
    assert f"{path}, line 4, column {column!r}" in str(err.value)
    assert "--allow-extreme-weather" in str(err.value)
    series = read_tidy_csv(path, allow_extreme=True)
    assert len(series) == 31 and series.between(series.dates[1], series.dates[3]) is not None


def test_extreme_weather_on_the_command_line(tmp_path, capsys):
    path = write_weather(tmp_path, f"2022-05-16,12.0,0.0,{EXTREME_ET0_MM + 5}")
    argv = ["evaluate", "--weather", str(path), "--scheduler", "never", "--days", "2"]
    argv += ["--out", str(tmp_path / "ev")]
    main_error(capsys, argv, str(path), "line 17", "'et0_mm'", "--allow-extreme-weather")
    assert main([*argv, "--allow-extreme-weather", "--no-progress"]) == 0
    assert (tmp_path / "ev" / "metrics.json").exists()


def test_binary_weather_file_names_the_file(tmp_path, capsys):
    path = tmp_path / "weather.bin"
    path.write_bytes(GARBAGE)
    with pytest.raises(ValueError, match="not a text weather file"):
        read_weather_csv(path)
    argv = ["evaluate", "--weather", str(path), "--days", "1", "--out", str(tmp_path / "ev")]
    main_error(capsys, argv, str(path), "not a text weather file")
    main_error(capsys, [*argv[:2], str(tmp_path / "none.csv"), *argv[3:]], "none.csv")
