"""Volume fraction conventions, computed from stored disk centres (starts and minima alike).

Disks of diameter D = 1 (radius 1/2) with centres (x_i, y_i) in a box of width w, periodic in x,
floor at y = 0 (a disk resting on it has y = 1/2). The top surface is the upper envelope
    E(x) = max over the disks with |dx_i(x)| <= 1/2 of  y_i + sqrt(1/4 - dx_i(x)^2),
dx_i the periodic x distance (0 where no disk covers x: never in a settled pack).

* ``h2y``     phi = N pi/4 / (w h),  h = 2 <y>: the supplement's relation E = N m g h / 2 between
              the gravitational energy and the height, and the lattice's phi' (the campaign's
              stored phi). Default.
* ``surface`` phi = N pi/4 / (w h_s),  h_s = (1/w) int_0^w E(x) dx: floor to the mean height of
              the free surface (the container a pack fills, as in an experiment's filling height).
* ``band``    phi = A(0, b) / (w b),  b = min_x E(x) (the lowest point of the top surface),
              A(0, b) the disk area between y = 0 and y = b: the fraction of a horizontal band
              that lies wholly inside the pack (the supplement's "area delimited by two
              horizontal lines", with the lines at the floor and at the surface's lowest point).
"""
from __future__ import annotations

import numpy as np

from .errors import AnalysisError

CONVENTIONS = ("h2y", "band", "surface")
R = 0.5


def _envelope(pos, width, x):
    """E(x) of one configuration on the points x (periodic)."""
    dx = (x[:, None] - pos[None, :, 0] + 0.5 * width) % width - 0.5 * width
    cover = np.abs(dx) <= R
    with np.errstate(invalid="ignore"):
        top = np.where(cover, pos[None, :, 1] + np.sqrt(np.clip(R * R - dx * dx, 0, None)), 0.0)
    return top.max(axis=1)


def _envelope_breakpoints(pos, width):
    """x where the envelope can have a local minimum: ends of every disk's arc and the
    intersections of every pair of upper arcs (exactly, so the minimum is not grid-limited)."""
    xs = [(pos[:, 0] - R) % width, (pos[:, 0] + R) % width]
    n = len(pos)
    i, j = np.triu_indices(n, 1)
    for shift in (-width, 0.0, width):
        x1, y1 = pos[i, 0], pos[i, 1]
        x2, y2 = pos[j, 0] + shift, pos[j, 1]
        d2 = (x2 - x1) ** 2 + (y2 - y1) ** 2
        ok = (d2 > 1e-18) & (d2 <= 4 * R * R)
        if not ok.any():
            continue
        x1, y1, x2, y2, d2 = x1[ok], y1[ok], x2[ok], y2[ok], d2[ok]
        d = np.sqrt(d2)
        a = d / 2.0                       # equal radii: the chord is the perpendicular bisector
        hgt = np.sqrt(np.clip(R * R - a * a, 0, None))
        mx, my = (x1 + x2) / 2, (y1 + y2) / 2
        for sgn in (-1.0, 1.0):
            xs.append((mx + sgn * hgt * (y2 - y1) / d) % width)
    return np.concatenate(xs)


def _envelope_mean(pos, width, brk):
    """(1/w) int_0^w E(x) dx, exactly: between consecutive breakpoints one arc (or the floor) is
    on top, and its integral is closed-form."""
    x = np.unique(np.concatenate([np.mod(brk, width), [0.0, width]]))
    a, b = x[:-1], x[1:]
    keep = b - a > 1e-15
    a, b = a[keep], b[keep]
    mid = 0.5 * (a + b)
    dx = (mid[:, None] - pos[None, :, 0] + 0.5 * width) % width - 0.5 * width
    cover = np.abs(dx) <= R
    with np.errstate(invalid="ignore"):
        top = np.where(cover, pos[None, :, 1] + np.sqrt(np.clip(R * R - dx * dx, 0, None)), -np.inf)
    k = np.argmax(top, axis=1)
    on = np.isfinite(top[np.arange(len(mid)), k])
    u_mid = dx[np.arange(len(mid)), k]
    half = 0.5 * (b - a)
    u0, u1 = np.clip(u_mid - half, -R, R), np.clip(u_mid + half, -R, R)
    prim = lambda u: 0.5 * (u * np.sqrt(np.clip(R * R - u * u, 0, None)) + R * R * np.arcsin(u / R))
    area = np.where(on, pos[k, 1] * (b - a) + prim(u1) - prim(u0), 0.0)
    return float(area.sum() / width)


def _band_area(y, b):
    """Area of disks of radius R centred at heights y lying in 0 <= y' <= b (closed form)."""
    def below(t):    # area of a disk below the line y' = y + t (t relative to the centre)
        t = np.clip(t, -R, R)
        return R * R * np.arccos(-t / R) + t * np.sqrt(R * R - t * t)
    return float(np.sum(below(b - y) - below(0.0 - y)))


def phi_of(pos, width, convention="h2y"):
    """phi of one configuration (n, 2) under `convention`."""
    pos = np.asarray(pos, float)
    n = len(pos)
    if convention == "h2y":
        return n * np.pi * R * R / (width * 2.0 * float(pos[:, 1].mean()))
    if convention not in CONVENTIONS:
        raise AnalysisError(f"unknown phi convention {convention!r} (use {', '.join(CONVENTIONS)})")
    brk = _envelope_breakpoints(pos, width)
    if convention == "surface":
        return n * np.pi * R * R / (width * _envelope_mean(pos, width, brk))
    b = float(_envelope(pos, width, brk).min())
    if b <= 0:
        raise AnalysisError("phi convention 'band': the top surface touches the floor (no pack)")
    return _band_area(pos[:, 1], b) / (width * b)


def phi_many(positions, width, convention="h2y"):
    """phi of every configuration of an (R, n, 2) array."""
    positions = np.asarray(positions, float)
    if convention == "h2y":
        n = positions.shape[1]
        return n * np.pi * R * R / (width * 2.0 * positions[:, :, 1].mean(axis=1))
    return np.array([phi_of(p, width, convention) for p in positions])


def with_convention(store, convention="h2y"):
    """A copy of `store` whose minima (every settled row of every mu) and starts carry the phi of
    `convention`, computed from their stored positions. The lattice histogram Omega_L(phi') stays
    in h2y (it is exact only for that convention: other conventions need every configuration's
    positions, and the store holds only the sampled starts')."""
    import dataclasses
    if convention == "h2y":
        return store
    if convention not in CONVENTIONS:
        raise AnalysisError(f"unknown phi convention {convention!r} (use {', '.join(CONVENTIONS)})")
    results = {}
    for mu, res in store.results.items():
        phi = res.phi.copy()
        ok = res.settled
        if ok.any():
            if res.positions.shape[1] == 0:
                raise AnalysisError("phi conventions other than h2y need the stored positions")
            phi[ok] = phi_many(res.positions[ok], store.width, convention)
        results[mu] = dataclasses.replace(res, phi=phi)
    starts = store.starts
    if starts.positions is not None:
        starts = dataclasses.replace(starts, phi_lattice=phi_many(starts.positions, store.width, convention))
    return dataclasses.replace(store, results=results, starts=starts)
