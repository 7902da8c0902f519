"""A sweep killed with SIGKILL leaves no Ray process behind (:mod:`scmarl.training.sweep.watchdog`).

The end-to-end test runs the real command in a subprocess, with its own local Ray instance in
this session's temporary folder (``tests/temp_hygiene.py``), kills its driver, and looks at the
whole process table: nothing of that Ray session is left (nor of the driver's session), while
a Ray-like process of another instance is spared. The matching rule itself is checked on
hand-made process descriptions.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from tiny import TINY_RUNS

from scmarl.training.sweep import watchdog
from scmarl.training.sweep.watchdog import ProcessInfo, belongs_to_session

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="the watchdog reads the process table in /proc"
)

SESSION = "session_2026-01-02_03-04-05_123456_4242"
#: Another instance's session; and one whose name only starts like ours.
OTHER = "session_2026-01-02_03-04-05_123456_4243"
LONGER = SESSION + "7"


# ----------------------------------------------------------------------------- matching
@pytest.mark.parametrize(
    ("name", "argv", "files", "ray_env", "ours"),
    [
        # head processes name the session folder on their command lines
        ("gcs_server", ("gcs_server", f"--log_dir=/t/ray/{SESSION}/logs"), (), False, True),
        ("raylet", ("raylet", f"--raylet_socket_name=/t/ray/{SESSION}/sockets/r"), (), False, True),
        (
            "python",
            ("python", "-u", "/v/ray/_private/log_monitor.py", f"--session-dir=/t/ray/{SESSION}"),
            (),
            False,
            True,
        ),
        (
            "python",
            ("python", "/v/ray/dashboard/dashboard.py", f"--session-dir=/t/{SESSION}"),
            (),
            False,
            True,
        ),
        # agents and workers retitle themselves; their logs are open files of the folder
        (
            "ray::DashboardA",
            ("ray::DashboardAgent",),
            (f"/t/ray/{SESSION}/logs/a.log",),
            False,
            True,
        ),
        (
            "ray::IDLE",
            ("ray::IDLE",),
            ("/dev/null", f"/t/ray/{SESSION}/logs/worker-1.out"),
            True,
            True,
        ),
        # a worker's child (multiprocessing's resource tracker) carries Ray's worker environment
        (
            "python",
            ("python", "-B", "-c", "from multiprocessing.resource_tracker import main"),
            (f"/t/ray/{SESSION}/logs/worker-1.out",),
            True,
            True,
        ),
        # another instance, or a session whose name only starts like ours
        ("gcs_server", ("gcs_server", f"--log_dir=/t/ray/{OTHER}/logs"), (), False, False),
        ("ray::IDLE", ("ray::IDLE",), (f"/t/ray/{OTHER}/logs/worker-1.out",), True, False),
        ("raylet", ("raylet", f"--raylet_socket_name=/t/ray/{LONGER}/sockets/r"), (), False, False),
        ("ray::IDLE", ("ray::IDLE",), ("/t/ray/session_latest/logs/w.out",), True, False),
        # not Ray's: a reader of its logs, the watchdog itself, a Ray process naming nothing
        (
            "tail",
            ("tail", "-f", f"/t/ray/{SESSION}/logs/raylet.out"),
            (f"/t/ray/{SESSION}/logs/raylet.out",),
            False,
            False,
        ),
        (
            "python",
            ("python", "-I", "/s/watchdog.py", "--session", f"/t/ray/{SESSION}"),
            (f"/t/ray/{SESSION}/logs/scmarl_watchdog.log",),
            False,
            False,
        ),
        ("ray::IDLE", ("ray::IDLE",), ("/dev/null",), True, False),
    ],
)
def test_a_process_belongs_to_the_session_only_when_ray_and_naming_its_folder(
    name, argv, files, ray_env, ours
):
    proc = ProcessInfo(1234, 99, name, argv, files, ray_env)
    assert belongs_to_session(proc, SESSION) is ours


def test_the_keywords_are_those_of_ray_stop():
    constants = pytest.importorskip("ray.autoscaler._private.constants")
    assert [tuple(k) for k in constants.RAY_PROCESSES] == list(watchdog.RAY_PROCESS_KEYWORDS)


def test_the_watchdog_refuses_a_folder_that_is_no_ray_session(tmp_path, capsys):
    for folder in (tmp_path, "", "/"):
        with pytest.raises(SystemExit) as exc:
            watchdog.main(["--parent", str(os.getpid()), "--session", str(folder)])
        assert exc.value.code == 2
    assert "is not a Ray session folder" in capsys.readouterr().err
    assert not watchdog.is_own_session(SESSION, 4243) and watchdog.is_own_session(SESSION, 4242)


# ----------------------------------------------------------------------------- process table
def _stat(pid: int) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2 :].split()


def _mentions(pid: int, text: str) -> bool:
    """Whether the command line or an open file of ``pid`` names ``text``."""
    try:
        if text.encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
            return True
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return False
    for fd in fds:
        try:
            if text in os.readlink(f"/proc/{pid}/fd/{fd}"):
                return True
        except OSError:
            pass
    return False


def _left(session: str, sid: int) -> list[str]:
    """The live processes (not zombies) that name ``session`` or belong to process session
    ``sid``, as ``PID name``; this process excluded."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        pid = int(entry)
        fields = _stat(pid)
        if fields is None or fields[0] in ("Z", "X"):
            continue
        if int(fields[3]) == sid or _mentions(pid, session):
            try:
                name = Path(f"/proc/{pid}/comm").read_text().strip()
            except OSError:
                continue
            out.append(f"{pid} {name}")
    return out


