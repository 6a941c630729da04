"""Where a sedimentation's steps go: for each start, the step after which every disk stays within
2e-3 D of its final position (up to the mean horizontal drift) and phi within 1e-4 of its final
value, against the step at which the rest criterion ends the run (old defaults dt = 1e-4 tau,
rest window 1 tau, as in the issue-12 profile of docs/benchmarks.md).

    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/bench_dem_phases.py
"""
import numpy as np

from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory
from rvlp_hpc.dem.io import read_starts
st = read_starts("benchmarks/out/lattice_starts.h5")[0][:12]
for mu in (0.05, 1.0):
    m = ContactModel(mu=mu)
    p = SettleParams(dt=1e-4, rest_window=1.0)
    out = []
    for s in st:
        r = settle(s, m, params=p)
        every = 250
        _, rec = trajectory(s, m, r.steps, every=every, params=p)
        fin = rec[-1]
        d = rec[:, :, :2] - fin[None, :, :2]
        d[:, :, 0] -= d[:, :, 0].mean(axis=1, keepdims=True)   # drift
        d[:, :, 0] -= 4 * np.round(d[:, :, 0] / 4)
        far = np.hypot(d[..., 0], d[..., 1]).max(axis=1)
        ke = 0.5 * (rec[:, :, 2] ** 2 + rec[:, :, 3] ** 2).max(axis=1)
        phi = 20 * np.pi / 4 / (4 * 2 * rec[:, :, 1].mean(axis=1))
        t_pos = (np.nonzero(far > 2e-3)[0].max() + 1) * every if (far > 2e-3).any() else 0
        t_phi = (np.nonzero(np.abs(phi - phi[-1]) > 1e-4)[0].max() + 1) * every
        out.append((r.steps, t_pos, t_phi))
    o = np.array(out)
    print(mu, "steps", o[:, 0].mean(), "positions final (2e-3) at", o[:, 1].mean(), "phi final (1e-4) at", o[:, 2].mean())
    print(o.T)
