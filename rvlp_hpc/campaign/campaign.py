"""A campaign: three stages run by every rank through one WorkQueue, resumable after a kill.

1. ``lattice``  — units are lattice prefixes (subtrees); results (exact histograms) go to rank 0,
   which sums them into Ω_L(S) and checkpoints the finished subtrees.
2. ``starts``   — units are strata of S; each draws its starts uniformly without replacement from
   its own stream SeedSequence(seed, spawn_key=(1, stratum)), so the draws do not depend on ranks
   and a larger ``starts_per_stratum`` only appends draws (an extension keeps the old starts).
3. ``sediment`` — units are (μ, batch of start ids); the rank that runs the DEM writes each result
   to the store itself and reports the commit to rank 0.

Resume: rank 0 reloads what is checkpointed (stages 1, 2) or committed in the store (stage 3)
and queues the rest. The DEM is deterministic and every start is fixed by (seed, stratum, draw),
so a resumed campaign's store equals an uninterrupted one's (row order aside; readers sort).
"""
from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np

from rvlp_hpc import __version__
from rvlp_hpc.campaign import faults
from rvlp_hpc.campaign.executor import WorkQueue, sleepy_barrier, sleepy_bcast
from rvlp_hpc.campaign.jobfile import Job, check_run_directory, compare
from rvlp_hpc.campaign.helper import LocalWorker
from rvlp_hpc.campaign.progress import Log, Progress, write_json_atomic
from rvlp_hpc.campaign.runlock import RunLock
from rvlp_hpc.campaign.store import (FORMAT, FORMAT_VERSION, STATUS_CODE, UNITS, check_shard_owner,
                                     fixed_strings, make_backend, resolve_backend_name)
from rvlp_hpc.campaign.units import UnitRunner, _uniform_below, draw_ranks  # noqa: F401 (re-exported)
from rvlp_hpc.errors import UserError



def git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        rev = out.stdout.strip()
        if out.returncode == 0 and rev:
            dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                   cwd=Path(__file__).resolve().parent, capture_output=True, text=True,
                                   timeout=5).stdout.strip()
            return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


