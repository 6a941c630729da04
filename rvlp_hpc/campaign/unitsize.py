"""Sedimentation work units whose size adapts, so that one dispatcher serves many ranks.

Rank 0 spends a roughly fixed CPU time `c` on every work unit (receive the report, record the
commit, send the next unit; docs/benchmarks.md "Dispatcher cost per unit"). With P computing
processes that each settle one start in `t` seconds, units of b starts arrive at P / (b t) per
second, so the dispatcher uses the share

    f = c P / (b t)                 of a core.

`UnitSizer` picks the size from measured `c` and `t`: the smallest b that keeps f at the target
share, but never so large that fewer than `balance` units per process remain (the guided
self-scheduling rule b <= R / (balance P), R the starts not yet handed out: the last units are
small and every process finishes at about the same time), nor a unit longer than
`max_unit_seconds` (the work a kill -9 loses and the progress line's granularity), nor smaller
than `run.batch_size`.

A sedimentation's result depends only on its start and mu, never on the unit that carried it,
so the store does not depend on the unit sizes (tests/campaign/test_campaign.py).
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

from rvlp_hpc.errors import UserError

# the dispatcher's longest sleep between polls (s): the fixed default, and the bound for long units
MIN_PATIENCE, MAX_PATIENCE = 0.005, 0.05


@dataclass(frozen=True)
class UnitSizer:
    """Work-unit size from the dispatcher's cost per unit and the time per start (see module)."""

    min_size: int = 1                 # run.batch_size: the smallest unit (and the first ones)
    share: float = 0.02               # run.dispatcher_share; 0 = fixed units of min_size
    balance: int = 2                  # at least this many units per process remain at the tail
    max_unit_seconds: float = 30.0

    def __post_init__(self):
        if self.min_size < 1:
            raise UserError(f"unit size: min_size must be >= 1, got {self.min_size}")
        if not 0 <= self.share < 1:
            raise UserError(f"unit size: share must be in [0, 1), got {self.share}")
        if self.balance < 1 or not self.max_unit_seconds > 0:
            raise UserError("unit size: balance must be >= 1 and max_unit_seconds > 0")

    def size(self, *, remaining: int, processes: int, unit_cost: float | None,
             start_seconds: float | None) -> int:
        """Starts in the next unit. `unit_cost`: the dispatcher's CPU-s per unit, `start_seconds`:
        wall-s per start on one process (None: not measured yet -> min_size)."""
        if self.share == 0 or unit_cost is None or not start_seconds or processes < 1:
            return self.min_size
        for_dispatch = math.ceil(unit_cost * processes / (self.share * start_seconds))
        for_balance = remaining // (self.balance * processes)
        for_loss = int(self.max_unit_seconds / start_seconds)
        return max(self.min_size, min(for_dispatch, for_balance, for_loss))

    def share_of_core(self, b: int, *, processes: int, unit_cost: float, start_seconds: float) -> float:
        """The dispatcher's share of a core, f = c P / (b t), with all processes busy."""
        return unit_cost * processes / (b * start_seconds)


class FixedUnits:
    """A prepared list of units as a unit source of WorkQueue (take / bool / report)."""

    def __init__(self, units):
        self._queue = deque(units)

    def __bool__(self):
        return bool(self._queue)

    def take(self):
        return self._queue.popleft()

    def report(self, unit, seconds: float):
        pass

    def patience(self) -> float:
        return MIN_PATIENCE


