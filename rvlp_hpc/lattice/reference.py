"""Plain-Python row-by-row transfer count: the readable reference for the compiled kernels.

Configurations are built row by row from the floor up. Stability of a disk depends only on the K
rows below it and on its own row (bridges), so the state of the construction is the occupation of
the last K rows ("boundary"), reduced modulo horizontal rotation. With r disks still to place,

    f(state, r) = Σ_P  x^(r − |P|) · f(state', r − |P|),      f(·, 0) = 1,

over the row patterns P allowed on top of `state`, where state' = (P, state minus its lowest row).
f is a polynomial whose exponent is Σ (j − j_current) over the disks still to place, so the memo is
translation-invariant in height. A boundary of K empty rows above the floor is a dead end: no disk
above it could ever be supported. The floor rows (j < floor_rows) are stable unconditionally, so
the memo key also holds min(j, floor_rows).
"""
from __future__ import annotations

import sys
from functools import lru_cache

from rvlp_hpc.lattice.model import LatticeModel, canonical_state, row_patterns


class RowGeometry:
    """Per-column masks of the rows below: excluded sites and L/R support sites."""

    def __init__(self, model: LatticeModel):
        self.model = model
        k, w = model.resolution, model.columns
        self.k, self.w = k, w
        self.patterns = row_patterns(model)
        # excl[c][dy], lsup[c][dy], rsup[c][dy]: masks in row j - dy for a disk at column c of row j
        self.excl = [[0] * (k + 1) for _ in range(w)]
        self.lsup = [[0] * (k + 1) for _ in range(w)]
        self.rsup = [[0] * (k + 1) for _ in range(w)]
        for c in range(w):
            for dx, dy in model.exclusion_offsets:
                if dy > 0:
                    self.excl[c][dy] |= 1 << ((c + dx) % w)
            for dx, dy in model.left_offsets:
                self.lsup[c][-dy] |= 1 << ((c + dx) % w)
            for dx, dy in model.right_offsets:
                self.rsup[c][-dy] |= 1 << ((c + dx) % w)
        self.columns_of = {p: [c for c in range(w) if p >> c & 1] for p in self.patterns}

    def allowed(self, state: tuple[int, ...], pattern: int, on_floor: bool) -> bool:
        """Can `pattern` be the next row on top of `state` (state[0] = the row just below)?"""
        k, w = self.k, self.w
        cols = self.columns_of[pattern]
        for c in cols:
            for dy in range(1, k):
                if state[dy - 1] & self.excl[c][dy]:
                    return False
        if on_floor:
            return True
        has_l = {c: any(state[dy - 1] & self.lsup[c][dy] for dy in range(1, k + 1)) for c in cols}
        has_r = {c: any(state[dy - 1] & self.rsup[c][dy] for dy in range(1, k + 1)) for c in cols}
        for c in cols:
            if has_l[c] and has_r[c]:
                continue
            right, left = (c + k) % w, (c - k) % w
            if has_l[c] and right in has_r and has_r[right]:
                continue
            if has_r[c] and left in has_l and has_l[left]:
                continue
            return False
        return True


def _add_shifted(acc: list[int], poly: list[int], shift: int) -> None:
    need = shift + len(poly)
    if len(acc) < need:
        acc.extend([0] * (need - len(acc)))
    for e, v in enumerate(poly):
        acc[shift + e] += v


class ReferenceTransfer:
    """Memoised transfer count in exact Python integers."""

    def __init__(self, model: LatticeModel):
        self.model = model
        self.geom = RowGeometry(model)
        self.empty = (0,) * model.resolution
        sys.setrecursionlimit(max(sys.getrecursionlimit(), 20000))
        self.poly = lru_cache(maxsize=None)(self._poly)
        self.total = lru_cache(maxsize=None)(self._total)
        self.children = lru_cache(maxsize=None)(self._children)

    def _children(self, state, r, jc):
        """Allowed next rows in rank order: (pattern, canonical child state, rotation, disks)."""
        g, m = self.geom, self.model
        on_floor = jc < m.floor_rows
        out = []
        for p in g.patterns:
            d = len(g.columns_of[p])
            if d > r:
                break
            if g.allowed(state, p, on_floor):
                child, t = canonical_state((p,) + state[:-1], g.w)
                out.append((p, child, t, d))
        return tuple(out)

    def _poly(self, state, r, jc) -> tuple[int, ...]:
        """Histogram (tuple indexed by Σ(j − j_current)) of the completions of `state`."""
        if r == 0:
            return (1,)
        if jc >= self.model.floor_rows and state == self.empty:
            return ()
        acc: list[int] = []
        jn = min(jc + 1, self.model.floor_rows)
        for _p, child, _t, d in self.children(state, r, jc):
            _add_shifted(acc, self.poly(child, r - d, jn), r - d)
        while acc and acc[-1] == 0:
            acc.pop()
        return tuple(acc)

    def histogram(self) -> dict[int, int]:
        """{S: Ω_L(S)} for the whole model."""
        poly = self.poly(self.empty, self.model.n, 0)
        return {s: c for s, c in enumerate(poly) if c}

    def _total(self, state, r, jc) -> int:
        return sum(self.poly(state, r, jc))

    def coefficient(self, state, r, jc, e) -> int:
        poly = self.poly(state, r, jc)
        return poly[e] if 0 <= e < len(poly) else 0
