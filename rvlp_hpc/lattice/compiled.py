"""The compiled (Numba) transfer engine: same interface and same rank order as reference.py."""
from __future__ import annotations

import time

import numpy as np

from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice import kernels as kr
from rvlp_hpc.lattice.model import LatticeModel, row_patterns
from rvlp_hpc.lattice.reference import RowGeometry


def _is_prime(n: int) -> bool:
    if n < 2:
        return False
    small = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41)
    for p in small:
        if n % p == 0:
            return n == p
    d, s = n - 1, 0
    while d % 2 == 0:
        d //= 2
        s += 1
    for a in small:   # deterministic for n < 3.3e24
        x = pow(a, d, n)
        if x in (1, n - 1):
            continue
        for _ in range(s - 1):
            x = x * x % n
            if x == n - 1:
                break
        else:
            return False
    return True


def _primes_below(bound: int, count: int) -> list[int]:
    out, c = [], bound - 1
    while len(out) < count:
        if _is_prime(c):
            out.append(c)
        c -= 2 if c % 2 else 1
    return out


# Moduli: the largest primes below 2^62, so that a + b < 2^63 for residues a, b.
PRIMES = _primes_below(2**62, 8)
MAX_BYTES = 3 * 2**30      # counting: keep every layer in memory below this, else the top layers
SAMPLER_MAX_BYTES = 8 * 2**30   # sampling: the two-limb table of every layer


def crt(residues: np.ndarray, primes) -> list[int]:
    """Garner's CRT: residues (m, P) -> Python ints in [0, Π p)."""
    out = []
    inv = []
    m = 1
    for p in primes:
        inv.append(pow(m % p, -1, p) if m > 1 else 1)
        m *= p
    for row in residues.tolist():
        x, m = row[0], primes[0]
        for i in range(1, len(primes)):
            p = primes[i]
            x += m * (((row[i] - x) * inv[i]) % p)
            m *= p
        out.append(x)
    return out


