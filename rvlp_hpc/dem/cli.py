"""`rvlp dem settle` and `rvlp dem show`."""
from __future__ import annotations

import argparse
import os
import time


def _indices(text: str, count: int) -> list[int]:
    from rvlp_hpc.errors import UserError
    try:
        if ":" in text:
            a, b = text.split(":", 1)
            lo = int(a) if a else 0
            hi = int(b) if b else count
            idx = list(range(lo, hi))
        else:
            idx = [int(t) for t in text.split(",")]
    except ValueError:
        raise UserError(f"--index must be an integer, a list 0,3,5 or a range 2:10, got {text!r}") from None
    if not idx:
        raise UserError(f"--index {text!r} selects no starts")
    bad = [i for i in idx if not 0 <= i < count]
    if bad:
        raise UserError(f"--index {bad[0]} out of range: the file has {count} starts (0..{count - 1})")
    return idx


def register(subparsers, name: str) -> None:
    p = subparsers.add_parser(name, help="DEM sedimentation: settle, show")
    sub = p.add_subparsers(dest="dem_command", metavar="COMMAND", parser_class=type(p))
    s = sub.add_parser("settle", help="sediment lattice starts from a starts file into minimum.h5")
    s.add_argument("--in", dest="inp", required=True, help="HDF5 file with /starts/positions [S, N, 2]")
    s.add_argument("--index", default="0", help="start index, list (0,3,5) or range (2:10); default 0")
    s.add_argument("--out", required=True, help="output minimum.h5 (not overwritten unless --overwrite)")
    s.add_argument("--overwrite", action="store_true")
    s.add_argument("--mu", type=float, default=0.5)
    s.add_argument("--kn", type=float, default=2e5)
    s.add_argument("--kt-over-kn", type=float, default=2 / 7)
    s.add_argument("--gamma-n", type=float, default=50.0)
    s.add_argument("--gamma-t", type=float, default=0.0)
    s.add_argument("--law", default="hooke")
    s.add_argument("--dt", type=float, default=None, help="time step, tau (default: SettleParams().dt)")
    s.add_argument("--max-steps", type=int, default=2_000_000)
    s.add_argument("--width", type=float, default=None, help="box width in D (default: from the file, else 4)")
    s.set_defaults(func=cmd_settle)
    w = sub.add_parser("show", help="PNG of a minimum: disks, force network, the start beneath")
    w.add_argument("file")
    w.add_argument("--row", type=int, default=0, help="which result row of the file")
    w.add_argument("--out", default=None, help="PNG path (default FILE-ROW.png)")
    w.set_defaults(func=cmd_show)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def cmd_settle(args) -> int:
    from rvlp_hpc.dem.io import read_starts, write_minima
    from rvlp_hpc.dem.model import ContactModel, SettleParams
    from rvlp_hpc.dem.sediment import settle
    from rvlp_hpc.errors import UserError

    model = ContactModel(mu=args.mu, kn=args.kn, kt_over_kn=args.kt_over_kn, gamma_n=args.gamma_n,
                         gamma_t=args.gamma_t, law=args.law)
    params = SettleParams(dt=SettleParams.dt if args.dt is None else args.dt, max_steps=args.max_steps)
    if os.path.exists(args.out) and not args.overwrite:
        raise UserError(f"{args.out} exists; refusing to overwrite it (pass --overwrite)")
    starts, file_width, ids = read_starts(args.inp)
    width = args.width if args.width is not None else (file_width or 4.0)
    idx = _indices(args.index, starts.shape[0])
    results = []
    t0 = time.perf_counter()
    for k, i in enumerate(idx):
        r = settle(starts[i], model, width=width, params=params)
        results.append(r)
        rate = (k + 1) / (time.perf_counter() - t0)
        print(f"start {int(ids[i])}: {r.status} phi_f = {r.phi:.4f} steps = {r.steps} mu_min = {r.mu_min:.3f}"
              f"  [{k + 1}/{len(idx)}, {rate:.1f}/s, ETA {(len(idx) - k - 1) / rate:.0f} s]"
              + (f"  ({r.message})" if r.message else ""), flush=True)
    write_minima(args.out, results, ids[idx], starts[idx], model, params, width, source=args.inp,
                 overwrite=args.overwrite)
    print(f"wrote {len(results)} result(s) to {args.out}")
    return 0


def cmd_show(args) -> int:
    from rvlp_hpc.dem.io import read_minima
    from rvlp_hpc.dem.plot import show_minimum
    from rvlp_hpc.errors import UserError

    data = read_minima(args.file)
    r = data["positions"].shape[0]
    if not 0 <= args.row < r:
        raise UserError(f"--row {args.row} out of range: {args.file} has {r} result(s)")
    out = args.out or f"{os.path.splitext(args.file)[0]}-{args.row}.png"
    show_minimum(data, args.row, out)
    print(f"wrote {out}")
    return 0
