"""The tutorial "Scheduling your own field" (docs/tutorials/your_field_every_morning.md) runs as
written: every ``scmarl`` command of its bash blocks succeeds on the example field, the advice
it shows is the one printed, its Python block runs, ``scmarl serve`` answers, and the example's
data files are what their generator makes."""

from __future__ import annotations

import importlib.util
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scmarl.cli import main

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorials" / "your_field_every_morning.md"
EXAMPLE = ROOT / "examples" / "own_field"
DATA_FILES = ("field.csv", "weather.csv", "sensors.csv", "irrigation.csv", "forecast.csv")


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", TUTORIAL.read_text(encoding="utf-8"), re.S)


def _commands() -> list[str]:
    out = []
    for block in _blocks("bash"):
        for cmd in block.replace("\\\n", " ").splitlines():
            if cmd.strip():
                out.append(" ".join(cmd.split()))
    return out


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A copy of the example's data under ``examples/own_field`` of a fresh folder (the cwd)."""
    dest = tmp_path / "examples" / "own_field"
    dest.mkdir(parents=True)
    for name in DATA_FILES:
        shutil.copyfile(EXAMPLE / name, dest / name)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_every_tutorial_command_runs_and_prints_what_the_tutorial_shows(workdir, capsys):
    commands = _commands()
    assert [c.split()[1] for c in commands] == [
        "evaluate",
        "train",
        "advise",
        "advise",
        "advise",
        "serve",
    ]
    shown = _blocks("text")[0]
    outputs = []
    for cmd in commands:
        if cmd.startswith("scmarl serve"):
            continue  # blocks: test_the_serve_command_answers
        assert main(shlex.split(cmd)[1:]) == 0, cmd
        outputs.append(capsys.readouterr().out)
    assert outputs[2] == shown  # the first advice, exactly as the tutorial prints it
    assert outputs[3].splitlines()[-2] == (
        "stored: version 1 of 2025-06-20 (the same inputs as before: nothing written)"
    )
    assert '"scheduler": "scmarl"' in outputs[4] and '"version": 2' in outputs[4]
    assert (workdir / "advice" / "advice.png").stat().st_size > 10_000


def test_the_tutorials_python_block_runs(workdir, capsys):
    (code,) = _blocks("python")
    exec(compile(code, str(TUTORIAL), "exec"), {})
    assert capsys.readouterr().out.startswith("False [0.0, 0.0, 0.0] north will leave its band")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(importlib.util.find_spec("fastapi") is None, reason="needs the [web] extra")
def test_the_serve_command_answers(workdir):
    import httpx

    (cmd,) = [c for c in _commands() if c.startswith("scmarl serve")]
    port = _free_port()
    argv = [sys.executable, "-m", "scmarl.cli", *shlex.split(cmd)[1:], "--port", str(port)]
    proc = subprocess.Popen(argv, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline, page = time.monotonic() + 120, None
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                page = httpx.get(f"http://127.0.0.1:{port}/", timeout=60)
                break
            except httpx.TransportError:
                time.sleep(0.5)
        assert page is not None, proc.stdout.read().decode() if proc.poll() is not None else ""
        assert page.status_code == 200
        assert "north" in page.text and "middle" in page.text and "south" in page.text
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_the_example_data_is_what_its_generator_makes(tmp_path):
    spec = importlib.util.spec_from_file_location("make_example", EXAMPLE / "make_example_data.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(tmp_path)
    for name in DATA_FILES:
        assert (tmp_path / name).read_text() == (EXAMPLE / name).read_text(), name
