"""Numba kernels of the compiled transfer count (see reference.py for the readable algorithm).

Row occupations are int64 bit masks (≤ 62 columns). A graph node is a canonical boundary state —
the K rows below the next row, rotated to their lexicographic minimum — plus jc = min(j, floor_rows).
Counts are exact: every histogram coefficient is kept modulo a few primes p < 2^62 (the recursion
only adds, so a + b < 2^63 never overflows) and reconstructed by the CRT in Python; a float64
channel bounds the result, checks the reconstruction, and decides how many primes are needed.
"""
from __future__ import annotations

import numpy as np
from numba import njit



@njit(cache=True, inline="always")
def rot(m, t, w):
    """Rotate row mask m by t columns (0 ≤ t < w)."""
    if t == 0:
        return m
    full = (np.int64(1) << w) - 1
    return ((m << t) | (m >> (w - t))) & full


@njit(cache=True)
def canonicalize(rows, w, out):
    """out <- the rotation of `rows` that is lexicographically smallest; returns that rotation."""
    k = rows.shape[0]
    best_t = 0
    for i in range(k):
        out[i] = rows[i]
    for t in range(1, w):
        # compare rotate(rows, t) with out, lexicographically
        better = False
        for i in range(k):
            v = rot(rows[i], t, w)
            if v < out[i]:
                better = True
                break
            if v > out[i]:
                break
        if better:
            best_t = t
            for i in range(k):
                out[i] = rot(rows[i], t, w)
    return best_t


@njit(cache=True)
def allowed(state, p, on_floor, pat_cols, excl, lsup, rsup, k, w, has_l, has_r):
    """Can pattern index p be the next row on top of `state` (state[0] = the row just below)?"""
    ncols = 0
    for a in range(pat_cols.shape[1]):
        c = pat_cols[p, a]
        if c < 0:
            break
        ncols += 1
        for dy in range(1, k):
            if state[dy - 1] & excl[c, dy]:
                return False
    if on_floor or ncols == 0:
        return True
    for a in range(ncols):
        c = pat_cols[p, a]
        hl = False
        hr = False
        for dy in range(1, k + 1):
            if state[dy - 1] & lsup[c, dy]:
                hl = True
            if state[dy - 1] & rsup[c, dy]:
                hr = True
        has_l[a] = hl
        has_r[a] = hr
    for a in range(ncols):
        if has_l[a] and has_r[a]:
            continue
        c = pat_cols[p, a]
        ok = False
        for b in range(ncols):   # bridge partner in the same row, K columns to the right/left
            cb = pat_cols[p, b]
            if has_l[a] and has_r[b] and cb == (c + k) % w:
                ok = True
            if has_r[a] and has_l[b] and cb == (c - k) % w:
                ok = True
        if not ok:
            return False
    return True


@njit(cache=True)
def _hash(key):
    h = np.int64(1469598103934665603)
    for x in key:
        h = (h ^ x) * np.int64(1099511628211)
        h ^= (h >> 29)
    return h


