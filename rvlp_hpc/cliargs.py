"""Checks the `rvlp` subcommands share: argparse types for numbers and seeds, and output paths.

Every check runs before any computation and raises with one line naming the flag (argparse turns
`ArgumentTypeError` into `rvlp ...: error: argument --n: ...`, the CLI turns `UserError` into
`rvlp: error: ...`), so a bad request is refused within seconds and nothing is written.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import tempfile

from rvlp_hpc.errors import UserError

# Seeds are stored as HDF5 int64 attributes (starts files, stores, packs).
MAX_SEED = 2**63 - 1

# argparse takes "-1e-4" or "-inf" for an option flag ("expected one argument"); this pattern
# makes it a value, so that the flag's own check names the problem.
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


def integer(minimum: int | None = None, maximum: int | None = None, why: str = ""):
    """argparse type: an integer in [minimum, maximum]; `why` justifies the maximum."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if minimum is not None and value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be <= {maximum:,}{' (' + why + ')' if why else ''}, "
                                             f"got {value:,}")
        return value
    return parse


def real(*, positive: bool = False, minimum: float | None = None, allow_inf: bool = False):
    """argparse type: a number that is not NaN (nor infinite unless `allow_inf`), optionally > 0 / >= minimum."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if positive and not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
        if minimum is not None and not value >= minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum:g}, got {text!r}")
        return value
    return parse


seed = integer(0, MAX_SEED, "seeds are stored as 64-bit integers")


def unwritable_reason(directory) -> str | None:
    """Why nothing can be created in `directory` (an existing directory), or None.

    os.access says yes to root everywhere (also on a read-only mount): probe with an empty
    directory, removed at once."""
    if not os.access(directory, os.W_OK | os.X_OK):
        return f"{directory} denies write access"
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".rvlp-probe-", dir=directory))
    except OSError as exc:
        return f"{directory}: {exc.strerror}"
    return None


def image_formats() -> tuple[str, ...]:
    """File extensions matplotlib can write (png, pdf, svg, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase
    return tuple(sorted(FigureCanvasBase.get_supported_filetypes()))


# What a picture may take on disk (they are 30-300 KB).
IMAGE_BYTES = 2**20


def check_output(path, flag: str, *, overwrite: bool = False, overwrite_flag: str = "--force",
                 image: bool = False, size: int = 0) -> None:
    """Refuse an output path before anything is computed: a directory, an existing file (unless
    `overwrite`), a missing or unwritable parent directory, too little free space for `size`
    bytes (an image: IMAGE_BYTES), or (`image`) an extension matplotlib cannot write.

    The space check matters: HDF5 may crash instead of raising when the disk fills mid-file."""
    path = os.fspath(path)
    if not path:
        raise UserError(f"{flag} must name a file, got ''")
    if os.path.isdir(path):
        raise UserError(f"{flag} {path} is a directory")
    if image:
        ext = os.path.splitext(path)[1].lower().lstrip(".")
        if ext not in image_formats():
            raise UserError(f"{flag} {path}: not an image file name (use .png, .pdf, .svg, .jpg, ...)")
    parent = os.path.dirname(path) or "."
    if not os.path.isdir(parent):
        what = "is not a directory" if os.path.lexists(parent) else "does not exist"
        raise UserError(f"{flag} {path}: directory {parent} {what}")
    if os.path.lexists(path) and not overwrite:
        raise UserError(f"{path} exists; refusing to overwrite it (pass {overwrite_flag})")
    reason = unwritable_reason(parent)
    if reason:
        raise UserError(f"{flag} {path}: cannot write there ({reason})")
    check_free_space(parent, max(size, IMAGE_BYTES if image else 0), f"{flag} {path}")


def check_free_space(directory, size: int, what: str) -> None:
    st = os.statvfs(directory)
    free = st.f_bavail * st.f_frsize
    if free < size:
        raise UserError(f"{what} needs about {human_bytes(size)} of disk space, {directory} has "
                        f"{human_bytes(free)} free; free space first")


def human_bytes(b: int) -> str:
    return f"{b / 2**20:.1f} MiB" if b >= 2**20 else f"{b / 1024:.0f} KiB"


def check_input(path, flag: str) -> None:
    """Refuse an input file that is missing or a directory (readers then name what is wrong inside)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise UserError(f"{flag} {path} is a directory, not a file")
    if not os.path.isfile(path):
        raise UserError(f"{flag} {path} does not exist")


def one_line(message) -> str:
    """A message as one line (HDF5's own error texts span several)."""
    return " ".join(str(message).split())


def check_distinct(paths: dict) -> None:
    """Refuse two outputs of one command that name the same file ({flag: path})."""
    seen: dict[str, str] = {}
    for flag, path in paths.items():
        if path is None:
            continue
        key = os.path.realpath(path)
        if key in seen:
            raise UserError(f"{seen[key]} and {flag} name the same file {path}; one would overwrite the other")
        seen[key] = flag
