"""A dynamic work-queue executor over MPI ranks, read like mpi4py.futures.

    with WorkQueue(comm, local=LocalWorker(job)) as pool:
        for unit, result in pool.map(fn, units):   # on rank 0: results as they complete
            ...                                    # on other ranks: yields nothing

Rank 0 owns the queue. It hands each worker `prefetch` units up front and one more per result,
so a worker always holds its next unit. The units come from a list, or from a unit source that
decides each unit when it is handed out (the sedimentation stage sizes its units there from the
wall time each result reports: unitsize.py). Rank 0's own core computes too, through `local` (a
child process, see helper.py), while the MPI process only dispatches: it answers within a few
milliseconds however long a unit takes. Nobody busy-waits: a process with nothing to do polls
with a growing sleep, up to the unit source's `patience()` (MPICH's blocking receive spins a
core, which on a machine with more ranks than cores would steal it from a computing rank).
Without `local` (one rank, or by choice) rank 0 computes units itself between non-blocking checks.

`fn` must be deterministic in its unit; results therefore do not depend on which rank ran it.
"""
from __future__ import annotations

import time
from collections import deque

from rvlp_hpc.campaign.unitsize import FixedUnits

TASK, RESULT = 11, 12
_STOP = ("__stop__",)


def sleepy_wait(test, *, max_sleep=0.005):
    """Call `test()` until it returns a true value, sleeping max_sleep/100 … max_sleep between
    calls (50 µs … 5 ms by default). A sleep costs ~20 µs of CPU (measured under load), so the
    shortest sleep grows with the longest: fewer wake-ups where a late answer does no harm."""
    delay = max_sleep / 100
    while True:
        out = test()
        if out:
            return out
        time.sleep(delay)
        delay = min(delay * 2, max_sleep)


def sleepy_recv(comm, source, tag):
    from mpi4py import MPI
    status = MPI.Status()
    sleepy_wait(lambda: comm.Iprobe(source=source, tag=tag, status=status))
    return comm.recv(source=status.Get_source(), tag=tag), status.Get_source()


def sleepy_barrier(comm):
    if comm.Get_size() > 1:
        req = comm.Ibarrier()
        sleepy_wait(req.Test)


def sleepy_bcast(comm, obj, root=0):
    """bcast whose waiting ranks sleep instead of spinning (rank 0 may be busy for a while)."""
    if comm.Get_size() == 1:
        return obj
    if comm.Get_rank() == root:
        for r in range(comm.Get_size()):
            if r != root:
                comm.send(obj, dest=r, tag=TASK + 100)
        return obj
    return sleepy_recv(comm, root, TASK + 100)[0]


class WorkQueue:
    """Dynamic executor over all ranks of `comm` (see module docstring)."""

    def __init__(self, comm, *, prefetch: int = 2, poll=None, local=None):
        self.comm = comm
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.prefetch = max(1, int(prefetch))
        self.poll = poll            # optional callable run on rank 0 between checks (progress, checkpoints)
        self.local = local          # rank 0's local worker (submit/results), or None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def map(self, fn, units):
        """Run fn(unit) for every unit of `units` (only rank 0's argument is used): an iterable,
        or a unit source (take(), bool(), report(unit, seconds); see unitsize.py) that decides
        each unit when a process needs one.

        On rank 0 yields (unit, result) in completion order; on the other ranks yields nothing
        (they return once rank 0 stops them). Results travel to rank 0 by pickle, so keep them small.
        """
        if self.rank == 0:
            yield from self._serve(fn, units if hasattr(units, "take") else FixedUnits(units))
        else:
            self._work(fn)

    # -- rank 0 ------------------------------------------------------------------------------------
    def _serve(self, fn, units):
        from mpi4py import MPI
        queue = units
        in_flight = {r: deque() for r in range(1, self.size)}
        local_in_flight = deque()
        stopped = set()
        out = [0]                   # units handed to worker ranks and not yet back

        def hand_out(worker):
            if queue:
                unit = queue.take()
                in_flight[worker].append(unit)
                out[0] += 1
                self.comm.send(unit, dest=worker, tag=TASK)
            elif worker not in stopped:
                self.comm.send(_STOP, dest=worker, tag=TASK)
                stopped.add(worker)

        def feed_local():
            while self.local is not None and queue and len(local_in_flight) < self.prefetch:
                unit = queue.take()
                local_in_flight.append(unit)
                self.local.submit(unit)

        def drain():
            status, got = MPI.Status(), []
            while self.comm.Iprobe(source=MPI.ANY_SOURCE, tag=RESULT, status=status):
                worker = status.Get_source()
                result, seconds = self.comm.recv(source=worker, tag=RESULT)
                unit = in_flight[worker].popleft()
                out[0] -= 1
                queue.report(unit, seconds)
                got.append((unit, result))
                hand_out(worker)
            if self.local is not None:
                for result, seconds in self.local.results():
                    unit = local_in_flight.popleft()
                    queue.report(unit, seconds)
                    got.append((unit, result))
                feed_local()
            return got

        for worker in range(1, self.size):
            for _ in range(self.prefetch):
                hand_out(worker)
                if worker in stopped:
                    break
        feed_local()
        if self.local is None:      # rank 0 computes between non-blocking checks
            while queue:
                yield from drain()
                if self.poll:
                    self.poll()
                if not queue:
                    break
                unit = queue.take()
                t0 = time.perf_counter()
                result = fn(unit)
                queue.report(unit, time.perf_counter() - t0)
                yield unit, result

        def busy():     # O(1): the dispatcher asks this at every wake-up
            return queue or local_in_flight or out[0] or len(stopped) < self.size - 1

        while busy():
            got = sleepy_wait(lambda: drain() or (self.poll is not None and self._poll_due()) or not busy(),
                              max_sleep=queue.patience())
            if isinstance(got, list):
                yield from got
            if self.poll:
                self.poll()

    def _poll_due(self):
        """Wake the dispatcher every 0.5 s for the poll callback even when nothing arrives."""
        now = time.monotonic()
        if now - getattr(self, "_last_poll", 0.0) >= 0.5:
            self._last_poll = now
            return True
        return False

    # -- ranks > 0 ---------------------------------------------------------------------------------
    def _work(self, fn):
        pending = deque()
        while True:
            while self.comm.Iprobe(source=0, tag=TASK):
                pending.append(self.comm.recv(source=0, tag=TASK))
            if not pending:
                pending.append(sleepy_recv(self.comm, 0, TASK)[0])
            unit = pending.popleft()
            if unit == _STOP:
                return
            t0 = time.perf_counter()
            result = fn(unit)
            # the unit's wall time lets rank 0 size the next units (campaign/unitsize.py)
            self.comm.send((result, time.perf_counter() - t0), dest=0, tag=RESULT)
