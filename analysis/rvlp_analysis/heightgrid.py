"""Grid hash of sorted heights and x-anchor cells: the candidate index of the edge-free deduplication.

For regular configurations (disks pairwise >= 2 delta apart) A ~ B implies that the sorted heights
agree to < delta in every component (dedup.signature), and that A's top disk and its partner in B
share an x-anchor cell (dedup._anchor_groups). The index turns both necessary conditions into hash
keys, so that a query costs the same whatever the size of the indexed set (a k-d tree on the sorted
heights costs about in proportion to it: too many correlated dimensions for its pruning).

* Columns. `sig` holds the sorted heights in *check order* (`check_order`): the top height, then
  every third rank downwards, then the rest; the first `nb` columns are hashed, column `nb` orders a
  bucket (window), the next `NF` are copied next to the entries (a contiguous scan), the others
  are read from `sig` for the few survivors.
* Buckets. Cell of a height v: floor(v / w), w = r (1 + 1e-6) >= r. If |v - v'| < r the cells differ
  by at most 1, so a query probes the 3^nb neighbouring cells of its own. A configuration of the
  indexed set is entered once per x-anchor cell of its top window (`anchor_cells`, radius delta only)
  or once (group 0); a query probes its top disk's cell in both shifted x grids. A bucket's entries
  are sorted by the window column, so only those within r of the query's value are scanned.
* Keys. (group, cells) are mixed into a 64-bit key; two tuples sharing a key only merge buckets,
  which adds candidates, never loses one, so the result is exact whatever the hash.

Every returned pair passes the complete test |sig_A - sig_B| < r in every column; the caller then
applies the exact test (`verify_pairs`).
"""
from __future__ import annotations

import numpy as np
from numba import njit

NF = 8                                   # columns copied next to the entries (contiguous scan)
MAX_HASHED = 6                           # a query probes 3^nb cells per x grid: at most 729
_MULT = np.uint64(0x9E3779B97F4A7C15)    # 2^64 / golden ratio: multiplicative hashing
_OFFSET = 2 ** 61                        # cells are clipped to +-2^60: offset them to positive
_CLIP = 2.0 ** 60


def check_order(m: int) -> np.ndarray:
    """Height ranks (0 = lowest) in the order they are hashed and tested: the top one, every third
    rank below it (neighbouring ranks are strongly correlated), then the others, top first."""
    first = list(range(m - 1, -1, -3))
    return np.array(first + [r for r in range(m - 1, -1, -1) if r not in first], dtype=np.int64)


@njit(cache=True)
def _cell(v, w):
    c = np.floor(v / w)
    if c > _CLIP:
        c = _CLIP
    elif c < -_CLIP:
        c = -_CLIP
    return np.int64(c)


@njit(cache=True)
def _key(g, cells, nb):
    k = np.uint64(g + 1) * _MULT
    for d in range(nb):
        k = (k ^ np.uint64(cells[d] + _OFFSET)) * _MULT
    return k


@njit(cache=True)
def _slot(k, mask):
    return (k ^ (k >> np.uint64(29))) * _MULT & mask


@njit(cache=True)
def _table(ukeys):
    """Open-addressing hash table of the distinct bucket keys -> bucket number."""
    cap = 16
    while cap < 2 * len(ukeys):
        cap *= 2
    mask = np.uint64(cap - 1)
    tk = np.zeros(cap, np.uint64)
    tv = np.full(cap, -1, np.int64)
    for b in range(len(ukeys)):
        h = _slot(ukeys[b], mask)
        while tv[h] != -1:
            h = (h + np.uint64(1)) & mask
        tk[h] = ukeys[b]
        tv[h] = b
    return tk, tv


@njit(cache=True)
def _lookup(tk, tv, k):
    mask = np.uint64(len(tk) - 1)
    h = _slot(k, mask)
    while tv[h] != -1:
        if tk[h] == k:
            return tv[h]
        h = (h + np.uint64(1)) & mask
    return -1


