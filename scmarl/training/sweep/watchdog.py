"""A watchdog that ends the processes of a sweep's own Ray instance once the sweep is gone.

SIGKILL of a sweep's driver (``scmarl sweep``, ``scmarl reproduce``) cannot be caught, so the
``ray.shutdown()`` of :func:`scmarl.training.sweep.ray.run_sweep` never runs. Ray's raylet and
GCS share the driver's fate, but the processes the raylet started outlive it as orphans: with
Ray 2.61, ``ray::DashboardAgent`` and ``ray::RuntimeEnvAgent`` stay, and ignore SIGTERM.
:func:`scmarl.training.sweep.ray.init_ray` therefore starts this watchdog next to each local
instance it starts (never for a cluster joined with ``address=``): a process of its own
session that waits for the driver to end (a pidfd, so no PID reuse can fool it), or for the
instance to shut down, then does what ``ray stop`` does (SIGTERM, and SIGKILL after a grace
period; raylet first, GCS last) to the processes of *that instance only*. Plain ``ray stop``
would end every Ray instance on the machine, other users' included. On the normal path
(``ray.shutdown()`` ran) it finds nothing left and exits; it never outlives the driver and the
clean-up.

Which processes are the instance's (Ray 2.61 on Linux, measured; :func:`belongs_to_session`):

* A Ray process: one that ``ray stop`` would end (:data:`RAY_PROCESS_KEYWORDS`, its keywords),
  or a child of a worker (Ray's worker environment ``RAY_RAYLET_PID``, e.g. the resource
  tracker of ``multiprocessing``).
* of this instance: the session folder ``<temp dir>/<session name>``, whose name
  (``session_<date>_<time>_<microseconds>_<PID of the driver>``) no other instance has. The
  head processes name it on their command lines (``gcs_server --log_dir=…/session_…/logs``,
  ``raylet --raylet_socket_name=…/session_…/sockets/raylet``, ``monitor.py``,
  ``log_monitor.py`` and ``dashboard/dashboard.py --session-dir=…/session_…``). The agents
  and workers retitle themselves (``ray::DashboardAgent``, ``ray::IDLE``, ``ray::_ray_task``):
  their command lines name nothing, and their environments do not name the session, but their
  standard output, standard error and logs are open files in ``…/session_…/logs``.

The driver finds the session folder through Ray's public API: ``ray.get_runtime_context()``
gives ``get_temp_dir()`` (e.g. ``/tmp/ray``, or ``$RAY_TMPDIR/ray``) and
``get_session_name()``, and Ray makes the session folder ``os.path.join(temp_dir,
session_name)``.

The module imports the standard library only, and is run as a script
(``python -I …/watchdog.py --parent PID --session DIR``, :func:`watchdog_command`): ``python
-m scmarl.training.sweep.watchdog`` would first import the package ``scmarl.training.sweep``,
torch with it (seconds, hundreds of MB), for a process that mostly sleeps. It reads ``/proc``:
Linux only.

Examples:
    >>> session = "session_2026-01-02_03-04-05_123456_4242"
    >>> head = ProcessInfo(1, 0, "raylet", ("raylet", f"--log_dir=/tmp/ray/{session}/logs"))
    >>> belongs_to_session(head, session)
    True
    >>> other = "session_2026-01-02_03-04-05_123456_4243"
    >>> belongs_to_session(head, other)
    False
"""

from __future__ import annotations

import argparse
import os
import re
import select
import signal
import sys
import time
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from pathlib import Path

#: ``ray stop``'s keywords of Ray processes (Ray 2.61, ``RAY_PROCESSES`` of
#: ``ray.autoscaler._private.constants``, as on Linux): ``(keyword, by_name)``, matched against
#: the process name (``/proc/PID/comm``) when ``by_name``, else against the whole command line.
#: A copy, so that the watchdog imports no Ray (a test compares it with the installed Ray's).
RAY_PROCESS_KEYWORDS: tuple[tuple[str, bool], ...] = (
    ("raylet", True),
    ("plasma_store", True),
    ("monitor.py", False),
    ("ray.util.client.server", False),
    ("default_worker.py", False),
    ("setup_worker.py", False),
    ("fork_server.py", False),
    ("ray::", True),
    ("io.ray.runtime.runner.worker.DefaultWorker", False),
    ("log_monitor.py", False),
    ("ray::DashboardAgent", False),
    (os.path.join("dashboard", "dashboard.py"), False),
    ("ray::RuntimeEnvAgent", False),
    ("ray_process_reaper.py", False),
    ("gcs_server", True),
)

#: The environment variable Ray gives its workers (and so their children).
RAY_WORKER_ENV = "RAY_RAYLET_PID"

