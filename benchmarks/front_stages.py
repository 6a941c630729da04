"""Where a checked growth leaves unbalanced disks, as it grows (docs/growth.md, "At 10^5 disks (ninth pass)").

    NUMBA_NUM_THREADS=1 python benchmarks/front_stages.py N W MU_G P_BRIDGE STAGE DEPTH FULL
    e.g. 60000 316.5 1 0.47 5000 12 4   (the ninth pass; ~20 min CPU)

The growth kernel resumed every STAGE disks with the same generator (no front repair, no pruning); after
each stage the least-residual programme of the top DEPTH D (the 1 D under it fixed) names the unbalanced
disks near the front, and every FULL stages a slab pass of the whole pack (pruning plan) names them all."""
import sys, time, numpy as np
from rvlp_hpc.growth.params import GrowthParams
from rvlp_hpc.growth.pack import rng_for, STAT_NAMES
from rvlp_hpc.growth.kernels import grow_kernel
from rvlp_hpc.growth import slabs
from rvlp_hpc.growth.checked import _window_programme
from rvlp_hpc.growth.certify import least_residual, RESIDUAL_TOL, contact_network, without_closed_rows
n_tot, w, mu_g, pb, stage, depth, full = (int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]),
                                         float(sys.argv[4]), int(sys.argv[5]), float(sys.argv[6]), int(sys.argv[7]))
p = GrowthParams(n=n_tot, width=w, seed=1, p_bridge=pb, mu_max=mu_g, admissible_mu=mu_g, check_moves=True)
rng = rng_for(p.seed, 6)
start = None
tot = np.zeros(11, np.int64)
k = 0
while True:
    n = min(n_tot, (k + 1) * stage)
    c0 = time.process_time()
    out = grow_kernel(n, p.width, p.p_bridge, p.mu_max, p.kt_over_kn, p.max_tries, rng, False, p.n_min, start,
                      p.admissible_mu, p.check_radius, p.move_tries)
    tg = time.process_time() - c0
    x, y = out[0], out[1]
    tot += out[6]
    start = out[:6]
    top = y.max()
    sel = np.flatnonzero(y >= top - depth - 1.0)
    free = y[sel] >= top - depth
    c0 = time.process_time()
    g, b = _window_programme(np.column_stack([x[sel], y[sel]]), free, w, mu_g)
    _, slack = least_residual(g, b)
    bad = sel[free][slack > RESIDUAL_TOL]
    tl = time.process_time() - c0
    print(f"N {n}: top {top:.1f} D, growth {tg:.0f} s, kept-over {out[6][10]} (all {tot[10]}), taken back {out[6][8]}; "
          f"top {depth:g} D ({free.sum()} disks, LP {tl:.1f} s): {bad.size} unbalanced, residual {slack.sum():.3g} mg; "
          f"depth below top {np.round(top - y[bad], 1).tolist()[:20]}; age {(n - bad).tolist()[:20]}", flush=True)
    if full and (k + 1) % full == 0:
        c0 = time.process_time()
        r = slabs.slab_pass(without_closed_rows(contact_network(np.column_stack([x, y]), w)), mu_g,
                            slabs.SlabPlan.auto(w, slabs.PRUNE_SLAB_DISKS), residual=True)
        bb = np.flatnonzero(r.slack > RESIDUAL_TOL)
        print(f"   whole slab pass: {bb.size} unbalanced, residual {r.residual:.3g} mg, {time.process_time()-c0:.0f} s; "
              f"depth {np.round(top - y[bb], 1).tolist()[:30]}", flush=True)
    if n == n_tot:
        break
    k += 1
