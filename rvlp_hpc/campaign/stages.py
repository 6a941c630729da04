"""The three stages of a campaign, run by every rank through one WorkQueue.

Each takes the running `Campaign` (job, comm, rank, runner, local worker, log, progress,
checkpoints) and returns what the next stage needs on rank 0.

1. ``lattice``  — units are lattice prefixes (subtrees); results (exact histograms) go to rank 0,
   which sums them into Ω_L(S) and checkpoints the finished subtrees.
2. ``starts``   — units are strata of S; each draws its starts uniformly without replacement from
   its own stream (rvlp_hpc.lattice.sampling.stratum_draws), so the draws do not depend on ranks
   and more starts in a stratum only append draws; the start ids are layered by session
   (start_order), so an extension, equal or not, keeps every old start id.
3. ``sediment`` — units are (μ, batch of start ids), sized when handed out (unitsize.py); the
   rank that runs the DEM writes each result to the store itself and reports the commit to rank 0.
"""
from __future__ import annotations

import os
import time

import h5py
import numpy as np

from rvlp_hpc import storeformat as fmt
from rvlp_hpc.campaign import faults
from rvlp_hpc.campaign.executor import WorkQueue, sleepy_barrier, sleepy_bcast
from rvlp_hpc.campaign.store import make_backend
from rvlp_hpc.campaign.unitsize import SedimentUnits, UnitSizer
from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice.sampling import make_strata, start_order


# -- stage 1: Ω_L(S) from prefix subtrees ------------------------------------------------------
def count_lattice(c):
    """Rank 0: (height sums, exact counts) of Ω_L; other ranks: None."""
    job, units, done = c.job, [], {}
    if c.rank == 0:
        saved = c.ck.load("lattice.json") or {}
        # a finished count needs no prefixes (building them costs seconds for N = 20)
        n_pref = saved["n_prefixes"] if saved.get("complete") and len(saved.get("done", ())) == \
            saved.get("n_prefixes") else len(c.prefixes())
        try:
            if saved.get("n_prefixes") != n_pref or saved.get("depth") != job.run.prefix_depth:
                raise ValueError
            done = {int(k): v for k, v in saved["done"].items()}
        except (ValueError, KeyError, TypeError, AttributeError):
            if c.ck.path("lattice.json").exists():
                c.log("WARNING: checkpoint/lattice.json unreadable; recounting the lattice")
            done = {}
        # rank 0 enumerates the prefixes and hands the subtrees out
        units = [(i, c.prefixes()[i]) for i in range(n_pref) if i not in done]
        c.progress.begin("lattice", n_pref, len(done))

        def save():
            c.ck.save("lattice.json", {"n_prefixes": n_pref, "depth": job.run.prefix_depth,
                                       "complete": len(done) == n_pref,
                                       "done": {str(k): v for k, v in sorted(done.items())}})
            faults.point("checkpoint.lattice_saved", c.rank)

        def poll():
            if c.ck.due():
                save()

    if c.local is not None:
        c.local.begin("lattice")
    with WorkQueue(c.comm, poll=poll if c.rank == 0 else None, local=c.local) as pool:
        for _, (index, hs, counts) in pool.map(c.runner.count, units):
            done[index] = [hs, counts]
            c.progress.advance()
    if c.rank != 0:
        return None
    save()
    acc: dict[int, int] = {}
    for hs, counts in done.values():
        for s, n in zip(hs, counts):
            acc[int(s)] = acc.get(int(s), 0) + int(n)
    keys = sorted(acc)
    c.progress.end()
    hist = (np.array(keys, dtype=np.int64), [acc[k] for k in keys])
    c.log(f"[lattice] Omega_L total = {sum(hist[1])} stable configurations, S in [{keys[0]}, {keys[-1]}]")
    return hist