#: A session name as Ray makes it (``node.py``): the watchdog refuses any other, so that a
#: wrong argument (``""``, ``ray``) can never match other processes.
SESSION_NAME = re.compile(r"session_\d{4}-\d{2}-\d{2}_\d{2}-\d{2}-\d{2}_\d+_\d+")

#: Seconds of the grace period between SIGTERM and SIGKILL, shared by the three groups
#: (raylet, the others, GCS), as ``ray stop --grace-period`` (whose default is 16 s).
GRACE_S = 6.0

#: Seconds to wait for a process to go after SIGKILL.
KILL_WAIT_S = 2.0

#: Seconds between two checks that the instance still runs (the driver's end wakes at once).
POLL_S = 1.0

#: Rounds of clean-up: a process started while the previous round ended the others is found
#: by the next one.
ROUNDS = 3

#: The watchdog's log, in the session's ``logs`` folder next to Ray's own.
LOG_FILE = "scmarl_watchdog.log"


@dataclass(frozen=True)
class ProcessInfo:
    """What the watchdog knows of a live process.

    Attributes:
        pid: its process ID.
        start_time: its start time (clock ticks after boot, ``/proc/PID/stat``); with the PID
            it names one process, even after the PID is reused.
        name: its name (``/proc/PID/comm``, at most 15 characters).
        argv: its command line.
        open_files: the targets of its open file descriptors (read for Ray processes only).
        ray_worker_env: whether its environment holds :data:`RAY_WORKER_ENV`.
    """

    pid: int
    start_time: int
    name: str
    argv: tuple[str, ...]
    open_files: tuple[str, ...] = ()
    ray_worker_env: bool = False


def is_ray_process(name: str, argv: Iterable[str]) -> bool:
    """Whether ``ray stop`` would end a process of this name and command line.

    Examples:
        >>> is_ray_process("ray::IDLE", ["ray::IDLE"])
        True
        >>> is_ray_process("python", ["python", "-u", "/x/ray/_private/log_monitor.py"])
        True
        >>> is_ray_process("tail", ["tail", "-f", "/tmp/ray/session_latest/logs/raylet.out"])
        False
    """
    command = " ".join(argv)
    return any(kw in (name if by_name else command) for kw, by_name in RAY_PROCESS_KEYWORDS)


def names_session(text: str, session: str) -> bool:
    """Whether ``text`` (an argument, a path) names the folder ``session`` (a whole path part).

    Examples:
        >>> s = "session_2026-01-02_03-04-05_123456_42"
        >>> names_session(f"--session-dir=/tmp/ray/{s}", s), names_session(f"/r/{s}/logs/a", s)
        (True, True)
        >>> names_session(f"/tmp/ray/{s}7/logs", s), names_session("/tmp/ray/session_latest", s)
        (False, False)
    """
    return re.search(rf"(?:^|[/=\s]){re.escape(session)}(?:$|[/\s])", text) is not None


def belongs_to_session(proc: ProcessInfo, session: str) -> bool:
    """Whether ``proc`` is a process of the Ray instance of the session named ``session``.

    It is when it is a Ray process (:func:`is_ray_process`, or it carries Ray's worker
    environment) and names the session's folder on its command line or holds a file of that
    folder open. A process of another instance names another session; a process that is not
    Ray's (``tail -f`` of a log) is left alone.

    Examples:
        >>> s = "session_2026-01-02_03-04-05_123456_42"
        >>> log = f"/tmp/ray/{s}/logs/dashboard_agent.log"
        >>> agent = ProcessInfo(7, 0, "ray::DashboardA", ("ray::DashboardAgent",), (log,))
        >>> belongs_to_session(agent, s)
        True
        >>> tail = ProcessInfo(8, 0, "tail", ("tail", "-f", log), (log,))
        >>> belongs_to_session(tail, s)
        False
    """
    if not (proc.ray_worker_env or is_ray_process(proc.name, proc.argv)):
        return False
    return any(names_session(a, session) for a in proc.argv) or any(
        names_session(f, session) for f in proc.open_files
    )


def _stat_fields(pid: int) -> list[str]:
    """The fields of ``/proc/PID/stat`` after the name (the name may hold spaces)."""
    text = Path(f"/proc/{pid}/stat").read_text()
    return text[text.rindex(")") + 2 :].split()


def _start_time(pid: int) -> int | None:
    """The start time of a live process, ``None`` when it has exited (gone or a zombie)."""
    try:
        fields = _stat_fields(pid)
    except (OSError, ValueError):
        return None
    return None if fields[0] in ("Z", "X") else int(fields[19])


def _open_files(pid: int) -> tuple[str, ...]:
    targets = []
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:  # gone, or another user's
        return ()
    for fd in fds:
        try:
            targets.append(os.readlink(f"/proc/{pid}/fd/{fd}"))
        except OSError:
            pass
    return tuple(targets)


