"""The lattice model of the supplement ("Hard disks on a lattice"): parameters and geometry.

Lattice units: spacing δl = D/K = 1, so the disk diameter is K. Sites (i, j), i ∈ Z_{width·K}
(periodic), j ≥ 0; a disk on (i, j) has its centre at x = i/K, y = 1/2 + j/K (in D).

Rules (each a parameter of :class:`LatticeModel`):
* exclusion: two disks overlap iff dx² + dy² < K² (dx the periodic minimum image);
* supports: the L sites of a disk are the offsets (dx, dy) with dx < 0, dy < 0 and
  K² ≤ dx² + dy² < (K + τ)²; R sites are their mirror images (dx > 0);
* stability: j < floor_rows; or an occupied L and an occupied R site; or a bridge — disks A at
  (i, j) and B at (i + K, j) where A has an occupied L site and B an occupied R site are both stable.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rvlp_hpc.errors import UserError
from rvlp_hpc.storeformat import phi_of_height

# Row occupations are bit masks of width·K bits, held in int64 by the compiled kernels.
MAX_COLUMNS = 62
# The exact count's memory grows ~N^3 (K = 5, width 4, measured: N = 60 0.55 GiB 3 s, N = 100
# 2.1 GiB 11 s, N = 150 3.2 GiB 45 s, N = 200 out of memory after 80 s); the fast two-limb sampler
# ends at N = 102. Larger N is refused before anything is computed.
MAX_N = 100


@dataclass(frozen=True)
class LatticeModel:
    n: int = 20            # number of disks
    resolution: int = 5    # K: lattice sites per diameter, spacing δl = D/K
    tau: float = 0.7       # contact tolerance, lattice units: K² ≤ dx²+dy² < (K+τ)²
    width: int = 4         # box width in D (periodic), width·K columns
    floor_rows: int = 2    # rows j < floor_rows are stable by the floor (paper: j ∈ {0, 1})

    def __post_init__(self):
        def is_int(v):
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        for name in ("n", "resolution", "width", "floor_rows"):
            if not is_int(getattr(self, name)):
                raise UserError(f"lattice: {name} must be an integer, got {getattr(self, name)!r}")
        if self.n <= 0:
            raise UserError(f"lattice: n (number of disks) must be positive, got {self.n}")
        if self.n > MAX_N:
            raise UserError(f"lattice: n = {self.n:,} disks exceeds the supported maximum {MAX_N} "
                            f"(the exact count needs ~2 GiB at N = {MAX_N}, growing as N^3)")
        if self.resolution < 2:
            raise UserError(f"lattice: resolution K must be >= 2, got {self.resolution}")
        try:
            tau = float(self.tau)
        except (TypeError, ValueError):
            raise UserError(f"lattice: tau must be a number, got {self.tau!r}") from None
        if not (0.0 <= tau < 1.0):
            raise UserError(f"lattice: tau (contact tolerance) must be in [0, 1), got {self.tau}")
        object.__setattr__(self, "tau", tau)
        if self.width < 2:
            raise UserError(f"lattice: width must be >= 2 diameters, got {self.width}")
        if self.width * self.resolution > MAX_COLUMNS:
            raise UserError(f"lattice: width*resolution = {self.width * self.resolution} columns "
                            f"exceeds the supported maximum of {MAX_COLUMNS}")
        if self.floor_rows < 1:
            raise UserError(f"lattice: floor_rows must be >= 1, got {self.floor_rows}")

    # -- derived geometry ------------------------------------------------------------------------
    @property
    def columns(self) -> int:
        """Number of lattice columns, width·K."""
        return self.width * self.resolution

    @property
    def max_per_row(self) -> int:
        """Horizontal exclusion: at most `width` disks fit in one row."""
        return self.width

    @cached_property
    def exclusion_offsets(self) -> tuple[tuple[int, int], ...]:
        """Offsets (dx, dy), dy ≥ 0, of sites another disk may not occupy (dx² + dy² < K²)."""
        k = self.resolution
        return tuple((dx, dy) for dy in range(0, k) for dx in range(-k + 1, k)
                     if dx * dx + dy * dy < k * k)

    @cached_property
    def left_offsets(self) -> tuple[tuple[int, int], ...]:
        """L support offsets (dx < 0, dy < 0, K² ≤ dx² + dy² < (K + τ)²), ordered by dy then dx."""
        k = self.resolution
        hi = (k + self.tau) ** 2
        return tuple((dx, dy) for dy in range(-1, -k - 1, -1) for dx in range(-k - 1, 0)
                     if k * k <= dx * dx + dy * dy < hi)

    @cached_property
    def right_offsets(self) -> tuple[tuple[int, int], ...]:
        return tuple((-dx, dy) for dx, dy in self.left_offsets)

    # -- physics -----------------------------------------------------------------------------------
    def phi(self, height_sum):
        """Volume fraction from S = Σ j: h = 2⟨y⟩ = 1 + 2S/(nK), φ = n·π/4 / (width·h)."""
        s = np.asarray(height_sum, dtype=float)
        h = 1.0 + 2.0 * s / (self.n * self.resolution)
        out = phi_of_height(self.n, self.width, h)
        return float(out) if out.ndim == 0 else out

    def height_sum_of_phi(self, phi: float) -> float:
        """Inverse of :meth:`phi` (a real number; S is an integer in the model)."""
        h = phi_of_height(self.n, self.width, phi)     # the map h <-> φ is its own inverse
        return (h - 1.0) * self.n * self.resolution / 2.0

    def positions(self, sites) -> np.ndarray:
        """(n, 2) int sites (i, j) -> (n, 2) float centres (x, y) in D."""
        s = np.asarray(sites)
        if s.ndim != 2 or s.shape[1] != 2:
            raise UserError(f"lattice: sites must have shape (n, 2), got {s.shape}")
        out = np.empty(s.shape, dtype=float)
        out[:, 0] = s[:, 0] / self.resolution
        out[:, 1] = 0.5 + s[:, 1] / self.resolution
        return out

    def as_dict(self) -> dict:
        return {"n": self.n, "resolution": self.resolution, "tau": self.tau,
                "width": self.width, "floor_rows": self.floor_rows}


# -- row patterns ---------------------------------------------------------------------------------
def row_patterns(model: LatticeModel) -> list[int]:
    """All occupations of one row (bit masks) allowed by horizontal exclusion: periodic column
    distance ≥ K between any two disks. Sorted by (number of disks, mask)."""
    w, k = model.columns, model.resolution
    out = [0]

    def extend(mask, first, last, count):
        for c in range(last + k, w):
            if (first + w) - c < k:   # periodic distance to the first disk
                break
            m = mask | (1 << c)
            out.append(m)
            if count + 1 < model.max_per_row:
                extend(m, first, c, count + 1)

    for first in range(w):
        out.append(1 << first)
        extend(1 << first, first, first, 1)
    out = sorted(set(out), key=lambda m: (bin(m).count("1"), m))
    return out


def rotate(mask: int, t: int, w: int) -> int:
    """Rotate a row mask by t columns (column c -> c + t mod w)."""
    t %= w
    full = (1 << w) - 1
    return ((mask << t) | (mask >> (w - t))) & full


def canonical_state(rows: tuple[int, ...], w: int) -> tuple[tuple[int, ...], int]:
    """Representative of `rows` under horizontal rotation, and the rotation t that maps the
    actual frame to it: canonical = rotate(actual, t). Ties are broken by the smallest t."""
    best, best_t = None, 0
    for t in range(w):
        cand = tuple(rotate(r, t, w) for r in rows)
        if best is None or cand < best:
            best, best_t = cand, t
    return best, best_t


def sites_to_rows(sites, model: LatticeModel) -> list[int]:
    """(n, 2) sites -> list of row masks, index j (length top row + 1)."""
    s = np.asarray(sites, dtype=np.int64)
    top = int(s[:, 1].max()) if len(s) else -1
    rows = [0] * (top + 1)
    for i, j in s:
        rows[int(j)] |= 1 << int(i)
    return rows


def rows_to_sites(rows) -> np.ndarray:
    """Row masks -> (n, 2) int sites sorted by (j, i)."""
    out = []
    for j, m in enumerate(rows):
        m = int(m)
        c = 0
        while m:
            if m & 1:
                out.append((c, j))
            m >>= 1
            c += 1
    return np.array(out, dtype=np.int64).reshape(-1, 2)
