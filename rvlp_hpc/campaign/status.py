"""`rvlp status RUN_DIR`: what a run directory holds, read from the files that hold it.

The stage counts come from the checkpoints and the committed rows of the store (the shards'
``rows`` marks, or the mpio store's commit marks), never from ``progress.json`` alone, which only
adds the rate and ETA of the last session. Every file read is checked (format, campaign id,
readability) and what is wrong is said. Nothing is written, and no lock is taken.

Exit status: 0 when everything read is consistent (complete or not), 1 when something is damaged,
missing or foreign (each problem is one ``PROBLEM:`` line), 2 when RUN_DIR is not a run directory.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import h5py

from rvlp_hpc.campaign.progress import STAGES, fmt_duration
from rvlp_hpc.campaign.runlock import describe, lock_state
from rvlp_hpc import storeformat as fmt
from rvlp_hpc.errors import UserError


@dataclass
class StageCount:
    done: int | None = None
    total: int | None = None


@dataclass
class Findings:
    stages: dict = field(default_factory=lambda: {s: StageCount() for s in STAGES})
    problems: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    published_complete: bool = False
    per_mu: list = field(default_factory=list)     # (mu, committed, planned) of the sedimentation stage


def _first_line(exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}{': ' + text if text else ''}"


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        return exc


def _load_job(run_dir: Path) -> tuple[str, str, list[float]]:
    if not run_dir.is_dir():
        raise UserError(f"{run_dir} is not a directory")
    job_json = run_dir / "checkpoint" / "job.json"
    if not job_json.is_file():
        raise UserError(f"{run_dir} is not a campaign run directory (no checkpoint/job.json)")
    job = _read_json(job_json)
    try:
        cid, backend, mus = job["campaign_id"], job["backend"], job["content"]["dem.mu"]
        if not (isinstance(cid, str) and isinstance(backend, str) and isinstance(mus, list)):
            raise TypeError
        mus = [float(m) for m in mus]
    except (KeyError, TypeError, ValueError):
        raise UserError(f"{job_json} is corrupt (not the job record rvlp run writes)") from None
    return cid, backend, mus


class _Inspector:
    def __init__(self, run_dir: Path, campaign_id: str, backend: str, mus: list[float], live: bool):
        self.run_dir, self.cid, self.backend, self.mus, self.live = run_dir, campaign_id, backend, mus, live
        self.ck = run_dir / "checkpoint"
        self.out = Findings()

    def problem(self, msg):
        self.out.problems.append(msg)

    def _owned(self, where: str, owner) -> bool:
        if owner is not None and owner != self.cid:
            self.problem(f"{where} belongs to campaign {owner}, not {self.cid}")
            return False
        return True

    def lattice(self):
        data = _read_json(self.ck / "lattice.json")
        st = self.out.stages["lattice"]
        if data is None:
            return
        try:
            if isinstance(data, Exception) or not isinstance(data.get("done"), dict):
                raise ValueError
            n_pref = data["n_prefixes"]
            if isinstance(n_pref, bool) or not isinstance(n_pref, int):
                raise ValueError
        except (ValueError, KeyError, AttributeError):
            self.problem("checkpoint/lattice.json is unreadable (the next run recounts the lattice)")
            return
        if self._owned("checkpoint/lattice.json", data.get("campaign_id")):
            st.done, st.total = len(data["done"]), n_pref

    def starts(self) -> dict | None:
        """Checks checkpoint/static.h5; returns {μ: the start ids planned at it}."""
        st = self.out.stages["starts"]
        files = sorted((self.ck / "starts").glob("stratum-*.json")) if (self.ck / "starts").is_dir() else []
        st.done = len(files)
        static = self.ck / "static.h5"
        if not static.exists():
            return None
        try:
            with h5py.File(static, "r") as f:
                owner = f.attrs.get("campaign_id")
                planned = fmt.read_planned(f, self.mus)
                st.total = int(f["design/stratum"].shape[0])
        except Exception as exc:  # noqa: BLE001
            self.problem(f"checkpoint/static.h5 is unreadable ({_first_line(exc)}); the next run rewrites it")
            return None
        if not self._owned("checkpoint/static.h5", owner):
            return None
        st.done = st.total            # static.h5 is written once every stratum is drawn
        return planned

    def committed_shards(self, planned: dict) -> dict[float, set]:
        done = {m: set() for m in self.mus}
        allowed = {m: set(ids.tolist()) for m, ids in planned.items()}
        shard_dir = self.run_dir / "shards"
        for path in sorted(shard_dir.glob("rank-*.h5")) if shard_dir.is_dir() else []:
            name = f"shards/{path.name}"
            try:
                with h5py.File(path, "r", locking=False) as f:
                    if f.attrs.get("format") != fmt.SHARD:
                        raise ValueError("not an rvlp shard")
                    if not self._owned(name, f.attrs.get("campaign_id")):
                        continue
                    for g in f["results"].values():
                        mu, rows = float(g.attrs["mu"]), int(g.attrs["rows"])
                        ids = g["start_id"][:rows]
                        if len(ids) < rows:
                            raise ValueError(f"{rows} rows committed, {len(ids)} stored")
                        ids = {int(s) for s in ids}
                        if len(ids) < rows or (mu in allowed and not ids <= allowed[mu]):
                            raise ValueError("duplicate start ids or ids not planned at this mu")
                        twice = done.setdefault(mu, set()) & ids
                        if twice:
                            self.problem(f"start {min(twice)} of {fmt.mu_group(mu)} is committed in two shards")
                        done[mu] |= ids
            except Exception as exc:  # noqa: BLE001
                if self.live:
                    self.out.notes.append(f"{name} could not be read while the run writes it ({_first_line(exc)})")
                else:
                    self.problem(f"{name} is truncated or corrupt ({_first_line(exc)}); "
                                 "the next run sets it aside and recomputes its units")
        return done

    def published(self, planned: dict, committed: dict | None):
        """Checks store.h5; for mpio its commit marks are the committed rows (returned)."""
        path = self.run_dir / "store.h5"
        if not path.exists():
            if self.backend == "mpio":
                self.problem("store.h5 is missing")
            elif any(committed.values()):
                self.problem("store.h5 is missing (the next run republishes it)")
            return committed
        if path.is_dir():
            self.problem("store.h5 is a directory, not the store")
            return committed
        try:
            if not h5py.is_hdf5(path):
                raise ValueError("not an HDF5 file")
            with h5py.File(path, "r", locking=False) as f:
                if f.attrs.get("format") != fmt.STORE:
                    raise ValueError("not an rvlp store")
                if not self._owned("store.h5", f.attrs.get("campaign_id")):
                    return committed
                rows, missing_sources = {}, set()
                for mu in self.mus:
                    g = f.get(f"results/{fmt.mu_group(mu)}")
                    if g is None:
                        continue
                    ds = g["start_id"]
                    if ds.is_virtual:
                        missing_sources |= {s.file_name for s in ds.virtual_sources()
                                            if not (path.parent / s.file_name).is_file()}
                    ids = ds[()]
                    rows[mu] = {int(s) for s in ids[ids >= 0]}
                complete = bool(f.attrs.get("complete", False))
        except Exception as exc:  # noqa: BLE001
            self.problem(f"store.h5 is unreadable ({_first_line(exc)})"
                         + ("; the next run republishes it" if self.backend == "shards" else ""))
            return committed
        for src in sorted(missing_sources):
            self.problem(f"store.h5 refers to {src}, which is missing")
        if committed is None:          # mpio: store.h5 is where rows are committed
            committed = {m: rows.get(m, set()) for m in self.mus}
        n_pub = sum(len(v) for v in rows.values())
        n_com = sum(len(v) for v in committed.values())
        if n_pub < n_com:
            self.out.notes.append(f"store.h5 publishes {n_pub} of the {n_com} committed sedimentations "
                                  "(republished at the next checkpoint, the end of the run, or a resume)")
        elif any(not rows.get(m, set()) <= committed.get(m, set()) for m in self.mus):
            self.problem("store.h5 publishes rows that no shard commits")
        missing_mu = [m for m in self.mus if m not in rows]
        if complete and missing_mu:
            self.problem(f"store.h5 says complete but has no results for mu = "
                         f"{', '.join(f'{m:g}' for m in missing_mu)}")
        self.out.published_complete = complete and not missing_sources and \
            n_pub == sum(len(planned[m]) for m in self.mus)
        return committed

    def sediment(self, planned):
        st = self.out.stages["sediment"]
        if planned is None:
            return
        committed = self.committed_shards(planned) if self.backend == "shards" else None
        committed = self.published(planned, committed)
        st.total = sum(len(planned[m]) for m in self.mus)
        st.done = sum(len(committed.get(m, ())) for m in self.mus) if committed is not None else 0
        self.out.per_mu = [(m, len((committed or {}).get(m, ())), len(planned[m])) for m in self.mus]


def inspect(run_dir) -> tuple[str, int]:
    """(the text `rvlp status` prints, its exit status)."""
    run_dir = Path(run_dir)
    cid, backend, mus = _load_job(run_dir)
    live, holder = lock_state(run_dir)
    ins = _Inspector(run_dir, cid, backend, mus, live)
    ins.lattice()
    ins.sediment(ins.starts())
    found = ins.out

    prog = _read_json(run_dir / "checkpoint" / "progress.json")
    prog = prog if isinstance(prog, dict) and isinstance(prog.get("stages"), dict) else {"stages": {}}
    lines = [f"campaign {cid} in {run_dir}  (backend {backend}, mu = {', '.join(f'{m:g}' for m in mus)})",
             f"  running: {describe(holder)}" if live else "  no live run (rvlp run on the job file resumes it)"]
    for stage in STAGES:
        c = found.stages[stage]
        if c.done is None or (not c.done and c.total is None):
            lines.append(f"  {stage:9s} not started")
            continue
        if c.total is None:
            lines.append(f"  {stage:9s} {c.done} units done, total not known yet")
            continue
        pct = 100.0 * c.done / c.total if c.total else 100.0
        hint = prog["stages"].get(stage)
        hint = hint if isinstance(hint, dict) else {}
        rate = hint.get("rate") if live else None
        rate = rate if isinstance(rate, (int, float)) and not isinstance(rate, bool) and rate > 0 else None
        tail = "done" if c.done >= c.total else (f"ETA {fmt_duration((c.total - c.done) / rate)}" if rate
                                                 else "")
        speed = (f"  {rate:.3g} units/s" if rate else "  - units/s") if live else ""
        lines.append(f"  {stage:9s} {c.done}/{c.total} units ({pct:.1f}%){speed}  {tail}".rstrip())
        if stage == "sediment" and len({n for _, _, n in found.per_mu}) > 1:   # an extension skipped some mu
            lines.append("            per mu: " + ", ".join(f"{m:g}: {d}/{n}" for m, d, n in found.per_mu))
    lines += [f"  note: {n}" for n in found.notes]
    lines += [f"  PROBLEM: {p}" for p in found.problems]
    sed = found.stages["sediment"]
    if found.problems:
        lines.append(f"  damaged: {len(found.problems)} problem(s) found")
    elif sed.total and sed.done == sed.total and found.published_complete:
        lines.append(f"  complete: all {sed.total} planned sedimentations are committed and published in store.h5")
    else:
        updated = prog.get("updated")
        age = f"; last progress {fmt_duration(time.time() - updated)} ago" \
            if isinstance(updated, (int, float)) and not isinstance(updated, bool) else ""
        lines.append(f"  not complete{age}")
    return "\n".join(lines), (1 if found.problems else 0)