def read_process(pid: int) -> ProcessInfo | None:
    """What ``/proc`` says of ``pid``; ``None`` when it has exited or cannot be read.

    The open files are read only for a Ray process (they are the costly part).
    """
    base = Path(f"/proc/{pid}")
    start = _start_time(pid)
    if start is None:
        return None
    try:
        name = (base / "comm").read_text().rstrip("\n")
        raw = (base / "cmdline").read_bytes()
    except OSError:
        return None
    argv = tuple(a.decode("utf-8", "replace") for a in raw.rstrip(b"\0").split(b"\0") if a)
    try:
        environ = (base / "environ").read_bytes()
    except OSError:
        environ = b""
    worker_env = f"{RAY_WORKER_ENV}=".encode()
    ray_env = environ.startswith(worker_env) or b"\0" + worker_env in environ
    files = _open_files(pid) if ray_env or is_ray_process(name, argv) else ()
    return ProcessInfo(pid, start, name, argv, files, ray_env)


def session_processes(session: str, exclude: Collection[int] = ()) -> list[ProcessInfo]:
    """The live processes of the Ray instance of ``session`` (:func:`belongs_to_session`),
    except those of ``exclude``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) in exclude:
            continue
        proc = read_process(int(entry))
        if proc is not None and belongs_to_session(proc, session):
            found.append(proc)
    return found


def instance_is_running(session: str, exclude: Collection[int] = ()) -> bool:
    """Whether a head process of the instance (one that names its session on its command
    line: GCS, raylet, monitors) still runs."""
    for proc in session_processes(session, exclude):
        if any(names_session(a, session) for a in proc.argv):
            return True
    return False


class ProcessHandle:
    """One process, signalled through a pidfd where Linux gives one (no PID-reuse race).

    Raises:
        ProcessLookupError: the process has exited, or its PID now names another process
            (its start time is not ``start_time``).
    """

    def __init__(self, pid: int, start_time: int | None = None):
        self.pid = pid
        self.start_time = _start_time(pid) if start_time is None else start_time
        self.fd: int | None = None
        try:
            self.fd = os.pidfd_open(pid)
        except ProcessLookupError:
            raise
        except (AttributeError, OSError):  # no pidfds (old kernel, seccomp): by PID
            self.fd = None
        # Checked after the pidfd is open: it names the process that was identified.
        if self.start_time is None or _start_time(pid) != self.start_time:
            self.close()
            raise ProcessLookupError(pid)

    def alive(self) -> bool:
        """Whether the process still runs (a zombie has exited)."""
        if self.fd is not None:
            return not self._readable(0)
        return _start_time(self.pid) == self.start_time

    def _readable(self, timeout_s: float) -> bool:
        poller = select.poll()
        poller.register(self.fd, select.POLLIN)
        return bool(poller.poll(max(0, int(timeout_s * 1000))))

    def wait(self, timeout_s: float) -> bool:
        """Wait until the process exits or ``timeout_s`` passes; whether it exited."""
        if self.fd is not None:
            return self._readable(timeout_s)
        deadline = time.monotonic() + timeout_s
        while self.alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        return not self.alive()

    def send(self, sig: int) -> None:
        """Send ``sig``, unless the process has exited."""
        try:
            if self.fd is not None:
                signal.pidfd_send_signal(self.fd, sig)
            elif self.alive():
                os.kill(self.pid, sig)
        except OSError:  # exited meanwhile (or not ours to signal: left alone)
            pass

    def close(self) -> None:
        """Close the pidfd."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def _group(proc: ProcessInfo) -> int:
    """``ray stop``'s order: the raylet first (the agents share its fate), the GCS last."""
    if "raylet" in proc.name:
        return 0
    return 2 if "gcs_server" in proc.name else 1


def _wait_all(handles: Iterable[ProcessHandle], timeout_s: float) -> list[ProcessHandle]:
    """Wait until all exit or ``timeout_s`` passes; those still alive."""
    deadline = time.monotonic() + timeout_s
    left = list(handles)
    while left and time.monotonic() < deadline:
        left = [h for h in left if not h.wait(min(0.05, max(0.0, deadline - time.monotonic())))]
    return [h for h in left if h.alive()]


