"""Fault injection for the kill-and-resume tests (inactive unless RVLP_FAULT is set).

    RVLP_FAULT="<point>:<nth>:<rank>[:all]"

kills (SIGKILL, no clean-up of any kind) the process of MPI rank <rank> the <nth> time (1-based)
it passes the named point. With ``:all`` it instead freezes (SIGSTOP) at that point and creates
the file named by RVLP_FAULT_MARKER, for the test to SIGKILL every process of the job at once
(mpiexec puts every rank in its own session, so no rank can kill the others by group). With
``:pause`` it freezes the same way but goes on normally after SIGCONT (a run held alive). The points are named where they are placed, e.g. ``lattice.unit``,
``starts.unit``, ``sediment.row_written`` (a row's data written, its commit mark not yet),
``sediment.committed``, ``checkpoint.tmp_written`` (a checkpoint file written, not yet renamed),
``store.published``.
"""
from __future__ import annotations

import os
import signal

_SPEC = None
_COUNTS: dict[str, int] = {}
KILL_PARENT = False     # set in rank 0's local worker process: rank 0 dies with it


def _spec():
    global _SPEC
    if _SPEC is None:
        raw = os.environ.get("RVLP_FAULT", "")
        parts = raw.split(":") if raw else []
        _SPEC = (parts[0], int(parts[1]), int(parts[2]), parts[3] if len(parts) > 3 else "") \
            if len(parts) >= 3 else ()
    return _SPEC


def point(name: str, rank: int) -> None:
    spec = _spec()
    if not spec or spec[0] != name or spec[2] != rank:
        return
    _COUNTS[name] = _COUNTS.get(name, 0) + 1
    if _COUNTS[name] == spec[1]:
        if spec[3] in ("all", "pause"):
            marker = os.environ.get("RVLP_FAULT_MARKER")
            if marker:
                with open(marker, "w") as fh:
                    fh.write(f"{name} {os.getpid()}\n")
            os.kill(os.getpid(), signal.SIGSTOP)
            if spec[3] == "pause":      # SIGCONT resumes the run as if nothing had happened
                return
        if KILL_PARENT:
            os.kill(os.getppid(), signal.SIGKILL)
        os.kill(os.getpid(), signal.SIGKILL)
