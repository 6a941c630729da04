"""Grid hash of sorted heights and x-anchor cells: the candidate index of the edge-free deduplication.

For regular configurations (disks pairwise >= 2 delta apart) A ~ B implies that the sorted heights
agree to < delta in every component (dedup.signature), and that A's top disk and its partner in B
share an x-anchor cell (dedup._anchor_groups). The index turns both necessary conditions into hash
keys: a query reads its probed windows, whose entries grow with the density of the indexed set
(about linearly: cheap entries, see x words), not the whole set (a k-d tree on the sorted heights
costs about in proportion to it: too many correlated dimensions for its pruning).

* Columns. `sig` holds the sorted heights in *check order* (`check_order`): the top height, then
  every third rank downwards, then the rest; the first `nb` columns are hashed, column `nb` orders a
  bucket (window), the next `NF` are copied next to the entries (a contiguous scan), the others
  are read from `sig` for the few survivors.
* Buckets. Cell of a height v: floor(v / w), w = r (1 + 1e-6) >= r. If |v - v'| < r the cells differ
  by at most 1, so a query probes the 3^nb neighbouring cells of its own. A configuration of the
  indexed set is entered once per x-anchor cell of its top window (`anchor_cells`, radius delta only)
  or once (group 0); a query probes its top disk's cell in both shifted x grids. A bucket's entries
  are sorted by the window column, so only those within r of the query's value are scanned.
* x words (radius delta, `x_words`). Each entry carries a 64-bit word of the x-anchor cells of
  three more height ranks (m-2, m-3, m-4), each query the matching word of its own disks of those
  ranks: A ~ B needs a common bit in each of the three fields. The scan tests that first, without
  branches: one AND per entry, ~3 % of the scanned synthetic entries pass (the first three height
  columns passed ~12 %), so an entry costs ~2 ns and 2 hashed heights (9 buckets per x grid) beat 3
  (27): the windows, not the entries, were the cost (docs/benchmarks.md, "Analysis at depth").
* Sub-cells (large indexes without x words, `default_subcells`). Inside a bucket the entries are sorted by the
  cells of `nsub` more columns first, then by the window column: a query sweeps 3^nsub windows
  per bucket (its sub-cells +-1), skipping the entries of the other sub-cells without a hash
  lookup. The windows of a fixed set of hashed cells grow with the density of the indexed set
  (1,365 entries per query and grid at 1.7e6 indexed synthetic minima, 342 at 4.3e5): one
  sub-cell column halves them.
* Scan. The x words (or, without them, the first three filter columns) are tested without
  branches and the survivors' positions compacted into a small buffer, which the remaining tests
  then read.
* Keys. (group, cells) are mixed into a 64-bit key; two tuples sharing a key only merge buckets,
  which adds candidates, never loses one, so the result is exact whatever the hash.

Every returned pair passes the complete test |sig_A - sig_B| < r in every column; the caller then
applies the exact test (`verify_pairs`).
"""
from __future__ import annotations

import numpy as np
from numba import njit

NF = 8                                   # columns copied next to the entries (contiguous scan)
MAX_SUB = 3                              # sub-cell columns inside a bucket: 3^nsub windows per bucket
SUB1_FROM = 1_500_000                    # indexed configurations from which one sub-cell column
_DIGIT_BITS = 20                         # bits per sub-cell digit of an entry's code
_DIGIT = 1 << _DIGIT_BITS
GROUPED_HASHED = 2                       # default hashed heights with x-anchor cells and x words (radius delta)
UNGROUPED_HASHED = 3                     # default hashed heights without them (radius 2 delta)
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


X_FIELD_BITS = 21                        # bits per field of an x word (a cell c sets bit c % 21)
X_FIELDS = 3                             # fields per 64-bit word: height ranks m-2, m-3, m-4
_X_FIELD = (1 << X_FIELD_BITS) - 1
_XF0 = np.uint64(_X_FIELD)
_XF1 = np.uint64(_X_FIELD << X_FIELD_BITS)
_XF2 = np.uint64(_X_FIELD << (2 * X_FIELD_BITS))


