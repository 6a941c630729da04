"""Why a sedimentation step costs more at a larger time step: CPU per step of the same lattice starts
at two (dt, rest_window) settings, next to what a step has to do on average — entries of the Verlet
list, touching disk pairs, floor contacts, list rebuilds, check steps.

    NUMBA_NUM_THREADS=1 nice -n 3 .venv/bin/python benchmarks/bench_dem_dt_cost.py [--count 40] [--reps 3] [--mu 1.0] [--flips 4]

Settings: `old` dt = 1e-4 tau, rest window 1 tau (the defaults before issue 12); `new` the defaults
(dt = 3e-4 tau, rest window 0.5 tau).  CPU: min over --reps interleaved passes over the starts, one
process.  The counts come from each start's trajectory over exactly its settle() steps (the same
dynamics: the rest test does not act on the state), recorded every 0.01 tau, so they are averages
over the steps of a sedimentation.  `--flips K`: also, for the first K starts recorded at every
step, how often per step a pair starts or stops touching and a disk meets or leaves the floor (the
events that make the pair loop's branches change outcome).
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


def pair_r2(x, y):
    """Squared distances (minimum image in x) of all pairs i < j, per frame of x, y (frames, N)."""
    iu = np.triu_indices(x.shape[1], 1)
    dx = x[:, iu[0]] - x[:, iu[1]]
    dx -= WIDTH * np.round(dx / WIDTH)
    return dx ** 2 + (y[:, iu[0]] - y[:, iu[1]]) ** 2


def counts(rec, skin):
    """Mean per frame: list-range pairs (r < 1 + skin), touching pairs (r < 1), floor contacts."""
    x, y = rec[:, :, 0], rec[:, :, 1]
    r2 = pair_r2(x, y)
    return (np.mean(np.sum(r2 < (1 + skin) ** 2, axis=1)), np.mean(np.sum(r2 < 1.0, axis=1)),
            np.mean(np.sum(y < 0.5, axis=1)))


def flips(rec, chunk=5000):
    """Changes per record step of the touching state of all pairs and of the floor contacts."""
    x, y = rec[:, :, 0], rec[:, :, 1]
    pair = floor = 0
    for a in range(0, x.shape[0] - 1, chunk):
        b = min(x.shape[0], a + chunk + 1)
        t = pair_r2(x[a:b], y[a:b]) < 1.0
        f = y[a:b] < 0.5
        pair += np.sum(t[1:] != t[:-1])
        floor += np.sum(f[1:] != f[:-1])
    return int(pair), int(floor)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=40)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--mu", type=float, nargs="+", default=[1.0])
    ap.add_argument("--flips", type=int, default=0)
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
    for mu in a.mu if a.flips else []:
        model = ContactModel(mu=mu)
        for k, p in SETTINGS.items():
            pair, floor, steps = 0, 0, 0
            for s in starts[:a.flips]:
                n = settle(s, model, params=p).steps
                pair_k, floor_k = flips(trajectory(s, model, n, every=1, params=p)[1])
                pair, floor, steps = pair + pair_k, floor + floor_k, steps + n
            print(f"mu = {mu:g}, {k} (dt {p.dt:g}), {a.flips} starts: touching changes {pair / steps:.3f} per step, "
                  f"floor contacts made or lost {floor / steps:.4f} per step", flush=True)
    load = os.getloadavg()
    print(f"\nload average at end {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")


if __name__ == "__main__":
    main()
