"""Reading lattice starts (the ``/starts`` group of the store format) and writing ``minimum.h5``.

minimum.h5 (format "rvlp-dem-minimum", version 1), R results of N disks, C contacts in total:

  root attrs   format, format_version, units, width, n, mu, every ContactModel and SettleParams
               field, moment_of_inertia, source (the starts file)
  start_id     int64 [R]         index into the starts file's /starts/positions
  status       int8  [R]         0 settled, 1 step_limit, 2 unstable (attr status_names)
  message      str   [R]         why a run is unstable ("" otherwise)
  phi, steps, sim_time, wall_time, mu_min, coordination, max_force_residual,
  max_torque_residual, sliding_fraction, rattlers            [R]
  positions    float64 [R, N, 2] final centres (x wrapped into [0, width))
  angles       float64 [R, N]
  start_positions float64 [R, N, 2]
  contact_offset int64 [R + 1]   contacts of row r are [contact_offset[r], contact_offset[r+1])
  contact_i, contact_j int64 [C] (j = -1: the floor)
  contact_fn, contact_ft float64 [C]; contact_normal float64 [C, 2] (from j to i)
"""
from __future__ import annotations

import os

import numpy as np

from rvlp_hpc import storeformat as fmt
from rvlp_hpc.dem.model import MOMENT_OF_INERTIA, ContactModel, SettleParams
from rvlp_hpc.dem.sediment import STATUS_NAMES, Contacts, SettleResult
from rvlp_hpc.errors import UserError
from rvlp_hpc.outfiles import replaced_atomically

FORMAT = fmt.MINIMUM
SCALARS = ("phi", "steps", "sim_time", "wall_time", "mu_min", "coordination", "max_force_residual",
           "max_torque_residual", "sliding_fraction", "rattlers", "instant_force_residual",
           "instant_torque_residual")


def _h5():
    import h5py
    return h5py



def _open_for_reading(path: str, missing: str):
    """Open an HDF5 file read-only, or raise a one-line UserError (`missing` if it is absent)."""
    h5py = _h5()
    if not os.path.exists(path):
        raise UserError(missing)
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise UserError(f"{path} is not a readable HDF5 file ({exc.__class__.__name__})") from None

def read_starts(path: str):
    """(positions [S, N, 2], width or None, start_id [S]) from a file with a /starts group."""
    with _open_for_reading(path, f"starts file {path} does not exist") as f:
        if "starts" not in f or "positions" not in f["starts"]:
            raise UserError(f"{path} has no /starts/positions dataset (see docs/store-format.md)")
        ds = f["starts/positions"]
        if ds.ndim != 3 or ds.shape[2] != 2 or ds.shape[1] < 1:
            raise UserError(f"{path}: /starts/positions must have shape [S, N, 2], got {list(ds.shape)}")
        try:
            pos = np.asarray(ds[...], dtype=np.float64)
        except (OSError, TypeError, ValueError) as exc:
            raise UserError(f"{path}: cannot read /starts/positions ({exc})") from None
        if not np.all(np.isfinite(pos)):
            raise UserError(f"{path}: /starts/positions contains NaN or inf")
        width = None
        if "lattice" in f:
            attrs = f["lattice"].attrs
            if "n" in attrs and int(attrs["n"]) != pos.shape[1]:
                raise UserError(f"{path}: /lattice says n = {int(attrs['n'])} disks but /starts/positions "
                                f"has N = {pos.shape[1]}")
            if "width" in attrs:
                width = float(attrs["width"])
        ids = np.arange(pos.shape[0])
        if "start_id" in f["starts"]:
            ids = np.asarray(f["starts/start_id"][...], dtype=np.int64)
            if ids.shape != (pos.shape[0],):
                raise UserError(f"{path}: /starts/start_id has {ids.shape} entries for {pos.shape[0]} starts")
    return pos, width, ids


def write_minima(path: str, results: list[SettleResult], start_ids, starts, model: ContactModel,
                 params: SettleParams, width: float, *, source: str = "", overwrite: bool = False) -> None:
    h5py = _h5()
    if os.path.exists(path) and not overwrite:
        raise UserError(f"{path} exists; refusing to overwrite it (pass --overwrite)")
    n = results[0].positions.shape[0]
    with replaced_atomically(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update(fmt.root_attrs(FORMAT, width=width, n=n, moment_of_inertia=MOMENT_OF_INERTIA,
                                      source=source))
        f.attrs.update(model.as_attrs())
        f.attrs.update(params.as_attrs())
        f["start_id"] = np.asarray(start_ids, np.int64)
        st = f.create_dataset("status", data=np.array([r.status_code for r in results], np.int8))
        st.attrs["status_names"] = ",".join(STATUS_NAMES)
        f["message"] = np.array([r.message for r in results], dtype=h5py.string_dtype())
        for k in SCALARS:
            f[k] = np.array([getattr(r, k) for r in results])
        f["positions"] = np.stack([r.positions for r in results])
        f["angles"] = np.stack([r.angles for r in results])
        f["start_positions"] = np.asarray(starts, np.float64)
        off = np.concatenate([[0], np.cumsum([len(r.contacts) for r in results])]).astype(np.int64)
        f["contact_offset"] = off
        cat = (lambda name: np.concatenate([getattr(r.contacts, name) for r in results]))
        f["contact_i"] = cat("i").astype(np.int64)
        f["contact_j"] = cat("j").astype(np.int64)
        f["contact_fn"] = cat("fn")
        f["contact_ft"] = cat("ft")
        f["contact_normal"] = np.concatenate([r.contacts.normal.reshape(-1, 2) for r in results])


def read_minima(path: str) -> dict:
    """Everything in a minimum.h5 as numpy arrays (plus 'attrs')."""
    with _open_for_reading(path, f"{path} does not exist") as f:
        if f.attrs.get("format") != FORMAT:
            raise UserError(f"{path} is not an rvlp-dem-minimum file (format attribute missing or wrong)")
        need = ("start_id", "status", "positions", "start_positions", "contact_offset", "contact_i",
                "contact_j", "contact_fn", "contact_ft", "contact_normal", "phi")
        missing = [k for k in need if k not in f]
        if missing:
            raise UserError(f"{path} is missing datasets: {', '.join(missing)}")
        try:
            out = {k: f[k][...] for k in f.keys()}
        except (OSError, KeyError) as exc:
            raise UserError(f"{path} is truncated or damaged ({exc})") from None
        out["attrs"] = dict(f.attrs)
    r = out["positions"].shape[0]
    if out["contact_offset"].shape != (r + 1,) or out["contact_offset"][-1] != out["contact_i"].shape[0]:
        raise UserError(f"{path}: contact_offset does not match the contact arrays")
    return out


def contacts_of(data: dict, row: int) -> Contacts:
    a, b = data["contact_offset"][row], data["contact_offset"][row + 1]
    return Contacts(data["contact_i"][a:b], data["contact_j"][a:b], data["contact_fn"][a:b],
                    data["contact_ft"][a:b], data["contact_normal"][a:b])
