"""Bitwise identity of two code trees' DEM outputs: every array of settle() results (positions,
angles, steps, phi, forces, contacts, residuals, ...) on 6 deposition starts x 5 mu at the defaults
and 3 starts each at dt 1e-4 / Hertz / gamma_t 50 / the strict rest criterion, a 120-disk cell-list
pile, and two 20-disk trajectories.

    git archive main rvlp_hpc | tar -x -C /tmp/main_tree
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/compare_dem_outputs.py save /tmp/a.npz /tmp/main_tree
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/compare_dem_outputs.py save /tmp/b.npz .
    .venv/bin/python benchmarks/compare_dem_outputs.py cmp /tmp/a.npz /tmp/b.npz    # exit 1 if any differ

Further arguments after the tree, key=value, are given to every ContactModel of that tree (e.g.
history=project: the sub-model of the trees before issue 12's rotating history).
"""
import os
import sys

import numpy as np

if sys.argv[1] == "cmp":
    a, b = np.load(sys.argv[2]), np.load(sys.argv[3])
    bad = [k for k in a.files if not (a[k].shape == b[k].shape and np.array_equal(a[k], b[k], equal_nan=True))]
    print(f"{len(a.files)} arrays, {len(bad)} differ:", bad[:20]); sys.exit(1 if bad else 0)
sys.path.insert(0, os.path.abspath(sys.argv[3]))   # the tree's rvlp_hpc first
from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory
from rvlp_hpc.dem.starts import deposition_starts
import rvlp_hpc.dem.kernels as K  # noqa: E402
print(K.__file__)
_extra = dict(a.split("=", 1) for a in sys.argv[4:])


def Model(**kw):
    return ContactModel(**kw, **_extra)



starts = list(deposition_starts(6, 20, seed=3))
big = deposition_starts(1, 120, seed=4, width=12)[0]     # cell-list scene
out = {}
cases = [("def", Model(mu=m), SettleParams()) for m in (0.0, 0.05, 0.5, 1.0, 10.0)]
cases += [("dt1", Model(mu=1.0), SettleParams(dt=1e-4, rest_window=1.0)),
          ("hertz", Model(mu=0.5, law="hertz", kn=2e6), SettleParams(dt=1e-4)),
          ("gt", Model(mu=0.5, gamma_t=50.0), SettleParams()),
          ("strict", Model(mu=0.2), SettleParams(dt=5e-5, rest_ke=1e-6, rest_force=2e-3, rest_disp=5e-4, rest_window=2.0))]
def put(key, r):
    for f in ("positions", "angles", "steps", "phi", "forces", "torques", "velocities", "omegas",
              "max_force_residual", "max_torque_residual", "instant_force_residual", "rebuilds", "mu_min"):
        out[f"{key}/{f}"] = np.asarray(getattr(r, f))
    out[f"{key}/status"] = np.asarray(r.status_code)
    for f in ("i", "j", "fn", "ft", "normal"):
        out[f"{key}/c{f}"] = np.asarray(getattr(r.contacts, f))
for name, m, p in cases:
    for k, s in enumerate(starts if name == "def" else starts[:3]):
        put(f"{name}{m.mu}/{k}", settle(s, m, params=p))
for mu in (0.0, 0.5):
    put(f"big{mu}", settle(big, Model(mu=mu), width=12.0, params=SettleParams(max_steps=20000)))
    st, rec = trajectory(starts[0], Model(mu=mu), 5000, every=50, params=SettleParams(dt=1e-4))
    out[f"traj{mu}"] = rec
np.savez(sys.argv[2], **out); print(len(out), "arrays")
