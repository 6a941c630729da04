"""Why grown packs collapse when relaxed (issue 14): the measurements of docs/growth.md, "Diagnosis".

    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/diagnose_growth.py [--mu 10]

On `rvlp grow --n 600 --width 20 --seed 3` (p_bridge 0.5, mu_max inf) it prints
1. statics: admissibility at mu (LP), the disks that cannot be balanced, mu_min;
2. the linear elastic solution with every contact held (gravity applied statically, DEM stiffness):
   how many contacts it puts in tension or beyond the Coulomb cap;
3. the DEM from unloaded springs (the standard relaxation): at 0.1 / 0.3 / 0.5 tau, the fraction
   of contacts open, slipping and rolling, and of disks moved;
4. the DEM from a preloaded, exactly compatible admissible force network (preload.py);
5. the same packs with fewer bridges (p_bridge 0.05, 0.1), relaxed from unloaded springs.
"""
from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from rvlp_hpc.dem import ContactModel, SettleParams, settle
from rvlp_hpc.dem.sediment import trajectory
from rvlp_hpc.growth import Band, GrowthParams, band_limits, grow
from rvlp_hpc.growth.certify import admissible, contact_network, equilibrium_matrix, least_friction
from rvlp_hpc.growth.preload import compatible_forces, preloaded_start
from rvlp_hpc.growth.relax import compaction, periodic_displacement, relax

W = 20.0


def elastic_held(net, model):
    """Forces of the linear elastic solution with every contact held (normal kn, tangential kt)."""
    a, b = equilibrium_matrix(net)
    c = len(net)
    k = np.concatenate([np.full(c, model.kn), np.full(c, model.kt)])
    at = a.T.tocsr()
    u = spsolve((at.T @ sp.diags(k) @ at).tocsc(), b)
    x = k * (at @ u)
    return x[:c], x[c:]


def contact_states(net, p0, frame, width):
    """Open / slipping (> 1e-3 D at the contact point) / rolling (relative turn > 1e-2 rad) fractions."""
    d = net.j >= 0
    i, j, t0 = net.i[d], net.j[d], net.tangent[d]
    dx = frame[i, 0] - frame[j, 0]
    dx -= width * np.round(dx / width)
    r = np.hypot(dx, frame[i, 1] - frame[j, 1])
    du = (frame[i, :2] - p0[i]) - (frame[j, :2] - p0[j])
    du[:, 0] -= width * np.round(du[:, 0] / width)
    slip = np.abs(np.sum(du * t0, axis=1) - (frame[i, 5] + frame[j, 5]) / 2)
    roll = np.abs(frame[i, 5] - frame[j, 5]) / 2
    op = r > 1 + 1e-5
    return op.mean(), np.mean(~op & (slip > 1e-3)), np.mean(~op & (slip <= 1e-3) & (roll > 1e-2))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mu", type=float, default=10.0)
    mu = ap.parse_args().mu
    model = ContactModel(mu=mu, gamma_t=50.0)
    pk = grow(GrowthParams(n=600, width=W, seed=3))
    p = pk.positions
    band = band_limits(p, W, Band())
    net = contact_network(p, W)
    adm = admissible(net, mu)
    print(f"1. statics at mu = {mu:g}: admissible {adm.feasible}, unbalanced force {adm.residual:.3g} mg on disks "
          f"{list(adm.unbalanced)} (y = {np.round(p[adm.unbalanced, 1], 1).tolist()}); mu_min = {least_friction(net):.4g}")
    fn, ft = elastic_held(net, model)
    print(f"2. elastic, all {len(net)} contacts held: {np.mean(fn < 0):.3f} in tension (min N {fn.min():.2f} mg), "
          f"{np.mean((fn >= 0) & (np.abs(ft) > mu * fn)):.3f} beyond the cap; tension contacts at y = "
          f"{np.percentile(p[net.i[fn < 0], 1], [10, 50, 90]).round(1).tolist()} (10/50/90 %)")
    every = 50
    _, rec = trajectory(p, model, 5000, every=every, width=W)
    for tt in (0.1, 0.3, 0.5):
        k = int(round(tt / (every * 1e-4))) - 1
        o, s, r = contact_states(net, p, rec[k], W)
        moved = np.mean(np.hypot(rec[k, :, 0] - p[:, 0], rec[k, :, 1] - p[:, 1]) > 0.01)
        print(f"3. unloaded start, t = {tt} tau: contacts open {o:.3f}, slipping {s:.3f}, rolling {r:.3f}; "
              f"disks moved > 0.01 D {moved:.3f}")
    res = relax(p, W, mu, band, model=model, params=SettleParams(max_steps=200000), kind=pk.kind)
    print(f"3. unloaded start, relaxed: {res.status}, phi {res.phi_before:.4f} -> {res.phi_after:.4f}, "
          f"mean displacement {res.mean_displacement:.3g} D")
    fn, ft, u, slack = compatible_forces(net, mu, model.kn, interior=0.5)
    pos, springs, resid = preloaded_start(net, fn, ft, model.kn, model.kt, u=u)
    r = settle(pos, model, width=W, params=SettleParams(max_steps=100000), springs=springs)
    d = periodic_displacement(p, r.positions, W)
    lo, hi, a, b = compaction(p, r.positions, W, band)
    print(f"4. preloaded compatible admissible network (unbalanced: {np.flatnonzero(slack > 1e-7).tolist()}, "
          f"overlap mismatch {resid:.1e} D): {r.status}, phi {a:.4f} -> {b:.4f}, mean displacement {d.mean():.3g} D, "
          f"{np.mean(d > 0.1):.2f} moved > 0.1 D")
    for pb in (0.05, 0.1):
        q = grow(GrowthParams(n=600, width=W, seed=3, p_bridge=pb))
        bq = band_limits(q.positions, W, Band())
        for m in (1.0, mu):
            rr = relax(q.positions, W, m, bq, params=SettleParams(max_steps=200000), kind=q.kind)
            print(f"5. p_bridge {pb} (bridge fraction {q.bridge_fraction:.2f}), mu {m:g}: {rr.status}, phi "
                  f"{rr.phi_before:.4f} -> {rr.phi_after:.4f}, mean displacement {rr.mean_displacement:.3g} D")


if __name__ == "__main__":
    main()
