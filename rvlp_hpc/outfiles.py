"""Atomic writing of output files (the checks of an output path before any work are
rvlp_hpc.cliargs.check_output)."""
from __future__ import annotations

import os
from contextlib import contextmanager

from rvlp_hpc.cliargs import check_output
from rvlp_hpc.errors import UserError


@contextmanager
def replaced_atomically(path, prefix: str = ""):
    """Yield a temporary name next to ``path`` (same extension, for writers that go by it); when
    the block succeeds it replaces ``path``, otherwise it is removed and an OSError becomes a
    one-line UserError (starting with ``prefix``).  An interrupted write never leaves a truncated file under ``path``."""
    stem, ext = os.path.splitext(os.fspath(path))
    tmp = f"{stem}.tmp-{os.getpid()}{ext}"
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        raise UserError(f"{prefix}cannot write {path}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_texts(files: dict, overwrite: bool, flag: str = "--force") -> None:
    """Write {path: text}; every path is checked before the first is written, and each one is
    replaced atomically, so nothing existing is lost if a write fails."""
    for path in files:
        check_output(path, "--out", overwrite=overwrite, overwrite_flag=flag)
    for path, text in files.items():
        with replaced_atomically(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
