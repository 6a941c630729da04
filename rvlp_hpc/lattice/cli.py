"""`rvlp lattice count | sample | show | plot`."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from rvlp_hpc.cliargs import check_distinct, check_free_space, check_input, check_output, integer, real, seed
from rvlp_hpc.errors import UserError


MODEL_FLAGS = {"n": "--n", "resolution": "--resolution", "tau": "--tau", "width": "--width",
               "floor_rows": "--floor-rows"}


def _model_args(p: argparse.ArgumentParser) -> None:
    # Defaults are LatticeModel's (None here: `show --in` must know which flags were given).
    p.add_argument("--n", type=int, default=None, help="number of disks (default 20)")
    p.add_argument("--resolution", "-K", type=int, default=None,
                   help="lattice sites per diameter K (default 5)")
    p.add_argument("--tau", type=float, default=None,
                   help="contact tolerance in lattice units, 0 <= tau < 1 (default 0.7)")
    p.add_argument("--width", type=int, default=None, help="box width in D (default 4)")
    p.add_argument("--floor-rows", type=int, default=None,
                   help="rows j < floor-rows are stable by the floor (default 2)")
    p.add_argument("--engine", choices=("auto", "compiled", "reference"), default="auto",
                   help="auto (default: compiled if available), compiled (Numba) or reference (plain Python)")


def _model(args):
    from rvlp_hpc.lattice.model import LatticeModel
    return LatticeModel(**{k: getattr(args, k) for k in MODEL_FLAGS if getattr(args, k) is not None})


def register(subparsers, name: str) -> None:
    p = subparsers.add_parser(name, help="exact lattice model: count, sample, show, plot",
                              description="The exact lattice model of the supplement.")
    sub = p.add_subparsers(dest="lattice_command", metavar="ACTION", parser_class=type(p))
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])

    c = sub.add_parser("count", help="exact count and histogram Omega_L(S)")
    _model_args(c)
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=cmd_count)

    s = sub.add_parser("sample", help="uniform sample of stable configurations to HDF5")
    _model_args(s)
    s.add_argument("--count", type=int, required=True, help="number of configurations")
    s.add_argument("--seed", type=seed, default=0)
    s.add_argument("--phi-min", type=real(allow_inf=True), default=None)
    s.add_argument("--phi-max", type=real(allow_inf=True), default=None)
    s.add_argument("--out", required=True, help="output HDF5 file (/lattice, /design, /starts)")
    s.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    s.set_defaults(func=cmd_sample)

    sh = sub.add_parser("show", help="render one configuration to PNG")
    _model_args(sh)
    g = sh.add_mutually_exclusive_group()
    g.add_argument("--rank", type=str, default=None, help="configuration of this rank")
    g.add_argument("--seed", type=seed, default=None, help="a uniformly random configuration")
    g.add_argument("--in", dest="infile", default=None, help="a starts file written by sample")
    sh.add_argument("--start", type=int, default=0, help="start_id in --in (default 0)")
    sh.add_argument("--disk", type=int, default=None,
                    help="mark excluded, L and R sites of this disk (default: the highest disk)")
    sh.add_argument("--out", default="lattice_config.png")
    sh.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    sh.set_defaults(func=cmd_show)

    pl = sub.add_parser("plot", help="Omega_L(phi) and the total count against N (PNG)")
    _model_args(pl)
    from rvlp_hpc.lattice.model import MAX_N
    pl.add_argument("--n-max", type=integer(1, MAX_N, "the largest N counted exactly"), default=None,
                    help="largest N of the total-vs-N figure (default: --n)")
    pl.add_argument("--out-omega", default="lattice_omega.png")
    pl.add_argument("--out-totals", default="lattice_totals.png")
    pl.add_argument("--force", action="store_true", help="overwrite existing PNG files")
    pl.set_defaults(func=cmd_plot)


def cmd_count(args) -> int:
    from rvlp_hpc.lattice.counting import count
    model = _model(args)
    t0 = time.perf_counter()
    hist = count(model, engine=args.engine)
    seconds = time.perf_counter() - t0
    if args.json:
        out = {**model.as_dict(), "total": hist.total, "seconds": seconds,
               "histogram": [{"height_sum": int(s), "phi": float(p), "count": int(c)}
                             for s, p, c in zip(hist.height_sum, hist.phi, hist.count)]}
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    else:
        i = max(range(len(hist.count)), key=lambda k: hist.count[k])
        print(f"N={model.n} K={model.resolution} tau={model.tau} width={model.width} "
              f"floor_rows={model.floor_rows}")
        print(f"stable configurations: {hist.total} ({float(hist.total):.6g})")
        print(f"height sums S: {hist.height_sum[0]} … {hist.height_sum[-1]}  "
              f"(phi {hist.phi[-1]:.4f} … {hist.phi[0]:.4f}); "
              f"most probable phi {hist.phi[i]:.4f}")
        print(f"time: {seconds:.3f} s")
    return 0


def cmd_sample(args) -> int:
    from rvlp_hpc.lattice.counting import count
    from rvlp_hpc.lattice.sampling import sample_starts
    from rvlp_hpc.lattice.store import write_starts
    model = _model(args)
    check_output(args.out, "--out", overwrite=args.force)
    t0 = time.perf_counter()
    _sampler, sites, ranks, design = sample_starts(model, args.count, args.seed, args.phi_min,
                                                   args.phi_max, engine=args.engine)
    check_free_space(os.path.dirname(args.out) or ".", 64 * 1024 + len(sites) * (16 * model.n + 64),
                     f"--out {args.out}")   # HDF5 may crash rather than raise on a full disk
    write_starts(args.out, model, sites, ranks, histogram=count(model, engine=args.engine),
                 design=design, overwrite=args.force)
    print(f"wrote {len(sites)} configurations (population {design['population'][0]}, "
          f"S {design['s_lo'][0]}…{design['s_hi'][0]}) to {args.out} "
          f"in {time.perf_counter() - t0:.2f} s")
    return 0


def cmd_show(args) -> int:
    import numpy as np
    from rvlp_hpc.lattice.plots import show_configuration
    from rvlp_hpc.lattice.sampling import Sampler, uniform_int
    check_output(args.out, "--out", overwrite=args.force, image=True)
    if args.infile:
        from rvlp_hpc.lattice.store import read_starts
        check_input(args.infile, "--in")
        given = [flag for k, flag in MODEL_FLAGS.items() if getattr(args, k) is not None]
        if given:
            raise UserError(f"lattice: {given[0]} cannot be combined with --in: the model is read from "
                            f"{args.infile}")
        d = read_starts(args.infile)
        model = d["model"]
        if not 0 <= args.start < len(d["positions"]):
            raise UserError(f"lattice: --start {args.start} not in the file "
                            f"({len(d['positions'])} starts)")
        pos = d["positions"][args.start]
        sites = np.column_stack([np.rint(pos[:, 0] * model.resolution),
                                 np.rint((pos[:, 1] - 0.5) * model.resolution)]).astype(np.int64)
        rank = d["lattice_rank"][args.start]
    else:
        model = _model(args)
        sampler = Sampler(model, engine=args.engine)
        if args.rank is not None:
            try:
                rank = int(args.rank)
            except ValueError:
                raise UserError(f"lattice: --rank must be an integer, got {args.rank!r}") from None
        else:
            rank = uniform_int(np.random.Generator(np.random.PCG64(
                np.random.SeedSequence(args.seed or 0))), sampler.total)
        sites = sampler.unrank(rank)
    disk = int(np.argmax(sites[:, 1])) if args.disk is None else args.disk
    if not 0 <= disk < model.n:
        raise UserError(f"lattice: --disk {disk} not in 0…{model.n - 1}")
    s = int(sites[:, 1].sum())
    show_configuration(model, sites, args.out, disk,
                       title=f"N={model.n}, K={model.resolution}: rank {rank}, S={s}, "
                             f"phi={model.phi(s):.4f}")
    print(f"wrote {args.out}")
    return 0


def cmd_plot(args) -> int:
    from dataclasses import replace
    from rvlp_hpc.lattice.counting import count
    from rvlp_hpc.lattice.plots import plot_omega, plot_totals
    model = _model(args)
    n_max = model.n if args.n_max is None else args.n_max
    check_distinct({"--out-omega": args.out_omega, "--out-totals": args.out_totals})
    check_output(args.out_omega, "--out-omega", overwrite=args.force, image=True)
    check_output(args.out_totals, "--out-totals", overwrite=args.force, image=True)
    from rvlp_hpc.lattice.counting import totals_by_n
    hist = count(model, engine=args.engine)
    plot_omega(hist, args.out_omega)
    big = replace(model, n=n_max)
    totals = totals_by_n(big, engine=args.engine)
    plot_totals([replace(model, n=k) for k in range(1, n_max + 1)], totals, args.out_totals)
    print(f"wrote {args.out_omega} and {args.out_totals}")
    return 0
