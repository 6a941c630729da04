"""Exact counting: the histogram Ω_L(S), prefixes (the campaign's work decomposition) and subtrees."""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice.model import LatticeModel, canonical_state, rotate


@dataclass(frozen=True)
class Histogram:
    """Ω_L(S): exact counts (Python ints) of stable configurations by height sum S = Σ j."""
    model: LatticeModel
    height_sum: np.ndarray            # int64, increasing, only S with a non-zero count
    count: list                       # Python ints, exact
    seconds: float = field(default=0.0, compare=False)

    @property
    def total(self) -> int:
        return sum(self.count)

    @property
    def phi(self) -> np.ndarray:
        return np.asarray(self.model.phi(self.height_sum), dtype=float).reshape(-1)

    def as_dict(self) -> dict[int, int]:
        return {int(s): int(c) for s, c in zip(self.height_sum, self.count)}

    @classmethod
    def from_poly(cls, model, poly, offset=0, seconds=0.0):
        s = [offset + e for e, c in enumerate(poly) if c]
        c = [int(v) for v in poly if v]
        return cls(model, np.array(s, dtype=np.int64), c, seconds)

    def __add__(self, other: "Histogram") -> "Histogram":
        if other.model != self.model:
            raise ValueError("histograms of different models")
        acc = self.as_dict()
        for s, c in other.as_dict().items():
            acc[s] = acc.get(s, 0) + c
        keys = sorted(acc)
        return Histogram(self.model, np.array(keys, dtype=np.int64), [acc[k] for k in keys])


@dataclass(frozen=True)
class Prefix:
    """The first `len(rows)` rows of a configuration (row masks, actual frame, bit c = column c).
    Every stable configuration has exactly one prefix of a given depth: prefixes are disjoint."""
    rows: tuple
    n_disks: int
    height_sum: int

    @property
    def depth(self) -> int:
        return len(self.rows)


def replay_prefix(transfer, rows):
    """Walk the transfer graph along actual rows; returns (state, remaining, jc, rotation) or None
    if a row is not allowed."""
    model = transfer.model
    w = model.columns
    state, r, jc, t = transfer.empty, model.n, 0, 0
    for row in rows:
        if not 0 <= int(row) < (1 << w):
            return None
        p = rotate(int(row), t, w)
        d = bin(p).count("1")
        if p not in transfer.geom.columns_of or d > r or not transfer.geom.allowed(state, p, jc < model.floor_rows):
            return None
        state, dt = canonical_state((p,) + state[:-1], w)
        t += dt
        r -= d
        jc = min(jc + 1, model.floor_rows)
    return state, r, jc, t


def _transfer(model: LatticeModel, engine: str = "auto"):
    """The transfer engine: 'compiled' (Numba, default) or 'reference' (plain Python)."""
    if engine == "reference":
        return _engine("reference", model)
    if engine in ("auto", "compiled"):
        try:
            return _engine("compiled", model)
        except ImportError:  # the compiled engine is optional during development
            if engine == "compiled":
                raise
            return _transfer(model, "reference")
    raise UserError(f"lattice: unknown engine {engine!r} (use 'compiled' or 'reference')")


@functools.lru_cache(maxsize=4)
def _engine(kind: str, model: LatticeModel):
    # One engine per model and process: prefixes/count_subtree/Sampler on a worker share the memo.
    if kind == "reference":
        from rvlp_hpc.lattice.reference import ReferenceTransfer
        return ReferenceTransfer(model)
    from rvlp_hpc.lattice.compiled import CompiledTransfer
    return CompiledTransfer(model)


def count(model: LatticeModel, engine: str = "auto") -> Histogram:
    """Ω_L(S) of the whole model, exact."""
    import time
    t0 = time.perf_counter()
    tr = _transfer(model, engine)
    poly = tr.poly(tr.empty, model.n, 0)
    return Histogram.from_poly(model, poly, 0, time.perf_counter() - t0)


def totals_by_n(model: LatticeModel, engine: str = "auto") -> list[int]:
    """Total number of stable configurations for N = 1 … model.n (one transfer run: the root's
    histograms for every number of disks)."""
    tr = _transfer(model, engine)
    return [int(tr.total(tr.empty, r, 0)) for r in range(1, model.n + 1)]


def prefixes(model: LatticeModel, depth: int, engine: str = "auto") -> list[Prefix]:
    """All prefixes of `depth` rows with a non-zero subtree, in rank order. Disjoint and covering:
    Σ count_subtree(model, p) over the list == count(model)."""
    if not isinstance(depth, int) or depth < 0:
        raise UserError(f"lattice: prefix depth must be a non-negative integer, got {depth!r}")
    tr = _transfer(model, engine)
    w = model.columns
    out: list[Prefix] = []

    def walk(state, r, jc, t, rows, s):
        if len(rows) == depth:
            out.append(Prefix(tuple(rows), model.n - r, s))
            return
        j = len(rows)
        jn = min(jc + 1, model.floor_rows)
        for p, child, dt, d in tr.children(state, r, jc):
            if tr.total(child, r - d, jn) == 0:
                continue
            walk(child, r - d, jn, (t + dt) % w, rows + [rotate(p, -t, w)], s + d * j)

    if tr.total(tr.empty, model.n, 0):
        walk(tr.empty, model.n, 0, 0, [], 0)
    return out


def count_subtree(model: LatticeModel, prefix: Prefix, engine: str = "auto") -> Histogram:
    """Ω_L(S) of the stable configurations whose first rows are `prefix.rows`."""
    tr = _transfer(model, engine)
    rows = tuple(int(r) for r in prefix.rows)
    end = replay_prefix(tr, rows)
    if end is None:
        raise UserError(f"lattice: prefix {rows} is not an allowed beginning of a configuration")
    state, r, jc, _t = end
    offset = sum(j * bin(m).count("1") for j, m in enumerate(rows)) + len(rows) * r
    return Histogram.from_poly(model, tr.poly(state, r, jc), offset)