class SedimentUnits:
    """The sedimentation stage's unit source: (mu, tuple of start ids), sized by a UnitSizer at
    the moment each unit is handed out. The mus take turns so that a partial store covers every
    mu evenly; within a mu the ids are handed out in order."""

    def __init__(self, todo: dict, mus, sizer: UnitSizer, processes: int, clock=time.process_time):
        self.todo = {float(mu): deque(todo.get(float(mu), ())) for mu in mus}
        self.cycle = deque(float(mu) for mu in mus if self.todo[float(mu)])
        self.sizer, self.processes, self.clock = sizer, int(processes), clock
        self.remaining = sum(len(v) for v in self.todo.values())
        self.sizes: list[int] = []        # every unit's size, in hand-out order (the log's summary)
        self._work_s = 0.0                # wall-s of the reported units, on their processes
        self._starts = 0                  # starts in the reported units
        self._units = 0                   # units reported since _cpu0
        self._cpu0 = None                 # dispatcher CPU time at the first report

    def __bool__(self):
        return self.remaining > 0

    def unit_cost(self) -> float | None:
        """The dispatcher's CPU-s per unit since the first result (everything it did meanwhile)."""
        if self._cpu0 is None or self._units < self.processes:
            return None
        return (self.clock() - self._cpu0) / self._units

    def start_seconds(self) -> float | None:
        return self._work_s / self._starts if self._starts else None

    def next_size(self) -> int:
        return self.sizer.size(remaining=self.remaining, processes=self.processes,
                               unit_cost=self.unit_cost(), start_seconds=self.start_seconds())

    def take(self):
        mu = self.cycle.popleft()
        ids = self.todo[mu]
        unit = (mu, tuple(ids.popleft() for _ in range(min(self.next_size(), len(ids)))))
        if ids:
            self.cycle.append(mu)
        self.remaining -= len(unit[1])
        self.sizes.append(len(unit[1]))
        return unit

    def patience(self) -> float:
        """How long the dispatcher may sleep between polls: half the time of the last unit handed
        out. Every process holds its next unit (prefetch 2), so an answer that late starves
        nobody, and every wake-up not taken is CPU the dispatcher does not spend (~0.1 ms each
        under load: the idle floor of its share is that over the sleep)."""
        t = self.start_seconds()
        if t is None or not self.sizes:
            return MIN_PATIENCE
        return min(MAX_PATIENCE, max(MIN_PATIENCE, 0.5 * self.sizes[-1] * t))

    def report(self, unit, seconds: float):
        """A unit came back after `seconds` of wall time on its process."""
        if self._cpu0 is None:
            self._cpu0 = self.clock()
        else:
            self._units += 1
        self._work_s += float(seconds)
        self._starts += len(unit[1])

    def summary(self) -> str:
        if not self.sizes:
            return "no units"
        c, t = self.unit_cost(), self.start_seconds()
        s = sorted(self.sizes)
        out = (f"{len(s)} units of {s[0]}..{s[-1]} starts (median {s[len(s) // 2]})")
        if c is not None and t:
            out += f"; dispatcher {1e3 * c:.3f} ms CPU per unit, {1e3 * t:.1f} ms per start on {self.processes} processes"
        return out


def simulate_stage(n_starts: int, processes: int, start_seconds, unit_cost: float, sizer: UnitSizer,
                   prefetch: int = 2) -> dict:
    """The sedimentation stage as the dispatcher sees it, without MPI: `processes` processes that
    each hold `prefetch` units, settle a start in `start_seconds` (a number, or a callable
    (start id) -> seconds), and a dispatcher that spends `unit_cost` CPU-s on every unit (its
    service time is not modelled: it is the share, not the latency, that the sizing bounds).

    Returns units, makespan (s), the ideal makespan (work / processes), the dispatcher's share of
    a core over the stage and over its busy middle (10 % … 60 % of the makespan), the unit sizes.
    Used to project the measured cost per unit to rank counts this machine cannot run
    (benchmarks/bench_dispatch.py) and to test the sizing rule (tests/campaign/test_unitsize.py)."""
    import heapq
    per = start_seconds if callable(start_seconds) else (lambda sid: start_seconds)
    reported = [0]
    units = SedimentUnits({0.0: range(n_starts)}, [0.0], sizer, processes,
                          clock=lambda: unit_cost * reported[0])
    events, handed = [], []          # (finish time, process, unit); (hand-out time, size)
    free_at = [0.0] * processes      # when each process finishes the units it holds

    def give(p, now):
        unit = units.take()
        start = max(now, free_at[p])
        free_at[p] = start + sum(per(s) for s in unit[1])
        handed.append((now, len(unit[1])))
        heapq.heappush(events, (free_at[p], p, start, unit))

    for _ in range(prefetch):
        for p in range(processes):
            if units:
                give(p, 0.0)
    end, work = 0.0, 0.0
    while events:
        t, p, start, unit = heapq.heappop(events)
        units.report(unit, t - start)
        reported[0] += 1
        work += t - start
        end = max(end, t)
        if units:
            give(p, t)
    n = len(handed)
    lo, hi = 0.1 * end, 0.6 * end           # the busy middle: after the first units, before the tail
    mid = sum(1 for when, _ in handed if lo <= when < hi)
    return {"units": n, "makespan": end, "ideal": work / processes,
            "share": unit_cost * n / end if end else 0.0,
            "share_middle": unit_cost * mid / (hi - lo) if hi > lo else None,
            "sizes": [b for _, b in handed]}