@njit(cache=True)
def x_words(p, width, delta):
    """(entry word, query word) of every configuration: x-anchor cells of three more disks as bits,
    a necessary condition for A ~ B (regular, radius delta) tested with one AND per entry.

    Field f is about height rank k = m-2-f (the anchors below the top one, which the keys use). As
    for the top anchor (`anchor_cells`): A's disk of rank k has its partner in B within 2 delta
    (1 + 1e-9) of B's rank-k height, at periodic |dx| < delta, so the two share a cell of one of the
    two shifted x grids. The query word of A sets, in field f, the bits of its rank-k disk's cell in
    both grids; the entry word of B the bits of both grids' cells of every disk of B's rank-k
    window. A ~ B implies (entry(B) & query(A)) has a bit in every field (cell c sets bit c % 21:
    a shared cell is a shared bit whatever the grid size; merged cells only add candidates).
    Fields without a rank (m < 4) have bit 0 set in both words (always pass)."""
    n, m = p.shape[0], p.shape[1]
    ncx = int(np.floor(width / (2 * delta * (1 + 1e-9))))
    w = width / max(ncx, 1)
    ew = np.zeros(n, np.uint64)
    qw = np.zeros(n, np.uint64)
    top = np.empty(X_FIELDS + 1, np.int64)        # the X_FIELDS + 1 highest disks, highest first
    for c in range(n):
        nt = 0
        for d in range(m):                        # insertion into the short sorted list (no sort of all)
            y = p[c, d, 1]
            if nt < len(top) or y > p[c, top[nt - 1], 1]:
                t = min(nt, len(top) - 1)
                while t > 0 and p[c, top[t - 1], 1] < y:
                    top[t] = top[t - 1]
                    t -= 1
                top[t] = d
                nt = min(nt + 1, len(top))
        e_c = np.uint64(0)
        q_c = np.uint64(0)
        for f in range(X_FIELDS):
            shift = np.uint64(X_FIELD_BITS * f)
            k = m - 2 - f
            if k < 0 or ncx < 2:
                e_c |= np.uint64(1) << shift
                q_c |= np.uint64(1) << shift
                continue
            dk = top[m - 1 - k]                   # rank k = the (m-1-k)-th highest (ties: any)
            s_k = p[c, dk, 1]
            for g in range(2):
                q_c |= np.uint64(1) << (shift + np.uint64(_xcell(p[c, dk, 0], g, w, ncx, width) % X_FIELD_BITS))
            for d in range(m):
                if abs(p[c, d, 1] - s_k) < 2 * delta * (1 + 1e-9):
                    for g in range(2):
                        e_c |= np.uint64(1) << (shift + np.uint64(_xcell(p[c, d, 0], g, w, ncx, width) % X_FIELD_BITS))
        ew[c] = e_c
        qw[c] = q_c
    return ew, qw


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


