"""The pack file (format "rvlp-pack", version 1; layout in docs/growth.md).

    /            attrs: format, format_version, units, software_version, params (every
                 GrowthParams field as an attribute), band_floor_margin, band_top_margin
    /grown       positions [N,2], kind int8 [N], supports int64 [N,2], mu_required [N];
                 attrs: n, width, phi_band, band_lo, band_hi, phi_h, bridge_fraction, wall_time, stats
    /relaxed/mu_<repr(mu)>   positions [N,2], angles [N], contacts_i/j/fn/ft [C];
                 attrs: mu, status, phi_before, phi_after, delta_phi, mu_min, band_lo, band_hi, ...
Readers check the format and refuse other or truncated files with a UserError.
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np

from rvlp_hpc import storeformat as fmt
from rvlp_hpc.errors import UserError
from rvlp_hpc.outfiles import replaced_atomically
from rvlp_hpc.growth.pack import Pack
from rvlp_hpc.growth.params import GrowthParams

FORMAT, FORMAT_VERSION = fmt.PACK, fmt.FORMAT_VERSION


def _h5py():
    import h5py
    return h5py


def write_pack(path, pack: Pack, band_lo: float, band_hi: float, phi_band: float, *, band=None,
               overwrite: bool = False) -> None:
    h5py = _h5py()
    if os.path.exists(path) and not overwrite:
        raise UserError(f"{path} exists; refusing to overwrite it (pass --force to replace it)")
    with replaced_atomically(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update(fmt.root_attrs(FORMAT))
        for k, v in pack.params.as_attrs().items():
            f.attrs[f"param_{k}"] = v
        if band is not None:
            f.attrs["band_floor_margin"] = band.floor_margin
            f.attrs["band_top_margin"] = band.top_margin
        g = f.create_group("grown")
        g.create_dataset("positions", data=pack.positions)
        g.create_dataset("kind", data=pack.kind.astype(np.int8))
        g["kind"].attrs["names"] = "0 first disk, 1 n=1 move, 2 bridge alpha, 3 bridge beta"
        g.create_dataset("supports", data=pack.supports)
        g["supports"].attrs["meaning"] = "ids of the disks a disk was placed against; -1 floor, -2 none"
        g.create_dataset("mu_required", data=pack.mu_required)
        g.attrs.update(n=pack.n, width=pack.width, phi_band=phi_band, band_lo=band_lo,
                       band_hi=band_hi, phi_h=fmt.phi_h2y(pack.positions, pack.width),
                       bridge_fraction=pack.bridge_fraction, wall_time=pack.wall_time)
        for k, v in pack.stats.items():
            g.attrs[f"stat_{k}"] = v


def read_pack(path):
    """Returns (Pack, dict of /grown attrs).  UserError if the file is not a complete pack file."""
    h5py = _h5py()
    if not os.path.exists(path):
        raise UserError(f"{path}: no such pack file")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise UserError(f"{path} is not an rvlp pack file (format attribute {f.attrs.get('format')!r})")
            if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
                raise UserError(f"{path}: unsupported pack format version {f.attrs.get('format_version')!r}")
            if "grown" not in f or "positions" not in f["grown"]:
                raise UserError(f"{path}: no /grown/positions (truncated or incomplete pack file)")
            g = f["grown"]
            kw = {k[6:]: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items() if k.startswith("param_")}
            kw.setdefault("repair_front", False)    # a pack written before the front repair existed
            params = GrowthParams(**kw)
            pos = np.asarray(g["positions"][...], float)
            n = pos.shape[0]
            if pos.ndim != 2 or pos.shape[1] != 2 or n != int(g.attrs["n"]):
                raise UserError(f"{path}: /grown/positions has shape {pos.shape}, expected ({g.attrs['n']}, 2)")
            if not np.all(np.isfinite(pos)):
                raise UserError(f"{path}: /grown/positions contains non-finite values")
            pack = Pack(params=params, positions=pos, kind=np.asarray(g["kind"][...]),
                        supports=np.asarray(g["supports"][...]),
                        mu_required=np.asarray(g["mu_required"][...]),
                        stats={k[5:]: int(v) for k, v in g.attrs.items() if k.startswith("stat_")},
                        wall_time=float(g.attrs["wall_time"]))
            attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()}
            for k in ("band_floor_margin", "band_top_margin"):
                if k in f.attrs:
                    attrs[k] = float(f.attrs[k])
    except (OSError, KeyError) as exc:
        raise UserError(f"{path}: cannot read the pack file ({exc.__class__.__name__}: {exc})") from None
    return pack, attrs


def relaxed_group_name(mu: float) -> str:
    return f"mu_{float(mu)!r}"


def check_relaxed_free(path, mu: float, *, overwrite: bool = False) -> None:
    """Refuse early (before a long DEM run) if the result for this mu is already stored."""
    h5py = _h5py()
    name = relaxed_group_name(mu)
    with h5py.File(path, "r") as f:
        if not overwrite and "relaxed" in f and name in f["relaxed"]:
            raise UserError(f"{path} already holds /relaxed/{name}; refusing to overwrite it (pass --force)")


def write_relaxed(path, result, *, overwrite: bool = False) -> str:
    h5py = _h5py()
    name = relaxed_group_name(result.mu)
    with h5py.File(path, "a") as f:
        rg = f.require_group("relaxed")
        if name in rg:
            if not overwrite:
                raise UserError(f"{path} already holds /relaxed/{name}; refusing to overwrite it (pass --force)")
            del rg[name]
        g = rg.create_group(name)
        g.create_dataset("positions", data=result.positions)
        g.create_dataset("angles", data=result.angles)
        for k in ("i", "j", "fn", "ft"):
            g.create_dataset(f"contacts_{k}", data=getattr(result, f"contacts_{k}"))
        g.attrs.update(mu=result.mu, status=result.status, phi_before=result.phi_before,
                       phi_after=result.phi_after, delta_phi=result.delta_phi, mu_min=result.mu_min,
                       band_lo=result.band[0], band_hi=result.band[1],
                       max_displacement=result.max_displacement,
                       mean_displacement=result.mean_displacement,
                       moved_fraction=result.moved_fraction, coordination=result.coordination,
                       steps=result.steps, sim_time=result.sim_time, wall_time=result.wall_time,
                       scene=result.scene, message=result.message,
                       bridges_intact=result.bridges_intact, preload_mu=result.preload_mu,
                       preload_residual=result.preload_residual)
    return f"/relaxed/{name}"


def read_relaxed(path, mu: float) -> dict:
    """The relaxation /relaxed/mu_<mu> of a pack file as arrays (positions, angles, contacts_*)
    plus its attributes and 'group'.  UserError if it is missing or truncated."""
    h5py = _h5py()
    name = relaxed_group_name(mu)
    try:
        with h5py.File(path, "r") as f:
            if "relaxed" not in f or name not in f["relaxed"]:
                have = sorted(f["relaxed"].keys()) if "relaxed" in f else []
                raise UserError(f"{path} has no /relaxed/{name} (it has: {', '.join(have) or 'none'}; "
                                f"run `rvlp grow --relax {path} --mu {float(mu):g}`)")
            g = f["relaxed"][name]
            out = {k: np.asarray(g[k][...]) for k in ("positions", "angles", "contacts_i", "contacts_j",
                                                      "contacts_fn", "contacts_ft")}
            out.update({k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()})
    except (OSError, KeyError) as exc:
        raise UserError(f"{path}: cannot read /relaxed/{name} ({exc.__class__.__name__}: {exc})") from None
    out["group"] = f"/relaxed/{name}"
    return out


def read_relaxed_attrs(path, mu: float):
    """The attrs of /relaxed/mu_<mu>, or None if that relaxation is not stored."""
    h5py = _h5py()
    with h5py.File(path, "r") as f:
        name = relaxed_group_name(mu)
        if "relaxed" not in f or name not in f["relaxed"]:
            return None
        return {k: (v.item() if hasattr(v, "item") else v) for k, v in f["relaxed"][name].attrs.items()}


def write_certificate(path, cert) -> str:
    """/certificate/mu_<repr(mu)>: the certificate's fields as attrs (replaced if present: it is
    recomputed from the stored pack, nothing measured is lost)."""
    h5py = _h5py()
    name = relaxed_group_name(cert.mu)
    with h5py.File(path, "a") as f:
        cg = f.require_group("certificate")
        if name in cg:
            del cg[name]
        g = cg.create_group(name)
        for k, v in dataclasses.asdict(cert).items():
            g.attrs[k] = np.asarray(v, np.int64) if k == "unbalanced" else v
        g.attrs["stays_put"] = cert.stays_put
        g.attrs["certified"] = cert.certified
    return f"/certificate/{name}"
