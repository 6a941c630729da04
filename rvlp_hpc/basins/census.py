"""Exact basin facts where every configuration is known: the same-minimum test and the connected
components of the basins under the walk's single-disk moves."""
from __future__ import annotations

import numpy as np

from rvlp_hpc.basins.walk import Moves
from rvlp_hpc.errors import UserError


def same_minimum(a, b, width: float, delta: float = 0.2) -> bool:
    """Periodic Hausdorff distance < delta: every disk of a has one of b closer than delta and
    vice versa (the analysis' dedup criterion, docs/analysis.md; the simulation may not import
    rvlp_analysis, so the definition is restated here and tested against it)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    dx = np.abs(a[:, None, 0] - b[None, :, 0]) % width
    dx = np.minimum(dx, width - dx)
    close = dx * dx + (a[:, None, 1] - b[None, :, 1]) ** 2 < delta * delta
    return bool(close.any(axis=1).all() and close.any(axis=0).all())


def _keys(codes: np.ndarray) -> np.ndarray:
    """A 64-bit hash of each row of sorted site codes (matches are verified exactly)."""
    mult = np.random.default_rng(12345).integers(1, 2**63, codes.shape[-1], dtype=np.uint64) | np.uint64(1)
    with np.errstate(over="ignore"):
        return (codes.astype(np.uint64) * mult).sum(axis=-1, dtype=np.uint64)


def basin_components(sites, labels, sampler, moves: str = "mixed", reach: int = 1) -> np.ndarray:
    """Component index per configuration of a census: configurations `sites[r]` (r = lattice rank,
    every stable configuration present) joined when one single-disk move (`Moves(kind, reach)`)
    maps one to the other and both have the same `labels`. Components never cross basins.
    A neighbour is in S iff it is one of the census configurations (looked up by its site codes)."""
    sites = np.asarray(sites, np.int64)
    labels = np.asarray(labels)
    total = len(sites)
    if total != sampler.total or len(labels) != total:
        raise UserError(f"basins: a census needs all {sampler.total} configurations, got {total}")
    columns = sampler.model.columns
    codes = sites[:, :, 1] * columns + sites[:, :, 0]             # sorted rows: sites sorted by (j, i)
    keys = _keys(codes)
    order = np.argsort(keys)
    sorted_keys = keys[order]
    parent = np.arange(total)

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    mv = Moves(sampler.model, moves, reach)
    n = sites.shape[1]
    for r in range(total):
        x = sites[r]
        rows = []
        for disk in range(n):
            t = mv.targets(x, disk)
            others = np.delete(codes[r], disk)
            rows.append(np.concatenate([np.broadcast_to(others, (len(t), n - 1)),
                                        (t[:, 1] * columns + t[:, 0])[:, None]], axis=1))
        mat = np.sort(np.concatenate(rows), axis=1)
        h = _keys(mat)
        pos = np.minimum(np.searchsorted(sorted_keys, h), total - 1)
        hit = sorted_keys[pos] == h
        q = order[pos[hit]]
        q = q[np.all(codes[q] == mat[hit], axis=1) & (labels[q] == labels[r]) & (q != r)]
        for b in np.unique(q):
            ra, rb = root(r), root(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    comp = np.array([root(r) for r in range(total)])
    return np.unique(comp, return_inverse=True)[1]