class HeightGrid:
    """The index of one set `tidx` of regular configurations for queries at radius r."""

    def __init__(self, sig, tidx, r, nb, grouped=False, gptr=None, gkey=None, nsub=None, xw=None):
        m = sig.shape[1]
        self.sig, self.tidx, self.r = sig, np.asarray(tidx, np.int64), float(r)
        self.nb = nb = min(nb, m, MAX_HASHED)
        self.grouped = grouped
        self.w = self.r * (1 + 1e-6)
        self.wcol = nb if m > nb else (0 if m else -1)
        nsub = default_subcells(len(self.tidx), xw is not None) if nsub is None else nsub
        self.scols = np.arange(nb + 1, min(m, nb + 1 + min(nsub, MAX_SUB)), dtype=np.int64)
        self.fcols = np.arange(nb + 1 + len(self.scols), min(m, nb + 1 + len(self.scols) + NF), dtype=np.int64)
        if gptr is None:
            gptr, gkey = np.zeros(1, np.int64), np.zeros(0, np.int64)
        self.gptr, self.gkey = gptr, gkey
        ent_t, ent_k = _entries(sig, self.tidx, gptr, gkey, grouped, nb, self.w)
        cfg = self.tidx[ent_t]
        v = sig[cfg, self.wcol] if self.wcol >= 0 else np.zeros(len(ent_t))
        self.base = np.zeros(len(self.scols), np.int64)
        ent_c = np.zeros(len(ent_t), np.int64)
        if len(self.scols) and len(cfg):
            cells = np.floor(sig[self.tidx][:, self.scols] / self.w)
            lo, hi = cells.min(axis=0), cells.max(axis=0)
            if np.all(hi - lo <= _DIGIT - 4):          # else no sub-cells (absurd heights)
                self.base = lo.astype(np.int64) - 2
                ent_c = _subcodes(sig, cfg, self.scols, self.w, self.base)
            else:
                self.scols = self.scols[:0]
        o = np.lexsort((v, ent_c, ent_k))
        self.ent_t, self.ent_v, ent_k = ent_t[o], np.ascontiguousarray(v[o]), ent_k[o]
        self.ent_c = np.ascontiguousarray(ent_c[o])
        # column-major: the first filter column of a window is one contiguous run; gathered
        # column by column (no temporary of every column of every entry: 1.7 GB at 10^7 minima)
        self.ent_f = np.empty((len(self.fcols), len(o)))
        cfg_o = cfg[o]
        for f, c in enumerate(self.fcols):
            self.ent_f[f] = sig[cfg_o, c]
        # x words (radius <= delta only, `x_words`): the entries' copies, contiguous like ent_v
        self.use_x = xw is not None
        self.ent_x = np.ascontiguousarray(xw[0][cfg_o]) if self.use_x else np.zeros(0, np.uint64)
        self.qw = xw[1] if self.use_x else np.zeros(0, np.uint64)
        cut = np.flatnonzero(ent_k[1:] != ent_k[:-1]) + 1
        self.ustart = np.concatenate([[0], cut, [len(ent_k)]]).astype(np.int64)
        self.tk, self.tv = _table(ent_k[self.ustart[:-1]] if len(ent_k) else ent_k)
        # queries, bucket lookups, buckets hit, window entries scanned, past the first (branch-free)
        # test (x words, or without them the first 3 filter columns), past all NF filter columns
        self.stats = np.zeros(6, np.int64)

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
            qc = _subcodes(self.sig, q, self.scols, self.w, self.base, True)
            qs = q[np.lexsort((va, qc, keys))]
            budget = -1 if max_pairs < 0 else max_pairs - sum(len(x) for x in outs_a)
            a, b, complete = _query_run(self.sig, qs, probe, gi, self.grouped, self.nb, self.w, self.r,
                                        self.wcol, self.scols, self.base, self.fcols, self.tk, self.tv,
                                        self.ustart, self.ent_t, self.ent_c, self.ent_v, self.ent_f, self.tidx,
                                        self.gptr, self.gkey, self.use_x, self.ent_x, self.qw, budget,
                                        self.stats)
            if not complete:
                return None
            outs_a.append(a)
            outs_b.append(b)
        return np.concatenate(outs_a), np.concatenate(outs_b)


def default_subcells(n_indexed, x_words=False):
    """Sub-cell columns of an index of `n_indexed` configurations: none below SUB1_FROM (the
    3^nsub window searches per bucket cost more than the entries they skip), one above (the
    windows grow with the density); none with x words at any size (a scanned entry costs one AND,
    so the extra windows never pay). Measured on the synthetic benchmark sets: docs/benchmarks.md,
    "Analysis at depth"."""
    return 0 if x_words or n_indexed < SUB1_FROM else 1


@njit(cache=True)
def _subcodes(sig, rows, scols, w, base, clip=False):
    """Mixed-radix code of the sub-cells floor(v / w) - base of the columns `scols` (digits of
    _DIGIT_BITS bits). Entries' digits are >= 2 and <= _DIGIT - 3 (checked by the caller); a
    query's digits are clipped to [1, _DIGIT - 2], so that a digit +-1 never carries into the next
    one, and a clipped digit only adds candidates (it matches no entry or a neighbouring cell)."""
    out = np.zeros(len(rows), np.int64)
    for k in range(len(rows)):
        code = 0
        for d in range(len(scols)):
            c = _cell(sig[rows[k], scols[d]], w) - base[d]
            if clip:
                c = min(max(c, 1), _DIGIT - 2)
            code |= c << (_DIGIT_BITS * d)
        out[k] = code
    return out


