"""A shards store at cluster scale: 1024 shards written, recovered, published and read.

    .venv/bin/python benchmarks/bench_store_shards.py [--shards 1024] [--starts 20000] [--mus 4]

At 1024 ranks the shards backend keeps 1024 shard files, and every /results dataset of the
published store.h5 is an HDF5 virtual dataset with one source per shard (x 13 fields x the mus).
This builds a run directory of that shape without running the DEM: the static part of a real
N = 20 lattice (exact count, `--starts` exact uniform starts, one stratum), and result rows
written through the campaign's own shard writer (`ShardsBackend.write_rows`, units of `--unit`
rows, start s on shard s mod shards). Each row is a start's own positions and phi_lattice, so the
reader's consistency checks hold and every value read back can be compared with what was written.
Then it times what rank 0 and the analysis do with it:

* recover   — `ShardsBackend.recover`: validate every shard, read every committed row back
              (what a resumed campaign does first);
* publish   — `ShardsBackend.publish`: write store.h5 with the virtual datasets (rank 0, at every
              `checkpoint_interval` and at the end); run twice: the second is the republish;
* open_store — `rvlp_analysis.store.open_store`, the analysis reader, with positions, checking
              every shard's campaign id and every row;
and checks that the reader returns every row written, bitwise.
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN_ID = "bench-shards-0001"


def build_static(run_dir: Path, model, n_starts: int, mus, seed: int = 1):
    """checkpoint/static.h5 of `n_starts` exact uniform starts in one stratum (as a campaign writes it)."""
    from rvlp_hpc import storeformat as fmt
    from rvlp_hpc.dem.model import MOMENT_OF_INERTIA, ContactModel, SettleParams
    from rvlp_hpc.lattice import count
    from rvlp_hpc.lattice.sampling import sample_starts
    hist = count(model)
    _, sites, ranks, _ = sample_starts(model, n_starts, seed)
    (run_dir / "checkpoint").mkdir(parents=True, exist_ok=True)
    path = run_dir / "checkpoint" / "static.h5"
    with h5py.File(path, "w") as f:
        f.attrs["campaign_id"] = CAMPAIGN_ID
        fmt.write_lattice_group(f, model, hist.height_sum, hist.count)
        fmt.write_design_group(f, seed=seed, s_lo=[int(hist.height_sum[0])], s_hi=[int(hist.height_sum[-1])],
                               n_starts=[n_starts], population=[hist.total])
        fmt.write_starts_group(f, model, sites, ranks, np.zeros(n_starts, np.int64))
        fmt.write_dem_group(f, ContactModel(), SettleParams(), model.width, MOMENT_OF_INERTIA)
    with h5py.File(path, "r") as f:
        return path, f["starts/positions"][()], f["starts/phi_lattice"][()]


def synthetic_row(sid: int, positions, phi_lattice) -> dict:
    from rvlp_hpc import storeformat as fmt
    n = positions.shape[1]
    return {"status": fmt.STATUS_CODE["settled"], "phi": float(phi_lattice[sid]),
            "phi_lattice": float(phi_lattice[sid]), "positions": positions[sid],
            "angles": np.zeros(n), "steps": 1000 + sid, "sim_time": 0.1, "wall_time": 0.01,
            "mu_min": 0.0, "coordination": 3.0, "max_force_residual": 0.0, "sliding_fraction": 0.0,
            "start_id": sid}


def measure(work: Path, *, shards: int, n_starts: int, mus, unit: int = 8, model=None) -> dict:
    """Build the run directory under `work`, time the four steps; returns timings and checks."""
    from rvlp_hpc import storeformat as fmt
    from rvlp_hpc.campaign.store import ShardsBackend, make_worker_writer
    from rvlp_hpc.lattice import LatticeModel
    from rvlp_analysis.store import open_store
    model = model or LatticeModel()
    run_dir = work / "run"
    shutil.rmtree(run_dir, ignore_errors=True)
    static, positions, phi_lattice = build_static(run_dir, model, n_starts, mus)

    t0, c0 = time.perf_counter(), time.process_time()
    for r in range(shards):
        w = make_worker_writer("shards", run_dir, model.n, CAMPAIGN_ID, r)
        w.open(mus)
        ids = range(r, n_starts, shards)
        for mu in mus:
            for i in range(0, len(ids), unit):
                w.write_rows(mu, [synthetic_row(s, positions, phi_lattice) for s in ids[i:i + unit]])
        w.close()
    t_write, c_write = time.perf_counter() - t0, time.process_time() - c0

    backend = ShardsBackend(run_dir, None, model.n, CAMPAIGN_ID, log=lambda m: None, rank=0)
    t0, c0 = time.perf_counter(), time.process_time()
    planned = {float(m): np.arange(n_starts, dtype=np.int64) for m in mus}    # every start at every mu
    done = backend.recover(mus, planned)
    t_recover, c_recover = time.perf_counter() - t0, time.process_time() - c0
    assert all(done[float(m)] == set(range(n_starts)) for m in mus), "recover lost rows"
    attrs = fmt.root_attrs(fmt.STORE, job_toml="[dem]\nmu = [" + ", ".join(repr(float(m)) for m in mus) + "]\n",
                           campaign_id=CAMPAIGN_ID)
    t_publish, c_publish = [], []
    for _ in range(2):                  # publish, then republish over it (os.replace)
        backend.static_path, backend.mus, backend.planned, backend.root_attrs = static, list(mus), planned, attrs
        t0, c0 = time.perf_counter(), time.process_time()
        backend.publish(complete=True)
        t_publish.append(time.perf_counter() - t0)
        c_publish.append(time.process_time() - c0)
    with h5py.File(run_dir / "store.h5", "r") as f:
        sources = len(f[f"results/{fmt.mu_group(mus[0])}/start_id"].virtual_sources())

    t0, c0 = time.perf_counter(), time.process_time()
    store = open_store(run_dir)
    t_read, c_read = time.perf_counter() - t0, time.process_time() - c0
    same = True
    for mu in mus:
        res = store.results[float(mu)]
        same &= np.array_equal(res.start_id, np.arange(n_starts))
        same &= np.array_equal(res.positions, positions) and np.array_equal(res.phi_lattice, phi_lattice)
        same &= np.array_equal(res.extra["steps"], 1000 + np.arange(n_starts))
    size = sum(p.stat().st_size for p in (run_dir / "shards").glob("rank-*.h5"))
    return {"shards": shards, "rows": n_starts * len(mus), "sources": sources,
            "write_s": (t_write, c_write), "recover_s": (t_recover, c_recover),
            "publish_s": (t_publish[0], c_publish[0]), "republish_s": (t_publish[1], c_publish[1]),
            "open_store_s": (t_read, c_read), "same": bool(same), "store_kib": (run_dir / "store.h5").stat().st_size >> 10,
            "shards_mib": size / 2**20}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shards", type=int, nargs="+", default=[1024])
    ap.add_argument("--starts", type=int, default=20000, help="starts (the paper campaign: 20000)")
    ap.add_argument("--mus", type=int, default=4, help="number of mu groups (the paper: 4)")
    ap.add_argument("--unit", type=int, default=8, help="rows per write_rows call (a work unit)")
    ap.add_argument("--workdir", default=str(ROOT / "benchmarks" / "out" / "store_shards"))
    args = ap.parse_args()
    mus = [0.05, 0.2, 1.0, 2.0, 0.5, 0.1, 0.7, 1.5][:args.mus]
    work = Path(args.workdir).resolve()
    work.mkdir(parents=True, exist_ok=True)
    print(f"Machine: {platform.node()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"h5py {h5py.version.version}, HDF5 {h5py.version.hdf5_version}; load average before "
          f"{os.getloadavg()[0]:.1f}\n")
    print("Times: wall s (CPU s).\n")
    print("| shards | rows | VDS sources per dataset | write all shards | recover | publish | "
          "republish | open_store | store.h5 (KiB) | shards (MiB) | read == written |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|")
    for n in args.shards:
        r = measure(work, shards=n, n_starts=args.starts, mus=mus, unit=args.unit)
        times = " | ".join(f"{w:.2f} ({c:.2f})" for w, c in
                           (r[k] for k in ("write_s", "recover_s", "publish_s", "republish_s", "open_store_s")))
        print(f"| {r['shards']} | {r['rows']} | {r['sources']} | {times} | {r['store_kib']} | "
              f"{r['shards_mib']:.1f} | {'yes' if r['same'] else 'NO'} |", flush=True)


if __name__ == "__main__":
    main()