def _kill_all(session: str, sid: int) -> None:
    """Clean-up of a failed test: SIGKILL what is left."""
    for line in _left(session, sid):
        try:
            os.kill(int(line.split()[0]), signal.SIGKILL)
        except OSError:
            pass


def _session_of(driver: int) -> str | None:
    """The Ray session the driver started: Ray names it ``session_<date>_<time>_<µs>_<PID>``
    with the PID of the process that started the instance."""
    found = sorted((Path(tempfile.gettempdir()) / "ray").glob(f"session_*_{driver}"))
    return found[-1].name if found else None


def test_a_killed_sweep_leaves_no_ray_process_and_spares_another_instance(tmp_path):
    # A Ray-like process of another instance: `ray stop` would end it, the watchdog must not.
    other_log = tmp_path / "other" / "ray" / OTHER / "logs" / "raylet.out"
    other_log.parent.mkdir(parents=True)
    code = "import sys, time; f = open(sys.argv[1], 'a'); time.sleep(300)"
    other = subprocess.Popen(
        [sys.executable, "-c", code, str(other_log), "log_monitor.py", f"--session-dir={OTHER}"],
        env={**os.environ, watchdog.RAY_WORKER_ENV: "1"},
    )
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY_RUNS | {"logger": "csv", "episodes": 400}))
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "scmarl.cli", "sweep", "--config", str(cfg), "--out", str(out)]
    cmd += ["--workers", "1", "--no-progress"]
    log = tmp_path / "sweep.log"
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, start_new_session=True, stdout=f, stderr=f)
    session = None
    try:
        metrics = out / "scmarl" / "seed_0" / "metrics.jsonl"
        deadline = time.monotonic() + 90
        while not (metrics.exists() and metrics.read_text().count("\n") >= 1):
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "the sweep did not start training"
            time.sleep(0.1)
        session = _session_of(proc.pid)
        assert session is not None
        before = _left(session, proc.pid)
        assert any("ray::" in p for p in before) and any("raylet" in p for p in before), before
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 30
        while (left := _left(session, proc.pid)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert left == [], f"left after SIGKILL of the driver: {left}"
        assert other.poll() is None, "the other instance's process was killed"
        logs = Path(tempfile.gettempdir()) / "ray" / session / "logs"
        text = (logs / watchdog.LOG_FILE).read_text()
        assert f"the driver {proc.pid} ended" in text, text
    finally:
        other.kill()
        other.wait()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if session is not None:
            _kill_all(session, proc.pid)


def test_after_a_clean_shutdown_the_watchdog_exits_by_itself():
    from scmarl.training.sweep import ray as sweep_ray

    ray = sweep_ray.init_ray(workers=1)
    try:
        context = ray.get_runtime_context()
        session = context.get_session_name()
        logs = Path(context.get_temp_dir()) / session / "logs"
        dog = sweep_ray._WATCHDOGS[-1]
        assert session in dog.args[-1] and dog.poll() is None  # watching this instance
        assert sweep_ray.init_ray(workers=1) is ray  # the same instance: no second watchdog
        assert sweep_ray._WATCHDOGS[-1] is dog
    finally:
        ray.shutdown()
    assert dog.wait(timeout=30) == 0
    assert _left(session, -1) == []
    text = (logs / watchdog.LOG_FILE).read_text()
    assert "the instance shut down" in text, text


def test_ending_a_session_sigkills_what_ignores_sigterm_and_spares_the_rest(tmp_path):
    # Names unique to this test, so that nothing else on the machine can match them.
    ours = f"session_2000-01-01_00-00-00_{time.time_ns() % 10**6:06d}_{os.getpid()}"
    theirs = ours.replace("session_2000", "session_2001")
    code = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print(1)\n"
    code += "time.sleep(300)"
    argv = [sys.executable, "-u", "-c", code, "log_monitor.py"]
    procs = {
        name: subprocess.Popen([*argv, f"--session-dir=/r/{name}"], stdout=subprocess.PIPE)
        for name in (ours, theirs)
    }
    try:
        for proc in procs.values():
            assert proc.stdout.readline() == b"1\n"  # SIGTERM is ignored from now on
        lines = []
        ended = watchdog.end_session_processes(ours, grace_s=0.6, log=lines.append)
        assert [p.pid for p in ended] == [procs[ours].pid]
        assert procs[ours].wait(timeout=5) == -signal.SIGKILL
        assert "by SIGKILL (it ignored SIGTERM)" in lines[0]
        assert procs[theirs].poll() is None and watchdog.session_processes(ours) == []
    finally:
        for proc in procs.values():
            proc.kill()
            proc.wait()
            proc.stdout.close()


def test_no_watchdog_for_an_instance_another_process_started(tmp_path):
    """A cluster joined with ``ray.init(address=...)`` is named after the process that started
    it (``ray start``), not this one: it gets no watchdog."""
    from types import SimpleNamespace

    from scmarl.training.sweep import ray as sweep_ray

    context = SimpleNamespace(get_session_name=lambda: OTHER, get_temp_dir=lambda: str(tmp_path))
    fake_ray = SimpleNamespace(get_runtime_context=lambda: context)
    assert sweep_ray.start_watchdog(fake_ray) is None
