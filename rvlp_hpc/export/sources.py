"""Configuration sources of `rvlp export`, read through the existing readers.

Every source becomes one :class:`Configuration`: a lattice start (a starts file, or the `/starts`
of a campaign store), a campaign minimum (`/results/mu_<mu>` of a store, by start_id), a row of a
`minimum.h5` (or the start that row was settled from), a grown pack or one of its relaxations.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from rvlp_hpc.dem.model import ContactModel, SettleParams
from rvlp_hpc.dem.sediment import Contacts, phi_of
from rvlp_hpc.errors import UserError


@dataclass(frozen=True)
class Configuration:
    """One configuration of unit disks (D = 1, m = 1) in a box periodic in x with a floor at y = 0."""

    positions: np.ndarray               # (n, 2) centres in D, x in [0, width)
    width: float                        # D
    kind: str                           # "lattice start", "DEM minimum", "grown pack", "relaxed pack"
    source: str                         # where it came from, for the file headers
    model: ContactModel                 # the contact model of the source (or the user's --mu)
    params: SettleParams
    angles: np.ndarray | None = None    # rotation angles, where the source stores them
    velocities: np.ndarray | None = None    # (n, 2): known only for starts (at rest)
    omegas: np.ndarray | None = None
    contacts: Contacts | None = None    # stored contact network with forces (j = -1: floor)
    contact_tol: float = 0.0            # D; the geometric contact criterion when none is stored
    start_id: int = -1

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    @property
    def phi(self) -> float:
        return phi_of(self.positions, self.width)


def contact_normals(positions, width: float, i, j) -> np.ndarray:
    """(c, 2) unit normals from j to i (minimum image in x); (0, 1) for the floor (j = -1)."""
    pos = np.asarray(positions, float)
    i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
    d = pos[i] - pos[np.maximum(j, 0)]
    d[:, 0] -= width * np.round(d[:, 0] / width)
    d[j < 0] = (0.0, 1.0)
    return d / np.hypot(d[:, 0], d[:, 1])[:, None]


def geometric_contacts(positions, width: float, tol: float) -> Contacts:
    """Pairs closer than D + tol (minimum image in x) and disks within 1/2 D + tol of the floor,
    with unknown forces (NaN): the network of a source that stores no contacts."""
    from rvlp_hpc.dem import kernels as K
    pos = np.asarray(positions, float)
    x, y = np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1])
    pi, pj = K.build_list(x, y, float(width), float(tol), pos.shape[0] > 64)
    dx = x[pi] - x[pj]
    dx -= width * np.round(dx / width)
    keep = np.hypot(dx, y[pi] - y[pj]) < 1.0 + tol
    floor = np.flatnonzero(y < 0.5 + tol)
    i = np.concatenate([pi[keep], floor]).astype(np.int64)
    j = np.concatenate([pj[keep], np.full(floor.size, -1)]).astype(np.int64)
    nan = np.full(i.size, np.nan)
    return Contacts(i, j, nan, nan.copy(), contact_normals(pos, width, i, j))


def contact_network(config: Configuration) -> tuple[Contacts, str]:
    """(contacts, "stored" | "geometric ...") of a configuration."""
    if config.contacts is not None:
        return config.contacts, "stored by the simulation (forces in mg)"
    return (geometric_contacts(config.positions, config.width, config.contact_tol),
            f"geometric: centre distance < D + {config.contact_tol:g} D, floor at y < 0.5 + "
            f"{config.contact_tol:g} D (forces unknown)")


def coordination(config: Configuration, contacts: Contacts) -> np.ndarray:
    """Contacts per disk, the floor counted (as `SettleResult.contact_numbers`)."""
    n = config.n
    return (np.bincount(contacts.i, minlength=n) + np.bincount(contacts.j[contacts.j >= 0], minlength=n)
            ).astype(np.int64)


def _attrs_model(attrs, mu: float) -> tuple[ContactModel, SettleParams]:
    """The ContactModel and SettleParams recorded in a file's attributes (others at defaults)."""
    from dataclasses import fields

    def pick(cls, skip=()):
        out = {}
        for f in fields(cls):
            if f.name in attrs and f.name not in skip:
                v = attrs[f.name]
                out[f.name] = v.decode() if isinstance(v, bytes) else (v.item() if hasattr(v, "item") else v)
        return out

    # a file written before ContactModel.history existed was made with the projected history
    contact = {"history": "project", **pick(ContactModel, skip=("mu",))}
    return ContactModel(mu=float(mu), **contact), SettleParams(**pick(SettleParams))


