"""Lattice-like starts for tests and benchmarks, independent of ``rvlp_hpc.lattice``.

Random sequential deposition with rolling, on a grid of spacing D/K (K = ``resolution``): a disk
falls straight down in a random column and stops at the lowest grid row at distance >= D from
every disk (and y >= 1/2).  Like a lattice "almost stable" disk it must then rest on the two floor
rows, or have supports (disks below it within D + tol, tol = 0.7/K as the lattice tolerance) on both
sides; otherwise it rolls one column away from its support and falls again (at most ``max_rolls``
times).  The piles are therefore close to, but generally not at, mechanical equilibrium.
"""
from __future__ import annotations

import numpy as np


def _land(pos, a, i, k, width):
    """Lowest grid row j for a disk in column i given disks pos[:a] (integer-exact distances)."""
    cols = width * k
    jmin = 0
    for b in range(a):
        ib = int(round(pos[b, 0] * k))
        jb = int(round((pos[b, 1] - 0.5) * k))
        di = abs(ib - i) % cols
        di = min(di, cols - di)
        if di < k:
            dj = int(np.ceil(np.sqrt(k * k - di * di) - 1e-12))
            while di * di + dj * dj < k * k:
                dj += 1
            jmin = max(jmin, jb + dj)
    return jmin


def deposition_start(n: int, rng: np.random.Generator, *, width: int = 4, resolution: int = 5,
                     max_rolls: int = 40, tol: float = 0.7) -> np.ndarray:
    """(n, 2) disk centres in D on the grid x = i/K, y = 1/2 + j/K, no overlaps, periodic in x."""
    k = resolution
    cols = width * k
    pos = np.empty((n, 2))
    for a in range(n):
        i = int(rng.integers(cols))
        for _ in range(max_rolls):
            j = _land(pos, a, i, k, width)
            if j < 2:
                break
            left = right = False
            for b in range(a):
                ib = int(round(pos[b, 0] * k))
                jb = int(round((pos[b, 1] - 0.5) * k))
                di = (i - ib) % cols
                if di > cols // 2:
                    di -= cols
                d2 = di * di + (j - jb) ** 2
                if jb < j and d2 < (k + tol) ** 2:
                    left |= di > 0
                    right |= di < 0
                    if di == 0:
                        left = right = True
            if left and right:
                break
            i = (i + (1 if left else -1)) % cols
        else:
            j = _land(pos, a, i, k, width)
        pos[a] = (i / k, 0.5 + j / k)
    return pos


def deposition_starts(count: int, n: int = 20, *, seed: int = 0, width: int = 4, resolution: int = 5) -> np.ndarray:
    """(count, n, 2) independent starts from ``numpy.random.SeedSequence(seed)``."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    return np.stack([deposition_start(n, rng, width=width, resolution=resolution) for _ in range(count)])
