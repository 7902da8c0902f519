"""Advisory locks on the folders a process writes (a run folder, a sweep folder).

:class:`FolderLock` holds ``fcntl.flock`` on ``FOLDER/.scmarl.lock`` for as long as the process
writes the folder; the lock file names the holder (its PID and host). A second writer is refused
with one line naming that PID (:class:`FolderBusyError`), before it writes anything. The kernel
releases a ``flock`` when its process dies, so a lock left by a killed process is simply taken
over by the next writer (its stale PID in the file is overwritten). The lock is advisory: it
orders scmarl's own writers (``train``, ``sweep``, ``reproduce``, two shells or two machines
on one local file system); it does not stop other programs.

POSIX only (``fcntl``); where ``fcntl`` is missing the lock is a no-op and says so in
:attr:`FolderLock.enforced`.

Examples:
    >>> import tempfile
    >>> folder = tempfile.mkdtemp()
    >>> with FolderLock(folder, "run folder") as lock:
    ...     try:
    ...         FolderLock(folder, "run folder").acquire()
    ...     except FolderBusyError as err:
    ...         print(str(err).split(" is ")[1].split(";")[0])  # doctest: +ELLIPSIS
    being written by process ... on ...
    >>> FolderLock(folder, "run folder").acquire().release()  # free again
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from types import TracebackType

from scmarl.cli_support import UserError

try:
    import fcntl
except ImportError:  # not POSIX: no locking
    fcntl = None  # type: ignore[assignment]

#: Name of the lock file inside a locked folder.
LOCK_FILE = ".scmarl.lock"


class FolderBusyError(UserError):
    """Another process holds the folder's lock (its message names that process)."""


class FolderLock:
    """An exclusive advisory lock on ``folder`` (see the module docstring).

    Args:
        folder: the folder (created when missing).
        what: how messages name the folder (``"run folder"``, ``"sweep folder"``).
    """

    def __init__(self, folder: str | Path, what: str = "folder"):
        self.folder, self.what = Path(folder), what
        self.path = self.folder / LOCK_FILE
        self._fd: int | None = None

    @property
    def enforced(self) -> bool:
        """Whether this system can lock (POSIX ``fcntl``)."""
        return fcntl is not None

    def acquire(self) -> FolderLock:
        """Take the lock.

        Raises:
            FolderBusyError: another process holds it.
            ValueError: the lock file is a link (a folder set up to redirect writes).
        """
        if self._fd is not None:
            raise RuntimeError(f"{self.path} is already held by this FolderLock")
        self.folder.mkdir(parents=True, exist_ok=True)
        if self.path.is_symlink():
            raise ValueError(f"{self.path} is a link; a {self.what} holds no links")
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
        fd = os.open(self.path, flags, 0o644)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "unknown"
                os.close(fd)
                raise FolderBusyError(
                    f"{self.folder} is being written by {holder}; wait for it to finish, or "
                    f"use another {self.what}"
                ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"process {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Give the lock back (the file stays; the next writer overwrites its holder)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()