@njit(cache=True)
def anchor_cells(p, width, delta):
    """x-anchor cells (dedup._anchor_groups, one anchor) of every configuration.

    Two x grids of ncx cells of width w = width / ncx >= 2 delta (1 + 1e-9), the second shifted by
    w / 2. probe[c] = the cells of c's top disk in grid 0 and grid 1 (+ ncx); the cells of c as an
    indexed configuration are gkey[gptr[c]:gptr[c + 1]]: both grids' cells of every disk within
    2 delta (1 + 1e-9) of c's top height. If A ~ B (regular), A's top disk and its partner in B
    (which is in B's window) are < delta apart in x, so they share a cell of one grid: one of
    probe[A] is among B's cells."""
    n, m = p.shape[0], p.shape[1]
    ncx = int(np.floor(width / (2 * delta * (1 + 1e-9))))
    w = width / ncx
    probe = np.zeros((n, 2), np.int64)
    counts = np.zeros(n, np.int64)
    gptr = np.zeros(n + 1, np.int64)
    cells = np.empty(2 * m, np.int64)
    gkey = np.empty(0, np.int64)
    for pass_ in range(2):                    # count, then fill
        if pass_ == 1:
            for c in range(n):
                gptr[c + 1] = gptr[c] + counts[c]
            gkey = np.empty(gptr[n], np.int64)
        for c in range(n):
            if m == 0:
                continue
            top = 0
            for d in range(1, m):
                if p[c, d, 1] > p[c, top, 1]:
                    top = d
            s_top = p[c, top, 1]
            for g in range(2):
                probe[c, g] = _xcell(p[c, top, 0], g, w, ncx, width)
            k = 0
            for d in range(m):
                if abs(p[c, d, 1] - s_top) < 2 * delta * (1 + 1e-9):
                    for g in range(2):
                        x = _xcell(p[c, d, 0], g, w, ncx, width)
                        new = True
                        for e in range(k):
                            if cells[e] == x:
                                new = False
                                break
                        if new:
                            cells[k] = x
                            k += 1
            if pass_ == 0:
                counts[c] = k
            else:
                gkey[gptr[c]:gptr[c] + k] = np.sort(cells[:k])
    return probe, gptr, gkey


@njit(cache=True)
def _xcell(x, g, w, ncx, width):
    xx = x - g * 0.5 * w
    xx = xx - width * np.floor(xx / width)
    c = int(xx / w)
    if c > ncx - 1:
        c = ncx - 1
    if c < 0:
        c = 0
    return c + g * ncx


@njit(cache=True)
def _entries(sig, tidx, gptr, gkey, grouped, nb, w):
    """(local index into tidx, key) of every entry of the index: one per x-anchor cell, or one."""
    total = 0
    for t in range(len(tidx)):
        total += gptr[tidx[t] + 1] - gptr[tidx[t]] if grouped else 1
    ent_t = np.empty(total, np.int64)
    ent_k = np.empty(total, np.uint64)
    cells = np.empty(max(nb, 1), np.int64)
    e = 0
    for t in range(len(tidx)):
        c = tidx[t]
        for d in range(nb):
            cells[d] = _cell(sig[c, d], w)
        if grouped:
            for s in range(gptr[c], gptr[c + 1]):
                ent_t[e] = t
                ent_k[e] = _key(gkey[s], cells, nb)
                e += 1
        else:
            ent_t[e] = t
            ent_k[e] = _key(0, cells, nb)
            e += 1
    return ent_t, ent_k