# -- stage 2: stratified exact sampling of the starts --------------------------------------------
def draw_starts(c, hist):
    """Draw every stratum's starts (checkpointed per stratum); rank 0 writes checkpoint/static.h5."""
    design, units = c.job.design, []
    if c.rank == 0:
        strata = make_strata(*hist, design.strata)
        layers = design.allocations([pop for _, _, pop in strata])
        n_starts = layers[-1]
        c.ck.path("starts").mkdir(exist_ok=True)
        done = {}
        for k, (lo, hi, pop) in enumerate(strata):
            d = c.ck.load(f"starts/stratum-{k:04d}.json")
            try:
                if d is not None and d.get("campaign_id") == c.campaign_id and \
                        (d["s_lo"], d["s_hi"], int(d["population"]), d["n"]) == (lo, hi, pop, n_starts[k]):
                    done[k] = d
            except (KeyError, TypeError, ValueError):
                pass
        units = [(k, lo, hi, pop, n_starts[k]) for k, (lo, hi, pop) in enumerate(strata) if k not in done]
        c.progress.begin("starts", len(strata), len(done))

    if c.local is not None:
        c.local.begin("starts")
    with WorkQueue(c.comm, local=c.local) as pool:
        for _, (k, n, rows) in pool.map(c.runner.draw, units):
            lo, hi, pop = strata[k]
            d = {"s_lo": lo, "s_hi": hi, "population": str(pop), "n": n,
                 "rank": [r for r, _, _ in rows], "height_sum": [s for _, s, _ in rows],
                 "sites": [np.asarray(x).tolist() for _, _, x in rows]}
            c.ck.save(f"starts/stratum-{k:04d}.json", d)
            done[k] = d
            c.progress.advance()
    if c.rank == 0:
        c.progress.end()
        write_static(c, hist, strata, layers, done)
    sleepy_barrier(c.comm)


