"""Growth checked as it goes (GrowthParams.check_moves): a move is kept only if the pack around it
still balances.

Pruning a grown pack (certify.prune_to_admissible) removes disks from under others, and at
mu_g <= 1 that cascades: each removal unbalances the disks that leaned on it (docs/growth.md,
sixth pass).  The growth's own rules judge a move with its bed fixed, but its weight and push
reach the bed: a bridge that stands on a fixed A and B can leave A with no compressive forces at
any friction (tests/growth/test_checked.py).  So here every move is checked when it is made, while
nothing rests on it yet: the balance at mu_g of the disks within ``check_radius`` D of its new
disks, the disks just outside held fixed (window_balanced, called from the growth kernel,
kernels.move_balanced).  A move that fails is taken back and drawn again (another bridge, or the
n = 1 move), up to ``move_tries`` draws; a position where every draw fails waits and is offered
again after kernels.WAIT_MOVES kept moves, since the pack around it has changed.  The growth
jams (UserError) if no position is left.

The window is local: a load can travel further than ``check_radius``, so the pack is still passed
through the pruning afterwards (grow()), which then removes what the windows missed
(``stats['pruned_disks']``; measured in docs/growth.md).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from rvlp_hpc.growth.certify import cone_matrix, contact_network, solve_lp, without_closed_rows


def _window_programme(positions, free, width: float, mu: float):
    """Cone-form balance rows of the ``free`` disks of ``positions`` (the others fixed supports):
    (G, b) over the contacts that touch a free disk."""
    net = without_closed_rows(contact_network(positions, width))
    touches_free = free[net.i] | ((net.j >= 0) & free[np.maximum(net.j, 0)])
    g, b = cone_matrix(net, mu)
    cols = np.flatnonzero(np.concatenate([touches_free, touches_free]))
    rows = (3 * np.flatnonzero(free)[:, None] + np.arange(3)).ravel()
    return g[rows][:, cols], b[rows]


def window_balanced(wx, wy, wfree, width: float, mu: float) -> bool:
    """Whether forces with N >= 0, |T| <= mu N balance every free disk of a window (wx, wy; the
    other disks fixed).  The check of one move in the growth (kernels.move_balanced): HiGHS, which
    decides a programme of ~100 disks in a few ms (measured in docs/benchmarks.md)."""
    free = np.asarray(wfree, bool)
    if not free.any():
        return True
    g, b = _window_programme(np.column_stack([wx, wy]), free, width, mu)
    if g.shape[1] == 0:
        return False
    return solve_lp(np.ones(g.shape[1]), sp.csr_matrix(g), b, solver="highs").status == "optimal"


def move_verdict(wx, wy, wfree, wnew, width: float, mu: float) -> int:
    """The check of one move (``wnew``: its disks in the window): kernels.MOVE_BALANCED if the window
    balances at mu; MOVE_UNBALANCES if it does not but does without the move's disks (the move is
    to blame); MOVE_UNBALANCED_BEFORE if it does not balance without them either -- an imbalance an
    earlier move left beyond its own window (the window is local), which this move did not cause:
    it is kept, and the pruning after the growth removes what is left.  Without this a single
    such disk makes every later move near it fail and the growth jams (measured: 8599 of 10^4 disks
    at mu_g 0.5, p_bridge 0.2; docs/growth.md)."""
    from rvlp_hpc.growth.kernels import MOVE_BALANCED, MOVE_UNBALANCED_BEFORE, MOVE_UNBALANCES

    if window_balanced(wx, wy, wfree, width, mu):
        return MOVE_BALANCED
    old = ~np.asarray(wnew, bool)
    if window_balanced(wx[old], wy[old], np.asarray(wfree, bool)[old], width, mu):
        return MOVE_UNBALANCES
    return MOVE_UNBALANCED_BEFORE


# --- the front at the end of the growth -------------------------------------------------------------
# A move's window holds the disks beyond check_radius fixed, so a load that travels further can leave
# a disk unbalanced that no window sees; inside the pack the later layers heal it (measured at W =
# 316.5: 0-2 unbalanced disks in the top 12 D after every 5000 disks, none left deeper), but at the
# end nothing comes after.  Pruning such a front disk by the culprit rule starts a cascade (73-777
# disks for one), so the front is repaired instead: the latest moves near an unbalanced disk are taken
# back until the top region balances, and the holes are grown again with a window twice as wide.
FRONT_CYCLES = 20        # take back + grow again, at most; what is left goes to the pruning


def front_unbalanced(positions, width: float, mu: float, depth: float) -> np.ndarray:
    """Ids of the disks within ``depth`` D of the top that no forces with N >= 0, |T| <= mu N can
    balance, the disks in the 1 D below them fixed supports (one least-residual programme; the top
    region of a 10^5-disk pack, ~4700 disks at depth 16 D, in ~2 s CPU)."""
    p = np.asarray(positions, float)
    top = float(p[:, 1].max())
    sel = np.flatnonzero(p[:, 1] >= top - depth - 1.0)
    return _unbalanced_in(p, width, mu, sel, p[sel, 1] >= top - depth)


def unbalanced_near(positions, width: float, mu: float, centres, radius: float, floor_y: float = -np.inf) -> np.ndarray:
    """Ids of the disks within ``radius`` D of ``centres`` (points, periodic in x) and at y >= floor_y
    that no admissible forces can balance, the disks within 1 D more held fixed.  Fixed disks carry
    any force, so a disk named here is also unbalanced in any larger region around it
    (front_unbalanced): the cheap programme of the take-back's inner loop (pack._take_back)."""
    p = np.asarray(positions, float)
    c = np.asarray(centres, float).reshape(-1, 2)
    # only disks in the centres' height range can be near (the distance matrix is disks x centres)
    band = np.flatnonzero(np.abs(p[:, 1] - 0.5 * (c[:, 1].min() + c[:, 1].max()))
                          <= 0.5 * (c[:, 1].max() - c[:, 1].min()) + radius + 1.0)
    dx = np.abs(p[band, None, 0] - c[None, :, 0])
    dx = np.minimum(dx, width - dx)
    d = np.sqrt((dx * dx + (p[band, None, 1] - c[None, :, 1]) ** 2).min(axis=1))
    near = d <= radius + 1.0
    sel, d = band[near], d[near]
    return _unbalanced_in(p, width, mu, sel, (d <= radius) & (p[sel, 1] >= floor_y))


