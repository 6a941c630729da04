"""One `rvlp-analyze report` per run directory at a time.

The report holds an exclusive ``flock`` on ``RUN_DIR/analysis.lock`` while it reads the store and
writes ``analysis/``; the kernel drops it when the process ends in any way, so no stale lock
survives a killed report. The file's text names the holder for the refusal. (The analysis package
keeps its own small lock rather than importing the simulation's run lock.)
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import time
import warnings

from .errors import AnalysisError, AnalysisWarning

LOCK_NAME = "analysis.lock"


class ReportLock:
    def __init__(self, run_dir):
        self.path = os.path.join(os.fspath(run_dir), LOCK_NAME)
        self.fd = None

    def __enter__(self):
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise AnalysisError(f"cannot create the report lock {self.path} ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = json.loads(os.pread(fd, 4096, 0) or b"null") or {}
            except ValueError:
                holder = {}
            os.close(fd)
            raise AnalysisError(
                f"{os.path.dirname(self.path)} is being analysed by another rvlp-analyze report "
                f"(host {holder.get('host', '?')}, pid {holder.get('pid', '?')}, since "
                f"{holder.get('since', '?')}); wait for it to end") from None
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.ENOLCK, errno.ENOSYS, errno.EOPNOTSUPP, errno.EINVAL):
                raise AnalysisError(f"cannot lock {self.path} ({exc.strerror})") from None
            warnings.warn(f"{self.path}: this file system has no flock; concurrent reports are not "
                          "excluded", AnalysisWarning, stacklevel=2)
            return self
        record = {"host": socket.gethostname(), "pid": os.getpid(),
                  "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(record).encode() + b"\n", 0)
        self.fd = fd
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            os.ftruncate(self.fd, 0)
            os.close(self.fd)
            self.fd = None
