"""How often a sedimentation rebuilds its Verlet list, and what the rebuilds cost at most: the
evidence that an all-pairs loop without a list cannot pay for N = 20.

    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_dem_rebuilds.py [--count 20]

Per mu (defaults of SettleParams): CPU-s per sedimentation, steps and rebuilds per sedimentation,
entries of a settled pile's list, and one rebuild's cost (build_list + carry_history called from
Python, so an upper bound) times the number of rebuilds as a share of the CPU time.
"""
import argparse
import os
import time

from rvlp_hpc.dem import ContactModel, settle
from rvlp_hpc.dem import kernels as K
from rvlp_hpc.dem.io import read_starts

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--starts-file", default=os.path.join(HERE, "out", "lattice_starts.h5"))
    a = ap.parse_args()
    starts = read_starts(a.starts_file)[0][:a.count]
    print(f"load average {os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    for mu in (0.05, 1.0):
        model = ContactModel(mu=mu)
        settle(starts[0], model)
        t = time.process_time()
        res = [settle(s, model) for s in starts]
        cpu = time.process_time() - t
        steps = sum(r.steps for r in res)
        rebuilds = sum(r.rebuilds for r in res)
        x, y = res[0].positions[:, 0].copy(), res[0].positions[:, 1].copy()
        pi, pj = K.build_list(x, y, res[0].width, 0.15, False)
        pl = K.PairList(pi, pj, pi * 0.0, pi * 0.0)      # the projected history's two arrays (an upper bound)
        K.carry_history(len(x), pl, pi, pj)
        reps = 20000
        t = time.process_time()
        for _ in range(reps):
            qi, qj = K.build_list(x, y, res[0].width, 0.15, False)
            K.carry_history(len(x), pl, qi, qj)
        one = (time.process_time() - t) / reps
        print(f"mu {mu:g}: {cpu / len(res) * 1e3:.2f} ms CPU per sedimentation, {steps / len(res):.0f} steps, "
              f"{rebuilds / len(res):.0f} rebuilds (one per {steps / rebuilds:.0f} steps), settled list "
              f"{len(pi)} entries; one rebuild <= {one * 1e6:.2f} us -> <= {rebuilds * one / cpu:.1%} of the CPU")


if __name__ == "__main__":
    main()
