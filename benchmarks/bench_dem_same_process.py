"""Per-step cost of kernels.run against the c7772f0 kernel, in ONE process (the old kernels.py
loaded from a `git archive` copy by file path), interleaved, min of 7: less noisy than
bench_dem_ab.py on a loaded machine.  20-disk pile, 5e4 steps at dt = 1e-4, no rest test.

    git archive c7772f0 rvlp_hpc | tar -x -C benchmarks/out/old_c7772f0
    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/bench_dem_same_process.py [old kernels.py]
"""
import importlib.util
import sys
import time

import numpy as np
spec = importlib.util.spec_from_file_location("oldk", sys.argv[1] if len(sys.argv) > 1 else "benchmarks/out/old_c7772f0/rvlp_hpc/dem/kernels.py")
OK = importlib.util.module_from_spec(spec); spec.loader.exec_module(OK)
from rvlp_hpc.dem import kernels as K, ContactModel
from rvlp_hpc.dem.starts import deposition_starts
from rvlp_hpc.dem.sediment import control
from rvlp_hpc.dem import SettleParams
start = deposition_starts(1, 20, seed=3)[0]
n = 20
def old(mu, steps):
    m = ContactModel(mu=mu)
    x, y = start[:, 0].copy(), start[:, 1].copy()
    pi, pj = OK.build_list(x, y, 4.0, 0.15, False)
    z = lambda: np.zeros(n)
    t = time.process_time()
    OK.run(x, y, z(), z(), z(), z(), pi, pj, np.zeros(len(pi)), np.zeros(len(pi)), z(), 4.0, m.kn, m.kt, m.gamma_n, m.gamma_t, m.mu, False, m.frictional,
           1e-4, steps, 25, -1.0, 1e-2, 2e-3, 400, 0.05, 0.05, 0.15, False, np.zeros((0, n, 6)), 1)
    return time.process_time() - t
def new(mu, steps):
    m = ContactModel(mu=mu)
    x, y = start[:, 0].copy(), start[:, 1].copy()
    pi, pj = K.build_list(x, y, 4.0, 0.15, False)
    z = lambda: np.zeros(n)
    d = K.Disks(x, y, z(), z(), z(), z(), z())
    pl = K.PairList(pi, pj, np.zeros(len(pi)), np.zeros(len(pi)))
    ctl = control(SettleParams(dt=1e-4), use_cells=False, rest=False, max_steps=steps)
    t = time.process_time()
    K.run(d, pl, 4.0, m.coefficients(), ctl, np.zeros((0, n, 6)))
    return time.process_time() - t
for mu in (0.0, 0.5):
    old(mu, 10); new(mu, 10)
    to, tn = [], []
    for r in range(7):
        to.append(old(mu, 50000)); tn.append(new(mu, 50000))
    print(f"mu {mu}: old min {min(to):.3f} s  new min {min(tn):.3f} s  new/old speed {min(to)/min(tn):.3f}  (medians {np.median(to):.3f} {np.median(tn):.3f})")
