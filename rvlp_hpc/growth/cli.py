"""`rvlp grow`: grow a very loose stable pack, or (`--relax PACK`) relax one with the DEM.

    rvlp grow --n 5000 --width 50 --seed 1 --out pack.h5 [--plot pack.png]
    rvlp grow --relax pack.h5 --mu 2 [--plot relaxed.png]
    rvlp grow --certify pack.h5 --mu 2 [--no-dem]
"""
from __future__ import annotations

import math
import os
import sys

from rvlp_hpc.cliargs import check_distinct, check_input, check_output, seed
from rvlp_hpc.errors import UserError


def register(subparsers, name):
    p = subparsers.add_parser(name, help="grow very loose stable packs by bridge growth (or --relax one)",
                              description=__doc__.splitlines()[0])
    g = p.add_argument_group("growth")
    g.add_argument("--n", type=int, default=None, help="number of disks (> 0)")
    g.add_argument("--width", type=float, default=50.0, help="box width in D, periodic (>= 2; default 50)")
    g.add_argument("--seed", type=seed, default=1, help="random seed (default 1)")
    g.add_argument("--p-bridge", type=float, default=0.5,
                   help="probability that a move tries an n = 2 bridge (default 0.5)")
    g.add_argument("--mu-max", type=float, default=None,
                   help="friction the moves may rely on (default: --admissible-mu if given, else inf, "
                   "the paper's infinite friction)")
    g.add_argument("--admissible-mu", type=float, default=math.inf,
                   help="the friction the pack is meant for: remove the disks (and bridges) the "
                   "admissibility LP cannot balance at it until the pack is admissible (default inf: no pruning)")
    g.add_argument("--check-moves", action="store_true",
                   help="check every move as it is made: the disks within --check-radius of it must balance "
                   "at --admissible-mu, else it is taken back and drawn again (docs/growth.md; needs --admissible-mu)")
    g.add_argument("--check-radius", type=float, default=8.0, help="radius of a move's check (D, default 8)")
    g.add_argument("--move-tries", type=int, default=8, help="draws per position under --check-moves (default 8)")
    g.add_argument("--repair-every", type=int, default=0,
                   help="under --check-moves: also repair the front during the growth, every this many disks "
                        "(0, the default: at the end only; for packs taller than ~100 D, docs/growth.md)")
    g.add_argument("--check-mu", type=float, default=0.0,
                   help="under --check-moves: friction the moves are checked at, <= --admissible-mu (a margin; "
                        "default 0: --admissible-mu)")
    g.add_argument("--repair-depth", type=float, default=0.0,
                   help="D of the top region a front repair balances (default 0: 2 x --check-radius)")
    g.add_argument("--max-tries", type=int, default=50, help="bridge attempts per move (default 50)")
    g.add_argument("--n-min", type=float, default=0.0,
                   help="smallest normal force (mg) a bridge contact may carry (default 0)")
    g.add_argument("--bridge-rule", default="exact", help="exact (force/torque balance, default) or paper "
                   "(also the supplement's geometric rule)")
    g.add_argument("--floor-margin", type=float, default=5.0, help="band starts this far above the floor (D)")
    g.add_argument("--top-margin", type=float, default=3.0,
                   help="band ends this far below the lowest point of the top surface (D)")
    g.add_argument("--out", default=None, help="pack file to write (HDF5)")
    r = p.add_argument_group("relaxation")
    r.add_argument("--relax", metavar="PACK", default=None, help="relax this pack file with the DEM")
    r.add_argument("--mu", type=float, default=None, help="DEM friction coefficient for --relax")
    r.add_argument("--gamma-t", type=float, default=None,
                   help="DEM tangential damping for --relax (default 50 = gamma_n)")
    r.add_argument("--max-steps", type=int, default=None, help="DEM step limit for --relax")
    r.add_argument("--preload", action="store_true",
                   help="--relax/--certify: start the DEM from the pack's compatible admissible force network "
                   "(overlaps and tangential springs preloaded) instead of unloaded contacts")
    c = p.add_argument_group("certificate")
    c.add_argument("--certify", metavar="PACK", default=None,
                   help="static admissibility (LP), margin and mu_min of this pack at --mu, and the DEM verdict")
    c.add_argument("--no-dem", action="store_true", help="--certify: statics only, no DEM relaxation")
    p.add_argument("--plot", default=None, help="PNG to write (default: next to the pack file)")
    p.add_argument("--no-plot", action="store_true", help="write no PNG")
    p.add_argument("--force", action="store_true", help="overwrite an existing pack file / relaxed group")
    p.set_defaults(func=run)