def end_session_processes(
    session: str,
    *,
    grace_s: float = GRACE_S,
    exclude: Collection[int] = (),
    log=None,
) -> list[ProcessInfo]:
    """``ray stop`` restricted to the instance of ``session``: SIGTERM, then SIGKILL after
    the grace period, by groups (raylet, others, GCS), in up to :data:`ROUNDS` rounds.

    Args:
        session: the session name (``session_…``, the last part of its folder).
        grace_s: seconds between SIGTERM and SIGKILL, shared by the three groups.
        exclude: PIDs never to signal (the watchdog, the driver).
        log: called with a line per process ended (``None``: quiet).

    Returns:
        The processes that were signalled.
    """
    ended: list[ProcessInfo] = []
    for _ in range(ROUNDS):
        procs = session_processes(session, exclude)
        if not procs:
            break
        for group in range(3):
            signalled: dict[ProcessHandle, ProcessInfo] = {}
            for proc in (p for p in procs if _group(p) == group):
                try:
                    handle = ProcessHandle(proc.pid, proc.start_time)
                except ProcessLookupError:  # gone meanwhile, or its PID reused
                    continue
                handle.send(signal.SIGTERM)
                signalled[handle] = proc
            stubborn = _wait_all(signalled, grace_s / 3)
            for handle in stubborn:
                handle.send(signal.SIGKILL)
            _wait_all(stubborn, KILL_WAIT_S)
            for handle, proc in signalled.items():
                if log is not None:
                    how = "SIGKILL (it ignored SIGTERM)" if handle in stubborn else "SIGTERM"
                    log(f"ended {proc.pid} {' '.join(proc.argv)[:100]!r} by {how}")
                handle.close()
            ended.extend(signalled.values())
    return ended


def watch(
    parent: int,
    session: str,
    *,
    grace_s: float = GRACE_S,
    poll_s: float = POLL_S,
    log=None,
) -> list[ProcessInfo]:
    """Wait until the driver ``parent`` ends or the instance of ``session`` shuts down, then
    end what is left of the instance (:func:`end_session_processes`).

    Returns:
        The processes that were left and ended (none after a clean ``ray.shutdown()``).
    """
    exclude = {os.getpid(), parent}
    try:
        driver: ProcessHandle | None = ProcessHandle(parent)
    except ProcessLookupError:
        driver = None
    why = "the driver had ended"
    while driver is not None:
        if driver.wait(poll_s):
            why = f"the driver {parent} ended"
            break
        if not instance_is_running(session, exclude):
            why = "the instance shut down"
            break
    if driver is not None:
        driver.close()
    ended = end_session_processes(session, grace_s=grace_s, exclude=exclude, log=log)
    if log is not None:
        left = f"{len(ended)} process(es) of it were left and ended" if ended else "none was left"
        log(f"{why}; of {session}, {left}")
    return ended


def watchdog_command(parent: int, session_dir: str | os.PathLike) -> list[str]:
    """The command line that starts a watchdog of driver ``parent`` for ``session_dir``.

    Examples:
        >>> cmd = watchdog_command(42, "/tmp/ray/session_2026-01-02_03-04-05_123456_42")
        >>> cmd[1], cmd[2].endswith("watchdog.py"), cmd[3:5]
        ('-I', True, ['--parent', '42'])
        >>> cmd[5:]
        ['--session', '/tmp/ray/session_2026-01-02_03-04-05_123456_42']
    """
    return [sys.executable, "-I", __file__, "--parent", str(parent), "--session", str(session_dir)]


def is_own_session(session: str, pid: int) -> bool:
    """Whether ``session`` is a session name Ray made in process ``pid``, i.e. whether that
    process started the instance (a cluster joined by ``ray.init`` has another's name).

    Examples:
        >>> is_own_session("session_2026-01-02_03-04-05_123456_42", 42)
        True
        >>> is_own_session("session_2026-01-02_03-04-05_123456_42", 4)
        False
    """
    return SESSION_NAME.fullmatch(session) is not None and session.endswith(f"_{pid}")


def main(argv: list[str] | None = None) -> int:
    """``watchdog.py --parent PID --session DIR [--grace S]``: :func:`watch`, logged to
    standard error; exit status 0, 2 for a folder that is not a Ray session's."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--parent", type=int, required=True, help="PID of the sweep's driver")
    parser.add_argument("--session", required=True, help="the Ray instance's session folder")
    parser.add_argument("--grace", type=float, default=GRACE_S, help="SIGTERM to SIGKILL, s")
    args = parser.parse_args(argv)
    session = os.path.basename(os.path.normpath(args.session))
    if SESSION_NAME.fullmatch(session) is None:
        parser.error(f"{args.session!r} is not a Ray session folder (session_<date>_<time>_…)")

    def log(line: str) -> None:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        print(f"{stamp} scmarl watchdog {os.getpid()}: {line}", file=sys.stderr, flush=True)

    log(f"watching driver {args.parent} and {session}")
    watch(args.parent, session, grace_s=args.grace, log=log)
    return 0


if __name__ == "__main__":
    sys.exit(main())