def write_static(c, hist, strata, layers, done):
    """checkpoint/static.h5: /lattice, /design, /starts, /dem — the store's fixed part. `layers`:
    the cumulative starts per stratum after each session (DesignConfig.allocations)."""
    from rvlp_hpc.dem.model import MOMENT_OF_INERTIA
    job, model = c.job, c.model
    order = start_order(*layers)
    sites = np.array([done[k]["sites"][j] for j, k in order], dtype=np.int64).reshape(-1, model.n, 2)
    ranks = [done[k]["rank"][j] for j, k in order]
    start_stratum = np.array([k for _, k in order], dtype=np.int64)
    static = c.ck.path("static.h5")
    if static.exists():      # an extension must keep every earlier start exactly
        try:
            with h5py.File(static, "r") as old:
                old_pos = old["starts/positions"][()]
        except Exception as exc:  # noqa: BLE001 - rewritten below from the stratum checkpoints
            c.log(f"WARNING: checkpoint/static.h5 unreadable ({type(exc).__name__}); rewriting it")
        else:
            m = old_pos.shape[0]
            new = np.stack([model.positions(s) for s in sites[:m]]) if m else old_pos
            if m > len(order) or not np.array_equal(old_pos, new):
                raise UserError(f"{static}: the starts of the extended design do not begin with the "
                                "stored ones (the run directory was modified by hand)")
    tmp = static.with_name(f"static.h5.{os.getpid()}.tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs["campaign_id"] = c.campaign_id
        fmt.write_lattice_group(f, model, *hist)
        fmt.write_design_group(f, seed=job.design.seed, s_lo=[a for a, _, _ in strata],
                               s_hi=[b for _, b, _ in strata], n_starts=layers[-1],
                               population=[p for _, _, p in strata],
                               starts_per_stratum=job.design.starts_per_stratum, allocation=layers,
                               mus=job.mus, layer_mu=job.design.layer_mu(job.mus))
        fmt.write_starts_group(f, model, sites, ranks, start_stratum)
        fmt.write_dem_group(f, job.contact, job.settle, model.width, MOMENT_OF_INERTIA)
    faults.point("checkpoint.tmp_written", c.rank)
    os.replace(tmp, static)


# -- stage 3: sedimentation -------------------------------------------------------------------------
def _plan_units(c, planned, done):
    """The unit source of every sedimentation not yet committed: (μ, batch of start ids), the μ
    interleaved so that a partial store covers every μ evenly, each unit sized when it is handed
    out (campaign/unitsize.py). `planned`: {μ: the start ids sedimented at it}."""
    job = c.job
    todo = {mu: [int(s) for s in planned[mu] if s not in done.get(mu, set())] for mu in job.mus}
    processes = max(1, c.size - 1 + (c.local is not None))     # the processes that settle starts
    sizer = UnitSizer(min_size=job.run.batch_size, share=job.run.dispatcher_share if c.size > 1 else 0.0)
    return SedimentUnits(todo, job.mus, sizer, processes)


def _describe_plan(n_starts, planned, mus) -> str:
    counts = [len(planned[mu]) for mu in mus]
    if all(n == n_starts for n in counts):
        return f"{n_starts} starts x {len(mus)} mu"
    return (f"{sum(counts)} sedimentations of {n_starts} starts ("
            + ", ".join(f"mu = {mu:g}: {n}" for mu, n in zip(mus, counts)) + ")")


def sediment(c):
    job = c.job
    with h5py.File(c.ck.path("static.h5"), "r") as f:
        n_starts = f["starts/start_id"].shape[0]
        planned = fmt.read_planned(f, job.mus)
    backend = make_backend(c.backend_name, c.run_dir, c.comm, c.model.n, c.campaign_id, log=c.log)
    units, err = [], None
    if c.rank == 0:
        try:
            done = backend.recover(job.mus, planned)
            backend.prepare(c.ck.path("static.h5"), job.mus, planned, c.root_attrs)
        except UserError as exc:
            err = str(exc)
        else:
            units = _plan_units(c, planned, done)
            c.progress.begin("sediment", sum(len(planned[mu]) for mu in job.mus),
                             sum(len(done.get(mu, ())) for mu in job.mus))
            share = units.sizer.share
            c.log(f"[sediment] {_describe_plan(n_starts, planned, job.mus)} in work units of "
                  + (f">= {job.run.batch_size} starts, sized for a dispatcher share <= {share:g} of a core"
                     if share else f"{job.run.batch_size} starts"))
    err = sleepy_bcast(c.comm, err)
    if err:
        c.coordinated = True
        if c.rank == 0:
            raise UserError(err)
        raise SystemExit(2)
    sleepy_barrier(c.comm)
    # Every rank writes its own results through `backend`; rank 0's local worker writes its own
    # too, or hands them to rank 0 (the backend decides: worker_writes_own_rows).
    if c.local is None:
        c.runner.begin_sediment(c.run_dir, job.mus, backend)      # opens the writer
    else:
        backend.open(job.mus, writer=False)
        c.local.begin("sediment", (str(c.run_dir), list(job.mus),
                                   backend.name if backend.worker_writes_own_rows else None))

    def poll():
        if c.ck.due():
            backend.checkpoint()
            c.progress.save()

    cpu0, wall0 = time.process_time(), time.time()
    try:
        with WorkQueue(c.comm, poll=poll if c.rank == 0 else None, local=c.local) as pool:
            for _, (mu, ids, payload) in pool.map(c.runner.sediment, units):
                backend.committed(mu, payload)
                c.progress.advance(len(ids))
        if c.local is not None:
            c.local.end()                   # the local worker's writer closed
    finally:
        backend.close()
    cpu, wall = time.process_time() - cpu0, time.time() - wall0
    sleepy_barrier(c.comm)
    if c.rank == 0:
        backend.publish(complete=True)
        c.progress.end()
        c.log(f"[sediment] {units.summary()}")
        if c.local is not None:   # evidence that dispatching does not burn rank 0's core
            c.log(f"[sediment] rank 0 dispatcher: {cpu:.2f} CPU-s in {wall:.1f} s "
                  f"({100 * cpu / max(wall, 1e-9):.1f}% of a core); its core ran the local worker")
        _log_store_counts(c, planned)


def _log_store_counts(c, planned):
    counts = dict.fromkeys(fmt.STATUS_NAMES, 0)
    with h5py.File(c.run_dir / "store.h5", "r") as f:
        for mu in c.job.mus:
            st = f[f"results/{fmt.mu_group(mu)}/status"][()]
            for name, code in fmt.STATUS_CODE.items():
                counts[name] += int(np.sum(st == code))
            if st.shape[0] != len(planned[mu]):
                raise RuntimeError(f"store holds {st.shape[0]} rows for mu={mu}, planned {len(planned[mu])}")
    c.log("[sediment] store: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
