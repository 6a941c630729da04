"""A campaign: rank 0 takes the run directory (lock, new or resume, checkpoints checked), then
every rank runs the three stages (rvlp_hpc/campaign/stages.py) through one WorkQueue.

Resume: rank 0 reloads what is checkpointed (stages 1, 2) or committed in the store (stage 3)
and queues the rest. The DEM is deterministic and every start is fixed by (seed, stratum, draw),
so a resumed campaign's store equals an uninterrupted one's (row order aside; readers sort).
"""
from __future__ import annotations

import json
import os
import time

from rvlp_hpc import __version__
from rvlp_hpc import storeformat as fmt
from rvlp_hpc.campaign import stages
from rvlp_hpc.campaign.checkpoint import Checkpoints
from rvlp_hpc.campaign.executor import sleepy_bcast
from rvlp_hpc.campaign.helper import LocalWorker
from rvlp_hpc.campaign.jobfile import Job, check_run_directory, compare
from rvlp_hpc.campaign.progress import Progress, campaign_log, write_json_atomic
from rvlp_hpc.campaign.runlock import RunLock
from rvlp_hpc.campaign.store import resolve_backend_name
from rvlp_hpc.campaign.units import UnitRunner
from rvlp_hpc.errors import UserError


# -- the campaign ----------------------------------------------------------------------------------
class Campaign:
    def __init__(self, job: Job, comm, mode: str):
        self.job, self.comm, self.mode = job, comm, mode
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.run_dir = job.run_dir
        self.campaign_id = job.campaign_id()
        self.ck = Checkpoints(self.run_dir, self.campaign_id, job.run.checkpoint_interval)
        self.model = job.lattice
        self._prefixes = None
        self.runner = UnitRunner(job, self.rank)
        self.local = None            # rank 0's local worker process (only with other ranks)
        self.log = campaign_log(self.run_dir / "log.txt") if self.rank == 0 else (lambda msg: None)
        self.coordinated = False     # True when every rank knows about the error being raised
        self.lock = None             # rank 0's RunLock, held for the whole run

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
            hist = stages.count_lattice(self)
            stages.draw_starts(self, hist)
            stages.sediment(self)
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
        self.ck.check_owned()            # before anything is written
        self.ck.dir.mkdir(parents=True, exist_ok=True)
        backend = resolve_backend_name(job.run.backend)
        job_json = self.ck.path("job.json")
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
        write_json_atomic(job_json, {"content": job.content(), "campaign_id": self.campaign_id,
                                     "backend": backend, "sessions": self.sessions,
                                     "source": job.source})
        (self.run_dir / "job.toml").write_text(job.text)
        self.backend_name = backend
        self.root_attrs = fmt.root_attrs(fmt.STORE, job_toml=job.text, campaign_id=self.campaign_id)
        self.log(f"rvlp-hpc {__version__}: {'resuming' if self.mode == 'resume' else 'starting'} campaign "
                 f"{self.campaign_id} in {self.run_dir} with {self.size} rank(s), backend {backend}")

    @property
    def progress(self) -> Progress:
        if not hasattr(self, "_progress"):
            self._progress = Progress(self.ck.path("progress.json"), self.log,
                                      self.job.run.progress_interval, self.campaign_id)
        return self._progress

    def prefixes(self):
        """The lattice prefixes (stage-1 units), built once, by rank 0 only when needed."""
        if self._prefixes is None:
            from rvlp_hpc.lattice import prefixes
            self._prefixes = prefixes(self.model, self.job.run.prefix_depth)
        return self._prefixes
