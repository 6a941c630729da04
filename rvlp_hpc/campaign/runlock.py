"""The run-directory lock: one `rvlp run` per run directory at a time.

Rank 0 holds an exclusive ``flock`` on ``RUN_DIR/rvlp.lock`` for the whole run. The kernel
releases it when the process ends in any way (kill -9 included), so a dead run never leaves a
stale lock behind; the file's text (host, pid, start time, command) only names the holder in the
refusal and in `rvlp status`. Where the file system has no ``flock`` (ENOLCK/ENOSYS/EOPNOTSUPP,
e.g. Lustre mounted without ``-o flock``) the lock falls back to exclusive creation of the
file, whose holder is stale when it names a process of this host that no longer exists; a holder
on another host cannot be checked from here and is reported, never broken.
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

from rvlp_hpc.errors import UserError

LOCK_NAME = "rvlp.lock"
_NO_FLOCK = (errno.ENOLCK, errno.ENOSYS, errno.EOPNOTSUPP, errno.EINVAL)


def _holder_record() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid(),
            "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "command": " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))}


def read_holder(path: Path) -> dict | None:
    """The holder record in a lock file, or None if it is absent, empty or unreadable."""
    try:
        data = json.loads(Path(path).read_text() or "null")
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def describe(holder: dict | None) -> str:
    if not holder:
        return "holder unknown"
    return (f"host {holder.get('host', '?')}, pid {holder.get('pid', '?')}, since {holder.get('since', '?')}"
            + (f": {holder['command']}" if holder.get("command") else ""))


def _pid_alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True            # exists but not ours, or unreadable: assume alive
    return True


class RunLock:
    """Exclusive lock of a run directory; `acquire` creates the directory if needed."""

    def __init__(self, run_dir: Path, what: str = "rvlp run"):
        self.run_dir, self.what = Path(run_dir), what
        self.path = self.run_dir / LOCK_NAME
        self.fd = None
        self.mode = None

    def acquire(self) -> "RunLock":
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise UserError(f"run directory {self.run_dir}: cannot create its lock file "
                            f"{LOCK_NAME} ({exc.strerror})") from None
        try:
            self._flock_retrying(fd)
        except BlockingIOError:
            os.close(fd)
            raise UserError(self._refusal(read_holder(self.path))) from None
        except OSError as exc:
            os.close(fd)
            if exc.errno not in _NO_FLOCK:
                raise UserError(f"run directory {self.run_dir}: cannot lock {LOCK_NAME} "
                                f"({exc.strerror})") from None
            return self._acquire_exclusive_file()
        self.fd, self.mode = fd, "flock"
        self._write_record(fd)
        return self

    @staticmethod
    def _flock_retrying(fd, tries=10, pause=0.05):
        """flock(LOCK_EX), retried for half a second: `rvlp status` probes the lock with a brief
        shared flock, which must not make a starting run fail."""
        for i in range(tries):
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return
            except BlockingIOError:
                if i == tries - 1:
                    raise
                time.sleep(pause)

    def _acquire_exclusive_file(self) -> "RunLock":
        """Fallback without flock: the lock is the existence of a record naming a live holder."""
        holder = read_holder(self.path)
        if holder and holder.get("mode") == "file":
            same_host = holder.get("host") == socket.gethostname()
            if not same_host or _pid_alive(holder.get("pid")):
                raise UserError(self._refusal(holder, stale_hint=not same_host))
        tmp = self.path.with_name(f"{LOCK_NAME}.{os.getpid()}.tmp")
        fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        self._write_record(fd, mode="file")
        os.close(fd)
        os.replace(tmp, self.path)          # takes over an absent, empty or stale record
        if (read_holder(self.path) or {}).get("pid") != os.getpid():
            raise UserError(self._refusal(read_holder(self.path)))
        self.mode = "file"
        return self

    def _write_record(self, fd, mode="flock"):
        data = json.dumps({**_holder_record(), "what": self.what, "mode": mode}).encode()
        os.ftruncate(fd, 0)
        os.pwrite(fd, data + b"\n", 0)
        os.fsync(fd)

    def _refusal(self, holder, stale_hint=False) -> str:
        msg = (f"run directory {self.run_dir} is in use by another {self.what} ({describe(holder)}); "
               "wait for it to end or stop it")
        if stale_hint:
            msg += f" (this file system has no flock: if that process is gone, delete {self.path})"
        return msg

    def release(self):
        if self.mode == "flock" and self.fd is not None:
            try:
                os.ftruncate(self.fd, 0)       # the record names no holder once released
            except OSError:
                pass
            os.close(self.fd)                  # closing the descriptor drops the flock
        elif self.mode == "file":
            holder = read_holder(self.path)
            if holder and holder.get("pid") == os.getpid():
                try:
                    self.path.unlink()
                except OSError:
                    pass
        self.fd = self.mode = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def lock_state(run_dir: Path) -> tuple[bool, dict | None]:
    """(held by a live run, holder record) without taking the lock (for `rvlp status`)."""
    path = Path(run_dir) / LOCK_NAME
    holder = read_holder(path)
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False, None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True, holder
    except OSError:    # no flock here: the fallback record tells
        if holder and holder.get("mode") == "file":
            return (holder.get("host") != socket.gethostname() or _pid_alive(holder.get("pid"))), holder
        return False, holder
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False, holder
    finally:
        os.close(fd)