def _png_path(args, default):
    if args.no_plot:
        return None
    return args.plot or default


def run(args) -> int:
    if getattr(args, "certify", None) is not None:
        return run_certify(args)
    if args.relax is not None:
        return run_relax(args)
    return run_grow(args)


def run_grow(args) -> int:
    from rvlp_hpc.growth.pack import band_limits, band_phi, grow, phi_h
    from rvlp_hpc.growth.params import Band, GrowthParams
    from rvlp_hpc.growth.store import write_pack

    if args.mu is not None:
        raise UserError("--mu belongs to --relax; for the growth use --mu-max")
    if args.n is None:
        raise UserError("--n is required (number of disks to grow), or use --relax PACK")
    if args.out is None:
        raise UserError("--out is required (the pack file to write)")
    mu_max = args.mu_max if args.mu_max is not None else (
        args.admissible_mu if math.isfinite(args.admissible_mu) and args.admissible_mu > 0 else math.inf)
    params = GrowthParams(n=args.n, width=args.width, p_bridge=args.p_bridge, mu_max=mu_max,
                          max_tries=args.max_tries, seed=args.seed,
                          bridge_rule=args.bridge_rule, n_min=args.n_min, admissible_mu=args.admissible_mu,
                          check_moves=args.check_moves, check_radius=args.check_radius, move_tries=args.move_tries,
                          repair_every=args.repair_every, repair_depth=args.repair_depth, check_mu=args.check_mu)
    band = Band(floor_margin=args.floor_margin, top_margin=args.top_margin)
    # positions, kind, supports, mu_required: ~50 B per disk
    check_output(args.out, "--out", overwrite=args.force, size=64 * 1024 + 64 * params.n)
    png = _png_path(args, os.path.splitext(args.out)[0] + ".png")
    if png:   # checked before the growth: a bad --plot must not leave a pack without its picture
        check_distinct({"--out": args.out, "--plot": png})
        check_output(png, "--plot", overwrite=args.force, image=True)
    pack = grow(params)
    lo, hi = band_limits(pack.positions, pack.width, band)
    phi = band_phi(pack.positions, pack.width, lo, hi)
    write_pack(args.out, pack, lo, hi, phi, band=band, overwrite=args.force)
    print(f"grew {pack.n} disks in width {pack.width:g} D in {pack.wall_time:.2f} s "
          f"(seed {params.seed}, p_bridge {params.p_bridge:g}, mu_max {params.mu_max:g}, "
          f"bridge rule {params.bridge_rule})")
    print(f"bridges: {pack.stats['bridges']} ({100 * pack.bridge_fraction:.1f}% of disks), "
          f"n=1 moves: {pack.stats['moves_single']}")
    if params.check_moves:
        print(f"checked moves: {pack.stats['moves_rejected_by_check']} taken back, "
              f"{pack.stats['positions_deferred']} positions deferred, "
              f"{pack.stats['moves_kept_over_an_earlier_imbalance']} kept over an earlier imbalance")
    if "front_disks_taken_back" in pack.stats:
        stages = f" in {pack.stats['repair_stages']} stages" if "repair_stages" in pack.stats else ""
        print(f"front repair{stages}: {pack.stats['front_disks_taken_back']} disks taken back, "
              f"{pack.stats['front_regrowths']} regrowths")
    if "pruned_disks" in pack.stats:
        print(f"admissible at mu = {params.admissible_mu:g} after removing {pack.stats['pruned_disks']} disks "
              f"in {pack.stats['prune_rounds']} rounds: {pack.n} disks left")
    print(f"phi = {phi:.4f} in the band {lo:.2f} <= y <= {hi:.2f} D   (phi_h = {phi_h(pack.positions, pack.width):.4f})")
    print(f"wrote {args.out}")
    if png:
        from rvlp_hpc.growth.plot import plot_pack
        plot_pack(png, pack.positions, pack.kind, pack.width, (lo, hi),
                  f"grown pack: N = {pack.n}, W = {pack.width:g} D, seed {params.seed}, "
                  f"φ = {phi:.4f} in the band", max_height=_view_height(pack))
        print(f"wrote {png}")
    return 0


