"""`rvlp dem settle` and `rvlp dem show`."""
from __future__ import annotations

import argparse
import os
import time

from rvlp_hpc.cliargs import check_input, check_output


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
    s.add_argument("--history", default=None,
                   help="tangential history on a turning contact: rotate (the default) or project (before issue 12)")
    s.add_argument("--dt", type=float, default=None, help="time step, tau (default: SettleParams().dt)")
    s.add_argument("--max-steps", type=int, default=2_000_000)
    s.add_argument("--width", type=float, default=None, help="box width in D (default: from the file, else 4)")
    s.set_defaults(func=cmd_settle)
    w = sub.add_parser("show", help="PNG of a minimum: disks, force network, the start beneath")
    w.add_argument("file")
    w.add_argument("--row", type=int, default=0, help="which result row of the file")
    w.add_argument("--out", default=None, help="PNG path (default FILE-ROW.png)")
    w.add_argument("--overwrite", action="store_true", help="overwrite an existing PNG")
    w.set_defaults(func=cmd_show)
    v = sub.add_parser("movie", help="GIF/MP4 of one sedimentation: speed colours, force network at rest")
    v.add_argument("--in", dest="inp", required=True, help="HDF5 file with /starts/positions [S, N, 2]")
    v.add_argument("--index", type=int, default=0, help="which start (default 0)")
    v.add_argument("--mu", type=float, default=0.5)
    v.add_argument("--out", required=True, help="movie.gif, or movie.mp4 when ffmpeg is installed")
    v.add_argument("--frames", type=int, default=100, help="frame budget, the hold included (default 100)")
    v.add_argument("--hold", type=int, default=20, help="frames of the state at rest with its force network")
    v.add_argument("--fps", type=float, default=15.0)
    v.add_argument("--dpi", type=int, default=72)
    v.add_argument("--dt", type=float, default=1e-4)
    v.add_argument("--max-steps", type=int, default=2_000_000)
    v.add_argument("--overwrite", "--force", dest="overwrite", action="store_true")
    v.set_defaults(func=cmd_movie)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def cmd_settle(args) -> int:
    from rvlp_hpc.dem.io import read_starts, write_minima
    from rvlp_hpc.dem.model import ContactModel, SettleParams, check_time_step
    from rvlp_hpc.dem.sediment import settle

    model = ContactModel(mu=args.mu, kn=args.kn, kt_over_kn=args.kt_over_kn, gamma_n=args.gamma_n,
                         gamma_t=args.gamma_t, law=args.law,
                         **({} if args.history is None else {"history": args.history}))
    params = SettleParams(dt=SettleParams.dt if args.dt is None else args.dt, max_steps=args.max_steps)
    check_time_step(model, params, "--dt")
    check_input(args.inp, "--in")
    starts, file_width, ids = read_starts(args.inp)
    width = args.width if args.width is not None else (file_width or 4.0)
    idx = _indices(args.index, starts.shape[0])
    # per minimum: positions, angles, the start, and ~3 contacts per disk (i, j, fn, ft, normal)
    check_output(args.out, "--out", overwrite=args.overwrite, overwrite_flag="--overwrite",
                 size=64 * 1024 + len(idx) * 200 * starts.shape[1])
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

    check_input(args.file, "FILE")
    data = read_minima(args.file)
    r = data["positions"].shape[0]
    if not 0 <= args.row < r:
        raise UserError(f"--row {args.row} out of range: {args.file} has {r} result(s)")
    out = args.out or f"{os.path.splitext(args.file)[0]}-{args.row}.png"
    check_output(out, "--out", overwrite=args.overwrite, overwrite_flag="--overwrite", image=True)
    show_minimum(data, args.row, out)
    print(f"wrote {out}")
    return 0


def cmd_movie(args) -> int:
    """`rvlp dem movie` (rvlp_hpc/dem/movie.py)."""
    from rvlp_hpc.dem.io import read_starts
    from rvlp_hpc.dem.model import ContactModel, SettleParams
    from rvlp_hpc.dem.movie import MovieParams, make_movie, writer_for
    from rvlp_hpc.errors import UserError

    movie = MovieParams(frames=args.frames, hold=args.hold, fps=args.fps, dpi=args.dpi)
    model, params = ContactModel(mu=args.mu), SettleParams(dt=args.dt, max_steps=args.max_steps)
    writer_for(args.out)
    check_output(args.out, "--out", overwrite=args.overwrite, overwrite_flag="--overwrite")
    starts, file_width, ids = read_starts(args.inp)
    if not 0 <= args.index < starts.shape[0]:
        raise UserError(f"--index {args.index} out of range: the file has {starts.shape[0]} starts (0..{starts.shape[0] - 1})")
    info = make_movie(starts[args.index], model, args.out, width=file_width or 4.0, params=params, movie=movie,
                      label=f"start {int(ids[args.index])}")
    print(f"wrote {args.out}: {info['frames']} frames, {info['bytes'] / 1e6:.2f} MB, {info['status']} after "
          f"{info['sim_time']:.1f} tau, phi_f = {info['phi']:.4f} ({info['wall_time']:.1f} s)")
    return 0