def _lattice_tol(attrs) -> float:
    """The lattice model's contact tolerance in D: tau / K (disks within (K + tau) sites touch)."""
    try:
        return float(attrs["tau"]) / float(attrs["resolution"])
    except KeyError:
        return 0.0


def _wrap(pos, width):
    pos = np.array(pos, float)
    pos[:, 0] = np.mod(pos[:, 0], width)
    pos[pos[:, 0] >= width, 0] = 0.0
    return pos


def _at_rest(n):
    return np.zeros((n, 2)), np.zeros(n)


def _not_for(kind: str, **given):
    bad = [name for name, value in given.items() if value is not None and value is not False]
    if bad:
        flag = "--" + bad[0].replace("_", "-")
        raise UserError(f"{flag} does not apply to {kind}")


def _h5_format(path: str):
    """(open h5py file, format attr) or a UserError."""
    import h5py
    if not os.path.exists(path):
        raise UserError(f"{path} does not exist")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise UserError(f"{path} is not a readable HDF5 file ({exc.__class__.__name__})") from None
    fmt = f.attrs.get("format", "")
    return f, (fmt.decode() if isinstance(fmt, bytes) else str(fmt))


def read_configuration(path, *, index=None, row=None, start_id=None, mu=None, start=False) -> Configuration:
    """The configuration selected in ``path`` (docs/export.md lists which flag selects what):

    * starts file (``/starts``): ``index`` (default 0); ``mu`` is the friction of the deck
    * campaign store (``store.h5`` or its RUN_DIR): ``start_id`` and ``mu`` -> that minimum;
      ``start_id`` with ``start=True`` -> the lattice start (``mu`` then sets the deck's friction)
    * ``minimum.h5``: ``row`` (default 0); ``start=True`` -> the start that row was settled from
    * pack file: the grown pack, or ``mu`` -> its relaxation ``/relaxed/mu_<mu>``
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, "store.h5")
    f, fmt = _h5_format(path)
    with f:
        is_store = fmt == "rvlp-store"
        has_starts = "starts" in f
    if fmt == "rvlp-dem-minimum":
        _not_for("a minimum.h5 file", index=index, start_id=start_id, mu=mu)
        return _from_minimum(path, 0 if row is None else row, start)
    if fmt == "rvlp-pack":
        _not_for("a pack file", index=index, row=row, start_id=start_id, start=start)
        return _from_pack(path, mu)
    if is_store:
        _not_for("a campaign store", index=index, row=row)
        return _from_store(path, start_id, mu, start)
    if has_starts:
        _not_for("a starts file", row=row, start_id=start_id, start=start)
        return _from_starts(path, 0 if index is None else index, mu)
    raise UserError(f"{path} is neither a starts file, a campaign store, a minimum.h5 nor a pack file "
                    f"(format attribute {fmt!r})")


def _from_starts(path, index, mu) -> Configuration:
    import h5py
    from rvlp_hpc.dem.io import read_starts
    pos, width, ids = read_starts(path)
    if not 0 <= index < pos.shape[0]:
        raise UserError(f"--index {index} out of range: {path} has {pos.shape[0]} starts (0..{pos.shape[0] - 1})")
    with h5py.File(path, "r") as f:
        tol = _lattice_tol(f["lattice"].attrs) if "lattice" in f else 0.0
    width = width or 4.0
    v, w = _at_rest(pos.shape[1])
    return Configuration(positions=_wrap(pos[index], width), width=width, kind="lattice start",
                         source=f"{os.path.basename(path)} /starts index {index} (start_id {int(ids[index])})",
                         model=ContactModel(mu=0.5 if mu is None else mu), params=SettleParams(),
                         velocities=v, omegas=w, contact_tol=tol, start_id=int(ids[index]))


def _from_store(path, start_id, mu, start) -> Configuration:
    import h5py
    from rvlp_hpc.storeformat import mu_group
    if start_id is None:
        raise UserError("a campaign store needs --start-id (and --mu for a minimum, or --start for the start)")
    if mu is None and not start:
        raise UserError("give --mu for the minimum of this start, or --start for the lattice start itself")
    try:
        with h5py.File(path, "r") as f:
            for group in ("lattice", "starts", "dem"):
                if group not in f:
                    raise UserError(f"{path} has no /{group} group (truncated or not a complete store)")
            width = float(f["lattice"].attrs["width"])
            ids = np.asarray(f["starts/start_id"][...])
            hit = np.flatnonzero(ids == start_id)
            if hit.size != 1:
                raise UserError(f"{path}: no start with start_id {start_id} ({ids.size} starts, ids 0..{ids.size - 1})")
            model, params = _attrs_model(f["dem"].attrs, 0.5 if mu is None else mu)
            if start:
                v, w = _at_rest(f["starts/positions"].shape[1])
                return Configuration(positions=_wrap(f["starts/positions"][int(hit[0])], width), width=width,
                                     kind="lattice start", source=f"{path} /starts start_id {start_id}",
                                     model=model, params=params, velocities=v, omegas=w,
                                     contact_tol=_lattice_tol(f["lattice"].attrs), start_id=start_id)
            name = mu_group(mu)
            if "results" not in f or name not in f["results"]:
                have = sorted(f["results"].keys()) if "results" in f else []
                raise UserError(f"{path} has no group /results/{name} (it has: {', '.join(have) or 'none'})")
            g = f["results"][name]
            rows = np.flatnonzero(np.asarray(g["start_id"][...]) == start_id)
            if rows.size == 0:
                raise UserError(f"{path}: start_id {start_id} has no result at mu = {mu:g} (yet)")
            if rows.size > 1:
                raise UserError(f"{path}: start_id {start_id} appears {rows.size} times in /results/{name} (corrupt store)")
            r = int(rows[0])
            status = int(g["status"][r])
            pos = _wrap(g["positions"][r], width)
            angles = np.asarray(g["angles"][r], float)
    except (OSError, KeyError) as exc:
        raise UserError(f"{path} is truncated or damaged ({exc.__class__.__name__}: {exc})") from None
    state = ("settled", "step_limit", "unstable")[status] if 0 <= status < 3 else f"status {status}"
    return Configuration(positions=pos, width=width, kind="DEM minimum" if status == 0 else f"DEM end state ({state})",
                         source=f"{path} /results/{name} start_id {start_id}", model=model, params=params,
                         angles=angles, start_id=start_id)


def _from_minimum(path, row, start) -> Configuration:
    from rvlp_hpc.dem.io import contacts_of, read_minima
    data = read_minima(path)
    r = data["positions"].shape[0]
    if not 0 <= row < r:
        raise UserError(f"--row {row} out of range: {path} has {r} result(s) (0..{r - 1})")
    attrs = data["attrs"]
    width = float(attrs["width"])
    model, params = _attrs_model(attrs, float(attrs["mu"]))
    sid = int(data["start_id"][row])
    if start:
        v, w = _at_rest(data["positions"].shape[1])
        return Configuration(positions=_wrap(data["start_positions"][row], width), width=width,
                             kind="lattice start", source=f"{path} row {row}: the start (start_id {sid})",
                             model=model, params=params, velocities=v, omegas=w, contact_tol=0.0, start_id=sid)
    status = ("settled", "step_limit", "unstable")[int(data["status"][row])]
    return Configuration(positions=_wrap(data["positions"][row], width), width=width,
                         kind="DEM minimum" if status == "settled" else f"DEM end state ({status})",
                         source=f"{path} row {row} (start_id {sid})", model=model, params=params,
                         angles=np.asarray(data["angles"][row], float) if "angles" in data else None,
                         contacts=contacts_of(data, row), start_id=sid)


def _from_pack(path, mu) -> Configuration:
    from rvlp_hpc.growth.relax import DEFAULT_GAMMA_T
    from rvlp_hpc.growth.store import read_pack, read_relaxed
    pack, attrs = read_pack(path)
    width = float(pack.width)
    if mu is None:
        # the growth places disks exactly in contact: round-off decides, hence a tolerance
        return Configuration(positions=_wrap(pack.positions, width), width=width, kind="grown pack",
                             source=f"{path} /grown", model=ContactModel(mu=0.5, gamma_t=DEFAULT_GAMMA_T),
                             params=SettleParams(), contact_tol=1e-6)
    rel = read_relaxed(path, mu)
    pos = _wrap(rel["positions"], width)
    contacts = Contacts(rel["contacts_i"], rel["contacts_j"], rel["contacts_fn"], rel["contacts_ft"],
                        contact_normals(pos, width, rel["contacts_i"], rel["contacts_j"]))
    return Configuration(positions=pos, width=width, kind="relaxed pack",
                         source=f"{path} {rel['group']} (status {rel['status']})",
                         model=ContactModel(mu=float(mu), gamma_t=DEFAULT_GAMMA_T), params=SettleParams(),
                         angles=rel["angles"], contacts=contacts)


def check_finite(config: Configuration) -> None:
    if not np.all(np.isfinite(config.positions)) or not math.isfinite(config.width):
        raise UserError(f"{config.source}: positions are not finite (an unstable run?)")
