"""Deduplication of energy minima with tolerance delta (default D/5), periodic in x.

Definitions (the paper's footnote, made precise)
-------------------------------------------------
Two minima A and B (each N disk centres) are *the same state*, A ~ B, if every disk of A has a disk
of B at distance < delta and every disk of B has a disk of A at distance < delta, distances being
periodic in x with period `width` (strict inequality, as in the footnote: (x-x')^2+(y-y')^2 < delta^2).

"~" is reflexive and symmetric but not transitive (A ~ B ~ C does not imply A ~ C). Equivalently,
A ~ B iff the periodic Hausdorff distance H(A, B) < delta; H is a metric (triangle inequality).
Two definitions of *distinct states* (both defined by the edge set {(i, j): A_i ~ A_j}):

* linkage="greedy" (leader clustering, the default of the estimators): minima are taken in index
  order (the store's start_id order, so independent of ranks and run order); a minimum joins the
  first earlier *representative* it is ~ to, otherwise it becomes a representative. Every member is
  within tolerance of its representative and representatives are pairwise distinct, so a
  continuous family of minima (e.g. a crystal translated in x: it occurs at every offset) counts
  as about (extent / delta) states, as the paper's footnote implies (a larger delta multiplies
  Omega by a factor < 1).
* linkage="single": connected components of the graph (single linkage). Order independent, but a
  chain of near-duplicates merges a whole continuous family into ONE state. Measured on the demo
  campaign: the triangular crystal (phi = 0.8797) is one component of 47 of the 75 minima at
  mu = 0.05, in which only 37 % of the pairs are directly within tolerance.

`deduplicate` finds both without the complete edge set (on a real campaign store the crystal
alone gives ~3e7 edges), with labels identical to the complete edge search (`edges=True`). The
algorithms (edge-free greedy `_leader`, edge-free single linkage `_single_fast`, both over the
grid hash of sorted heights and x-anchor cells in `heightgrid`; the complete search: sorted-height
signatures, x-anchor groups, k-d trees, cell bitsets, exact matching), why each is exact, and their
measured costs are in docs/analysis.md, "Deduplication".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.sparse import coo_matrix
from numba import njit
from scipy.sparse.csgraph import connected_components

from . import heightgrid
from .errors import AnalysisError

DELTA = 0.2  # D/5, the paper's tolerance


@dataclass
class DedupResult:
    labels: np.ndarray          # (n,) int64: state index of each minimum, 0..n_states-1, by first appearance
    n_states: int
    edges: np.ndarray | None    # (E, 2) int64: verified pairs i < j with A_i ~ A_j; None unless
                                # deduplicate(..., edges=True) (brute_force always has them)
    n_candidates: int           # pairs that reached an exact test (H < delta, 2 delta or 3 delta)
    n_irregular: int            # configurations compared by brute force (disks closer than 2 delta)
    linkage: str = "single"

    def multiplicity(self) -> np.ndarray:
        """Number of minima in the state of each minimum."""
        return np.bincount(self.labels, minlength=self.n_states)[self.labels]


def _check(positions, width, delta):
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 2:
        raise AnalysisError(f"positions must have shape (n_minima, n_disks, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise AnalysisError("positions contain NaN or infinite values")
    if not (np.isfinite(width) and width > 0):
        raise AnalysisError(f"width must be positive, got {width}")
    if not (np.isfinite(delta) and 0 < delta < width / 2):
        raise AnalysisError(f"delta must be in (0, width/2), got {delta}")
    if p.size and (p[..., 0].min() < 0 or p[..., 0].max() >= width):   # else: no copy (read only)
        p = p.copy()
        p[..., 0] = np.mod(p[..., 0], width)
    return p


def _pdist2(dx, dy, width):
    dx = np.abs(dx)
    dx = np.minimum(dx, width - dx)
    return dx * dx + dy * dy


def same_state(a, b, width: float = 4.0, delta: float = DELTA) -> bool:
    """The definition, for one pair (reference implementation, plain loops over disks)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d2 = _pdist2(np.mod(a[:, None, 0], width) - np.mod(b[None, :, 0], width),
                 a[:, None, 1] - b[None, :, 1], width)
    close = d2 < delta * delta
    return bool(close.any(axis=1).all() and close.any(axis=0).all())


def match_pairs(p, i, j, width, delta, chunk=4096):
    """Vectorised exact test A_i ~ A_j for arrays of pair indices (p already wrapped in x)."""
    out = np.empty(len(i), dtype=bool)
    d2max = delta * delta
    for s in range(0, len(i), chunk):
        a = p[i[s:s + chunk]]
        b = p[j[s:s + chunk]]
        close = _pdist2(a[:, :, None, 0] - b[:, None, :, 0], a[:, :, None, 1] - b[:, None, :, 1],
                        width) < d2max
        out[s:s + chunk] = close.any(axis=2).all(axis=1) & close.any(axis=1).all(axis=1)
    return out


