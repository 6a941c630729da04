"""Growth plus static certificate (admissibility LP at mu, max-min normal force, mu_min by
bisection), wall time against N on one core; the DEM verdict is not included (see docs/growth.md).

    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_certify.py [--solver highs|clarabel]
        [--p-bridge P] [--mu MU] [N ...]
    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_certify.py --series PNG

--one-programme N ...: CPU time of one residual programme per size (the unit cost).
--compare [--pack PACK.h5 ...] N ...: the whole-pack programmes against the slab decomposition
(slabs.py, SlabPlan.auto) on packs grown at mu_max = 5 (p_bridge 0.35) and pruned to admissible at 5
(whole-pack pruning), and on the raw p_bridge 0.5 growth: verdict at mu = 10, margin, mu_min, CPU.
--check PACK.h5 MU: the slab certificate of a stored pack (10^4 disks) checked against three
whole-pack programmes: admissibility at MU, the margin, and feasibility at 0.99 x the slab mu_min
(must be infeasible if the slab mu_min is within 1 % of the whole pack's; the whole pack is feasible
at the slab mu_min by construction).
--prune-ab N W MU_G P_BRIDGE [local|merge ...]: the slab pruning at MU_G of one growth with the
local windows (SlabPlan default) and with the merging of whole slabs, side by side: removals per CPU s.
--large-checked [--mu MU --mu-g G --p-bridge P --width W --repair-every K --repair-depth D --save DIR] N ...:
the same with every move checked at G (GrowthParams.check_moves; defaults 10, 5, 0.35), the front repaired
during the growth every K disks, the top D D (GrowthParams.repair_every / repair_depth; 0: at the end only),
pruned at --prune-mu (default G), certified at MU; --save DIR keeps the grown pack before the pruning (DIR/grown_*.npz) and reuses it.
--large N ...: the stay-put pack at scale: growth at mu_max = 5 (p_bridge 0.35, W = round(sqrt N) + 0.5:
a non-integer width, so that the floor row cannot close into a ring, docs/growth.md sixth pass), pruning
to admissible at 5 slab by slab, and the certificate at mu = 10 (slabs), CPU time of each part; the
pruning's removals are logged to stderr as they happen.
--series: packs grown and made admissible at mu = 5, certified at mu = 10 (statics and the DEM
relaxation from the preloaded network): phi and mu_min against N (300, 400, 1000, p_bridge 0.5) and
against the bridge fraction (N = 400); 3·10⁴ DEM steps.
"""
from __future__ import annotations

import math
import platform
import sys
import time

from rvlp_hpc.growth import GrowthParams, grow
from rvlp_hpc.growth.certify import certify_statics


