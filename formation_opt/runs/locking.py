"""An exclusive lock on an output folder: one writer at a time.

The lock is the file :data:`LOCK_NAME` in the folder, holding the owner's process id,
with an exclusive ``flock`` on it for as long as the owner runs. The kernel drops a
``flock`` when its process dies, however it dies, so a lock file left by a killed
process (a stale lock) is simply taken over. On a file system without ``flock`` the
process id alone decides: a lock whose process is no longer running is stale.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
from pathlib import Path

from formation_opt.core.errors import ScenarioError

log = logging.getLogger(__name__)

#: Name of the lock file inside a locked folder.
LOCK_NAME = ".formation-opt.lock"


def pid_alive(pid: int) -> bool:
    """Whether a process with id ``pid`` exists (on this machine)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
        return int(text.split()[0]) if text else None
    except (OSError, ValueError, IndexError):
        return None


class FolderLock:
    """The exclusive lock of one folder (a context manager).

    Parameters
    ----------
    folder
        The folder (must exist).
    what
        The option that named the folder, for messages (``"--out"``).
    """

    def __init__(self, folder: Path, what: str = "--out") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.what = what
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def _refuse(self, owner: int | None) -> ScenarioError:
        who = f"process {owner}" if owner else "another process"
        return ScenarioError(
            self.what, f"{self.folder} is in use by {who} (lock file {LOCK_NAME}); wait for "
            "it to finish or choose another folder",
        )  # fmt: skip

    def acquire(self) -> None:
        """Take the lock, or raise.

        Raises
        ------
        ScenarioError
            When another live process holds the lock, or the lock file cannot be made.
        """
        if self.held:
            return
        for _ in range(50):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise ScenarioError(
                    self.what, f"cannot create the lock file in {self.folder} "
                    f"({exc.strerror or exc})",
                ) from None  # fmt: skip
            kernel_lock = True
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = _read_pid(fd)
                os.close(fd)
                raise self._refuse(owner) from None
            except OSError:  # no flock here: the process id decides
                kernel_lock = False
            try:  # released and removed by its owner between our open and lock: retry
                current = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                current = False
            if not current:
                os.close(fd)
                continue
            previous = _read_pid(fd)
            if previous not in (None, os.getpid()):
                if not kernel_lock and pid_alive(previous):
                    os.close(fd)
                    raise self._refuse(previous)
                log.info("%s: taking over a stale lock of process %d", self.folder, previous)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
            self._fd = fd
            return
        raise self._refuse(_read_pid_path(self.path))

    def release(self) -> None:
        """Remove the lock file and drop the lock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid_path(path: Path) -> int | None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        return _read_pid(fd)
    finally:
        os.close(fd)
