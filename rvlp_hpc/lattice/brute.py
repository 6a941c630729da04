"""Brute-force enumerator for small N: an independent check of the transfer count.

A genuinely different code path: disks are placed one at a time on explicit sites in increasing
(j, i) order, overlaps are tested with the distance formula, and the stability rules are evaluated
from the definitions (distances to the other disks, no precomputed masks). Only two pruning steps,
both consequences of the rules: a disk's stability is decided once a disk in a higher row is placed
(it depends only on rows at or below its own); and the lowest disk must lie in a floor row.
"""
from __future__ import annotations

import numpy as np

from rvlp_hpc.lattice.model import LatticeModel


def _offsets(delta: int, w: int):
    """The two representatives dx ≡ delta (mod w) closest to zero (for the L/R definition)."""
    d = delta % w
    return (d, d - w)


def _overlap(a, b, model: LatticeModel) -> bool:
    k, w = model.resolution, model.columns
    dx = (a[0] - b[0]) % w
    dx = min(dx, w - dx)
    dy = a[1] - b[1]
    return dx * dx + dy * dy < k * k


def _is_support(disk, other, model: LatticeModel, side: int) -> bool:
    """Is `other` on an L (side = -1) or R (side = +1) site of `disk`?"""
    k, w = model.resolution, model.columns
    dy = other[1] - disk[1]
    if dy >= 0:
        return False
    for dx in _offsets(other[0] - disk[0], w):
        if dx * side > 0 and k * k <= dx * dx + dy * dy < (k + model.tau) ** 2:
            return True
    return False


def disk_stable(config, idx: int, model: LatticeModel) -> bool:
    """Stability of disk `idx` of `config` (a list of (i, j)) by the three rules."""
    k, w = model.resolution, model.columns
    me = config[idx]
    if me[1] < model.floor_rows:
        return True

    def has(disk, side):
        return any(_is_support(disk, o, model, side) for o in config if o is not disk)

    has_l, has_r = has(me, -1), has(me, +1)
    if has_l and has_r:
        return True
    for other in config:
        if other[1] != me[1] or other is me:
            continue
        # me = A, other = B at i + K: A needs L, B needs R; me = B, other = A at i - K: the mirror.
        if (other[0] - me[0]) % w == k % w and has_l and has(other, +1):
            return True
        if (me[0] - other[0]) % w == k % w and has_r and has(other, -1):
            return True
    return False


def is_stable(config, model: LatticeModel) -> bool:
    """All rules for a whole configuration (list of (i, j))."""
    config = [tuple(int(v) for v in s) for s in config]
    if len(set(config)) != len(config):
        return False
    for a in range(len(config)):
        for b in range(a + 1, len(config)):
            if _overlap(config[a], config[b], model):
                return False
    return all(disk_stable(config, i, model) for i in range(len(config)))


def enumerate_stable(model: LatticeModel):
    """Yield every stable configuration as a sorted list of (i, j) sites. Small n only."""
    n, k, w = model.n, model.resolution, model.columns
    config: list[tuple[int, int]] = []

    def row_final_ok(row):
        return all(disk_stable(config, i, model) for i, s in enumerate(config) if s[1] == row)

    def place(start_j, start_i):
        if len(config) == n:
            if row_final_ok(config[-1][1]) and is_stable(config, model):
                yield list(config)
            return
        top = config[-1][1] if config else None
        j_max = model.floor_rows - 1 if top is None else top + k
        for j in range(start_j, j_max + 1):
            if top is not None and j > top and not row_final_ok(top):
                return   # the disks of row `top` are final and one of them is unstable
            for i in range(start_i if j == start_j else 0, w):
                site = (i, j)
                if any(_overlap(site, o, model) for o in config):
                    continue
                config.append(site)
                yield from place(j, i + 1)
                config.pop()

    yield from place(0, 0)


def brute_histogram(model: LatticeModel) -> dict[int, int]:
    """{S: count} by explicit enumeration."""
    hist: dict[int, int] = {}
    for config in enumerate_stable(model):
        s = sum(j for _i, j in config)
        hist[s] = hist.get(s, 0) + 1
    return hist


def brute_configurations(model: LatticeModel) -> list[np.ndarray]:
    return [np.array(c, dtype=np.int64) for c in enumerate_stable(model)]
