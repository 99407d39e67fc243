"""One writer per results folder: an OS file lock (``flock``) with its holder's PID and host in the file.

``run`` (``pedibench.harness.sweep.run_experiment``) holds ``OUT/EXPERIMENT/.pedibench.lock`` while it
writes that table, and ``reproduce`` holds ``OUT/.pedibench.lock`` for the whole run (its summaries,
figures and SUMMARY.md), so two processes never append to one table: a second writer is refused
(``ResultsLockedError``, exit 2) with a message naming the holder. Executors never write (Ray's
workers return rows to the driver, which holds the lock and appends them).

The lock is the kernel's: it goes with the holder's process, however that ends (kill -9, power loss on
a local disk, a lost node on NFS once its lease ends). A lock file whose holder is gone is therefore
free, and is taken over with a note naming the previous holder; a holder that releases normally
removes the file. On NFS ``flock`` is carried by the server's byte-range locks (Linux >= 2.6.12).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path

from pedibench.core.errors import PedibenchError

LOCK_NAME = ".pedibench.lock"


class ResultsLockedError(PedibenchError):
    """Another process writes this results folder; ``holder`` is what it recorded (pid, host, since, argv)."""

    def __init__(self, folder: str, holder: dict):
        self.folder = folder
        self.holder = holder
        who = f"pid {holder.get('pid', '?')} on {holder.get('host', '?')}"
        since = f" since {holder['since_utc']}" if holder.get("since_utc") else ""
        cmd = f" ({' '.join(map(str, holder['argv']))[:120]})" if holder.get("argv") else ""
        super().__init__(
            f"{folder} is being written by {who}{since}{cmd}: one writer per results folder; wait for it to "
            "finish, or choose another --out"
        )


def _read_holder(fd: int) -> dict:
    os.lseek(fd, 0, os.SEEK_SET)
    raw = b""
    while chunk := os.read(fd, 65536):
        raw += chunk
    try:
        info = json.loads(raw.decode("utf-8")) if raw.strip() else {}
    except (UnicodeDecodeError, json.JSONDecodeError):
        return {"unreadable": raw[:80].decode("utf-8", "replace")}
    return info if isinstance(info, dict) else {}


class ResultsLock:
    """The write lock of one results folder; a context manager.

    ``acquire`` takes it without waiting: if another process holds it, ``ResultsLockedError``. A lock file
    left by a holder that is gone is taken over; ``took_over`` then holds what it recorded and a note is
    printed to ``note_stream`` (stderr). ``release`` removes the file.
    """

    def __init__(self, folder: str | Path, note_stream=None):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.took_over: dict | None = None
        self._fd: int | None = None
        self._note = note_stream
        self._created: list[Path] = []

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> ResultsLock:
        if self._fd is not None:
            return self
        missing, p = [], self.folder
        while not p.exists() and p != p.parent:
            missing.append(p)
            p = p.parent
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # read-only or full file system, a file in the way, no permission
            raise PedibenchError(f"cannot write to {self.folder}: {exc.strerror or exc}") from None
        self._created = missing  # removed again by release() when empty: a refused run leaves nothing
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                self._remove_created()
                raise PedibenchError(f"cannot write to {self.folder}: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_holder(fd)
                os.close(fd)
                self._remove_created()
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise ResultsLockedError(str(self.folder), holder) from None
                raise PedibenchError(f"cannot lock {self.path}: {exc.strerror}") from None
            # The holder before us may have removed the file between our open and our lock: then we
            # hold a lock on a file nobody else can see; open the path again.
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        previous = _read_holder(fd)
        if previous:
            self.took_over = previous
            print(
                f"pedibench: note: {self.folder}: took over the lock of pid {previous.get('pid', '?')} on "
                f"{previous.get('host', '?')} (since {previous.get('since_utc', '?')}), which is gone; its "
                "finished rows are kept, a torn last row is cut off",
                file=self._note or sys.stderr,
            )
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "argv": sys.argv,
        }
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(info) + "\n").encode("utf-8"), 0)
        except OSError as exc:  # e.g. a full disk: the lock is held all the same, the holder stays unnamed
            print(f"pedibench: note: {self.path}: could not record the holder ({exc.strerror})", file=sys.stderr)
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            os.unlink(self.path)  # while still locked: a waiting opener re-checks the path (acquire)
        except FileNotFoundError:
            pass
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
        self._remove_created()

    def _remove_created(self) -> None:
        for d in self._created:  # deepest first; stops at the first that holds something
            try:
                d.rmdir()
            except OSError:
                break
        self._created = []

    def __enter__(self) -> ResultsLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def holder(folder: str | Path) -> dict | None:
    """What the current holder of ``folder``'s lock recorded, or None if nobody holds it (read only)."""
    path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _read_holder(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
