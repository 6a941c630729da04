"""`rvlp export SOURCE --out FILE`: extended XYZ (+ contacts) or a LAMMPS data file (+ deck)."""
from __future__ import annotations

import os

FORMATS = {".xyz": "extxyz", ".extxyz": "extxyz", ".data": "lammps", ".lmp": "lammps"}


def register(subparsers, name: str) -> None:
    p = subparsers.add_parser(name, help="export a configuration to extended XYZ (OVITO/ASE) or LAMMPS",
                              description="Export one configuration: a lattice start, a campaign or "
                                          "minimum.h5 minimum, a grown or relaxed pack.")
    p.add_argument("source", metavar="SOURCE",
                   help="starts file, campaign store (store.h5 or RUN_DIR), minimum.h5 or pack file")
    p.add_argument("--out", required=True,
                   help="FILE.xyz (+ FILE.contacts.txt) or FILE.data (+ FILE.in, the LAMMPS deck)")
    p.add_argument("--format", choices=["extxyz", "lammps"], default=None,
                   help="default: from the extension of --out (.xyz/.extxyz, .data/.lmp)")
    p.add_argument("--index", type=int, default=None, help="starts file: which start (default 0)")
    p.add_argument("--row", type=int, default=None, help="minimum.h5: which result row (default 0)")
    p.add_argument("--start-id", type=int, default=None, help="campaign store: which start_id")
    p.add_argument("--mu", type=float, default=None,
                   help="store: the minimum at this mu; pack: its relaxation /relaxed/mu_MU; "
                        "starts file: the friction of the LAMMPS deck (default 0.5)")
    p.add_argument("--start", action="store_true",
                   help="store or minimum.h5: export the lattice start instead of the minimum")
    p.add_argument("--force", "--overwrite", dest="force", action="store_true",
                   help="replace existing output files")
    p.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    from rvlp_hpc.errors import UserError
    from rvlp_hpc.export import extxyz_texts, lammps_texts, read_configuration
    from rvlp_hpc.export.sources import check_finite
    from rvlp_hpc.cliargs import check_output
    from rvlp_hpc.outfiles import write_texts

    fmt = args.format or FORMATS.get(os.path.splitext(args.out)[1].lower())
    if fmt is None:
        raise UserError(f"--out {args.out}: unknown extension; use .xyz, .extxyz, .data or .lmp, or --format")
    check_output(args.out, "--out", overwrite=args.force)
    config = read_configuration(args.source, index=args.index, row=args.row, start_id=args.start_id,
                                mu=args.mu, start=args.start)
    check_finite(config)
    files = (extxyz_texts if fmt == "extxyz" else lammps_texts)(config, args.out)
    write_texts(files, args.force)
    print(f"wrote {', '.join(files)}: {config.kind}, N = {config.n}, phi = {config.phi:.4f} ({config.source})")
    return 0