def series(png, mu=10.0, margin=0.5):
    """Packs grown and made admissible at margin * mu (the stay-put procedure of docs/growth.md),
    certified at mu: statics, and the DEM relaxation at mu from the preloaded admissible network
    (rest criterion held for 2 tau).  phi and mu_min against N (p_bridge 0.5) and against the
    bridge fraction (N = 400)."""
    import numpy as np

    from rvlp_hpc.dem import SettleParams
    from rvlp_hpc.growth import Band, band_limits, band_phi
    from rvlp_hpc.growth.certify import STAY_PUT_DISP, STAY_PUT_DPHI
    from rvlp_hpc.growth.relax import relax

    mu_g = margin * mu
    rows = []
    print(f"grown and pruned at mu = {mu_g:g}, certified and relaxed (preloaded) at mu = {mu:g}\n")
    print("| N grown | N kept | width | p_bridge | bridge fraction | phi | admissible (mu) | mu_min | DEM | delta phi | mean disp. (D) | certified |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    from rvlp_hpc.errors import UserError
    sizes = (300, 400, 1000)
    runs = [(n, round(math.sqrt(n)), 0.5) for n in sizes] + [(400, 20, p) for p in (0.0, 0.2, 0.35)]
    for n, w, p in runs:
        pk = grow(GrowthParams(n=n, width=w, seed=1, p_bridge=p, mu_max=mu_g, admissible_mu=mu_g))
        try:
            lo, hi = band_limits(pk.positions, w, Band())
        except UserError:       # the pruning cascaded: too few disks left for a band
            print(f"| {n} | {pk.n} | {w} | {p} | {pk.bridge_fraction:.3f} | – (no band left) | – | – | – | – | – | no |")
            continue
        phi = band_phi(pk.positions, w, lo, hi)
        c = certify_statics(pk.positions, w, mu, with_margins=False)[0]
        r = relax(pk.positions, w, mu, (lo, hi), params=SettleParams(max_steps=30000, rest_window=2.0),
                  kind=pk.kind, preload=True, preload_mu=mu_g)
        put = r.status == "settled" and abs(r.delta_phi) <= STAY_PUT_DPHI and r.mean_displacement <= STAY_PUT_DISP
        rows.append((pk.n, pk.bridge_fraction, phi, c.mu_min, c.admissible and put, p))
        print(f"| {n} | {pk.n} | {w} | {p} | {pk.bridge_fraction:.3f} | {phi:.4f} | {c.admissible} | {c.mu_min:.3g} | "
              f"{r.status} ({r.sim_time:.1f} τ) | {r.delta_phi:+.5f} | {r.mean_displacement:.2g} | "
              f"{'yes' if c.admissible and put else 'no'} |", flush=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    a = np.array([(n, f, ph, mu_ if math.isfinite(mu_) else np.nan, ok, p) for n, f, ph, mu_, ok, p in rows], float)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    k = len(sizes)
    by_n, by_f = a[:k], np.vstack([a[k:], a[1:2]])     # a[1]: N = 400, p_bridge 0.5
    by_f = by_f[np.argsort(by_f[:, 1])]
    for axis, data, xcol, xlab, xlog in ((ax[0], by_n, 0, "N (p_bridge 0.5, W = √N)", True),
                                         (ax[1], by_f, 1, "bridge fraction (N = 400, W = 20)", False)):
        ok = data[:, 4] == 1
        axis.plot(data[:, xcol], data[:, 2], "-", color="tab:blue", lw=0.8)
        axis.plot(data[ok, xcol], data[ok, 2], "o", color="tab:blue", label="φ (certified)")
        axis.plot(data[~ok, xcol], data[~ok, 2], "x", color="tab:red", ms=9, label="φ (not certified)")
        axis.set_ylabel("φ in the band", color="tab:blue")
        axis.set_xlabel(xlab)
        if xlog:
            axis.set_xscale("log")
        twin = axis.twinx()
        twin.plot(data[:, xcol], data[:, 3], "s--", color="tab:orange", label="μ_min (statics)")
        twin.set_ylabel("μ_min (least friction for admissibility)", color="tab:orange")
        twin.set_ylim(0, max(1.0, np.nanmax(data[:, 3]) * 1.15))
        h1, l1 = axis.get_legend_handles_labels()
        h2, l2 = twin.get_legend_handles_labels()
        axis.legend(h1 + h2, l1 + l2, fontsize=7, loc="best")
    fig.suptitle(f"packs grown and made admissible at μ = {mu_g:g}, certified at μ = {mu:g} "
                 f"(admissible + preloaded DEM relaxation stays put)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


def one_programme(sizes, method="qdldl"):
    """CPU time and iterations of one residual programme (the always-feasible L1 programme) on the
    raw p_bridge 0.5 pack of N disks, W = sqrt(N), mu = 10: the unit cost of the certificate."""
    import clarabel
    import numpy as np
    import scipy.sparse as sp

    from rvlp_hpc.growth import certify as C
    for n in sizes:
        w = round(math.sqrt(n))
        pk = grow(GrowthParams(n=n, width=w, seed=1, p_bridge=0.5))
        net = C.contact_network(pk.positions, w)
        g, b = C.cone_matrix(net, 10.0)
        c, m = len(net), 3 * net.n
        a = sp.vstack([sp.hstack([g, sp.identity(m), -sp.identity(m)]), -sp.identity(2 * c + 2 * m)]).tocsc()
        nv = 2 * c + 2 * m
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.direct_solve_method = method
        t = time.process_time()
        sol = clarabel.DefaultSolver(sp.csc_matrix((nv, nv)), np.concatenate([np.full(2 * c, 1e-7), np.ones(2 * m)]),
                                     a, np.concatenate([b, np.zeros(nv)]),
                                     [clarabel.ZeroConeT(m), clarabel.NonnegativeConeT(nv)], st).solve()
        print(f"N {n}: {sol.status}, {sol.iterations} iterations, {time.process_time() - t:.1f} s CPU ({method})", flush=True)


def _cpu(f, *a, **k):
    t = time.process_time()
    r = f(*a, **k)
    return r, time.process_time() - t


def compare(args, mu=10.0, mu_g=5.0):
    """Whole pack against slabs (same verdict, margin, mu_min), CPU time of each."""
    import os

    from rvlp_hpc.growth import slabs
    from rvlp_hpc.growth.store import read_pack
    packs = []
    while args[:1] == ["--pack"]:
        pk = read_pack(args[1])[0]
        packs.append((f"{args[1].rsplit('/', 1)[-1]} (N {pk.n}, W {pk.width:g})", pk.positions, pk.width))
        args = args[2:]
    for n in (int(float(a)) for a in args):
        w = round(math.sqrt(n))
        pk = grow(GrowthParams(n=n, width=w, seed=1, p_bridge=0.35, mu_max=mu_g, admissible_mu=mu_g))
        packs.append((f"N {n} W {w} p_bridge 0.35 pruned at {mu_g:g} ({pk.n} kept)", pk.positions, w))
        raw = grow(GrowthParams(n=n, width=w, seed=1, p_bridge=0.5))
        packs.append((f"N {n} W {w} p_bridge 0.5 raw", raw.positions, w))
    print(f"machine: {platform.node()}; mu = {mu:g}; CPU seconds (time.process_time)\n")
    print("| pack | method | admissible | residual (mg) | unbalanced | margin (mg) | mu_min | CPU (s) | load |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, pos, w in packs:
        for plan in (None, slabs.SlabPlan.auto(w)):
            c, t = _cpu(certify_statics, pos, w, mu, plan=plan)
            c = c[0]
            print(f"| {label} | {c.method} | {c.admissible} | {c.residual:.4g} | {len(c.unbalanced)} | "
                  f"{c.normal_margin:.4g} | {c.mu_min:.4g} | {t:.1f} | {os.getloadavg()[0]:.1f} |", flush=True)


def check(path, mu):
    import os

    from rvlp_hpc.growth import slabs
    from rvlp_hpc.growth.certify import admissible, contact_network, is_admissible, normal_margin
    from rvlp_hpc.growth.store import read_pack
    pk = read_pack(path)[0]
    plan = slabs.SlabPlan.auto(pk.width)
    print(f"machine: {platform.node()}; {path}: N {pk.n}, W {pk.width:g}; mu {mu:g}; load {os.getloadavg()[0]:.1f}", flush=True)
    (c, _, _), t = _cpu(certify_statics, pk.positions, pk.width, mu, plan=plan)
    print(f"slabs ({c.method}): admissible {c.admissible} (exact {c.exact}), margin {c.normal_margin:.5g} mg, "
          f"mu_min {c.mu_min:.5g}; {t:.0f} s CPU; load {os.getloadavg()[0]:.1f}", flush=True)
    net = contact_network(pk.positions, pk.width)
    a, t = _cpu(admissible, net, mu)
    print(f"whole pack: admissible at {mu:g}: {a.feasible} ({t:.0f} s CPU)", flush=True)
    m, t = _cpu(normal_margin, net, mu)
    print(f"whole pack: margin {m[0]:.5g} mg ({t:.0f} s CPU)", flush=True)
    if math.isfinite(c.mu_min) and c.mu_min > 0:
        f, t = _cpu(is_admissible, net, 0.99 * c.mu_min)
        print(f"whole pack: admissible at 0.99 x slab mu_min = {0.99 * c.mu_min:.5g}: {f} ({t:.0f} s CPU; load "
              f"{os.getloadavg()[0]:.1f})", flush=True)


def large(sizes, mu=10.0, mu_g=5.0, p_bridge=0.35, checked=False, width=0.0, repair_every=0, repair_depth=0.0,
          save="", prune_mu=0.0):
    """Growth + slab pruning + slab certificate of the stay-put pack, CPU time of each part.
    ``checked``: the growth checks every move (GrowthParams.check_moves, its front repaired; with
    ``repair_every`` also during the growth, the top ``repair_depth`` D) and the pruning removes what
    the checks missed; "growth CPU" is then the checked growth and "pruning CPU" that final pruning.
    ``width`` 0: round(sqrt N) + 0.5.  ``save``: the checked growth is written there (npz) before the
    pruning, and read back instead of grown again if it exists with the same parameters.  ``prune_mu``
    (checked only; 0: mu_g): the friction of the pruning, the moves still checked at mu_g."""
    import logging
    import os

    import numpy as np

    from rvlp_hpc.growth import slabs
    from rvlp_hpc.growth.certify import prune_to_admissible
    from rvlp_hpc.growth.pack import Pack, grow_unpruned, prune
    logging.basicConfig(level=logging.INFO, format="  %(message)s")     # the slab pruning's removals
    print(f"machine: {platform.node()}; p_bridge {p_bridge:g}, grown at mu_max {mu_g:g}, pruned at {prune_mu or mu_g:g} "
          f"(slabs), certified at {mu:g} (slabs); CPU seconds\n")
    print("| N | W | growth CPU | pruned (rounds) | pruning CPU | slab plan | admissible | margin (mg) | mu_min | "
          "certificate CPU | total CPU | total wall | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        w = width or round(math.sqrt(n)) + 0.5
        t0 = time.perf_counter()
        plan = slabs.SlabPlan.auto(w)        # the certificate's; the pruning's as in grow()
        if checked:
            params = GrowthParams(n=n, width=w, seed=1, p_bridge=p_bridge, mu_max=mu_g, admissible_mu=prune_mu or mu_g,
                                  check_moves=True, repair_every=repair_every, repair_depth=repair_depth,
                                  check_mu=mu_g if prune_mu else 0.0)
            path = save and f"{save}/grown_{n}_{w:g}_{mu_g:g}_{p_bridge:g}_{repair_every}_{repair_depth:g}.npz"
            if path and os.path.exists(path):
                z = np.load(path, allow_pickle=False)
                pk = Pack(params=params, positions=z["positions"], kind=z["kind"], supports=z["supports"],
                          mu_required=z["mu_required"], stats={k: int(v) for k, v in zip(z["stat_names"], z["stats"])})
                tg = float(z["cpu"])
                print(f"  read the grown pack from {path} (grown in {tg:.1f} s CPU)", flush=True)
            else:
                pk, tg = _cpu(grow_unpruned, params)
                if path:
                    np.savez(path, positions=pk.positions, kind=pk.kind, supports=pk.supports,
                             mu_required=pk.mu_required, stat_names=np.array(list(pk.stats)),
                             stats=np.array(list(pk.stats.values())), cpu=tg)
            print(f"  checked growth: {pk.stats['moves_rejected_by_check']} moves taken back, "
                  f"{pk.stats['positions_deferred']} positions deferred, "
                  f"{pk.stats['moves_kept_over_an_earlier_imbalance']} kept over an earlier imbalance; front: "
                  f"{pk.stats.get('front_disks_taken_back', 0)} disks taken back, "
                  f"{pk.stats.get('front_regrowths', 0)} regrowths, {pk.stats.get('repair_stages', 1)} repair stages "
                  f"({tg:.1f} s CPU)", flush=True)
            pk, tp = _cpu(prune, pk)
            pruned, rounds = pk.stats["pruned_disks"], pk.stats["prune_rounds"]
        else:
            pk, tg = _cpu(grow, GrowthParams(n=n, width=w, seed=1, p_bridge=p_bridge, mu_max=mu_g))
            (keep, rounds), tp = _cpu(prune_to_admissible, pk.positions, w, mu_g, partner=pk.bridge_partner(),
                                      plan=slabs.SlabPlan.auto(w, slabs.PRUNE_SLAB_DISKS))
            pk, pruned = pk.subset(keep), int((~keep).sum())
        print(f"  N {n}: growth {tg:.1f} s CPU, pruning {tp:.0f} s CPU ({pruned} disks, {rounds} rounds); "
              f"load {os.getloadavg()[0]:.1f}", flush=True)
        c, tc = _cpu(certify_statics, pk.positions, w, mu, plan=plan)
        c = c[0]
        print(f"| {n} | {w} | {tg:.1f} | {pruned} ({rounds}) | {tp:.0f} | {plan.height:.3g} + {plan.buffer:.3g} D | "
              f"{c.admissible} | {c.normal_margin:.4g} | {c.mu_min:.4g} | {tc:.0f} | {tg + tp + tc:.0f} | "
              f"{time.perf_counter() - t0:.0f} | {os.getloadavg()[0]:.1f} |", flush=True)


def prune_ab(n, w, mu_g, p_bridge, schemes=("local", "merge")):
    """The slab pruning of one growth (mu_max = mu_g) with the local windows (SlabPlan default) and
    with the merging of whole slabs (local=()), side by side: disks removed, windows solved, CPU,
    removals per CPU second."""
    import dataclasses
    import os

    from rvlp_hpc.growth import slabs
    from rvlp_hpc.growth.certify import contact_network, without_closed_rows

    pk, tg = _cpu(grow, GrowthParams(n=n, width=w, seed=1, p_bridge=p_bridge, mu_max=mu_g))
    net = without_closed_rows(contact_network(pk.positions, w))
    auto = slabs.SlabPlan.auto(w)
    print(f"machine: {platform.node()}; N {n}, W {w:g}, p_bridge {p_bridge:g}, grown at mu_max {mu_g:g} "
          f"({tg:.1f} s CPU), pruned at {mu_g:g}, slabs {auto.height:.3g} + {auto.buffer:.3g} D\n")
    print("| scheme | removed | rounds | windows solved | merged | local | CPU (s) | removals / CPU s | load |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scheme in schemes:
        plan = auto if scheme == "local" else dataclasses.replace(auto, local=())
        r, t = _cpu(slabs.slab_pass, net, mu_g, plan, partner=pk.bridge_partner())
        m = int(r.removed.sum())
        print(f"| {scheme} {plan.local} | {m} | {r.prune_rounds} | {r.slabs} | {r.merges} | {r.local_windows} | "
              f"{t:.0f} | {m / t:.3g} | {os.getloadavg()[0]:.1f} |", flush=True)


def _leading_options(args, defaults):
    """(options, the remaining args): leading ``--name value`` pairs of ``defaults``' names, each
    converted to its default's type."""
    opts = dict(defaults)
    while args[:1] and args[0] in opts:
        opts[args[0]], args = type(opts[args[0]])(args[1]), args[2:]
    return opts, args


def main():
    import os
    args = sys.argv[1:]
    if args[:1] == ["--prune-ab"]:      # N W MU_G P_BRIDGE [local|merge ...]
        prune_ab(int(float(args[1])), float(args[2]), float(args[3]), float(args[4]), tuple(args[5:]) or ("local", "merge"))
        return
    if args[:1] == ["--compare"]:
        compare(args[1:])
        return
    if args[:1] == ["--check"]:
        check(args[1], float(args[2]))
        return
    if args[:1] == ["--large"]:
        large([int(float(a)) for a in args[1:]])
        return
    if args[:1] == ["--large-checked"]:     # [--mu MU --mu-g G --p-bridge P] N ...: with check_moves
        opts, rest = _leading_options(args[1:], {"--mu": 10.0, "--mu-g": 5.0, "--p-bridge": 0.35, "--width": 0.0,
                                                 "--repair-every": 0, "--repair-depth": 0.0, "--save": "",
                                                 "--prune-mu": 0.0})
        large([int(float(a)) for a in rest], mu=opts["--mu"], mu_g=opts["--mu-g"],
              p_bridge=opts["--p-bridge"], checked=True, width=opts["--width"],
              repair_every=opts["--repair-every"], repair_depth=opts["--repair-depth"], save=opts["--save"],
              prune_mu=opts["--prune-mu"])
        return
    if args[:1] == ["--series"]:
        series(args[1])
        return
    if args[:1] == ["--one-programme"]:
        one_programme([int(float(a)) for a in args[1:]])
        return
    opts, args = _leading_options(args, {"--p-bridge": 0.5, "--mu": 10.0, "--solver": "clarabel"})
    p_bridge, mu, solver = opts["--p-bridge"], opts["--mu"], opts["--solver"]
    sizes = [int(float(a)) for a in args] or [1000, 3000, 10000]
    grow(GrowthParams(n=50, width=5, seed=0))
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}; load {os.getloadavg()[0]:.1f}\n")
    print(f"p_bridge {p_bridge:g}, mu {mu:g}, LP solver {solver}\n")
    print("| N | width | contacts | growth (s) | certificate wall (s) | certificate CPU (s) | admissible | "
          "unbalanced disks | margin (mg) | mu_min | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        w = max(20, round(math.sqrt(n)))
        t0 = time.perf_counter()
        pk = grow(GrowthParams(n=n, width=w, seed=1, p_bridge=p_bridge))
        t1, c1 = time.perf_counter(), time.process_time()
        c = certify_statics(pk.positions, w, mu, solver=solver)[0]
        t2, c2 = time.perf_counter(), time.process_time()
        print(f"| {n} | {w} | {c.contacts} | {t1 - t0:.2f} | {t2 - t1:.1f} | {c2 - c1:.1f} | {c.admissible} | "
              f"{len(c.unbalanced)} | {c.normal_margin:.3g} | {c.mu_min:.4g} | {os.getloadavg()[0]:.1f} |", flush=True)


if __name__ == "__main__":
    main()
