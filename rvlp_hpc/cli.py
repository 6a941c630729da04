"""The `rvlp` console entry point.

Each subsystem owns its subcommands in its own `cli.py` with a `register(subparsers)` function;
this module only wires them together and turns `UserError` into one line and exit code 2.
"""
from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys

from rvlp_hpc import __version__
from rvlp_hpc.cliargs import NEGATIVE_NUMBER, one_line
from rvlp_hpc.errors import UserError

# (module, help) for each subsystem; imported lazily so that `rvlp lattice` does not pay for the DEM.
SUBSYSTEMS = {
    "lattice": ("rvlp_hpc.lattice.cli", "exact lattice model: count, sample, show, plot"),
    "dem": ("rvlp_hpc.dem.cli", "DEM sedimentation: settle, show, movie"),
    "run": ("rvlp_hpc.campaign.cli", "run or resume a campaign from a TOML job file"),
    "status": ("rvlp_hpc.campaign.cli", "show the progress of a campaign run directory"),
    "grow": ("rvlp_hpc.growth.cli", "grow very loose stable packs by bridge growth"),
    "export": ("rvlp_hpc.export.cli", "export a configuration to extended XYZ (OVITO/ASE) or LAMMPS"),
}


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad flags as one line (argparse already exits 2)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER   # `--dt -1e-4` is a value, not a flag

    def error(self, message):  # pragma: no cover - exercised through the CLI tests
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = _Parser(prog="rvlp", description="rvlp-hpc: lattice counting, DEM sedimentation, MPI campaigns and growth of random very loose packs")
    parser.add_argument("--version", action="version", version=f"rvlp-hpc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    wanted = argv[0] if argv and argv[0] in SUBSYSTEMS else None
    for name, (module, help_text) in SUBSYSTEMS.items():
        if wanted is not None and name != wanted:
            sub.add_parser(name, help=help_text)
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if not exc.name or not exc.name.startswith("rvlp_hpc"):
                raise
            sub.add_parser(name, help=f"{help_text} (not available)")
            continue
        mod.register(sub, name)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"rvlp: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rvlp: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `rvlp ... | head`: the reader went away; not an error of ours, and no traceback.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT) and "No space left" not in str(exc):
            raise
        # disk full: every file is written to a temporary name and renamed, so what exists is intact
        print(f"rvlp: error: no space left on the device ({exc.filename or 'while writing'}); "
              "free space and run the command again", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
