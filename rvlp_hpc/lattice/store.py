"""Writing lattice starts: the `/lattice` and `/starts` groups of the store format (version 1)."""
from __future__ import annotations

import os
import subprocess

import numpy as np

from rvlp_hpc import __version__
from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice.counting import Histogram
from rvlp_hpc.lattice.model import LatticeModel
from rvlp_hpc.outfiles import replaced_atomically

UNITS = "length D (disk diameter), mass m (disk mass), g = 1, time tau = sqrt(D/g), force mg"
STR = None  # set lazily: h5py string dtype


def _git_revision() -> str:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def write_lattice_group(h5file, histogram: Histogram) -> None:
    """`/lattice`: the exact histogram Ω_L(S) and the model parameters."""
    import h5py
    m = histogram.model
    g = h5file.require_group("lattice")
    for key, val in m.as_dict().items():
        g.attrs[key] = val
    g.attrs["total"] = str(histogram.total)
    g.create_dataset("height_sum", data=np.asarray(histogram.height_sum, dtype=np.int64))
    g.create_dataset("phi", data=histogram.phi.astype(np.float64))
    g.create_dataset("count", data=np.array([float(c) for c in histogram.count], dtype=np.float64))
    g.create_dataset("count_exact", data=np.array([str(c) for c in histogram.count], dtype=object),
                     dtype=h5py.string_dtype())


def write_design_group(h5file, *, seed: int, s_lo, s_hi, n_starts, population) -> None:
    """`/design`: strata of height sums, each sampled uniformly without replacement."""
    import h5py
    g = h5file.require_group("design")
    g.attrs["kind"] = "stratified-height-sum"
    g.attrs["seed"] = int(seed)
    g.attrs["replacement"] = False
    k = len(s_lo)
    g.create_dataset("stratum", data=np.arange(k, dtype=np.int64))
    g.create_dataset("s_lo", data=np.asarray(s_lo, dtype=np.int64))
    g.create_dataset("s_hi", data=np.asarray(s_hi, dtype=np.int64))
    g.create_dataset("n_starts", data=np.asarray(n_starts, dtype=np.int64))
    g.create_dataset("population", data=np.array([float(p) for p in population], dtype=np.float64))
    g.create_dataset("population_exact", data=np.array([str(int(p)) for p in population],
                                                        dtype=object), dtype=h5py.string_dtype())


def write_starts_group(h5file, model: LatticeModel, sites_list, ranks, strata=None) -> None:
    """`/starts`: positions (in D), exact lattice ranks, S and φ' of each start."""
    import h5py
    sites = np.asarray(sites_list, dtype=np.int64).reshape(-1, model.n, 2)
    if len(ranks) != len(sites):
        raise ValueError("one rank per configuration")
    n = len(sites)
    s = sites[:, :, 1].sum(axis=1).astype(np.int64)
    g = h5file.require_group("starts")
    g.create_dataset("start_id", data=np.arange(n, dtype=np.int64))
    g.create_dataset("stratum", data=np.zeros(n, np.int64) if strata is None
                     else np.asarray(strata, dtype=np.int64))
    g.create_dataset("lattice_rank", data=np.array([str(int(r)) for r in ranks], dtype=object),
                     dtype=h5py.string_dtype())
    g.create_dataset("height_sum", data=s)
    g.create_dataset("phi_lattice", data=np.asarray(model.phi(s), dtype=np.float64).reshape(n))
    pos = np.stack([model.positions(c) for c in sites]) if n else np.zeros((0, model.n, 2))
    g.create_dataset("positions", data=pos.astype(np.float64))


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
        f.attrs["format"] = "rvlp-starts"
        f.attrs["format_version"] = 1
        f.attrs["units"] = UNITS
        f.attrs["software_version"] = __version__
        f.attrs["git_revision"] = _git_revision()
        write_lattice_group(f, histogram)
        if design is not None:
            write_design_group(f, **design)
        write_starts_group(f, model, sites_list, ranks, strata)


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