def _view_height(pack):
    """Tall packs: picture the lowest part only (up to 4 widths high)."""
    top = float(pack.positions[:, 1].max()) + 1
    return None if top <= 4 * pack.width else 4 * pack.width


def run_relax(args) -> int:
    from rvlp_hpc.growth.relax import DEFAULT_GAMMA_T, relax
    from rvlp_hpc.growth.store import check_relaxed_free, read_pack, write_relaxed

    if args.n is not None or args.out is not None:
        raise UserError("--relax PACK takes no --n/--out: it relaxes an existing pack file in place")
    if args.mu is None:
        raise UserError("--relax needs --mu (the DEM friction coefficient)")
    if not (math.isfinite(args.mu) and args.mu > 0):
        raise UserError(f"--mu must be a finite number > 0, got {args.mu!r}")
    check_input(args.relax, "--relax")
    pack, attrs = read_pack(args.relax)
    check_relaxed_free(args.relax, args.mu, overwrite=args.force)
    png = _png_path(args, os.path.splitext(args.relax)[0] + f"_relaxed_mu_{args.mu:g}.png")
    if png:
        check_distinct({"--relax": args.relax, "--plot": png})
        check_output(png, "--plot", overwrite=args.force, image=True)
    from rvlp_hpc.dem import ContactModel, SettleParams
    model = ContactModel(mu=args.mu, gamma_t=DEFAULT_GAMMA_T if args.gamma_t is None else args.gamma_t)
    params = SettleParams() if args.max_steps is None else SettleParams(max_steps=args.max_steps)
    band = (float(attrs["band_lo"]), float(attrs["band_hi"]))
    top_margin = float(attrs.get("band_top_margin", 3.0))
    print(f"relaxing {pack.n} disks (width {pack.width:g} D) with the DEM at mu = {args.mu:g} ...",
          file=sys.stderr, flush=True)
    # the preloaded network is admissible at the pack's own friction when it was made admissible at
    # a lower one (a friction margin: docs/growth.md), else at the relaxation's
    own = pack.params.admissible_mu
    preload_mu = own if (math.isfinite(own) and own <= args.mu) else args.mu
    if args.preload:
        print(f"preloading the force network admissible at mu = {preload_mu:g}", file=sys.stderr, flush=True)
    res = relax(pack.positions, pack.width, args.mu, band, model=model, params=params, kind=pack.kind,
                top_margin=top_margin, preload=args.preload, preload_mu=preload_mu)
    band = res.band
    group = write_relaxed(args.relax, res, overwrite=args.force)
    print(f"status {res.status}{' (' + res.message + ')' if res.message else ''}: "
          f"{res.steps} steps, {res.sim_time:.2f} tau, {res.wall_time:.1f} s, scene {res.scene}")
    print(f"phi in the band {band[0]:.2f} <= y <= {band[1]:.2f} D: {res.phi_before:.4f} -> "
          f"{res.phi_after:.4f}  (delta phi = {res.delta_phi:+.4f})")
    print(f"mu_min = {res.mu_min:.4f} (max over contacts |F_t|/F_n), coordination {res.coordination:.3f}")
    print(f"displacement: max {res.max_displacement:.3g} D, mean {res.mean_displacement:.3g} D, "
          f"{100 * res.moved_fraction:.2f}% of disks moved > 0.1 D; "
          f"{100 * res.bridges_intact:.1f}% of the bridges keep their alpha-beta contact")
    print(f"wrote {args.relax}:{group}")
    if png:
        from rvlp_hpc.growth.plot import plot_before_after
        plot_before_after(png, pack.positions, res.positions, pack.kind, pack.width, band,
                          f"grown: φ = {res.phi_before:.4f}",
                          f"relaxed, μ = {args.mu:g} ({res.status}): φ = {res.phi_after:.4f}, "
                          f"μ_min = {res.mu_min:.3f}", max_height=_view_height(pack))
        print(f"wrote {png}")
    return 0 if res.status == "settled" else 1


