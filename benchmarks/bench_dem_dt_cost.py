"""Why a sedimentation step costs more at a larger time step: CPU per step of the same lattice starts
at two (dt, rest_window) settings, next to what a step has to do on average — entries of the Verlet
list, touching disk pairs, floor contacts, list rebuilds, check steps.

    NUMBA_NUM_THREADS=1 nice -n 3 .venv/bin/python benchmarks/bench_dem_dt_cost.py [--count 40] [--reps 3] [--mu 1.0]

Settings: `old` dt = 1e-4 tau, rest window 1 tau (the defaults before issue 12); `new` the defaults
(dt = 3e-4 tau, rest window 0.5 tau).  CPU: min over --reps interleaved passes over the starts, one
process.  The counts come from each start's trajectory over exactly its settle() steps (the same
dynamics: the rest test does not act on the state), recorded every 0.01 tau, so they are averages
over the steps of a sedimentation.
"""
import argparse
import os
import time

import numpy as np

from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory
from rvlp_hpc.dem.io import read_starts

HERE = os.path.dirname(os.path.abspath(__file__))
SETTINGS = {"old": SettleParams(dt=1e-4, rest_window=1.0), "new": SettleParams()}
WIDTH = 4.0


def counts(rec, skin):
    """Mean per frame: list-range pairs (r < 1 + skin), touching pairs (r < 1), floor contacts."""
    x, y = rec[:, :, 0], rec[:, :, 1]
    dx = x[:, :, None] - x[:, None, :]
    dx -= WIDTH * np.round(dx / WIDTH)
    r2 = dx ** 2 + (y[:, :, None] - y[:, None, :]) ** 2
    iu = np.triu_indices(x.shape[1], 1)
    r2 = r2[:, iu[0], iu[1]]
    return (np.mean(np.sum(r2 < (1 + skin) ** 2, axis=1)), np.mean(np.sum(r2 < 1.0, axis=1)),
            np.mean(np.sum(y < 0.5, axis=1)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=40)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--mu", type=float, nargs="+", default=[1.0])
    ap.add_argument("--starts-file", default=os.path.join(HERE, "out", "lattice_starts.h5"))
    a = ap.parse_args()
    starts = read_starts(a.starts_file)[0][:a.count]
    load = os.getloadavg()
    print(f"load average at start {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {len(starts)} lattice starts\n")
    print("| mu | setting | dt | CPU µs / step | steps / sed | simulated τ / sed | rebuilds / 1000 steps "
          "| list entries / step | touching pairs / step | floor contacts / step |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for mu in a.mu:
        model = ContactModel(mu=mu)
        for p in SETTINGS.values():
            settle(starts[0], model, params=p)            # compile / load the cache
        cpu = {k: np.inf for k in SETTINGS}
        res = {}
        for _ in range(a.reps):
            for k, p in SETTINGS.items():
                t = time.process_time()
                res[k] = [settle(s, model, params=p) for s in starts]
                cpu[k] = min(cpu[k], time.process_time() - t)
        for k, p in SETTINGS.items():
            steps = np.array([r.steps for r in res[k]])
            every = max(1, int(round(0.01 / p.dt)))
            c = np.array([counts(trajectory(s, model, int(n), every=every, params=p)[1], p.skin)
                          for s, n in zip(starts, steps)])
            w = steps / steps.sum()                       # per step: weight each start by its steps
            ent, touch, floor = (w[:, None] * c).sum(axis=0)
            rebuilds = sum(r.rebuilds for r in res[k])
            print(f"| {mu:g} | {k} | {p.dt:g} | {cpu[k] / steps.sum() * 1e6:.3f} | {steps.mean():.4g} | "
                  f"{steps.mean() * p.dt:.3f} | {rebuilds / steps.sum() * 1000:.3f} | {ent:.2f} | {touch:.2f} | "
                  f"{floor:.2f} |", flush=True)
    load = os.getloadavg()
    print(f"\nload average at end {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")


if __name__ == "__main__":
    main()
