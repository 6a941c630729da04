"""Starts files (`rvlp lattice sample`): root attributes, `/lattice`, `/design`, `/starts` of the
store format (written by rvlp_hpc.storeformat), and reading them back."""
from __future__ import annotations

import os

from rvlp_hpc import storeformat as fmt
from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice.counting import Histogram
from rvlp_hpc.lattice.model import LatticeModel
from rvlp_hpc.outfiles import replaced_atomically


def write_starts(path, model: LatticeModel, sites_list, ranks, *,
                 histogram: Histogram | None = None, strata=None, design: dict | None = None,
                 overwrite: bool = False) -> None:
    """Write a starts file (root attrs, `/lattice`, `/design` if given, `/starts`) atomically.
    `histogram` defaults to count(model); `design` holds the keyword arguments of
    write_design_group (seed, s_lo, s_hi, n_starts, population).

    Refuses to replace an existing file unless `overwrite`; writes to a temporary name first so
    that an interrupted write never leaves a truncated file under `path`."""
    import h5py
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise UserError(f"lattice: {path} exists; refusing to overwrite it (use --force)")
    if histogram is None:
        from rvlp_hpc.lattice.counting import count
        histogram = count(model)
    if histogram.model != model:
        raise ValueError("histogram of a different model")
    with replaced_atomically(path, "lattice: ") as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update(fmt.root_attrs(fmt.STARTS))
        fmt.write_lattice_group(f, model, histogram.height_sum, histogram.count)
        if design is not None:
            fmt.write_design_group(f, **design)
        fmt.write_starts_group(f, model, sites_list, ranks, strata)


def read_starts(path) -> dict:
    """Read back a starts file (for tests and `rvlp lattice show --in`)."""
    import h5py
    path = os.fspath(path)
    try:
        with h5py.File(path, "r") as f:
            if "lattice" not in f or "starts" not in f:
                raise UserError(f"lattice: {path} has no /lattice and /starts groups")
            lat = f["lattice"]
            model = LatticeModel(**{k: (float(lat.attrs[k]) if k == "tau" else int(lat.attrs[k]))
                                    for k in ("n", "resolution", "tau", "width", "floor_rows")})
            st = f["starts"]
            return {
                "model": model,
                "total": int(lat.attrs["total"]),
                "positions": st["positions"][()],
                "height_sum": st["height_sum"][()],
                "lattice_rank": [int(x) for x in st["lattice_rank"].asstr()[()]],
                "stratum": st["stratum"][()],
                "phi_lattice": st["phi_lattice"][()],
            }
    except (OSError, KeyError) as exc:
        raise UserError(f"lattice: cannot read starts file {path}: {exc}") from None