def _components(n, edges):
    if len(edges) == 0:
        return np.arange(n, dtype=np.int64), n
    g = coo_matrix((np.ones(len(edges), np.int8), (edges[:, 0], edges[:, 1])), shape=(n, n))
    k, lab = connected_components(g, directed=False)
    # relabel by first appearance so that labels do not depend on the algorithm
    first = np.full(k, n, dtype=np.int64)
    np.minimum.at(first, lab, np.arange(n))
    order = np.argsort(first, kind="stable")
    rank = np.empty(k, dtype=np.int64)
    rank[order] = np.arange(k)
    return rank[lab], k


@njit(cache=True)
def _leader_kernel(n, later, earlier):
    """Leader clustering in index order from the edges (later[e] > earlier[e]), sorted by
    (later, earlier): (is_rep, rep) of every minimum; rep = the lowest-index representative it is
    ~ to (the first one found in the sorted edges), else itself."""
    is_rep = np.zeros(n, np.bool_)
    rep = np.empty(n, np.int64)
    e = 0
    for j in range(n):
        r = -1
        while e < len(later) and later[e] == j:
            if r < 0 and is_rep[earlier[e]]:
                r = earlier[e]
            e += 1
        if r < 0:
            is_rep[j] = True
            r = j
        rep[j] = r
    return is_rep, rep


def _greedy_reps(n, i, j):
    """(is_rep, rep) of the leader clustering of n minima over the edges (i, j), any order."""
    later, earlier = np.maximum(i, j), np.minimum(i, j)
    o = np.lexsort((earlier, later))
    return _leader_kernel(n, later[o].astype(np.int64), earlier[o].astype(np.int64))


def _greedy(n, edges):
    """Leader clustering in index order over the edge set (see the module docstring); the
    reference (plain loops) for `_leader_kernel`."""
    if len(edges) == 0:
        return np.arange(n, dtype=np.int64), n
    from scipy.sparse import csr_matrix
    g = csr_matrix((np.ones(len(edges), np.int8), (edges[:, 1], edges[:, 0])), shape=(n, n))
    indptr, indices = g.indptr, g.indices      # row j: the earlier minima i < j with A_i ~ A_j
    is_rep = np.zeros(n, dtype=bool)
    rep = np.empty(n, dtype=np.int64)
    for j in range(n):
        lo, hi = indptr[j], indptr[j + 1]
        if lo == hi:
            is_rep[j] = True
            rep[j] = j
            continue
        cand = np.sort(indices[lo:hi])
        r = cand[is_rep[cand]]
        if len(r):
            rep[j] = r[0]
        else:
            is_rep[j] = True
            rep[j] = j
    reps = np.nonzero(is_rep)[0]
    index = np.full(n, -1, dtype=np.int64)
    index[reps] = np.arange(len(reps))
    return index[rep], len(reps)


def _label(n, edges, linkage):
    if linkage == "single":
        return _components(n, edges)
    if linkage == "greedy":
        return _greedy(n, edges)
    raise AnalysisError(f"unknown linkage {linkage!r} (use 'greedy' or 'single')")


def brute_force(positions, width: float = 4.0, delta: float = DELTA, chunk=4096, *,
                linkage: str = "single") -> DedupResult:
    """All-pairs reference: O(n^2) exact tests. For validation and small sets only."""
    p = _check(positions, width, delta)
    n = len(p)
    i, j = np.triu_indices(n, k=1)
    ok = match_pairs(p, i.astype(np.int64), j.astype(np.int64), width, delta, chunk)
    edges = np.stack([i[ok], j[ok]], axis=1).astype(np.int64)
    labels, k = _label(n, edges, linkage)
    return DedupResult(labels, k, edges, len(i), n, linkage)


@njit(cache=True)
def min_pair_distance(p, width):
    """Smallest periodic disk-disk distance inside each configuration, (n,) (inf for < 2 disks),
    over the N(N-1)/2 pairs i < j, with the arithmetic of `_pdist2`."""
    n, m = p.shape[0], p.shape[1]
    out = np.full(n, np.inf)
    for c in range(n):
        best = np.inf
        for k in range(m):
            for l in range(k + 1, m):
                dx = abs(p[c, k, 0] - p[c, l, 0])
                dx = min(dx, width - dx)
                dy = p[c, k, 1] - p[c, l, 1]
                best = min(best, dx * dx + dy * dy)
        out[c] = np.sqrt(best)
    return out


def signature(p):
    """(n, N) sorted y of each configuration: for regular configurations A ~ B implies
    |sort(y_A) - sort(y_B)| < delta in every component (a bijection moves each disk by < delta)."""
    return np.sort(p[..., 1], axis=1)


