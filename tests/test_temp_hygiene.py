"""The suite keeps out of the system temporary directory (``tests/temp_hygiene.py``).

The session's temporary directory is a folder of pytest's basetemp, for this process and the
ones it starts; and the end-of-session check fails a run that left entries in the real one
(an inner pytest run, whose "real" temporary directory is a folder of ``tmp_path``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
#: Wall-clock limit of one inner pytest run [s] (each takes about a second).
INNER_TIMEOUT_S = 120


def test_the_temporary_directory_is_in_basetemp(tmp_path_factory):
    temp = Path(tempfile.gettempdir())
    assert temp.is_relative_to(tmp_path_factory.getbasetemp())
    assert all(os.environ[name] == str(temp) for name in ("TMPDIR", "TEMP", "TMP"))
    assert Path(tempfile.mkdtemp()).parent == temp
    child = subprocess.run(
        [sys.executable, "-c", "import tempfile; print(tempfile.gettempdir())"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert child.stdout.strip() == str(temp)


#: Bodies of the inner runs' test: one that writes to the (inner run's) real temporary
#: directory, and one that only uses the redirected one, itself and from a subprocess.
LEAKING = """
def test_leaks():
    Path(os.environ["REAL_TEMP"], "leaked-probe").mkdir()
"""
CLEAN = """
def test_clean():
    Path(tempfile.mkdtemp(prefix="clean-probe"), "f").write_text("x")
    code = "import tempfile; tempfile.mkstemp(prefix='child-probe')"
    subprocess.run([sys.executable, "-c", code], check=True)
"""


def _inner_run(tmp_path: Path, body: str) -> tuple[subprocess.CompletedProcess, Path]:
    real, run = tmp_path / "real temp", tmp_path / "run"
    real.mkdir()
    run.mkdir()
    (run / "test_inner.py").write_text(
        "import os, subprocess, sys, tempfile\nfrom pathlib import Path\n" + body
    )
    env = {
        **os.environ,
        **dict.fromkeys(("TMPDIR", "TEMP", "TMP", "REAL_TEMP"), str(real)),
        "PYTHONPATH": os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")])),
        "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1",
    }
    env.pop("SCMARL_TEMP_HYGIENE_IGNORE", None)
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "temp_hygiene", "-p", "no:cacheprovider", "-q"],
        cwd=run,
        env=env,
        capture_output=True,
        text=True,
        timeout=INNER_TIMEOUT_S,
    )
    return out, real


def test_a_run_that_leaves_entries_in_the_real_temporary_directory_fails(tmp_path):
    out, real = _inner_run(tmp_path, LEAKING)
    assert out.returncode == pytest.ExitCode.TESTS_FAILED, out.stdout + out.stderr
    assert "1 passed" in out.stdout  # the test itself passed; the check failed the run
    assert "temporary files left behind" in out.stdout
    assert str(real / "leaked-probe") in out.stdout


def test_a_run_that_uses_the_redirected_temporary_directory_passes(tmp_path):
    out, real = _inner_run(tmp_path, CLEAN)
    assert out.returncode == pytest.ExitCode.OK, out.stdout + out.stderr
    assert "temporary files left behind" not in out.stdout
    # only pytest's own folder, which holds the probes
    (pytest_folder,) = os.listdir(real)
    assert pytest_folder.startswith("pytest-of-")
    names = {p.name for p in (real / pytest_folder).rglob("*")}
    assert any(n.startswith("clean-probe") for n in names)
    assert any(n.startswith("child-probe") for n in names)
