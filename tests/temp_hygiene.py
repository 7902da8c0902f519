"""A pytest plugin that keeps the test suite out of the system temporary directory.

``tests/conftest.py`` registers it (another suite can load it with ``-p temp_hygiene``, with
``tests/`` on ``sys.path``). It does two things:

* :func:`system_temp_in_basetemp`, a session-scoped autouse fixture, points :mod:`tempfile`
  (``tempfile.tempdir``) and the ``TMPDIR`` / ``TEMP`` / ``TMP`` environment variables at a
  folder inside pytest's own temporary directory (which pytest keeps for its last 3 runs only).
  Everything that asks for "a temporary folder" lands there: ``tempfile.mkdtemp()`` in
  doctests, Stable-Baselines3's default log folder, Ray's session folder, TorchInductor's
  cache, and the subprocesses the tests start, since they inherit the environment. The
  fixture belongs to a plugin, not to a conftest, so it applies to every item the session
  runs, the doctests under ``scmarl/`` included.
* the check: at the end of the session, entries of the real system temporary directory that
  were not there when the session started fail the run (exit status 1) and are listed in the
  summary. Pytest's own ``pytest-of-<user>`` folder (and a ``--basetemp`` folder) are allowed.

The check sees the whole machine: an entry another process made in the temporary directory
during the run counts too. ``SCMARL_TEMP_HYGIENE_IGNORE`` holds glob patterns of names to
allow, separated by ``os.pathsep``.
"""

from __future__ import annotations

import fnmatch
import getpass
import os
import tempfile
from pathlib import Path

import pytest

#: Environment variables that name the temporary folder (POSIX, then Windows).
TEMP_ENV_VARS = ("TMPDIR", "TEMP", "TMP")
#: Glob patterns of entries the suite may leave in the system temporary directory.
IGNORE_ENV = "SCMARL_TEMP_HYGIENE_IGNORE"

_REAL_TEMP = pytest.StashKey[tuple[Path, frozenset[str]]]()
_LEFT = pytest.StashKey[list[str]]()


def _pytest_folder() -> str:
    """The name of pytest's own folder in the temporary directory (``_pytest.tmpdir``)."""
    try:
        user = getpass.getuser()
    except (ImportError, OSError, KeyError):
        user = "unknown"
    return f"pytest-of-{user}"


def pytest_configure(config: pytest.Config) -> None:
    real = Path(tempfile.gettempdir()).resolve()
    config.stash[_REAL_TEMP] = (real, frozenset(os.listdir(real)))


@pytest.fixture(scope="session", autouse=True)
def system_temp_in_basetemp(tmp_path_factory: pytest.TempPathFactory):
    """The system temporary directory of this session: a folder of pytest's basetemp."""
    folder = tmp_path_factory.mktemp("tmp")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tempfile, "tempdir", str(folder))
        for name in TEMP_ENV_VARS:
            mp.setenv(name, str(folder))
        yield folder


def _new_entries(config: pytest.Config) -> list[str]:
    real, before = config.stash[_REAL_TEMP]
    allowed = {_pytest_folder()}
    if config.option.basetemp:
        basetemp = Path(config.option.basetemp).resolve()
        if basetemp.is_relative_to(real) and basetemp != real:
            allowed.add(basetemp.relative_to(real).parts[0])
    patterns = [p for p in os.environ.get(IGNORE_ENV, "").split(os.pathsep) if p]
    return sorted(
        name
        for name in set(os.listdir(real)) - before - allowed
        if not any(fnmatch.fnmatch(name, p) for p in patterns)
    )


def pytest_sessionfinish(session: pytest.Session) -> None:
    left = session.config.stash[_LEFT] = _new_entries(session.config)
    if left and session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, config: pytest.Config) -> None:
    left = config.stash.get(_LEFT, [])
    if not left:
        return
    real, _ = config.stash[_REAL_TEMP]
    terminalreporter.section("temporary files left behind", sep="=", red=True, bold=True)
    terminalreporter.line(
        f"The session left {len(left)} new {'entry' if len(left) == 1 else 'entries'} in the "
        f"system temporary directory {real}; write to tmp_path / tmp_path_factory instead:",
        red=True,
    )
    for name in left[:50]:
        terminalreporter.line(f"  {real / name}")
    if len(left) > 50:
        terminalreporter.line(f"  ... and {len(left) - 50} more")