def _hash_dims(sig, k):
    """k components of the signature to hash on: spread out over the ranks, largest spread first.

    Neighbouring order statistics are strongly correlated, so every other rank from the top
    (where configurations differ most) discriminates better than the k most spread-out ranks."""
    m = sig.shape[1]
    ranks = list(range(m - 1, -1, -2)) + list(range(m - 2, -1, -2))
    return np.array(ranks[:min(k, m)], dtype=np.int64)


def _anchor_groups(p, sig, width, delta, n_anchors, singletons=False):
    """Partition of the (regular) configurations into overlapping groups by the x of anchor disks.

    Anchor r (r = 0, 1, ...) of A is its disk of height rank N-1-r (the r-th highest), at height
    s_r(A). If A ~ B, its partner b in B has |y_b - s_r(A)| < delta and |s_r(A) - s_r(B)| < delta,
    so b lies in the window W_r(B) = {disks of B with |y - s_r(B)| < 2 delta}, at periodic
    |dx| < delta from the anchor. Two x grids of cells of width w >= 2 delta (1 + 1e-9), shifted by
    w/2, have all their boundaries >= delta apart, so an arc of length < delta crosses the boundary of
    at most one grid: the anchor and b share a cell in at least one grid. A configuration is put in
    the group (g_0, cell_0, g_1, cell_1, ...) for every choice of a disk of W_r and a grid g_r per
    anchor; A's own anchors are one such choice. Hence every pair A ~ B shares a group.
    Returns a list of sorted index arrays (groups of >= 2 configurations; all with `singletons`)."""
    n, m = sig.shape
    ncx = int(np.floor(width / (2 * delta * (1 + 1e-9))))
    if n_anchors <= 0 or ncx < 2:
        return [np.arange(n)]
    w = width / ncx
    cfg = np.arange(n, dtype=np.int64)
    key = np.zeros(n, dtype=np.int64)
    for r in range(min(n_anchors, m)):
        s_r = sig[:, m - 1 - r]
        c_i, c_k = np.nonzero(np.abs(p[..., 1] - s_r[:, None]) < 2 * delta)
        new_cfg, new_key = [], []
        for g in (0, 1):
            x = np.mod(p[c_i, c_k, 0] - g * 0.5 * w, width)
            cell = np.minimum((x / w).astype(np.int64), ncx - 1) + g * ncx
            # combine with every key the configuration already has
            order = np.argsort(cfg, kind="stable")
            cs, ks = cfg[order], key[order]
            lo = np.searchsorted(cs, c_i, "left")
            hi = np.searchsorted(cs, c_i, "right")
            cnt = hi - lo
            rep = np.repeat(np.arange(len(c_i)), cnt)
            pos = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + lo[rep]
            new_cfg.append(c_i[rep])
            new_key.append(ks[pos] * (2 * ncx) + cell[rep])
        cfg = np.concatenate(new_cfg)
        key = np.unique(np.concatenate(new_key) * n + cfg)
        cfg, key = key % n, key // n
    # key-major sorted, configurations ascending within a key
    cut = np.flatnonzero(np.diff(key)) + 1
    return [g for g in np.split(cfg, cut) if singletons or len(g) > 1]


