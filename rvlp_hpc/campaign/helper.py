"""Rank 0's local worker: a child process that computes work units for rank 0.

Why: a DEM sedimentation is one long Numba call holding the GIL, so a rank that computes cannot
answer its workers meanwhile, and a sedimentation takes 0.1 s … several seconds. Rank 0
therefore keeps its MPI process as a pure, sleepy dispatcher (a few % of a core) and lets a
child process use its core: with `mpiexec -n 2` on 2 cores both cores compute and no worker ever
waits for work. The child never touches MPI; with the shards backend it writes rank 0's shard
itself, with mpio it returns the rows and rank 0 writes them into the shared file.

The child dies with its parent (PR_SET_PDEATHSIG), so a kill -9 of rank 0 never leaves a
writer behind.
"""
from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import select
import signal
import time
import traceback

from rvlp_hpc.errors import UserError


def _die_with_parent():
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)   # PR_SET_PDEATHSIG
    except OSError:
        pass


def _main(conn, job_text, job_source, parent_pid):
    _die_with_parent()
    if os.getppid() != parent_pid:      # the parent died before prctl took effect
        os._exit(1)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    from rvlp_hpc.campaign import faults
    from rvlp_hpc.campaign.jobfile import parse_job
    from rvlp_hpc.campaign.units import UnitRunner
    faults.KILL_PARENT = True           # a fault "on rank 0" kills rank 0, not only its helper
    runner = UnitRunner(parse_job(job_text, job_source), rank=0)
    fn = None
    try:
        while True:
            msg = conn.recv()
            kind = msg[0]
            if kind == "unit":
                t0 = time.perf_counter()
                result = fn(msg[1])
                conn.send(("result", result, time.perf_counter() - t0))
            elif kind == "stage":
                stage, args = msg[1], msg[2]
                if stage == "sediment":
                    run_dir, mus, own_writer = args     # own_writer: a backend name, or None
                    if own_writer:
                        runner.open_own_writer(run_dir, mus, own_writer)
                    else:
                        runner.begin_sediment(run_dir, mus, None)
                fn = runner.function(stage)
                conn.send(("ok",))
            elif kind == "end":
                runner.end_sediment()
                conn.send(("ok",))
            elif kind == "stop":
                return
    except EOFError:
        return
    except UserError as exc:           # e.g. disk full: one line, as on any rank
        conn.send(("usererror", str(exc)))
    except BaseException:  # noqa: BLE001 - reported to rank 0, which aborts the job
        conn.send(("error", traceback.format_exc()))


class LocalWorker:
    """Rank 0's side: submit units, collect (result, wall-s) pairs in submission order, without
    blocking."""

    def __init__(self, job):
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_main, args=(child, job.text, job.source, os.getpid()),
                                name="rvlp-rank0-worker", daemon=True)
        self.proc.start()
        child.close()
        # one poll object for the dispatcher's every wake-up: Connection.poll() builds a selector
        # per call, 73 µs of CPU (measured), the bulk of an idle wake-up
        self._ready = select.poll()
        self._ready.register(self.conn.fileno(), select.POLLIN)

    def _recv(self):
        try:
            msg = self.conn.recv()
        except EOFError:
            raise RuntimeError("rank 0's local worker process died") from None
        if msg[0] == "error":
            raise RuntimeError("rank 0's local worker failed:\n" + msg[1])
        if msg[0] == "usererror":
            raise UserError(msg[1])
        return msg

    def begin(self, stage, args=()):
        self.conn.send(("stage", stage, args))
        self._recv()

    def end(self):
        self.conn.send(("end",))
        self._recv()

    def submit(self, unit):
        self.conn.send(("unit", unit))

    def results(self):
        out = []
        while self._ready.poll(0):      # readable, or the worker died (EOF: _recv raises)
            out.append(self._recv()[1:])
        return out

    def stop(self):
        try:
            self.conn.send(("stop",))
        except OSError:
            pass
        self.proc.join(timeout=10)
        if self.proc.is_alive():
            self.proc.kill()