@njit(cache=True)
def _first_at_least(v, lo, hi, x):
    """The first index in [lo, hi) of the sorted v[lo:hi] with v >= x (hi if none)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if v[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


class HeightGrid:
    """The index of one set `tidx` of regular configurations for queries at radius r."""

    def __init__(self, sig, tidx, r, nb, grouped=False, gptr=None, gkey=None):
        m = sig.shape[1]
        self.sig, self.tidx, self.r = sig, np.asarray(tidx, np.int64), float(r)
        self.nb = nb = min(nb, m, MAX_HASHED)
        self.grouped = grouped
        self.w = self.r * (1 + 1e-6)
        self.wcol = nb if m > nb else (0 if m else -1)
        self.fcols = np.arange(nb + 1, min(m, nb + 1 + NF), dtype=np.int64)
        if gptr is None:
            gptr, gkey = np.zeros(1, np.int64), np.zeros(0, np.int64)
        self.gptr, self.gkey = gptr, gkey
        ent_t, ent_k = _entries(sig, self.tidx, gptr, gkey, grouped, nb, self.w)
        cfg = self.tidx[ent_t]
        v = sig[cfg, self.wcol] if self.wcol >= 0 else np.zeros(len(ent_t))
        o = np.lexsort((v, ent_k))
        self.ent_t, self.ent_v, ent_k = ent_t[o], np.ascontiguousarray(v[o]), ent_k[o]
        # column-major: the first filter column of a window is one contiguous run; gathered
        # column by column (no temporary of every column of every entry: 1.7 GB at 10^7 minima)
        self.ent_f = np.empty((len(self.fcols), len(o)))
        cfg_o = cfg[o]
        for f, c in enumerate(self.fcols):
            self.ent_f[f] = sig[cfg_o, c]
        cut = np.flatnonzero(ent_k[1:] != ent_k[:-1]) + 1
        self.ustart = np.concatenate([[0], cut, [len(ent_k)]]).astype(np.int64)
        self.tk, self.tv = _table(ent_k[self.ustart[:-1]] if len(ent_k) else ent_k)

    def query(self, q, probe=None, max_pairs=-1):
        """Every pair (a in q, b in tidx) with |sig_a - sig_b| < r in every column (and, grouped,
        sharing an x-anchor cell): arrays (a, b) of global indices, each pair once.

        Queries are answered in runs that share their probed buckets: sorted by (x-anchor cell,
        hashed cells) and, inside a run, by the window column, each bucket is looked up once per run
        and its window is swept forwards (no per-query hash lookups or binary searches; the rows
        of a bucket are read by consecutive queries). One pass per x grid; a pair found in both is
        returned by the first only (`_query_run` repeats the first pass's test). With `max_pairs`
        >= 0, None as soon as there are more pairs than that (the caller takes another way)."""
        q = np.asarray(q, np.int64)
        if probe is None:
            probe = np.zeros((0, 2), np.int64)
        outs_a, outs_b = [], []
        for gi in range(2 if self.grouped else 1):
            keys = _query_keys(self.sig, q, probe, gi, self.grouped, self.nb, self.w)
            va = self.sig[q, self.wcol] if self.wcol >= 0 else np.zeros(len(q))
            qs = q[np.lexsort((va, keys))]
            budget = -1 if max_pairs < 0 else max_pairs - sum(len(x) for x in outs_a)
            a, b, complete = _query_run(self.sig, qs, probe, gi, self.grouped, self.nb, self.w, self.r,
                                        self.wcol, self.fcols, self.tk, self.tv, self.ustart, self.ent_t,
                                        self.ent_v, self.ent_f, self.tidx, self.gptr, self.gkey, budget)
            if not complete:
                return None
            outs_a.append(a)
            outs_b.append(b)
        return np.concatenate(outs_a), np.concatenate(outs_b)


@njit(cache=True)
def _query_keys(sig, q, probe, gi, grouped, nb, w):
    """The bucket key (x-anchor cell of grid gi, hashed cells) of every query: its sort key."""
    keys = np.empty(len(q), np.uint64)
    cells = np.empty(max(nb, 1), np.int64)
    for k in range(len(q)):
        a = q[k]
        for d in range(nb):
            cells[d] = _cell(sig[a, d], w)
        keys[k] = _key(probe[a, gi] if grouped else 0, cells, nb)
    return keys


@njit(cache=True)
def _advance(v, lo, hi, x):
    """The first index in [lo, hi) with v >= x, v[lo:hi] sorted: gallop from lo (the previous
    position of a forward sweep), then bisect."""
    step = 1
    while lo + step <= hi - 1 and v[lo + step - 1] < x:
        lo += step
        step *= 2
    return _first_at_least(v, lo, min(lo + step, hi), x)


@njit(cache=True)
def _same_run(sig, a, b, probe, gi, grouped, nb, w):
    if grouped and probe[a, gi] != probe[b, gi]:
        return False
    for d in range(nb):
        if _cell(sig[a, d], w) != _cell(sig[b, d], w):
            return False
    return True


@njit(cache=True)
def _found_in_grid0(sig, a, b, probe, nb, w, r, wcol, gptr, gkey):
    """Whether the grid-0 pass returns (a, b) (b passes the height tests): b has an entry in
    a's grid-0 cell, in a bucket a probes (hashed cells within 1), inside a's window."""
    has = False
    for s in range(gptr[b], gptr[b + 1]):
        if gkey[s] == probe[a, 0]:
            has = True
    if not has:
        return False
    for d in range(nb):
        if abs(_cell(sig[a, d], w) - _cell(sig[b, d], w)) > 1:
            return False
    if wcol >= 0:
        va, vb = sig[a, wcol], sig[b, wcol]
        if not (vb >= va - r and vb < np.nextafter(va + r, np.inf)):
            return False
    return True


@njit(cache=True)
def _query_run(sig, qs, probe, gi, grouped, nb, w, r, wcol, fcols, tk, tv, ustart, ent_t, ent_v, ent_f,
               tidx, gptr, gkey, max_pairs):
    """The pairs of the sorted queries `qs` through x grid `gi` (HeightGrid.query), and False
    instead of all of them once there are more than `max_pairs` (>= 0)."""
    m = sig.shape[1]
    nf = len(fcols)
    cap = max(16, len(qs))
    out_a = np.empty(cap, np.int64)
    out_b = np.empty(cap, np.int64)
    cnt = 0
    cells = np.empty(max(nb, 1), np.int64)
    cur = np.empty(max(nb, 1), np.int64)
    nprobe = 3 ** nb
    i = 0
    while i < len(qs):
        a0 = qs[i]
        j = i + 1
        while j < len(qs) and _same_run(sig, a0, qs[j], probe, gi, grouped, nb, w):
            j += 1
        for d in range(nb):
            cells[d] = _cell(sig[a0, d], w)
        g = probe[a0, gi] if grouped else 0
        for code in range(nprobe):
            c = code
            for d in range(nb):
                cur[d] = cells[d] + (c % 3) - 1
                c //= 3
            bkt = _lookup(tk, tv, _key(g, cur, nb))
            if bkt < 0:
                continue
            lo, hi = ustart[bkt], ustart[bkt + 1]
            s0, s1 = lo, lo
            for k in range(i, j):            # va ascending: both window ends move forwards
                a = qs[k]
                if wcol >= 0:
                    va = sig[a, wcol]
                    s0 = _advance(ent_v, s0, hi, va - r)
                    s1 = _advance(ent_v, max(s0, s1), hi, np.nextafter(va + r, np.inf))
                else:
                    s0, s1 = lo, hi
                # the first three filter columns without branches (most entries fail one of
                # them: a mispredicted branch per entry would cost more than the three tests)
                q0 = sig[a, fcols[0]] if nf > 0 else 0.0
                q1 = sig[a, fcols[1]] if nf > 1 else 0.0
                q2 = sig[a, fcols[2]] if nf > 2 else 0.0
                for e in range(s0, s1):
                    if nf > 2:
                        if not ((abs(ent_f[0, e] - q0) < r) & (abs(ent_f[1, e] - q1) < r)
                                & (abs(ent_f[2, e] - q2) < r)):
                            continue
                    ok = True
                    for f in range(nf):              # contiguous: the entries' own copies
                        if abs(ent_f[f, e] - sig[a, fcols[f]]) >= r:
                            ok = False
                            break
                    if not ok:
                        continue
                    # the complete height test (also what the window and filter columns passed)
                    b = tidx[ent_t[e]]
                    for d in range(m):
                        if abs(sig[a, d] - sig[b, d]) >= r:
                            ok = False
                            break
                    if not ok or (gi == 1 and _found_in_grid0(sig, a, b, probe, nb, w, r, wcol, gptr, gkey)):
                        continue
                    if cnt == max_pairs:
                        return out_a[:0], out_b[:0], False
                    if cnt == cap:
                        cap *= 2
                        na = np.empty(cap, np.int64)
                        nb_ = np.empty(cap, np.int64)
                        na[:cnt] = out_a[:cnt]
                        nb_[:cnt] = out_b[:cnt]
                        out_a, out_b = na, nb_
                    out_a[cnt] = a
                    out_b[cnt] = b
                    cnt += 1
        i = j
    return out_a[:cnt], out_b[:cnt], True