def _unbalanced_in(p, width, mu, sel, free) -> np.ndarray:
    """The least-residual programme of the disks ``sel`` (``free`` of them balanced, the others
    fixed): ids of the free disks that need a residual force."""
    from rvlp_hpc.growth.certify import RESIDUAL_TOL, least_residual, unbalanced_disks

    g, b = _window_programme(p[sel], free, width, mu)
    if g.shape[1] == 0:
        return sel[free]
    _, slack = least_residual(g, b)
    if slack.max(initial=0.0) <= RESIDUAL_TOL:
        return np.zeros(0, np.int64)
    return sel[free][unbalanced_disks(slack)]


def latest_near(positions, width: float, bad, radius: float) -> np.ndarray:
    """For each group of the ``bad`` disks (disks within 2 ``radius`` of one another are one group):
    the latest disk (largest id: the growth adds disks in order) within ``radius`` D of the group --
    the last move that can have changed its balance locally."""
    from scipy.sparse.csgraph import connected_components

    p = np.asarray(positions, float)
    bad = np.asarray(bad, np.int64)

    def dist2(a, b):
        dx = np.abs(a[:, None, 0] - b[None, :, 0])
        dx = np.minimum(dx, width - dx)
        return dx * dx + (a[:, None, 1] - b[None, :, 1]) ** 2

    _, group = connected_components(sp.csr_matrix(dist2(p[bad], p[bad]) <= 4 * radius * radius), directed=False)
    near = dist2(p, p[bad]) <= radius * radius          # (n, bad): small, a handful of bad disks
    return np.unique([np.flatnonzero(near[:, group == q].any(axis=1)).max() for q in range(group.max() + 1)])