@njit(cache=True)
def _advance2(c, v, lo, hi, ct, x):
    """The first index in [lo, hi) with (c, v) >= (ct, x) lexicographically, (c, v)[lo:hi]
    sorted: gallop from lo (the previous position of a forward sweep), then bisect."""
    step = 1
    while lo + step <= hi - 1 and (c[lo + step - 1] < ct or (c[lo + step - 1] == ct and v[lo + step - 1] < x)):
        lo += step
        step *= 2
    h = min(lo + step, hi)
    while lo < h:
        mid = (lo + h) >> 1
        if c[mid] < ct or (c[mid] == ct and v[mid] < x):
            lo = mid + 1
        else:
            h = mid
    return lo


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
def _query_run(sig, qs, probe, gi, grouped, nb, w, r, wcol, scols, base, fcols, tk, tv, ustart, ent_t, ent_c,
               ent_v, ent_f, tidx, gptr, gkey, use_x, ent_x, qw, max_pairs, stats):
    """The pairs of the sorted queries `qs` through x grid `gi` (HeightGrid.query), and False
    instead of all of them once there are more than `max_pairs` (>= 0). Adds to `stats` the
    queries, bucket lookups, buckets hit, window entries scanned and the entries past the first
    test and all NF filter columns (HeightGrid.stats). With `use_x` the first test is the x words'
    (one AND of two words per entry, ~3 % of the entries pass on the synthetic sets), else the
    first three filter columns."""
    m = sig.shape[1]
    nf = len(fcols)
    ns = len(scols)
    nsw = 3 ** ns
    off = np.zeros(nsw, np.int64)               # code offsets of the 3^ns neighbouring sub-cells
    for o in range(nsw):
        c = o
        for d in range(ns):
            off[o] += ((c % 3) - 1) << (_DIGIT_BITS * d)
            c //= 3
    s0 = np.empty(nsw, np.int64)
    s1 = np.empty(nsw, np.int64)
    cap = max(16, len(qs))
    out_a = np.empty(cap, np.int64)
    out_b = np.empty(cap, np.int64)
    cnt = 0
    cells = np.empty(max(nb, 1), np.int64)
    cur = np.empty(max(nb, 1), np.int64)
    CH = 256
    buf = np.empty(CH, np.int64)
    f0 = ent_f[0] if nf > 2 else ent_v
    f1 = ent_f[1] if nf > 2 else ent_v
    f2 = ent_f[2] if nf > 2 else ent_v
    nprobe = 3 ** nb
    stats[0] += len(qs)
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
            stats[1] += 1
            if bkt < 0:
                continue
            stats[2] += 1
            lo, hi = ustart[bkt], ustart[bkt + 1]
            for o in range(nsw):
                s0[o] = lo
                s1[o] = lo
            for k in range(i, j):            # (sub-code, va) ascending: every window end moves forwards
                a = qs[k]
                qc = 0
                for d in range(ns):
                    x = _cell(sig[a, scols[d]], w) - base[d]
                    qc |= min(max(x, 1), _DIGIT - 2) << (_DIGIT_BITS * d)
                va = sig[a, wcol] if wcol >= 0 else 0.0
                # the first three filter columns without branches, compacted into buf (most
                # entries fail one of them: a mispredicted branch per entry would cost more)
                q0 = sig[a, fcols[0]] if nf > 2 else 0.0
                q1 = sig[a, fcols[1]] if nf > 2 else 0.0
                q2 = sig[a, fcols[2]] if nf > 2 else 0.0
                qx = qw[a] if use_x else np.uint64(0)
                f_from = 0 if use_x else (3 if nf > 2 else 0)
                for o in range(nsw):
                    if wcol >= 0:
                        ct = qc + off[o]
                        s0[o] = _advance2(ent_c, ent_v, s0[o], hi, ct, va - r)
                        s1[o] = _advance2(ent_c, ent_v, max(s0[o], s1[o]), hi, ct, np.nextafter(va + r, np.inf))
                        e_lo, e_hi = s0[o], s1[o]
                    else:
                        e_lo, e_hi = lo, hi
                    stats[3] += e_hi - e_lo
                    for e0 in range(e_lo, e_hi, CH):
                        e1 = min(e0 + CH, e_hi)
                        nc = 0
                        if use_x:
                            for e in range(e0, e1):
                                xb = ent_x[e] & qx
                                buf[nc] = e
                                nc += np.int64(((xb & _XF0) != 0) & ((xb & _XF1) != 0) & ((xb & _XF2) != 0))
                        elif nf > 2:
                            for e in range(e0, e1):
                                buf[nc] = e
                                nc += np.int64((abs(f0[e] - q0) < r) & (abs(f1[e] - q1) < r) & (abs(f2[e] - q2) < r))
                        else:
                            for e in range(e0, e1):
                                buf[nc] = e
                                nc += 1
                        stats[4] += nc
                        for t in range(nc):
                            e = buf[t]
                            ok = True
                            for f in range(f_from, nf):     # contiguous: the entries' own copies
                                if abs(ent_f[f, e] - sig[a, fcols[f]]) >= r:
                                    ok = False
                                    break
                            if not ok:
                                continue
                            stats[5] += 1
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
