"""The exported LAMMPS deck against `rvlp dem settle`, and the cost of exports and movies.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_export.py    # needs lammps[mpi] (.ci/pre-lammps.sh)

Prints markdown tables (docs/benchmarks.md#export): the largest deviation |deck - rvlp| of x, y,
vx, vy, omega over time for real lattice starts (N = 20, `rvlp lattice sample --seed 7`) and for
a touching deposition pile; both runs to rest (steps, phi_f); the wall time of the exports.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import h5py  # noqa: E402
import numpy as np  # noqa: E402

from rvlp_hpc.cli import main  # noqa: E402
from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory  # noqa: E402
from rvlp_hpc.dem import lammps_peer  # noqa: E402
from rvlp_hpc.dem.io import read_starts  # noqa: E402
from rvlp_hpc.dem.starts import deposition_starts  # noqa: E402
from rvlp_hpc.export.lammps import read_dump, run_deck  # noqa: E402

TIMES = (0.5, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2)   # tau
EVERY = 250


def quiet(argv):
    with open(os.devnull, "w") as null:
        old, sys.stdout = sys.stdout, null
        try:
            assert main(argv) == 0
        finally:
            sys.stdout = old


def deviation(starts_file, index, mu, steps):
    """Max |deck - rvlp| at each frame (every EVERY steps) of `steps` steps."""
    quiet(["export", starts_file, "--index", str(index), "--mu", str(mu), "--out", "sed.data", "--force"])
    run_deck("sed.in", max_steps=steps, chunk=1000, dump_every=EVERY)
    start = read_starts(starts_file)[0][index]
    lmp = read_dump("sed.dump", start.shape[0])
    _, ref = trajectory(start, ContactModel(mu=mu), steps, every=EVERY, params=SettleParams())
    return np.max(np.abs(lmp[1:] - ref[..., :5]), axis=(1, 2))


def main_bench():
    if not lammps_peer.available():
        print("lammps (PyPI lammps[mpi]) not installed: nothing to compare")
        return 1
    os.chdir(tempfile.mkdtemp(prefix="bench_export_"))
    quiet(["lattice", "sample", "--n", "20", "--count", "20", "--seed", "7", "--out", "starts.h5"])
    with h5py.File("pile.h5", "w") as f:
        f["starts/positions"] = deposition_starts(1, 20, seed=3)
        f.create_group("lattice").attrs.update({"n": 20, "width": 4})
    steps = int(round(max(TIMES) / 1e-4))
    print("| start | mu | " + " | ".join(f"t = {t} τ" for t in TIMES) + " |")
    print("|---|---|" + "---|" * len(TIMES))
    for name, path, index, mu in [("lattice start 0 (seed 7)", "starts.h5", 0, 1.0),
                                  ("lattice start 12 (seed 7, the movie)", "starts.h5", 12, 1.0),
                                  ("lattice start 5 (seed 7)", "starts.h5", 5, 0.2),
                                  ("deposition pile (touching)", "pile.h5", 0, 0.5),
                                  ("deposition pile (touching)", "pile.h5", 0, 2.0)]:
        dev = deviation(path, index, mu, steps)
        cells = [f"{dev[int(round(t / (EVERY * 1e-4))) - 1]:.1e}" for t in TIMES]
        print(f"| {name} | {mu:g} | " + " | ".join(cells) + " |")
    print()
    print("| start | mu | rvlp settle: steps, phi_f | deck to rest: steps, phi_f | export wall (xyz, lammps) |")
    print("|---|---|---|---|---|")
    for index in (0, 5, 12):
        start = read_starts("starts.h5")[0][index]
        r = settle(start, ContactModel(mu=1.0))
        t0 = time.perf_counter()
        quiet(["export", "starts.h5", "--index", str(index), "--mu", "1", "--out", "s.xyz", "--force"])
        t1 = time.perf_counter()
        quiet(["export", "starts.h5", "--index", str(index), "--mu", "1", "--out", "sed.data", "--force"])
        t2 = time.perf_counter()
        end = run_deck("sed.in", dump_every=10_000_000)
        st, phi = end["steps"], end["phi"]
        print(f"| lattice start {index} | 1 | {r.steps}, {r.phi:.4f} | {st}, {phi:.4f} | "
              f"{1e3 * (t1 - t0):.0f} ms, {1e3 * (t2 - t1):.0f} ms |")
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())