@njit(cache=True)
def _grow2(a, n):
    b = np.empty((n, a.shape[1]), dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def _grow1(a, n):
    b = np.empty(n, dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def build_graph(n, k, w, floor_rows, pats, pat_d, pat_cols, excl, lsup, rsup):
    """Explore the nodes reachable with ≤ n disks, in order of the fewest disks needed to reach
    them (bucketed Dijkstra: edge weight = disks in the row). Returns node keys (K rows + jc),
    mind (fewest disks to reach), and per node its out-edges (child, pattern index, rotation) in
    pattern order — the rank order of the sampler."""
    kk = k + 1
    cap_nodes = 1024
    keys = np.zeros((cap_nodes, kk), dtype=np.int64)
    mind = np.full(cap_nodes, n + 1, dtype=np.int64)
    expanded = np.zeros(cap_nodes, dtype=np.bool_)
    e_start = np.zeros(cap_nodes, dtype=np.int64)
    e_count = np.zeros(cap_nodes, dtype=np.int64)
    nn = 0
    tcap = 2048
    table = np.full(tcap, -1, dtype=np.int64)
    cap_e = 4096
    e_child = np.empty(cap_e, dtype=np.int64)
    e_pat = np.empty(cap_e, dtype=np.int64)
    e_rot = np.empty(cap_e, dtype=np.int64)
    ne = 0
    # bucket queue: linked lists of entries per mind value
    head = np.full(n + 2, -1, dtype=np.int64)
    cap_q = 4096
    q_node = np.empty(cap_q, dtype=np.int64)
    q_next = np.empty(cap_q, dtype=np.int64)
    nq = 0

    key = np.zeros(kk, dtype=np.int64)
    # root: K empty rows below row 0, jc = 0
    keys[0] = key
    mind[0] = 0
    nn = 1
    table[_hash(keys[0]) & (tcap - 1)] = 0
    q_node[0] = 0
    q_next[0] = -1
    head[0] = 0
    nq = 1

    shifted = np.zeros(k, dtype=np.int64)
    canon = np.zeros(k, dtype=np.int64)
    has_l = np.zeros(pat_cols.shape[1], dtype=np.bool_)
    has_r = np.zeros(pat_cols.shape[1], dtype=np.bool_)
    npat = pats.shape[0]
    for b in range(n + 1):
        while head[b] != -1:
            qe = head[b]
            head[b] = q_next[qe]
            v = q_node[qe]
            if expanded[v] or mind[v] != b:
                continue
            expanded[v] = True
            e_start[v] = ne
            jc = keys[v, k]
            state = keys[v, :k]
            dead = jc >= floor_rows
            for i in range(k):
                if state[i] != 0:
                    dead = False
            if dead:
                continue
            on_floor = jc < floor_rows
            jn = min(jc + 1, floor_rows)
            for p in range(npat):
                d = pat_d[p]
                if b + d > n:
                    break
                if not allowed(state, p, on_floor, pat_cols, excl, lsup, rsup, k, w,
                               has_l, has_r):
                    continue
                shifted[0] = pats[p]
                for i in range(1, k):
                    shifted[i] = state[i - 1]
                t = canonicalize(shifted, w, canon)
                for i in range(k):
                    key[i] = canon[i]
                key[k] = jn
                # look up / insert
                h = _hash(key) & (tcap - 1)
                c = -1
                while table[h] != -1:
                    u = table[h]
                    same = True
                    for i in range(kk):
                        if keys[u, i] != key[i]:
                            same = False
                            break
                    if same:
                        c = u
                        break
                    h = (h + 1) & (tcap - 1)
                if c == -1:
                    c = nn
                    if nn == cap_nodes:
                        cap_nodes *= 2
                        keys = _grow2(keys, cap_nodes)
                        mind = _grow1(mind, cap_nodes)
                        mind[nn:] = n + 1
                        expanded = _grow1(expanded, cap_nodes)
                        expanded[nn:] = False
                        e_start = _grow1(e_start, cap_nodes)
                        e_count = _grow1(e_count, cap_nodes)
                        e_count[nn:] = 0
                        e_start[nn:] = 0
                    keys[c] = key
                    nn += 1
                    table[h] = c
                    if 2 * nn > tcap:   # rehash
                        tcap *= 4
                        table = np.full(tcap, -1, dtype=np.int64)
                        for u in range(nn):
                            hh = _hash(keys[u]) & (tcap - 1)
                            while table[hh] != -1:
                                hh = (hh + 1) & (tcap - 1)
                            table[hh] = u
                if b + d < mind[c]:
                    mind[c] = b + d
                    if nq == cap_q:
                        cap_q *= 2
                        q_node = _grow1(q_node, cap_q)
                        q_next = _grow1(q_next, cap_q)
                    q_node[nq] = c
                    q_next[nq] = head[b + d]
                    head[b + d] = nq
                    nq += 1
                if ne == cap_e:
                    cap_e *= 2
                    e_child = _grow1(e_child, cap_e)
                    e_pat = _grow1(e_pat, cap_e)
                    e_rot = _grow1(e_rot, cap_e)
                e_child[ne] = c
                e_pat[ne] = p
                e_rot[ne] = t
                ne += 1
            e_count[v] = ne - e_start[v]
    return (keys[:nn].copy(), mind[:nn].copy(), e_start[:nn].copy(), e_count[:nn].copy(),
            e_child[:ne].copy(), e_pat[:ne].copy(), e_rot[:ne].copy())


@njit(cache=True)
def empty_chain_order(e_start, e_count, e_child, e_pat):
    """Node order in which the child by an empty row (pattern 0, same r) comes first."""
    nn = e_start.shape[0]
    elen = np.full(nn, -1, dtype=np.int64)
    for v in range(nn):
        # follow the chain of empty-row edges to its end, then fill lengths backwards
        u = v
        depth = 0
        while elen[u] == -1 and e_count[u] > 0 and e_pat[e_start[u]] == 0:
            u = e_child[e_start[u]]
            depth += 1
        base = elen[u] if elen[u] != -1 else 0
        u = v
        for i in range(depth):
            elen[u] = base + depth - i
            u = e_child[e_start[u]]
        if elen[v] == -1:
            elen[v] = base
    return np.argsort(elen, kind="mergesort")


@njit(cache=True)
def ranges(n, mind, order, e_start, e_count, e_child, e_pat, pat_d):
    """lo[v, r], ln[v, r]: exponent range of the histogram f(v, r) (ln = 0: no completion)."""
    nn = mind.shape[0]
    lo = np.zeros((nn, n + 1), dtype=np.int64)
    ln = np.zeros((nn, n + 1), dtype=np.int64)
    for v in range(nn):
        ln[v, 0] = 1
    for r in range(1, n + 1):
        for idx in range(nn):
            v = order[idx]
            if mind[v] > n - r:
                continue
            a = np.int64(1) << 62
            z = np.int64(-1)
            for e in range(e_start[v], e_start[v] + e_count[v]):
                d = pat_d[e_pat[e]]
                if d > r:
                    break
                c = e_child[e]
                if ln[c, r - d] == 0:
                    continue
                a = min(a, r - d + lo[c, r - d])
                z = max(z, r - d + lo[c, r - d] + ln[c, r - d] - 1)
            if z >= a:
                lo[v, r] = a
                ln[v, r] = z - a + 1
    return lo, ln


@njit(cache=True)
def transfer_dp(n, mind, order, e_start, e_count, e_child, e_pat, pat_d, lo, ln, off, primes,
                vals, fvals, tot, ftot):
    """f(v, r) for r = 0 … n, layer by layer: vals[off[v,r] + e - lo[v,r], i] = coefficient
    mod primes[i], fvals the float64 channel; tot/ftot the sums over e."""
    nn = mind.shape[0]
    npr = primes.shape[0]
    for r in range(n + 1):
        for idx in range(nn):
            v = order[idx]
            if mind[v] > n - r or ln[v, r] == 0:
                continue
            o = off[v, r]
            L = ln[v, r]
            for x in range(L):
                fvals[o + x] = 0.0
                for i in range(npr):
                    vals[o + x, i] = 0
            if r == 0:
                fvals[o] = 1.0
                for i in range(npr):
                    vals[o, i] = 1
            else:
                for e in range(e_start[v], e_start[v] + e_count[v]):
                    d = pat_d[e_pat[e]]
                    if d > r:
                        break
                    c = e_child[e]
                    lc = ln[c, r - d]
                    if lc == 0:
                        continue
                    oc = off[c, r - d]
                    # child exponent x' maps to r - d + lo_c + x' in the parent
                    sh = r - d + lo[c, r - d] - lo[v, r]
                    for x in range(lc):
                        fvals[o + sh + x] += fvals[oc + x]
                        for i in range(npr):
                            s = vals[o + sh + x, i] + vals[oc + x, i]
                            if s >= primes[i]:
                                s -= primes[i]
                            vals[o + sh + x, i] = s
            ft = 0.0
            for x in range(L):
                ft += fvals[o + x]
            ftot[v, r] = ft
            for i in range(npr):
                acc = np.int64(0)
                for x in range(L):
                    acc += vals[o + x, i]
                    if acc >= primes[i]:
                        acc -= primes[i]
                tot[v, r, i] = acc
    return 0


# -- sampling: exact counts in two base-2^62 limbs (value = hi·2^62 + lo), totals < 2^124 ----------
LIMB = np.int64(1) << 62


@njit(cache=True)
def limb_dp(n, mind, order, e_start, e_count, e_child, e_pat, pat_d, lo, ln, off, vals, tot):
    """The recursion of transfer_dp in exact two-limb integers: vals[., 0] = lo, vals[., 1] = hi.
    Needs every layer in memory (off from a keep-all layout)."""
    nn = mind.shape[0]
    for r in range(n + 1):
        for idx in range(nn):
            v = order[idx]
            if mind[v] > n - r or ln[v, r] == 0:
                continue
            o = off[v, r]
            L = ln[v, r]
            for x in range(L):
                vals[o + x, 0] = 0
                vals[o + x, 1] = 0
            if r == 0:
                vals[o, 0] = 1
            else:
                for e in range(e_start[v], e_start[v] + e_count[v]):
                    d = pat_d[e_pat[e]]
                    if d > r:
                        break
                    c = e_child[e]
                    lc = ln[c, r - d]
                    if lc == 0:
                        continue
                    oc = off[c, r - d]
                    sh = r - d + lo[c, r - d] - lo[v, r]
                    for x in range(lc):
                        a = vals[o + sh + x, 0] + vals[oc + x, 0]
                        h = vals[o + sh + x, 1] + vals[oc + x, 1]
                        if a >= LIMB:
                            a -= LIMB
                            h += 1
                        vals[o + sh + x, 0] = a
                        vals[o + sh + x, 1] = h
            a = np.int64(0)
            h = np.int64(0)
            for x in range(L):
                a += vals[o + x, 0]
                h += vals[o + x, 1]
                if a >= LIMB:
                    a -= LIMB
                    h += 1
            tot[v, r, 0] = a
            tot[v, r, 1] = h
    return 0


@njit(cache=True)
def _rows_to_sites(rows, nrows, w, out):
    m = 0
    for j in range(nrows):
        x = rows[j]
        for c in range(w):
            if (x >> c) & 1:
                out[m, 0] = c
                out[m, 1] = j
                m += 1
    return m


@njit(cache=True, inline="always")
def _count_of(c, rr, tgt, tot, vals, lo, ln, off):
    """(lo, hi) limbs of the count of child c with rr disks; if tgt ≥ 0 only the completions
    that give the parent the height-sum offset tgt (child offset tgt - rr)."""
    if tgt < 0:
        return tot[c, rr, 0], tot[c, rr, 1]
    x = tgt - rr - lo[c, rr]
    if 0 <= x < ln[c, rr]:
        return vals[off[c, rr] + x, 0], vals[off[c, rr] + x, 1]
    return np.int64(0), np.int64(0)


@njit(cache=True)
def unrank_many(ranks, targets, n, w, maxrows, e_start, e_count, e_child, e_pat, e_rot, pats,
                pat_d, tot, vals, lo, ln, off, out):
    """out[q] <- the configuration of rank (ranks[q, 1]·2^62 + ranks[q, 0]); if targets[q] ≥ 0 the
    rank is among the configurations with height sum targets[q] (stratified). Returns 0, or q+1
    on a failure."""
    rows = np.zeros(maxrows, dtype=np.int64)
    for q in range(ranks.shape[0]):
        rl = ranks[q, 0]
        rh = ranks[q, 1]
        tgt = targets[q]
        v = 0
        r = n
        t = 0
        j = 0
        while r > 0:
            found = -1
            for e in range(e_start[v], e_start[v] + e_count[v]):
                d = pat_d[e_pat[e]]
                if d > r:
                    break
                cl, ch = _count_of(e_child[e], r - d, tgt, tot, vals, lo, ln, off)
                if rh < ch or (rh == ch and rl < cl):
                    found = e
                    break
                rl -= cl
                rh -= ch
                if rl < 0:
                    rl += LIMB
                    rh -= 1
            if found < 0 or j >= maxrows:
                return q + 1
            p = e_pat[found]
            d = pat_d[p]
            rows[j] = rot(pats[p], (w - t) % w, w)
            j += 1
            if tgt >= 0:
                tgt -= r - d
            t = (t + e_rot[found]) % w
            v = e_child[found]
            r -= d
        _rows_to_sites(rows, j, w, out[q])
    return 0


@njit(cache=True)
def rank_one(rows, nrows, within, n, w, e_start, e_count, e_child, e_pat, e_rot, pats, pat_d,
             tot, vals, lo, ln, off):
    """Rank (lo, hi limbs) of the configuration given by its row masks; hi = -1 if unstable."""
    v = 0
    r = n
    t = 0
    al = np.int64(0)
    ah = np.int64(0)
    tgt = np.int64(-1)
    if within:
        tgt = 0
        for j in range(nrows):
            x = rows[j]
            cnt = 0
            while x:
                cnt += x & 1
                x >>= 1
            tgt += j * cnt
    for j in range(nrows):
        want = rot(rows[j], t, w)
        found = -1
        for e in range(e_start[v], e_start[v] + e_count[v]):
            p = e_pat[e]
            d = pat_d[p]
            if d > r:
                break
            if pats[p] == want:
                found = e
                break
            cl, ch = _count_of(e_child[e], r - d, tgt, tot, vals, lo, ln, off)
            al += cl
            ah += ch
            if al >= LIMB:
                al -= LIMB
                ah += 1
        if found < 0:
            return np.int64(0), np.int64(-1)
        d = pat_d[e_pat[found]]
        if tgt >= 0:
            tgt -= r - d
        t = (t + e_rot[found]) % w
        v = e_child[found]
        r -= d
    if r != 0:
        return np.int64(0), np.int64(-1)
    return al, ah
