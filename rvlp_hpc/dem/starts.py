"""Lattice-like starts for tests and benchmarks, independent of ``rvlp_hpc.lattice``.

Random sequential deposition on a grid of spacing D/resolution: each disk falls straight down in
a random column and stops at the lowest grid row above its first contact (distance >= D to every
disk, y >= 1/2).  The piles are "almost stable" like lattice configurations (every disk touches
something below within one grid spacing) but generally not mechanically stable.
"""
from __future__ import annotations

import numpy as np


def deposition_start(n: int, rng: np.random.Generator, *, width: int = 4, resolution: int = 5) -> np.ndarray:
    """(n, 2) disk centres in D on the grid x = i/K, y = 1/2 + j/K, no overlaps, periodic in x."""
    k = resolution
    cols = width * k
    pos = np.empty((n, 2))
    for a in range(n):
        i = int(rng.integers(cols))
        x = i / k
        jmin = 0
        for b in range(a):
            dx = abs(pos[b, 0] - x)
            dx = min(dx, width - dx)
            if dx < 1.0:
                # lowest row j with y >= yb + sqrt(1 - dx^2) (integer arithmetic avoids rounding)
                need = pos[b, 1] + np.sqrt(1.0 - dx * dx) - 0.5
                j = int(np.ceil(need * k - 1e-9))
                # squared distance on the integer grid must be >= K^2
                while (round(dx * k)) ** 2 + (j - round((pos[b, 1] - 0.5) * k)) ** 2 < k * k:
                    j += 1
                jmin = max(jmin, j)
        pos[a] = (x, 0.5 + jmin / k)
    return pos


def deposition_starts(count: int, n: int = 20, *, seed: int = 0, width: int = 4, resolution: int = 5) -> np.ndarray:
    """(count, n, 2) independent starts from ``numpy.random.SeedSequence(seed)``."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    return np.stack([deposition_start(n, rng, width=width, resolution=resolution) for _ in range(count)])
