"""Packs that stay put (issue 14): grown and made admissible at a friction below the DEM's, then
relaxed from that admissible force network.

    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_stay_put.py --mu 10 --margin 0.5 \
        [--p-bridge 0.5] [--n 10000] [--width 100] [--seed 1] [--rest-window 2] [--unloaded] [--out PACK.h5]

Per run: growth with mu_max = admissible_mu = margin * mu (the disks the admissibility programme
cannot balance removed, certify.prune_to_admissible), the static certificate at mu, and the DEM
relaxation at mu from the compatible force network admissible at margin * mu (relax(preload=True));
--unloaded also relaxes from unloaded contacts (the standard start).  "settled" is the DEM's rest
criterion held for --rest-window tau (default 2 tau, four times the DEM default: a slowly growing
instability cannot pass it).  Stays put: settled, |dphi| <= 0.005, mean displacement <= 0.02 D.
"""
from __future__ import annotations

import argparse
import os
import time

from rvlp_hpc.dem import SettleParams
from rvlp_hpc.growth import Band, GrowthParams, band_limits, band_phi, grow
from rvlp_hpc.growth.certify import STAY_PUT_DISP, STAY_PUT_DPHI, certify_statics
from rvlp_hpc.growth.relax import relax


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mu", type=float, required=True)
    ap.add_argument("--margin", type=float, default=0.5)
    ap.add_argument("--p-bridge", type=float, default=0.5)
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--width", type=float, default=100.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rest-window", type=float, default=2.0)
    ap.add_argument("--max-steps", type=int, default=100000)
    ap.add_argument("--unloaded", action="store_true")
    ap.add_argument("--no-certificate", action="store_true",
                    help="skip the static certificate at mu (the pack is admissible at margin * mu by construction)")
    ap.add_argument("--kick", type=float, default=0.0,
                    help="also relax the preloaded start with random initial velocities of this rms (sqrt(gD))")
    ap.add_argument("--out", default=None, help="also write the pack file (rvlp grow format)")
    ap.add_argument("--pack", default=None, help="relax this pack file (from --out) instead of growing one; "
                    "preloaded at its admissible_mu")
    ap.add_argument("--figures", default=None, metavar="PREFIX",
                    help="write PREFIX_forces.png (the certified pack's force network) and PREFIX_overlay_<run>.png")
    ap.add_argument("--view-height", type=float, default=None, help="figures: show y <= this (D)")
    ap.add_argument("--check-moves", action="store_true", help="grow with every move checked (GrowthParams.check_moves)")
    ap.add_argument("--progress", action="store_true", help="print the slab pruning's removals as they happen")
    a = ap.parse_args()
    if a.progress:
        import logging
        logging.basicConfig(level=logging.INFO, format="  %(message)s")
    mu_g = a.margin * a.mu
    t0, c0 = time.perf_counter(), time.process_time()
    if a.pack:
        from rvlp_hpc.growth.store import read_pack
        pk = read_pack(a.pack)[0]
        mu_g, a.width, a.seed, a.p_bridge = pk.params.admissible_mu, pk.width, pk.params.seed, pk.params.p_bridge
        a.margin = mu_g / a.mu
        pk.stats.setdefault("pruned_disks", pk.params.n - pk.n)
        pk.stats.setdefault("prune_rounds", -1)
    else:
        pk = grow(GrowthParams(n=a.n, width=a.width, seed=a.seed, p_bridge=a.p_bridge, mu_max=mu_g, admissible_mu=mu_g,
                                check_moves=a.check_moves))
    tg, cg = time.perf_counter() - t0, time.process_time() - c0
    if pk.params.check_moves and "moves_rejected_by_check" in pk.stats:
        print(f"checked growth: {pk.stats['moves_rejected_by_check']} moves taken back, "
              f"{pk.stats['positions_deferred']} positions deferred, "
              f"{pk.stats['moves_kept_over_an_earlier_imbalance']} moves kept over an earlier imbalance", flush=True)
    band = band_limits(pk.positions, a.width, Band())
    phi = band_phi(pk.positions, a.width, *band)
    print(f"load {os.getloadavg()[0]:.1f}; N {a.n if not a.pack else pk.params.n} W {a.width:g} seed {a.seed} p_bridge {a.p_bridge:g}, grown at mu {mu_g:g}: "
          f"{pk.n} disks after pruning {pk.stats['pruned_disks']} in {pk.stats['prune_rounds']} rounds, "
          f"bridge fraction {pk.bridge_fraction:.3f}, phi {phi:.4f} in [{band[0]:.1f}, {band[1]:.1f}] D; "
          f"growth + pruning {tg:.1f} s wall, {cg:.1f} s CPU", flush=True)
    if a.out:
        from rvlp_hpc.growth.store import write_pack
        write_pack(a.out, pk, band[0], band[1], phi, band=Band(), overwrite=True)
    t0, c0 = time.perf_counter(), time.process_time()
    if not a.no_certificate:
        cert, net, fn = certify_statics(pk.positions, a.width, a.mu)
        print(f"certificate at mu {a.mu:g}: admissible {cert.admissible}, margin {cert.normal_margin:.3g} mg, "
          f"mu_min {cert.mu_min:.4g}; {time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU; "
          f"load {os.getloadavg()[0]:.1f}", flush=True)
    if a.figures and not a.no_certificate:
        from rvlp_hpc.growth.plot import plot_force_network
        plot_force_network(f"{a.figures}_forces.png", net, fn, pk.kind,
                           f"N = {pk.n}, W = {a.width:g}: admissible at μ = {a.mu:g} ({'yes' if cert.admissible else 'NO'}), "
                           f"μ_min = {cert.mu_min:.3g}, φ = {phi:.4f}; least-load forces, line width ∝ normal force",
                           unbalanced=cert.unbalanced, max_height=a.view_height)
    params = SettleParams(max_steps=a.max_steps, rest_window=a.rest_window)
    import numpy as np
    runs = [("preloaded", True, None)]
    if a.kick > 0:
        v = np.random.default_rng(np.random.SeedSequence(a.seed, spawn_key=(3,))).normal(0.0, a.kick, (pk.n, 2))
        runs.append((f"preloaded + kick {a.kick:g}", True, v))
    if a.unloaded:
        runs.append(("unloaded", False, None))
    for label, preload, v in runs:
        t0, c1 = time.perf_counter(), time.process_time()
        r = relax(pk.positions, a.width, a.mu, band, params=params, kind=pk.kind, preload=preload,
                  preload_mu=mu_g, velocities=v)
        out = a.out or a.pack
        if out and label == "preloaded":      # stored: `rvlp grow --certify OUT --mu MU` then uses this verdict
            from rvlp_hpc.growth.store import write_certificate, write_relaxed
            write_relaxed(out, r, overwrite=True)
            if not a.no_certificate:          # the statics above with this DEM verdict, as --certify stores it
                import dataclasses
                write_certificate(out, dataclasses.replace(cert, dem_status=r.status, delta_phi=r.delta_phi,
                                                           mean_displacement=r.mean_displacement,
                                                           dem_mu_min=r.mu_min))
        put = r.status == "settled" and abs(r.delta_phi) <= STAY_PUT_DPHI and r.mean_displacement <= STAY_PUT_DISP
        print(f"| {a.mu:g} | {a.margin:g} | {a.p_bridge:g} | {pk.n} | {pk.stats['pruned_disks']} | {pk.bridge_fraction:.3f} | "
              f"{label} | {r.phi_before:.4f} | {r.phi_after:.4f} | {r.delta_phi:+.5f} | "
              f"{r.mean_displacement:.2g} | {r.max_displacement:.2g} | {100 * r.moved_fraction:.1f} % | {r.status} "
              f"({r.sim_time:.1f} τ) | {r.mu_min:.3g} | {'yes' if put else 'no'} | {time.perf_counter() - t0:.0f} |", flush=True)
        if preload:
            print(f"  preloaded network at mu {mu_g:g}: {r.preload_residual:.3g} mg unbalanced; preload + DEM "
                  f"{time.process_time() - c1:.0f} s CPU; load {os.getloadavg()[0]:.1f}", flush=True)
        if a.figures:
            from rvlp_hpc.growth.plot import plot_overlay
            tag = label.split()[0] + ("_kick" if v is not None else "")
            plot_overlay(f"{a.figures}_overlay_{tag}.png", pk.positions, r.positions, a.width,
                         f"grown (outlines) vs relaxed at μ = {a.mu:g}, {label} ({r.status}): Δφ = {r.delta_phi:+.4f}, "
                         f"mean displacement {r.mean_displacement:.2g} D", max_height=a.view_height)


if __name__ == "__main__":
    main()