class CompiledTransfer:
    """Transfer graph + layer-by-layer DP in Numba; exact values by the CRT on demand."""

    def __init__(self, model: LatticeModel, keep_all: bool | None = None, n_primes: int = 2):
        t0 = time.perf_counter()
        self.model = model
        self.geom = RowGeometry(model)          # for prefix replays (rare, small)
        k, w, n = model.resolution, model.columns, model.n
        self.k, self.w, self.n = k, w, n
        self.empty = (0,) * k
        pats = row_patterns(model)
        self.pats = np.array(pats, dtype=np.int64)
        self.pat_d = np.array([bin(p).count("1") for p in pats], dtype=np.int64)
        self.pat_cols = np.full((len(pats), model.max_per_row), -1, dtype=np.int64)
        for a, p in enumerate(pats):
            cols = [c for c in range(w) if p >> c & 1]
            self.pat_cols[a, : len(cols)] = cols
        g = self.geom
        self.excl = np.array(g.excl, dtype=np.int64)
        self.lsup = np.array(g.lsup, dtype=np.int64)
        self.rsup = np.array(g.rsup, dtype=np.int64)
        (self.keys, self.mind, self.e_start, self.e_count, self.e_child, self.e_pat,
         self.e_rot) = kr.build_graph(n, k, w, model.floor_rows, self.pats, self.pat_d,
                                      self.pat_cols, self.excl, self.lsup, self.rsup)
        self.node_of = {tuple(row): v for v, row in enumerate(self.keys.tolist())}
        self.order = kr.empty_chain_order(self.e_start, self.e_count, self.e_child, self.e_pat)
        self.lo, self.ln = kr.ranges(n, self.mind, self.order, self.e_start, self.e_count,
                                     self.e_child, self.e_pat, self.pat_d)
        self.graph_seconds = time.perf_counter() - t0
        self._keep_all = keep_all
        self._run(n_primes)
        self.seconds = time.perf_counter() - t0

    # -- the DP ------------------------------------------------------------------------------
    def _layout(self, n_primes):
        n, ln = self.n, self.ln
        sizes = ln.sum(axis=0)                      # per layer r
        per = 8 * (n_primes + 1)
        keep_all = self._keep_all
        if keep_all is None:
            keep_all = int(sizes.sum()) * per <= MAX_BYTES
        r_keep = 0 if keep_all else max(0, n - 4 * self.model.max_per_row - 1)
        ring = self.model.max_per_row + 1
        cap_ring = int(sizes[:r_keep].max()) if r_keep > 0 else 0
        base = np.zeros(n + 1, dtype=np.int64)
        pos = ring * cap_ring
        for r in range(n + 1):
            if r < r_keep:
                base[r] = (r % ring) * cap_ring
            else:
                base[r] = pos
                pos += int(sizes[r])
        within = np.cumsum(ln, axis=0) - ln        # exclusive prefix sums over nodes
        off = within + base[None, :]
        return off, int(pos), r_keep

    def _run(self, n_primes):
        while True:
            primes = np.array(PRIMES[:n_primes], dtype=np.int64)
            off, size, r_keep = self._layout(n_primes)
            nn = len(self.mind)
            vals = np.zeros((max(size, 1), n_primes), dtype=np.int64)
            fvals = np.zeros(max(size, 1), dtype=np.float64)
            tot = np.zeros((nn, self.n + 1, n_primes), dtype=np.int64)
            ftot = np.zeros((nn, self.n + 1), dtype=np.float64)
            kr.transfer_dp(self.n, self.mind, self.order, self.e_start, self.e_count,
                           self.e_child, self.e_pat, self.pat_d, self.lo, self.ln, off, primes,
                           vals, fvals, tot, ftot)
            bound = float(ftot.max()) * (1 + 1e-9) + 1
            modulus = 1
            for p in PRIMES[:n_primes]:
                modulus *= p
            if bound * 4 < modulus:
                break
            # not enough moduli for exact reconstruction: more primes, same graph
            need = int(np.log2(bound) + 3) // 61 + 1
            if need > len(PRIMES):
                raise UserError("lattice: counts exceed the supported 2^490")
            n_primes = max(need, n_primes + 1)
        self.primes = [int(p) for p in primes]
        self.vals, self.fvals, self.tot, self.ftot, self.off = vals, fvals, tot, ftot, off
        self.r_keep = r_keep
        self.int64_exact = bound * 2 < self.primes[0]

    # -- the engine interface (same as ReferenceTransfer) --------------------------------------
    def node(self, state, jc) -> int:
        v = self.node_of.get(tuple(state) + (min(jc, self.model.floor_rows),))
        return -1 if v is None else v

    def _check_layer(self, r):
        if r < self.r_keep:
            raise UserError(f"lattice: layer r={r} was not kept in memory (model too large for "
                            f"a full table; subtrees are available for prefixes up to 4 rows)")

    def _check(self, value: int, approx: float) -> int:
        if abs(value - approx) > 1e-7 * approx + 1:   # pragma: no cover - would be a bug
            raise AssertionError(f"CRT reconstruction {value} disagrees with float {approx}")
        return value

    def poly(self, state, r, jc) -> tuple[int, ...]:
        v = self.node(state, jc)
        if v < 0 or r > self.n - self.mind[v] or self.ln[v, r] == 0:
            return self._poly_unlisted(state, r, jc) if v < 0 else ()
        self._check_layer(r)
        o, lo, L = self.off[v, r], self.lo[v, r], self.ln[v, r]
        exact = crt(self.vals[o:o + L], self.primes)
        approx = self.fvals[o:o + L]
        vals = [self._check(x, a) for x, a in zip(exact, approx)]
        return (0,) * int(lo) + tuple(vals)

    def _poly_unlisted(self, state, r, jc):
        # a state not in the graph (never reached with <= n disks): count it with the reference
        from rvlp_hpc.lattice.reference import ReferenceTransfer
        return ReferenceTransfer(self.model).poly(tuple(state), r, jc)

    def total(self, state, r, jc) -> int:
        v = self.node(state, jc)
        if v < 0:
            return sum(self._poly_unlisted(state, r, jc))
        if r > self.n - self.mind[v] or self.ln[v, r] == 0:
            return 0
        return self._check(crt(self.tot[v, r][None, :], self.primes)[0], self.ftot[v, r])

    def coefficient(self, state, r, jc, e) -> int:
        v = self.node(state, jc)
        if v < 0:
            poly = self._poly_unlisted(state, r, jc)
            return poly[e] if 0 <= e < len(poly) else 0
        if r > self.n - self.mind[v]:
            return 0
        x = e - self.lo[v, r]
        if not 0 <= x < self.ln[v, r]:
            return 0
        self._check_layer(r)
        o = self.off[v, r] + x
        return self._check(crt(self.vals[o:o + 1], self.primes)[0], self.fvals[o])

    def children(self, state, r, jc):
        v = self.node(state, jc)
        if v < 0:
            from rvlp_hpc.lattice.reference import ReferenceTransfer
            return ReferenceTransfer(self.model).children(tuple(state), r, jc)
        out = []
        for e in range(self.e_start[v], self.e_start[v] + self.e_count[v]):
            p = self.e_pat[e]
            d = int(self.pat_d[p])
            if d > r:
                break
            c = self.e_child[e]
            out.append((int(self.pats[p]), tuple(int(x) for x in self.keys[c, : self.k]),
                        int(self.e_rot[e]), d))
        return tuple(out)

    # -- fast sampling: exact two-limb counts (totals < 2^124) --------------------------------
    def sampling_tables(self):
        """Arrays for kernels.unrank_many / rank_one, or None if the counts need more than two
        62-bit limbs or the table does not fit in memory (then sampling uses Python integers)."""
        if hasattr(self, "_tables"):
            return self._tables
        self._tables = None
        bound = float(self.ftot.max()) * (1 + 1e-9) + 1
        if bound * 2 >= 2.0**124:
            return None
        keep = self._keep_all
        self._keep_all = True
        off, size, _ = self._layout(1)
        self._keep_all = keep
        if size * 16 > SAMPLER_MAX_BYTES:
            return None
        vals = np.zeros((max(size, 1), 2), dtype=np.int64)
        tot = np.zeros((len(self.mind), self.n + 1, 2), dtype=np.int64)
        kr.limb_dp(self.n, self.mind, self.order, self.e_start, self.e_count, self.e_child,
                   self.e_pat, self.pat_d, self.lo, self.ln, off, vals, tot)
        root = int(tot[0, self.n, 1]) * 2**62 + int(tot[0, self.n, 0])
        if root != self.total(self.empty, self.n, 0):   # pragma: no cover - would be a bug
            raise AssertionError("two-limb table disagrees with the CRT count")
        self._tables = (self.e_start, self.e_count, self.e_child, self.e_pat, self.e_rot,
                        self.pats, self.pat_d, tot, vals, self.lo, self.ln, off)
        return self._tables