# -- strata and draws (pure functions, also used by the tests) -----------------------------------
def make_strata(height_sum, counts, n_strata: int):
    """Equal-width bins of S over [S_min, S_max]; empty bins are dropped.

    Returns a list of (s_lo, s_hi, population) with exact integer populations.
    """
    hs = [int(s) for s in height_sum]
    lo, hi = min(hs), max(hs)
    span = hi - lo + 1
    k = min(n_strata, span)
    bounds = [lo + (span * i) // k for i in range(k + 1)]
    strata = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        pop = sum(int(c) for s, c in zip(hs, counts) if a <= s < b)
        if pop > 0:
            strata.append((a, b - 1, pop))
    return strata


def start_order(n_starts: list[int]) -> list[tuple[int, int]]:
    """(draw, stratum) of start ids 0, 1, ...: draw-major, so that more starts per stratum only
    appends ids."""
    return [(j, k) for j in range(max(n_starts, default=0)) for k in range(len(n_starts)) if j < n_starts[k]]


# -- the campaign ----------------------------------------------------------------------------------
class Campaign:
    def __init__(self, job: Job, comm, mode: str):
        self.job, self.comm, self.mode = job, comm, mode
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.run_dir = job.run_dir
        self.ck = self.run_dir / "checkpoint"
        self.model = job.lattice
        self._prefixes = None
        self.runner = UnitRunner(job, self.rank)
        self.local = None            # rank 0's local worker process (only with other ranks)
        self.log = Log(self.run_dir / "log.txt") if self.rank == 0 else (lambda msg: None)
        self.coordinated = False     # True when every rank knows about the error being raised
        self.lock = None             # rank 0's RunLock, held for the whole run
        self.campaign_id = job.campaign_id()

    # every rank calls run(); rank 0 decides, the others follow
    def run(self) -> int:
        err = None
        if self.rank == 0:
            try:
                self._lock_and_setup()
            except UserError as exc:
                err = str(exc)
        try:
            return self._run(err)
        finally:
            if self.lock is not None:
                self.lock.release()

    def _run(self, err) -> int:
        err, self.backend_name, self.root_attrs = sleepy_bcast(
            self.comm, (err, getattr(self, "backend_name", None), getattr(self, "root_attrs", None)))
        if err:
            self.coordinated = True
            if self.rank == 0:
                raise UserError(err)
            return 2
        t0 = time.time()
        if self.rank == 0 and self.size > 1 and os.environ.get("RVLP_RANK0_WORKER", "1") != "0":
            self.local = LocalWorker(self.job)
        try:
            hist = self.stage_lattice()
            self.stage_starts(hist)
            self.stage_sediment()
        finally:
            if self.local is not None:
                self.local.stop()
        if self.rank == 0:
            self.progress.finish(True)
            self.log(f"campaign complete in {time.time() - t0:.1f} s this session ({self.size} ranks); "
                     f"store: {self.run_dir / 'store.h5'}")
        return 0

    # -- rank 0: the run directory ------------------------------------------------------------
    def _lock_and_setup(self):
        resolve_backend_name(self.job.run.backend)     # refused before anything is created
        self.lock = RunLock(self.run_dir).acquire()
        # decided again under the lock: another run may have set the directory up meanwhile
        self.mode = check_run_directory(self.job)
        self._setup()

    def _setup(self):
        job = self.job
        self.ck.mkdir(parents=True, exist_ok=True)
        backend = resolve_backend_name(job.run.backend)
        job_json = self.ck / "job.json"
        self._check_checkpoints_owned()
        if self.mode == "resume":
            old = json.loads(job_json.read_text())
            bad, extends = compare(old["content"], job.content())
            if bad:   # checked before MPI already; re-checked here against races
                raise UserError(f"run directory {self.run_dir} holds a different campaign; differs in {bad}")
            if job.run.backend == "auto":
                backend = old["backend"]
            if backend != old["backend"]:
                raise UserError(f"run.backend: this campaign is stored with the {old['backend']} backend, "
                                f"cannot resume it with {backend}")
            resolve_backend_name(backend)
            self.sessions = old.get("sessions", 0) + 1
            if extends:
                (self.run_dir / f"job.toml.session-{self.sessions - 1}").write_text(
                    (self.run_dir / "job.toml").read_text())
        else:
            self.sessions = 1
        write_json_atomic(job_json, {"content": job.content(), "campaign_id": job.campaign_id(),
                                     "backend": backend, "sessions": self.sessions,
                                     "source": job.source})
        (self.run_dir / "job.toml").write_text(job.text)
        self.backend_name = backend
        self.root_attrs = {"format": FORMAT, "format_version": FORMAT_VERSION, "units": UNITS,
                           "software_version": __version__, "git_revision": git_revision(),
                           "job_toml": job.text, "campaign_id": job.campaign_id()}
        self.log(f"rvlp-hpc {__version__}: {'resuming' if self.mode == 'resume' else 'starting'} campaign "
                 f"{job.campaign_id()} in {self.run_dir} with {self.size} rank(s), backend {backend}")

    def _check_checkpoints_owned(self):
        """Every checkpoint, shard and store carries the campaign id: one copied in from another
        campaign is refused before anything is written (a missing id, as in an unreadable file,
        only means recomputing; a shard without one is refused)."""
        def owner_json(path):
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                return None
            return data.get("campaign_id") if isinstance(data, dict) else None

        def owner_h5(path):
            try:
                with h5py.File(path, "r") as f:
                    return f.attrs.get("campaign_id")
            except Exception:  # noqa: BLE001 - unreadable: rewritten from the stratum checkpoints
                return None

        found = [(p, owner_json(p)) for p in [self.ck / "lattice.json", self.ck / "progress.json",
                                              *sorted((self.ck / "starts").glob("stratum-*.json"))]]
        if (self.ck / "static.h5").exists():
            found.append((self.ck / "static.h5", owner_h5(self.ck / "static.h5")))
        if (self.run_dir / "store.h5").is_file():
            found.append((self.run_dir / "store.h5", owner_h5(self.run_dir / "store.h5")))
        for path, owner in found:
            if owner is not None and owner != self.campaign_id:
                raise UserError(f"{path} belongs to campaign {owner}, this run directory holds campaign "
                                f"{self.campaign_id}; move it out of {path.parent}")
        for shard in sorted((self.run_dir / "shards").glob("rank-*.h5")):
            check_shard_owner(shard, self.campaign_id, self.run_dir)

    @property
    def progress(self) -> Progress:
        if not hasattr(self, "_progress"):
            self._progress = Progress(self.ck / "progress.json", self.log, self.job.run.progress_interval,
                                      self.campaign_id)
        return self._progress

    def _checkpoint_due(self) -> bool:
        now = time.time()
        if now - getattr(self, "_last_ck", 0.0) >= self.job.run.checkpoint_interval:
            self._last_ck = now
            return True
        return False

    # -- stage 1: Ω_L(S) from prefix subtrees --------------------------------------------------
    def prefixes(self):
        if self._prefixes is None:
            from rvlp_hpc.lattice import prefixes
            self._prefixes = prefixes(self.model, self.job.run.prefix_depth)
        return self._prefixes

    def stage_lattice(self):
        path = self.ck / "lattice.json"
        units = []
        if self.rank == 0:
            try:
                saved = json.loads(path.read_text())
            except (OSError, ValueError):
                saved = {}
            if not isinstance(saved, dict):
                saved = {}
            # a finished count needs no prefixes (building them costs seconds for N = 20)
            n_pref = saved["n_prefixes"] if saved.get("complete") and len(saved.get("done", ())) == \
                saved.get("n_prefixes") else len(self.prefixes())
            try:
                if saved.get("n_prefixes") != n_pref or saved.get("depth") != self.job.run.prefix_depth:
                    raise ValueError
                done = {int(k): v for k, v in saved["done"].items()}
            except (OSError, ValueError, KeyError, TypeError, AttributeError):
                if path.exists():
                    self.log("WARNING: checkpoint/lattice.json unreadable; recounting the lattice")
                done = {}
            # rank 0 enumerates the prefixes and hands the subtrees out
            units = [(i, self.prefixes()[i]) for i in range(n_pref) if i not in done]
            self.progress.begin("lattice", n_pref, len(done))

            def save():
                write_json_atomic(path, {"campaign_id": self.campaign_id,
                                         "n_prefixes": n_pref, "depth": self.job.run.prefix_depth,
                                         "complete": len(done) == n_pref,
                                         "done": {str(k): v for k, v in sorted(done.items())}})
                faults.point("checkpoint.lattice_saved", self.rank)

            def poll():
                if self._checkpoint_due():
                    save()

        if self.local is not None:
            self.local.begin("lattice")
        with WorkQueue(self.comm, poll=poll if self.rank == 0 else None, local=self.local) as pool:
            for _, (index, hs, counts) in pool.map(self.runner.count, units):
                done[index] = [hs, counts]
                self.progress.advance()
        if self.rank != 0:
            return None
        save()
        acc: dict[int, int] = {}
        for hs, counts in done.values():
            for s, c in zip(hs, counts):
                acc[int(s)] = acc.get(int(s), 0) + int(c)
        keys = sorted(acc)
        self.progress.end()
        hist = (np.array(keys, dtype=np.int64), [acc[k] for k in keys])
        self.log(f"[lattice] Omega_L total = {sum(hist[1])} stable configurations, "
                 f"S in [{keys[0]}, {keys[-1]}]")
        return hist

    # -- stage 2: stratified exact sampling of the starts ----------------------------------------
    def stage_starts(self, hist):
        design = self.job.design
        units = []
        if self.rank == 0:
            hs, counts = hist
            strata = make_strata(hs, counts, design.strata)
            n_starts = [min(design.starts_per_stratum, pop) for _, _, pop in strata]
            sdir = self.ck / "starts"
            sdir.mkdir(exist_ok=True)
            done = {}
            for k, (lo, hi, pop) in enumerate(strata):
                f = sdir / f"stratum-{k:04d}.json"
                try:
                    d = json.loads(f.read_text())
                    owner = d.get("campaign_id")
                    if (d["s_lo"], d["s_hi"], int(d["population"]), d["n"]) == (lo, hi, pop, n_starts[k]) \
                            and owner == self.campaign_id:
                        done[k] = d
                except (OSError, ValueError, KeyError, TypeError, AttributeError):
                    pass
            units = [(k, lo, hi, pop, n_starts[k]) for k, (lo, hi, pop) in enumerate(strata) if k not in done]
            self.progress.begin("starts", len(strata), len(done))

        if self.local is not None:
            self.local.begin("starts")
        with WorkQueue(self.comm, local=self.local) as pool:
            for _, (k, n, rows) in pool.map(self.runner.draw, units):
                lo, hi, pop = strata[k]
                d = {"campaign_id": self.campaign_id, "s_lo": lo, "s_hi": hi, "population": str(pop), "n": n,
                     "rank": [r for r, _, _ in rows], "height_sum": [s for _, s, _ in rows],
                     "sites": [np.asarray(x).tolist() for _, _, x in rows]}
                write_json_atomic(sdir / f"stratum-{k:04d}.json", d)
                done[k] = d
                self.progress.advance()
        if self.rank == 0:
            self.progress.end()
            self._write_static(hist, strata, n_starts, done)
        sleepy_barrier(self.comm)

    def _write_static(self, hist, strata, n_starts, done):
        """checkpoint/static.h5: /lattice, /design, /starts, /dem — the store's fixed part."""
        job, model = self.job, self.model
        order = start_order(n_starts)
        n = model.n
        S = len(order)
        pos = np.empty((S, n, 2))
        start_stratum = np.empty(S, np.int64)
        start_hs = np.empty(S, np.int64)
        ranks = []
        for sid, (j, k) in enumerate(order):
            d = done[k]
            sites = np.asarray(d["sites"][j], dtype=np.int64)
            pos[sid] = model.positions(sites)
            start_stratum[sid] = k
            start_hs[sid] = d["height_sum"][j]
            ranks.append(d["rank"][j])
        static = self.ck / "static.h5"
        if static.exists():      # an extension must keep every earlier start exactly
            try:
                with h5py.File(static, "r") as old:
                    old_pos = old["starts/positions"][()]
            except Exception as exc:  # noqa: BLE001 - rewritten below from the stratum checkpoints
                self.log(f"WARNING: checkpoint/static.h5 unreadable ({type(exc).__name__}); rewriting it")
            else:
                m = old_pos.shape[0]
                if m > S or not np.array_equal(old_pos, pos[:m]):
                    raise UserError(f"{static}: the starts of the extended design do not begin with the "
                                    "stored ones (the run directory was modified by hand)")
        hs, counts = hist
        tmp = static.with_name(f"static.h5.{os.getpid()}.tmp")
        with h5py.File(tmp, "w") as f:
            f.attrs["campaign_id"] = self.campaign_id
            g = f.create_group("lattice")
            for key, value in model.as_dict().items():
                g.attrs[key] = value
            g.attrs["total"] = str(sum(counts))
            g.create_dataset("height_sum", data=hs)
            g.create_dataset("phi", data=np.asarray(model.phi(hs), dtype=float).reshape(-1))
            g.create_dataset("count", data=np.array([float(c) for c in counts]))
            g.create_dataset("count_exact", data=fixed_strings(counts))
            g = f.create_group("design")
            g.attrs["kind"] = "stratified-height-sum"
            g.attrs["seed"] = int(job.design.seed)
            g.attrs["replacement"] = False
            g.attrs["starts_per_stratum"] = int(job.design.starts_per_stratum)
            g.create_dataset("stratum", data=np.arange(len(strata), dtype=np.int64))
            g.create_dataset("s_lo", data=np.array([a for a, _, _ in strata], dtype=np.int64))
            g.create_dataset("s_hi", data=np.array([b for _, b, _ in strata], dtype=np.int64))
            g.create_dataset("n_starts", data=np.array(n_starts, dtype=np.int64))
            g.create_dataset("population", data=np.array([float(p) for _, _, p in strata]))
            g.create_dataset("population_exact", data=fixed_strings([p for _, _, p in strata]))
            g = f.create_group("starts")
            g.create_dataset("start_id", data=np.arange(S, dtype=np.int64))
            g.create_dataset("stratum", data=start_stratum)
            g.create_dataset("lattice_rank", data=fixed_strings(ranks))
            g.create_dataset("height_sum", data=start_hs)
            g.create_dataset("phi_lattice", data=np.asarray(model.phi(start_hs), dtype=float).reshape(-1))
            g.create_dataset("positions", data=pos)
            g = f.create_group("dem")
            for key, value in job.contact.as_attrs().items():
                if key != "mu":
                    g.attrs[key] = value
            for key, value in job.settle.as_attrs().items():
                g.attrs[key] = value
            g.attrs["width"] = float(model.width)
            from rvlp_hpc.dem import MOMENT_OF_INERTIA
            g.attrs["moment_of_inertia"] = MOMENT_OF_INERTIA
        faults.point("checkpoint.tmp_written", self.rank)
        os.replace(tmp, static)

    # -- stage 3: sedimentation ---------------------------------------------------------------
    def stage_sediment(self):
        job = self.job
        with h5py.File(self.ck / "static.h5", "r") as f:
            planned = f["starts/start_id"].shape[0]
        backend = make_backend(self.backend_name, self.run_dir, self.comm, self.model.n, self.campaign_id,
                               log=self.log)
        units, err = [], None
        if self.rank == 0:
            try:
                done = backend.recover(job.mus, planned)
                backend.prepare(self.ck / "static.h5", job.mus, planned, self.root_attrs)
                if backend.name == "shards":
                    backend.publish(complete=False)
            except UserError as exc:
                err = str(exc)
            else:
                b = job.run.batch_size
                todo = {mu: [s for s in range(planned) if s not in done.get(mu, set())] for mu in job.mus}
                batches = {mu: [tuple(t[i:i + b]) for i in range(0, len(t), b)] for mu, t in todo.items()}
                # interleave the μ so that a partial store covers every μ evenly
                for i in range(max((len(v) for v in batches.values()), default=0)):
                    units += [(mu, batches[mu][i]) for mu in job.mus if i < len(batches[mu])]
                n_done = sum(len(done.get(mu, ())) for mu in job.mus)
                self.progress.begin("sediment", planned * len(job.mus), n_done)
                self.log(f"[sediment] {len(units)} work units of <= {b} starts, {planned} starts x "
                         f"{len(job.mus)} mu")
        err = sleepy_bcast(self.comm, err)
        if err:
            self.coordinated = True
            if self.rank == 0:
                raise UserError(err)
            raise SystemExit(2)
        sleepy_barrier(self.comm)
        # Every rank writes its own results: the MPI ranks through `backend`; rank 0's local
        # worker into rank 0's shard (shards) or, for mpio, through rank 0's `backend`.
        if self.local is None:
            self.runner.begin_sediment(self.run_dir, job.mus, backend)     # opens the writer
        else:
            if backend.name == "mpio":
                backend.open(job.mus)      # collective; rank 0 writes its local worker's rows
            self.local.begin("sediment", (str(self.run_dir), list(job.mus), backend.name == "shards"))
        counts = {"settled": 0, "step_limit": 0, "unstable": 0}

        def poll():
            if backend.name == "shards" and self._checkpoint_due():
                backend.publish(complete=False)
                self.progress.save()
                faults.point("store.published", self.rank)

        cpu0, wall0 = time.process_time(), time.time()
        try:
            with WorkQueue(self.comm, poll=poll if self.rank == 0 else None, local=self.local) as pool:
                for _, (mu, ids, (kind, item)) in pool.map(self.runner.sediment, units):
                    if kind == "rows":             # computed by rank 0's local worker (mpio)
                        backend.write_rows(mu, item)
                        faults.point("sediment.committed", self.rank)
                    elif item is not None:
                        backend.note(item)
                    self.progress.advance(len(ids))
            if self.local is not None:
                self.local.end()                   # rank 0's shard closed
        finally:
            backend.close()
        cpu, wall = time.process_time() - cpu0, time.time() - wall0
        sleepy_barrier(self.comm)
        if self.rank == 0:
            backend.publish(complete=True)
            self.progress.end()
            if self.local is not None:   # evidence that dispatching does not burn rank 0's core
                self.log(f"[sediment] rank 0 dispatcher: {cpu:.2f} CPU-s in {wall:.1f} s "
                         f"({100 * cpu / max(wall, 1e-9):.1f}% of a core); its core ran the local worker")
            with h5py.File(self.run_dir / "store.h5", "r") as f:
                for mu in job.mus:
                    st = f[f"results/mu_{float(mu)!r}/status"][()]
                    for name, code in STATUS_CODE.items():
                        counts[name] += int(np.sum(st == code))
                    if st.shape[0] != planned:
                        raise RuntimeError(f"store holds {st.shape[0]} rows for mu={mu}, planned {planned}")
            self.log("[sediment] store: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