def run_certify(args) -> int:
    """Exit 0 if the pack is admissible at mu and stays put in the DEM, 1 if not, 2 on bad input."""
    from rvlp_hpc.growth.certify import STAY_PUT_DISP, STAY_PUT_DPHI, certify_statics
    from rvlp_hpc.growth.store import read_pack, read_relaxed_attrs, write_certificate

    if args.n is not None or args.out is not None or args.relax is not None:
        raise UserError("--certify PACK takes no --n/--out/--relax")
    if args.mu is None or not (math.isfinite(args.mu) and args.mu > 0):
        raise UserError(f"--certify needs --mu, a finite friction coefficient > 0 (got {args.mu!r})")
    pack, attrs = read_pack(args.certify)
    cert, net, fn = certify_statics(pack.positions, pack.width, args.mu)
    print(f"{cert.n} disks, {cert.contacts} contacts (gap <= 1e-6 D, floor included, closed rows' horizontal contacts left out); LPs {cert.lp_time:.1f} s "
          f"({cert.method}{': margin a lower bound, residual an upper bound' if cert.method != 'whole pack' else ''})")
    if cert.admissible:
        print(f"statically admissible at mu = {args.mu:g}: yes; margin (max-min normal force) "
              f"{cert.normal_margin:.4g} mg")
    else:
        print(f"statically admissible at mu = {args.mu:g}: NO; least unbalanced force {cert.residual:.3g} mg "
              f"on {len(cert.unbalanced)} disks (heights "
              f"{', '.join(f'{pack.positions[k, 1]:.1f}' for k in cert.unbalanced[:8])} D)")
        if not cert.exact:
            print("  (not proven: the slab decomposition found no admissible forces, and the infeasible "
                  "window did not reach the top of the pack; the whole-pack programme would decide)")
    print(f"mu_min (least friction for admissibility) = {cert.mu_min:.4g}")
    png = _png_path(args, os.path.splitext(args.certify)[0] + f"_forces_mu_{args.mu:g}.png")
    if png:
        from rvlp_hpc.growth.plot import plot_force_network
        plot_force_network(png, net, fn, pack.kind,
                           f"{'admissible' if cert.admissible else 'NOT admissible'} at μ = {args.mu:g}: "
                           f"N = {cert.n}, μ_min = {cert.mu_min:.3g}; line width ∝ normal force",
                           unbalanced=cert.unbalanced, max_height=_view_height(pack))
        print(f"wrote {png}")
    dem = None if args.no_dem else read_relaxed_attrs(args.certify, args.mu)
    if dem is None and not args.no_dem:
        rc = run_relax(_relax_args(args))
        if rc not in (0, 1):        # pragma: no cover - run_relax raises on bad input
            return rc
        dem = read_relaxed_attrs(args.certify, args.mu)
    if dem is not None:
        import dataclasses
        cert = dataclasses.replace(cert, dem_status=str(dem["status"]), delta_phi=float(dem["delta_phi"]),
                                   mean_displacement=float(dem["mean_displacement"]),
                                   dem_mu_min=float(dem["mu_min"]))
        print(f"DEM at mu = {args.mu:g}: {cert.dem_status}, delta phi {cert.delta_phi:+.4f}, mean displacement "
              f"{cert.mean_displacement:.3g} D -> {'stays put' if cert.stays_put else 'does NOT stay put'} "
              f"(|delta phi| <= {STAY_PUT_DPHI}, mean displacement <= {STAY_PUT_DISP} D, settled)")
    group = write_certificate(args.certify, cert)
    verdict = "CERTIFIED" if cert.certified else ("statics only" if dem is None and cert.admissible else "NOT certified")
    print(f"verdict: {verdict}; wrote {args.certify}:{group}")
    return 0 if cert.certified or (dem is None and cert.admissible) else 1


def _relax_args(args):
    import argparse
    ns = argparse.Namespace(**vars(args))
    ns.relax, ns.certify = args.certify, None
    return ns
