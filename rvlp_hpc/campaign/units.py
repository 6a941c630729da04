"""The computations of the work units, independent of MPI: run by every rank, and by rank 0's
local worker process (helper.py)."""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from rvlp_hpc import storeformat as fmt
from rvlp_hpc.campaign import faults
from rvlp_hpc.campaign.store import make_worker_writer
from rvlp_hpc.lattice.sampling import stratum_draws


class UnitRunner:
    """fn(unit) of each stage. `rank` names the shard this process writes (rank 0's helper: 0)."""

    def __init__(self, job, rank: int):
        self.job, self.rank, self.model = job, rank, job.lattice
        self._sampler = None
        self.writer = None

    def function(self, stage: str):
        return {"lattice": self.count, "starts": self.draw, "sediment": self.sediment}[stage]

    # -- stage 1 ---------------------------------------------------------------------------------
    def count(self, unit):
        from rvlp_hpc.lattice import count_subtree
        index, prefix = unit
        h = count_subtree(self.model, prefix)
        faults.point("lattice.unit", self.rank)
        return index, [int(s) for s in h.height_sum], [str(int(c)) for c in h.count]

    # -- stage 2 ---------------------------------------------------------------------------------
    def sampler(self):
        if self._sampler is None:
            from rvlp_hpc.lattice import Sampler
            self._sampler = Sampler(self.model)
        return self._sampler

    def draw(self, unit):
        k, s_lo, s_hi, population, n_draws = unit
        sampler = self.sampler()
        ranks = stratum_draws(self.job.design.seed, k, population, n_draws)
        sums = list(range(s_lo, s_hi + 1))
        cum, acc = [], 0
        for s in sums:
            acc += int(sampler.count_height_sum(s))
            cum.append(acc)
        if acc != population:
            raise RuntimeError(f"stratum {k}: Sampler counts {acc} configurations, the histogram {population}")
        rows = []
        for r in ranks:
            i = next(i for i, c in enumerate(cum) if r < c)
            r_in = r - (cum[i - 1] if i else 0)
            sites = np.asarray(sampler.unrank_in_height_sum(sums[i], r_in), dtype=np.int64)
            rows.append((str(int(sampler.rank(sites))), sums[i], sites))
        faults.point("starts.unit", self.rank)
        return k, n_draws, rows

    # -- stage 3 ---------------------------------------------------------------------------------
    def begin_sediment(self, run_dir, mus, backend=None):
        """Load the starts; `backend` is this process's store writer (None: return the rows)."""
        with h5py.File(Path(run_dir) / "checkpoint" / "static.h5", "r") as f:
            self.start_pos = f["starts/positions"][()]
            self.start_phi = f["starts/phi_lattice"][()]
        self.writer = backend
        if backend is not None:
            backend.open(mus)

    def open_own_writer(self, run_dir, mus, backend_name):
        """The writer of a process outside MPI (rank 0's local worker): its rank's own shard."""
        self.begin_sediment(run_dir, mus, make_worker_writer(backend_name, run_dir, self.model.n,
                                                             self.job.campaign_id(), self.rank))

    def end_sediment(self):
        if self.writer is not None:
            self.writer.close()

    def sediment(self, unit):
        """Settle each start of the unit; write the rows (or return them if there is no writer)."""
        from rvlp_hpc.dem import settle
        mu, ids = unit
        model = self.job.contact_for(mu)
        rows = []
        for sid in ids:
            faults.point("sediment.start", self.rank)
            res = settle(self.start_pos[sid], model, width=float(self.model.width), params=self.job.settle)
            rows.append(fmt.result_row(sid, self.start_phi[sid], res))
        if self.writer is None:         # rank 0 commits them (StoreBackend.committed)
            return mu, ids, rows
        report = self.writer.write_rows(mu, rows)
        faults.point("sediment.committed", self.rank)
        return mu, ids, report