def _candidate_pairs(sig, delta, hash_dims):
    """All pairs (i < j) whose hashed signature components all differ by <= delta.

    A k-d tree (scipy cKDTree, Chebyshev metric) on `hash_dims` components: the spatial hash of
    the signature. Returns a superset of the pairs with A ~ B (regular configurations)."""
    if len(sig) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    dims = _hash_dims(sig, hash_dims)
    tree = cKDTree(sig[:, dims], leafsize=32, balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(delta, p=np.inf, output_type="ndarray").astype(np.int64)
    return pairs[:, 0], pairs[:, 1]


def _filter_signature(sig, i, j, delta, chunk=1 << 18):
    """Keep pairs whose full signatures differ by < delta in every component (progressively:
    each component prunes the survivors of the previous one)."""
    keep_i, keep_j = [], []
    order = np.arange(sig.shape[1])[::-1]
    for s in range(0, len(i), chunk):
        a, b = i[s:s + chunk], j[s:s + chunk]
        for c in order:
            ok = np.abs(sig[a, c] - sig[b, c]) < delta
            a, b = a[ok], b[ok]
        keep_i.append(a)
        keep_j.append(b)
    if not keep_i:
        return i[:0], j[:0]
    return np.concatenate(keep_i), np.concatenate(keep_j)


class CellBitsets:
    """Occupied and 3x3-dilated cells of each configuration, as bitsets (x-aware necessary test).

    Grid: ncx = floor(width / (delta (1 + 1e-9))) columns of width width/ncx >= delta (periodic), rows
    of height delta (1 + 1e-9) from the lowest disk of the set. If A ~ B (regular or not), every disk
    a of A has a disk b of B with periodic |dx| < delta and |dy| < delta, hence b's cell is one of
    the 3x3 (x periodic) neighbours of a's cell: occ(A) is a subset of dil(B), and vice versa. The
    1e-9 margin keeps the floor() of the cell index safe from rounding. Unlike the sorted heights,
    this separates configurations that differ by an x translation of more than ~2 delta.
    """

    def __init__(self, p, width, delta, max_words=64):
        n, m, _ = p.shape
        h = delta * (1.0 + 1e-9)
        self.ncx = ncx = max(int(np.floor(width / h)), 1)
        cx = np.minimum((p[..., 0] * (ncx / width)).astype(np.int64), ncx - 1)
        y0 = p[..., 1].min() if n else 0.0
        cy = ((p[..., 1] - y0) / h).astype(np.int64)
        ncy = int(cy.max()) + 1 if n else 1
        nbits = ncx * ncy
        self.words = -(-nbits // 64)
        self.ok = self.words <= max_words
        if not self.ok:        # very tall or very fine: skip the filter (it is only a filter)
            return
        nbytes = 8 * self.words
        self.occ = np.empty((n, self.words), np.uint64)
        self.notdil = np.empty((n, self.words), np.uint64)
        for s in range(0, n, 8192):
            bx, by = cx[s:s + 8192], cy[s:s + 8192]
            k = len(bx)
            rows = np.repeat(np.arange(k), m)
            occ = np.zeros((k, nbytes * 8), bool)
            occ[rows, (by * ncx + bx).ravel()] = True
            dil = np.zeros((k, nbytes * 8 + 2 * ncx), bool)     # one spare row below and above
            for ox in (-1, 0, 1):
                xx = np.mod(bx + ox, ncx)
                for oy in (0, 1, 2):
                    dil[rows, ((by + oy) * ncx + xx).ravel()] = True
            dil = dil[:, ncx:ncx + nbytes * 8]
            self.occ[s:s + k] = np.packbits(occ, axis=1, bitorder="little").view(np.uint64)
            self.notdil[s:s + k] = ~np.packbits(dil, axis=1, bitorder="little").view(np.uint64)

    def filter(self, i, j, chunk=1 << 16):
        """Keep the pairs (i, j) with occ(A_i) in dil(A_j) and occ(A_j) in dil(A_i)."""
        if not self.ok or len(i) == 0:
            return i, j
        keep = np.empty(len(i), bool)
        for s in range(0, len(i), chunk):
            a, b = i[s:s + chunk], j[s:s + chunk]
            bad = (self.occ[a] & self.notdil[b]) | (self.occ[b] & self.notdil[a])
            keep[s:s + chunk] = ~bad.any(axis=1)
        return i[keep], j[keep]


# ---------------------------------------------------------------------------------------------
# Labels without the complete edge set (the default of `deduplicate`)
# ---------------------------------------------------------------------------------------------

@njit(cache=True)
def _within(p, a, b, width, r2):
    """H(A_a, A_b)^2 < r2: every disk of each has one of the other at squared periodic distance
    < r2, with the arithmetic of `_pdist2` (so the same decisions as `match_pairs`)."""
    m = p.shape[1]
    for s in range(2):
        u, v = (a, b) if s == 0 else (b, a)
        for k in range(m):
            found = False
            for l in range(m):
                dx = abs(p[u, k, 0] - p[v, l, 0])
                dx = min(dx, width - dx)
                dy = p[u, k, 1] - p[v, l, 1]
                if dx * dx + dy * dy < r2:
                    found = True
                    break
            if not found:
                return False
    return True


@njit(cache=True)
def _hd2(p, a, b, width):
    """Squared periodic Hausdorff distance of configurations a and b (max over disks of the min
    over partners of `_pdist2`'s squared distances)."""
    m = p.shape[1]
    h = 0.0
    for s in range(2):
        u, v = (a, b) if s == 0 else (b, a)
        for k in range(m):
            best = np.inf
            for l in range(m):
                dx = abs(p[u, k, 0] - p[v, l, 0])
                dx = min(dx, width - dx)
                dy = p[u, k, 1] - p[v, l, 1]
                best = min(best, dx * dx + dy * dy)
            h = max(h, best)
    return h


@njit(cache=True)
def _verify_kernel(p, sig, regular, i, j, r, r2, width, use_sig, want_h2):
    """Exact test H < r of the pairs (i, j), after the sorted-height filter (< r in every
    component) for pairs of regular configurations when `use_sig`. Returns (ok, h2, n_tested)."""
    n, m = len(i), sig.shape[1]
    ok = np.zeros(n, np.bool_)
    h2 = np.full(n if want_h2 else 0, np.inf)
    tested = 0
    for k in range(n):
        a, b = i[k], j[k]
        if use_sig and regular[a] and regular[b]:
            far = False
            for d in range(m):
                if abs(sig[a, d] - sig[b, d]) >= r:
                    far = True
                    break
            if far:
                continue
        tested += 1
        if want_h2:
            h = _hd2(p, a, b, width)
            if h < r2:
                ok[k] = True
                h2[k] = h
        else:
            ok[k] = _within(p, a, b, width, r2)
    return ok, h2, tested


def _hausdorff2(p, i, j, width):
    """Squared periodic Hausdorff distance H(A_i, A_j)^2 for arrays of pairs.

    H^2 < t^2 is exactly `match_pairs(..., t)` (max over disks of the min over partners of the same
    squared distances, compared with the same number), so A ~ B  <=>  H(A, B)^2 < delta^2."""
    return _hd2_many(p, np.asarray(i, np.int64), np.asarray(j, np.int64), width)


@njit(cache=True)
def _hd2_many(p, i, j, width):
    out = np.empty(len(i))
    for k in range(len(i)):
        out[k] = _hd2(p, i[k], j[k], width)
    return out


def _unique(x):
    """np.unique of an int64 array by sorting (numpy 2's hash-based unique is ~10x slower here)."""
    x = np.sort(x)
    return x[np.concatenate([[True], x[1:] != x[:-1]])] if len(x) else x


class _Search:
    """Everything the edge-free searches share: wrapped positions, regularity, the sorted heights
    (in the check order of `heightgrid.check_order`), the x-anchor cells, and the candidate search
    (`pairs`: a grid hash, `heightgrid.HeightGrid`) with the exact test (`verify`).

    hash_dims: sorted heights hashed into the grid (None: heightgrid.GROUPED_HASHED = 2 with x-anchor
    cells and x words, 9 probes per query and x grid; UNGROUPED_HASHED = 3 without); `grouped`
    (default) adds the x-anchor cells to the keys and the x words to the scan of the radius-delta
    searches."""

    def __init__(self, p, width, delta, hash_dims=None, grouped=True):
        self.p, self.width, self.delta = p, width, delta
        self.regular = min_pair_distance(p, width) >= 2 * delta
        self.ranks = heightgrid.check_order(p.shape[1])
        self.sig = np.ascontiguousarray(signature(p)[:, self.ranks])
        self.hash_dims = hash_dims
        self.n_candidates = 0
        ncx = int(np.floor(width / (2 * delta * (1 + 1e-9))))
        self.grouped = grouped and ncx >= 2
        if self.grouped:
            self.probe, self.gptr, self.gkey = heightgrid.anchor_cells(p, width, delta)
            self.xw = heightgrid.x_words(p, width, delta)

    def pairs(self, tidx, q, radius, max_pairs=-1):
        """Every pair (a in q, b in tidx) of regular configurations whose sorted heights all differ
        by < radius; for radius delta (the test A ~ B) only those that share an x-anchor cell, which
        every pair A ~ B does. Each pair once (a pair of a set with itself included). None if there
        are more than `max_pairs` (>= 0)."""
        tidx, q = np.asarray(tidx, np.int64), np.asarray(q, np.int64)
        if len(tidx) == 0 or len(q) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        if self.grouped and radius <= self.delta:
            nb = heightgrid.GROUPED_HASHED if self.hash_dims is None else self.hash_dims
            grid = heightgrid.HeightGrid(self.sig, tidx, radius, nb, True, self.gptr, self.gkey, xw=self.xw)
            return grid.query(q, self.probe, max_pairs)
        nb = heightgrid.UNGROUPED_HASHED if self.hash_dims is None else self.hash_dims
        return heightgrid.HeightGrid(self.sig, tidx, radius, nb).query(q, None, max_pairs)

    def verify(self, i, j, k=1, reg_sig=True):
        """The pairs (i, j) with H(A_i, A_j) < k delta (for k > 1 also their H^2). The sorted-height
        filter (< k delta) is applied to the pairs of regular configurations only when `reg_sig`
        says it is valid for them (for k > 1 the caller's argument: see _single_fast)."""
        i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
        r = k * self.delta
        r2 = self.delta * self.delta if k == 1 else r ** 2
        ok, h2, tested = _verify_kernel(self.p, self.sig, self.regular, i, j, r, r2, self.width,
                                        reg_sig, k != 1)
        self.n_candidates += tested
        if k == 1:
            return i[ok], j[ok]
        return i[ok], j[ok], h2[ok]


def _pairs_to(s: _Search, members, reps, k=1, max_pairs=-1):
    """Candidate pairs (member, rep) for H < k delta: the grid over the regular reps' sorted
    heights (`_Search.pairs`, radius k delta) for regular members; every pair involving an
    irregular configuration. None if there are more than `max_pairs` (>= 0)."""
    reg = s.regular
    mreg, mirr = members[reg[members]], members[~reg[members]]
    rreg, rirr = reps[reg[reps]], reps[~reg[reps]]
    if max_pairs >= 0 and len(mirr) * len(reps) + len(mreg) * len(rirr) > max_pairs:
        return None
    ci, cj = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    if len(mreg) and len(rreg):
        found = s.pairs(rreg, mreg, k * s.delta, max_pairs)
        if found is None:
            return None
        a, b = found
        ci.append(a)
        cj.append(b)
    if len(mirr) and len(reps):
        ci.append(np.repeat(mirr, len(reps)))
        cj.append(np.tile(reps, len(mirr)))
    if len(mreg) and len(rirr):
        ci.append(np.repeat(mreg, len(rirr)))
        cj.append(np.tile(rirr, len(mreg)))
    return np.concatenate(ci).astype(np.int64), np.concatenate(cj).astype(np.int64)


_NONE = np.iinfo(np.int64).max


def _leader(s: _Search, idx, first_block=64, max_block=None):
    """Greedy (leader) clustering of the minima `idx` (sorted global indices) in index order.

    Returns (reps, rep_of): the representatives (sorted) and the representative of each of `idx`.
    Blocks of growing size: a block's members are first matched against the representatives found
    so far (all of lower index than the block), each taking the lowest-index one it is ~ to; the
    unmatched ones are clustered among themselves by the same procedure (recursively, on a set at
    least `first_block` smaller), and those of them that become representatives are appended.
    Exact: an earlier representative always has a lower index than an in-block one."""
    n = len(idx)
    if n <= first_block:                      # small: all pairs, then the reference labelling
        i, j = np.triu_indices(n, k=1)
        ei, ej = s.verify(idx[i], idx[j])
        local = np.stack([np.searchsorted(idx, ei), np.searchsorted(idx, ej)], axis=1)
        lab, _ = _greedy(n, local)
        reps = idx[np.unique(lab, return_index=True)[1]]   # a cluster's first member is its rep
        return reps, reps[lab]
    rep_of = np.empty(n, np.int64)
    reps = np.zeros(0, np.int64)
    start, size = 0, first_block
    while start < n:
        blk = idx[start:start + size]
        best = np.full(len(blk), _NONE)
        if len(reps):
            ei, ej = s.verify(*_pairs_to(s, blk, reps))
            np.minimum.at(best, np.searchsorted(blk, ei), ej)
        matched = best != _NONE
        new = blk[~matched]
        got = _clustered_directly(s, new, DIRECT_PAIRS * len(new)) if len(new) > first_block else None
        new_reps, rep_new = got if got is not None else _leader(s, new, first_block, max_block)
        out = rep_of[start:start + len(blk)]
        out[matched] = best[matched]
        out[~matched] = rep_new
        reps = np.concatenate([reps, new_reps])
        start += len(blk)
        size = 2 * size if max_block is None else min(2 * size, max_block)
    return reps, rep_of


DIRECT_PAIRS = 16     # candidate pairs per minimum up to which a block's new minima are clustered directly


def _clustered_directly(s: _Search, idx, max_pairs):
    """Greedy clustering of the minima `idx` (sorted) from all their verified pairs: (reps, rep_of)
    as `_leader`, or None if they have more than `max_pairs` candidate pairs (a big family: the
    recursion of `_leader` bounds the work). One search of the set against itself instead of one
    per level of the recursion."""
    found = _pairs_to(s, idx, idx, 1, max_pairs)
    if found is None:
        return None
    ci, cj = found
    later = ci > cj                          # each unordered pair once (both orders are found)
    ei, ej = s.verify(ci[later], cj[later])
    is_rep, rep = _greedy_reps(len(idx), np.searchsorted(idx, ei), np.searchsorted(idx, ej))
    return idx[is_rep], idx[rep]


def _greedy_fast(s: _Search):
    n = len(s.p)
    reps, rep_of = _leader(s, np.arange(n, dtype=np.int64))
    return np.searchsorted(reps, rep_of).astype(np.int64), len(reps), reps


def _single_fast(s: _Search, labels, k, reps, pair_chunk=1 << 16, small=32, member_block=1 << 14):
    """Connected components of "~" from the greedy clusters (union-find over clusters).

    Every greedy cluster is connected (each member ~ its rep), and two reps are never ~, so an
    edge a ~ b joining clusters C1 != C2 (reps r1, r2) has a non-rep end. Three searches find
    enough of these edges to join every pair of clusters that an edge joins:
    1. edges with an irregular end: the exact test against every minimum;
    2. regular non-rep a ~ rep r2: k-d tree of the non-reps against all reps, radius delta;
    3. regular non-reps a ~ b: H is a metric, so H(a, r2) <= H(a, b) + H(b, r2) < 2 delta and
       H(b, r1) < 2 delta (hence H(r1, r2) < 3 delta). One k-d query (radius 2 delta) of the
       non-reps against the reps of clusters with >= 2 members, then the exact H < 2 delta,
       gives A' = {a in C1: H(a, r2) < 2 delta} and B' for every cluster pair at once; a pair
       with A' and B' non-empty and not yet joined is searched over A' x B' (sorted heights,
       bitsets, exact), closest members first, in chunks, until one edge is found."""
    n = len(labels)
    parent = np.arange(k)

    def find(c):
        root = c
        while parent[root] != root:
            root = parent[root]
        while parent[c] != root:
            parent[c], c = root, parent[c]
        return root

    def union(a, b):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)

    reg = s.regular
    everything = np.arange(n, dtype=np.int64)
    for a in np.nonzero(~reg)[0]:             # 1. edges with an irregular end: exact, against all
        others = everything[reg | (everything > a)]
        others = others[labels[others] != labels[a]]
        _, ej = s.verify(np.full(len(others), a, np.int64), others)
        for c in np.unique(labels[ej]):
            union(labels[a], c)
    is_rep = np.zeros(n, bool)
    is_rep[reps] = True
    nonrep = np.nonzero(~is_rep & reg)[0]
    if len(nonrep) == 0:
        root = np.array([find(c) for c in range(k)], dtype=np.int64)
        roots, comp = np.unique(root, return_inverse=True)
        return comp[labels].astype(np.int64), len(roots)
    # 2. non-rep ~ rep of another cluster
    ci, cj = _pairs_to(s, nonrep, reps, 1)
    other = labels[ci] != labels[cj]
    ei, ej = s.verify(ci[other], cj[other])
    for x, y in np.unique(np.stack([labels[ei], labels[ej]], axis=1), axis=0):
        union(x, y)
    # 3a. non-rep ~ non-rep, both in small clusters: directly (same-cluster pairs <= small * n)
    size = np.bincount(labels, minlength=k)
    big = size > small
    sm = nonrep[~big[labels[nonrep]]]
    if len(sm) > 1:
        ci, cj = s.pairs(sm, sm, s.delta)
        other = (ci < cj) & (labels[ci] != labels[cj])      # each list complete: every pair once
        ei, ej = s.verify(ci[other], cj[other])
        for x, y in np.unique(np.stack([labels[ei], labels[ej]], axis=1), axis=0):
            union(x, y)
    # 3b. non-rep ~ non-rep with an end in a big cluster: the members within 2 delta of the other
    # cluster's rep, from (all non-reps x big reps) and (big non-reps x reps of >= 2 members)
    # in blocks of members: the candidate lists of a whole store are ~100x the verified pairs
    # (650,000 minima of one mu: > 20 GB at once), so only the verified ones are kept
    found = []
    for members, targets in ((nonrep, reps[big[labels[reps]]]),
                             (nonrep[big[labels[nonrep]]], reps[size[labels[reps]] > 1])):
        for m0 in range(0, len(members), member_block):
            ci, cj = _pairs_to(s, members[m0:m0 + member_block], targets, 2)
            other = labels[ci] != labels[cj]
            pk = _unique(ci[other] * n + cj[other])
            ei, ej, eh = s.verify(pk // n, pk % n, k=2)        # valid: a, b, r2 are regular
            found.append((ei * n + ej, eh))
    pk = np.concatenate([f[0] for f in found] + [np.zeros(0, np.int64)])
    h2 = np.concatenate([f[1] for f in found] + [np.zeros(0)])
    o = np.argsort(pk, kind="stable")           # the two member sets overlap: each pair once
    pk, h2 = pk[o], h2[o]
    first = np.concatenate([[True], pk[1:] != pk[:-1]]) if len(pk) else np.zeros(0, bool)
    pk, h2 = pk[first], h2[first]
    ci, cj = pk // n, pk % n
    # directed entries (member cluster, rep cluster) -> unordered pairs needing both directions
    cm, cr = labels[ci], labels[cj]
    lo, hi = np.minimum(cm, cr), np.maximum(cm, cr)
    key = lo * k + hi
    side = cm == hi                            # False: member in lo (A'), True: member in hi (B')
    o = np.lexsort((h2, side, key))
    key, side, mem = key[o], side[o], ci[o]
    cut = np.flatnonzero(np.diff(key)) + 1
    starts = np.concatenate([[0], cut]) if len(key) else cut
    ends = np.concatenate([cut, [len(key)]]) if len(key) else cut
    for st, en in zip(starts, ends):
        sd = side[st:en]
        if sd[0] or not sd[-1]:                # one of A', B' is empty: no edge
            continue
        c1, c2 = divmod(int(key[st]), k)
        if find(c1) == find(c2):
            continue
        m = mem[st:en]
        A, B = m[~sd], m[sd]
        rows = max(1, pair_chunk // len(B))
        for r0 in range(0, len(A), rows):
            a = np.repeat(A[r0:r0 + rows], len(B))
            b = np.tile(B, len(a) // len(B))
            if len(s.verify(a, b)[0]):
                union(c1, c2)
                break
    root = np.array([find(c) for c in range(k)], dtype=np.int64)
    # component labels by first appearance: union keeps the lowest cluster id as the root, and a
    # component's lowest cluster id is the cluster of its first minimum
    roots, comp = np.unique(root, return_inverse=True)
    return comp[labels].astype(np.int64), len(roots)


def _edge_free(p, width, delta, hash_dims, linkages):
    """{linkage: DedupResult} of the edge-free searches; the single linkage starts from the greedy
    clusters, so asking for both costs one greedy search."""
    s = _Search(p, width, delta, hash_dims)
    labels, k, reps = _greedy_fast(s)
    n_irregular = int((~s.regular).sum())
    out = {"greedy": DedupResult(labels, k, None, s.n_candidates, n_irregular, "greedy")}
    if "single" in linkages:
        single, k_single = _single_fast(s, labels, k, reps)
        out["single"] = DedupResult(single, k_single, None, s.n_candidates, n_irregular, "single")
    return out


def deduplicate_linkages(positions, width: float = 4.0, delta: float = DELTA, *,
                         hash_dims: int | None = None) -> dict:
    """{"greedy": DedupResult, "single": DedupResult}: both linkages of `deduplicate` (edge-free)
    from one search, the same labels as two calls for half the work."""
    p = _check(positions, width, delta)
    if len(p) == 0:
        return {link: deduplicate(p, width, delta, linkage=link) for link in ("greedy", "single")}
    return _edge_free(p, width, delta, hash_dims, ("greedy", "single"))


def deduplicate(positions, width: float = 4.0, delta: float = DELTA, *, hash_dims: int | None = None,
                x_anchors: int = 1, linkage: str = "single", edges: bool = False) -> DedupResult:
    """Distinct states of minima `positions` (n, N, 2), in D: greedy clusters or connected components.

    Exact: identical labels to `brute_force(..., linkage=linkage)`. With edges=False (default) the
    labels are found without the complete edge set and `edges` of the result is None; edges=True
    runs the complete edge search (`x_anchors` applies to it only) and returns every verified pair.
    hash_dims: sorted heights hashed (edge-free: grid cells, default 2 with x-anchor cells and 3
    without (radius 2 delta), at most 6; complete
    search: k-d tree dimensions, default 6); a speed parameter, the labels do not depend on it.
    See the module docstring for both algorithms.
    """
    if linkage not in ("single", "greedy"):
        raise AnalysisError(f"unknown linkage {linkage!r} (use 'greedy' or 'single')")
    p = _check(positions, width, delta)
    n = len(p)
    if n == 0:
        return DedupResult(np.zeros(0, np.int64), 0, np.zeros((0, 2), np.int64) if edges else None,
                           0, 0, linkage)
    if not edges:
        return _edge_free(p, width, delta, hash_dims, (linkage,))[linkage]
    regular = min_pair_distance(p, width) >= 2 * delta
    reg = np.nonzero(regular)[0]
    irr = np.nonzero(~regular)[0]
    cells = CellBitsets(p, width, delta)
    found_edges = []
    n_cand = 0
    if len(reg) > 1:
        sig = signature(p[reg])
        found = []
        for grp in _anchor_groups(p[reg], sig, width, delta, x_anchors):
            gi, gj = _candidate_pairs(sig[grp], delta, 6 if hash_dims is None else hash_dims)
            gi, gj = _filter_signature(sig, grp[gi], grp[gj], delta)
            found.append(gi * len(reg) + gj)
        found = np.unique(np.concatenate(found)) if found else np.zeros(0, np.int64)
        ci, cj = reg[found // len(reg)], reg[found % len(reg)]
        ci, cj = cells.filter(ci, cj)
        n_cand += len(ci)
        ok = match_pairs(p, ci, cj, width, delta)
        found_edges.append(np.stack([ci[ok], cj[ok]], axis=1))
    # irregular configurations: exact test against everything (each unordered pair once)
    for a in irr:
        others = np.nonzero(regular | (np.arange(n) > a))[0]
        others = others[others != a]
        ai = np.full(len(others), a, dtype=np.int64)
        ai, others = cells.filter(ai, others)
        n_cand += len(others)
        ok = match_pairs(p, ai, others, width, delta)
        e = np.stack([ai[ok], others[ok]], axis=1)
        found_edges.append(np.sort(e, axis=1))
    e = np.concatenate(found_edges) if found_edges else np.zeros((0, 2), np.int64)
    e = np.unique(e.astype(np.int64), axis=0) if len(e) else e.reshape(0, 2).astype(np.int64)
    labels, k = _label(n, e, linkage)
    return DedupResult(labels, k, e, n_cand, len(irr), linkage)
