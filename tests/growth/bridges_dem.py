"""Shared helpers of the DEM cross-checks: a rigid-ish bed and random bridges/positions on it."""
import numpy as np

from rvlp_hpc.growth.statics import bridge_forces, required_mu, support_required_mu

S3 = np.sqrt(3) / 2


def rough_bed(width, rng, keep=0.5):
    """A floor row of touching disks and a second row in its pockets with vacancies."""
    row0 = np.column_stack([np.arange(width) + 0.5, np.full(width, 0.5)])
    row1 = np.column_stack([np.arange(width) + 1.0, np.full(width, 0.5 + S3)]) % [width, np.inf]
    row1 = row1[rng.random(width) < keep]
    return np.vstack([row0, row1])


def circle_points(p, q):
    """The points one diameter from both p and q."""
    d = q - p
    L = np.linalg.norm(d)
    if not 0 < L < 2:
        return []
    h = np.sqrt(1 - L * L / 4)
    m = (p + q) / 2
    e = np.array([-d[1], d[0]]) / L
    return [m + h * e, m - h * e]


def _image(p, q, width):
    """q's periodic image nearest to p."""
    d = q[0] - p[0]
    return np.array([p[0] + d - width * np.round(d / width), q[1]])


def free(points, new, width):
    for p in new:
        if p[1] < 0.5 - 1e-9:
            return False
        dx = points[:, 0] - p[0]
        dx -= width * np.round(dx / width)
        if np.any(dx * dx + (points[:, 1] - p[1]) ** 2 < 1 - 1e-9):
            return False
    return True


def random_bridge(bed, width, rng):
    """A random non-overlapping bridge A-alpha-beta-B on the bed: (alpha, beta, forces, mu_req)."""
    while True:
        ia = rng.integers(len(bed))
        a = bed[ia]
        th = rng.uniform(-np.pi, np.pi)
        al = a + [np.sin(th), np.cos(th)]
        if not free(bed, [al], width):
            continue
        opts = []
        for ib in range(len(bed)):
            if ib == ia:
                continue
            b = _image(al, bed[ib], width)
            for be in circle_points(al, b):
                if free(bed, [be], width):
                    opts.append((be, b))
        if not opts:
            continue
        be, b = opts[rng.integers(len(opts))]
        f = bridge_forces(*a, *al, *be, *b, False)
        return al, be, np.array(f), required_mu(*f)


def random_single(bed, width, rng):
    """A random non-overlapping position touching two bed disks: (p, mu_req)."""
    while True:
        i, j = rng.choice(len(bed), 2, replace=False)
        pi = bed[i]
        pj = _image(pi, bed[j], width)
        pts = circle_points(pi, pj)
        if not pts:
            continue
        p = pts[rng.integers(len(pts))]
        if free(bed, [p], width):
            return p, support_required_mu(p[0], p[1], pi[0], pi[1], False, pj[0], pj[1], False, 2 / 7)
