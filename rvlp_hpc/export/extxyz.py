"""Extended XYZ (OVITO, ``ase.io.read``) and the contact network as a companion text file.

The disks become unit spheres in the plane z = 0.  Numbers are written with ``repr`` so that a
reader gets back exactly the stored floats.  The cell is ``width`` x (top of the highest disk) x 1
with pbc "T F F": periodic in x only, the floor is the cell's lower face y = 0 (``floor_y``).
"""
from __future__ import annotations

import os

import numpy as np

from rvlp_hpc.export.sources import Configuration, contact_network, coordination

UNITS = "length D, mass m, g = 1, time tau = sqrt(D/g), force mg"


def contacts_path(xyz_path: str) -> str:
    stem, _ = os.path.splitext(xyz_path)
    return stem + ".contacts.txt"


def _q(text: str) -> str:
    return '"' + str(text).replace('"', "'") + '"'


def extxyz_texts(config: Configuration, path: str) -> dict:
    """{path: the extxyz frame, contacts_path(path): the contact network}."""
    contacts, network = contact_network(config)
    z = coordination(config, contacts)
    pos = config.positions
    n = config.n
    top = float(np.max(pos[:, 1])) + 0.5
    props = ["species:S:1", "pos:R:3", "radius:R:1"]
    cols = [np.full(n, "X"), pos[:, 0], pos[:, 1], np.zeros(n), np.full(n, 0.5)]
    if config.velocities is not None:
        props.append("velo:R:3")
        cols += [config.velocities[:, 0], config.velocities[:, 1], np.zeros(n)]
    if config.omegas is not None:
        props.append("omega:R:1")
        cols.append(config.omegas)
    if config.angles is not None:
        props.append("angle:R:1")
        cols.append(config.angles)
    props.append("coordination:I:1")
    cols.append(z)
    info = {
        "Lattice": _q(f"{config.width!r} 0.0 0.0 0.0 {top!r} 0.0 0.0 0.0 1.0"),
        "Properties": ":".join(props),
        "pbc": _q("T F F"),
        "floor_y": "0.0",
        "width": repr(float(config.width)),
        "phi": repr(float(config.phi)),
        "kind": _q(config.kind),
        "source": _q(config.source),
        "mu": repr(float(config.model.mu)),
        "n_contacts": str(len(contacts)),
        "contacts_file": _q(os.path.basename(contacts_path(path))),
        "units": _q(UNITS),
    }
    lines = [str(n), " ".join(f"{k}={v}" for k, v in info.items())]
    for k in range(n):
        row = []
        for c in cols:
            v = c[k]
            row.append(v if isinstance(v, str) else (str(int(v)) if c is z else repr(float(v))))
        lines.append(" ".join(row))
    head = [f"# rvlp-hpc contact network of {config.source} (companion of {os.path.basename(path)})",
            f"# network: {network}",
            "# columns: i j fn ft nx ny -- 0-based disk indices in the order of the xyz file, j = -1 is the "
            "floor; fn, ft in mg (ft signed along t = z x n), n the unit normal from j to i; nan = unknown"]
    rows = [f"{int(i)} {int(j)} {float(fn)!r} {float(ft)!r} {float(nx)!r} {float(ny)!r}"
            for i, j, fn, ft, (nx, ny) in zip(contacts.i, contacts.j, contacts.fn, contacts.ft,
                                               np.asarray(contacts.normal).reshape(-1, 2))]
    return {path: "\n".join(lines) + "\n", contacts_path(path): "\n".join(head + rows) + "\n"}
