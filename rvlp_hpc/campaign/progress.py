"""Progress of a campaign: the line rank 0 prints, the run directory's log and checkpoint/progress.json
(which `rvlp status` reads)."""
from __future__ import annotations

import json
import logging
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


def campaign_log(path: Path | None, *, echo: bool = True):
    """Rank 0's log: every message to `path` (UTC-timestamped) and to stdout; returns log(message)."""
    logger = logging.getLogger(f"rvlp.campaign.{os.getpid()}.{path}")
    logger.setLevel(logging.INFO)
    logger.propagate = False
    logger.handlers.clear()
    if path is not None:
        fh = logging.FileHandler(path, delay=True)      # nothing written until a message
        stamp = logging.Formatter("%(asctime)sZ %(message)s", "%Y-%m-%d %H:%M:%S")
        stamp.converter = time.gmtime
        fh.setFormatter(stamp)
        logger.addHandler(fh)
    if echo:
        logger.addHandler(logging.StreamHandler(sys.stdout))
    return logger.info


class Progress:
    """Units done/total, rate and ETA of the running stage; persisted to progress.json."""

    def __init__(self, path: Path, log, interval: float, campaign_id: str):
        self.path, self.log, self.interval = path, log, interval
        try:
            self.state = json.loads(path.read_text())
        except (OSError, ValueError):
            self.state = {}
        if not isinstance(self.state, dict) or not isinstance(self.state.get("stages"), dict):
            self.state = {"stages": {}}      # torn or foreign: the stages restart their counts
        self.state["campaign_id"] = campaign_id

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


def stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
