"""Progress of a campaign: the line rank 0 prints, the run directory's log and checkpoint/progress.json
(which `rvlp status` reads)."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

STAGES = ("lattice", "starts", "sediment")
STAGE_TITLES = {"lattice": "lattice count, units: prefix subtrees",
                "starts": "lattice starts, units: strata",
                "sediment": "sedimentation, units: sedimentations (one start at one mu)"}


def fmt_duration(seconds) -> str:
    if seconds is None or seconds != seconds or seconds == float("inf"):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


def write_json_atomic(path: Path, data) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
    os.replace(tmp, path)


class Log:
    """Rank 0's log: every message to run_dir/log.txt (timestamped) and to stdout."""

    def __init__(self, path: Path | None, *, echo=True):
        self.path, self.echo = path, echo

    def __call__(self, message: str) -> None:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())
        if self.path is not None:
            with open(self.path, "a") as fh:
                fh.write(f"{stamp}Z {message}\n")
        if self.echo:
            print(message, flush=True)


class Progress:
    """Units done/total, rate and ETA of the running stage; persisted to progress.json."""

    def __init__(self, path: Path, log: Log, interval: float):
        self.path, self.log, self.interval = path, log, interval
        try:
            self.state = json.loads(path.read_text())
        except (OSError, ValueError):
            self.state = {}
        self.state.setdefault("stages", {})

    def begin(self, stage: str, total: int, done: int):
        self.stage, self.total, self.done0, self.done = stage, total, done, done
        self.t0 = self.last_print = time.time()
        self.state["stages"][stage] = {"total": total, "done": done, "rate": None, "eta_s": None,
                                       "state": "running" if done < total else "complete"}
        self.state["current"] = stage
        self.state["pid_host"] = f"{os.uname().nodename}:{os.getpid()}"
        self.save()
        self.log(f"[{stage}] {STAGE_TITLES[stage]}: {total} units, {done} already done")

    def rate(self):
        elapsed = time.time() - self.t0
        n = self.done - self.done0
        return n / elapsed if elapsed > 0 and n > 0 else None

    def line(self) -> str:
        rate = self.rate()
        left = self.total - self.done
        eta = left / rate if rate else None
        pct = 100.0 * self.done / self.total if self.total else 100.0
        rate_s = f"{rate:.3g} units/s" if rate else "- units/s"
        return (f"[{self.stage}] {self.done}/{self.total} units ({pct:.1f}%)  {rate_s}  "
                f"ETA {fmt_duration(eta) if left else '0s'}")

    def advance(self, n: int = 1):
        self.done += n
        if time.time() - self.last_print >= self.interval:
            self.report()

    def report(self):
        self.last_print = time.time()
        self.log(self.line())
        self.save()

    def save(self):
        st = self.state["stages"].get(self.stage)
        if st is not None:
            rate = self.rate()
            st.update(done=self.done, rate=rate, elapsed_s=time.time() - self.t0,
                      done_this_session=self.done - self.done0,
                      eta_s=(self.total - self.done) / rate if rate else None,
                      state="complete" if self.done >= self.total else "running")
        self.state["updated"] = time.time()
        write_json_atomic(self.path, self.state)

    def end(self):
        self.save()
        self.log(self.line() + f"  (stage done in {fmt_duration(time.time() - self.t0)})")

    def finish(self, complete: bool):
        self.state["complete"] = bool(complete)
        self.state["updated"] = time.time()
        write_json_atomic(self.path, self.state)


def status_text(run_dir: Path) -> str:
    """What `rvlp status RUN_DIR` prints."""
    from rvlp_hpc.errors import UserError
    run_dir = Path(run_dir)
    job_json = run_dir / "checkpoint" / "job.json"
    if not run_dir.is_dir():
        raise UserError(f"{run_dir} is not a directory")
    if not job_json.is_file():
        raise UserError(f"{run_dir} is not a campaign run directory (no checkpoint/job.json)")
    try:
        job = json.loads(job_json.read_text())
    except ValueError:
        raise UserError(f"{job_json} is corrupt") from None
    try:
        prog = json.loads((run_dir / "checkpoint" / "progress.json").read_text())
    except (OSError, ValueError):
        prog = {"stages": {}}
    lines = [f"campaign {job.get('campaign_id', '?')} in {run_dir}  (backend {job.get('backend', '?')})"]
    updated = prog.get("updated")
    for stage in STAGES:
        st = prog["stages"].get(stage)
        if st is None:
            lines.append(f"  {stage:9s} not started")
            continue
        total, done = st["total"], st["done"]
        pct = 100.0 * done / total if total else 100.0
        rate = f"{st['rate']:.3g} units/s" if st.get("rate") else "- units/s"
        eta = "done" if done >= total else f"ETA {fmt_duration(st.get('eta_s'))}"
        lines.append(f"  {stage:9s} {done}/{total} units ({pct:.1f}%)  {rate}  {eta}")
    if prog.get("complete"):
        lines.append("  complete: every planned unit is in store.h5")
    elif updated:
        age = time.time() - updated
        lines.append(f"  not complete; last progress {fmt_duration(age)} ago"
                     + ("  (no live run? `rvlp run` on the job file resumes it)" if age > 120 else ""))
    return "\n".join(lines)


def stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
