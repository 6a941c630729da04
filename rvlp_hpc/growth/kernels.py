"""Numba kernels of the bridge-growth generator: cell list, candidate heap, n = 1 and n = 2 moves.

Geometry (D = 1): a disk touching two others has its centre one diameter from both centres, i.e. on
an intersection of two unit circles; a disk on the floor has y = 1/2.  The box is periodic in x
with width W >= 2; y >= 1/2 above the floor.  Two disks overlap if their centres are closer than
``1 - OVERLAP_TOL`` (touching disks, placed at distance exactly 1 up to round-off, do not).

Data structures (all O(1) per disk, so the growth is O(N log N) with the heap and O(N) otherwise):
* a cell list with cells ``W / floor(W) >= 1`` D wide and 1 D high, the row array grown as the
  pack grows; neighbours within 2 D are found in the 5 x 5 surrounding cells;
* a heap (``heapq``) of candidate n = 1 positions keyed by (height, creation number), so ties in
  height go to the older candidate; each entry names a slot holding its position, its two supports
  and the friction it needs; candidates are validated lazily when popped (disks are only ever
  added, so a candidate that overlaps a disk stays invalid).
"""
from __future__ import annotations

import heapq

import numpy as np
from numba import njit, objmode

from rvlp_hpc.growth.statics import (bridge_forces, bridge_required_mu, paper_bridge_rule_nb,
                                     support_required_mu)

OVERLAP_TOL = 1e-9
FLOOR = -1          # support id of the floor
NONE = -2           # no support (the first disk)

# kinds of placed disks
KIND_FIRST, KIND_SINGLE, KIND_ALPHA, KIND_BETA = 0, 1, 2, 3
WAIT_MOVES = 16     # checked growth: positions that failed are put back after this many kept moves
# verdicts of a move's check (checked.move_verdict)
MOVE_BALANCED, MOVE_UNBALANCES, MOVE_UNBALANCED_BEFORE = 0, 1, 2


@njit(cache=True)
def min_image(dx, width):
    return dx - width * np.floor(dx / width + 0.5)


@njit(cache=True)
def wrap(x, width):
    x = x - width * np.floor(x / width)
    if x >= width:
        x -= width
    return x


# --- cell list ------------------------------------------------------------------------------------
@njit(cache=True)
def cell_of(x, y, ncx, cw):
    cx = int(x / cw)
    if cx >= ncx:
        cx = ncx - 1
    cy = int(y)
    if cy < 0:
        cy = 0
    return cx, cy


@njit(cache=True)
def cells_insert(head, nxt, ncx, ncy, cw, x, y, i):
    """Insert disk i; returns the (possibly enlarged) head array and its row count."""
    cx, cy = cell_of(x[i], y[i], ncx, cw)
    while cy + 3 >= ncy:            # keep two spare rows above the highest disk
        new = np.full(head.size * 2, -1, np.int64)
        new[:head.size] = head
        head = new
        ncy *= 2
    c = cy * ncx + cx
    nxt[i] = head[c]
    head[c] = i
    return head, ncy


@njit(cache=True)
def overlaps_any(px, py, x, y, head, nxt, ncx, ncy, cw, width):
    """Whether a disk at p overlaps any placed disk or the floor."""
    if py < 0.5 - OVERLAP_TOL:
        return True
    lim = 1.0 - OVERLAP_TOL
    lim2 = lim * lim
    cx, cy = cell_of(wrap(px, width), py, ncx, cw)
    if ncx >= 3:
        klo, khi = cx - 1, cx + 2
    else:
        klo, khi = 0, ncx
    for ry in range(max(cy - 1, 0), min(cy + 2, ncy)):
        for k in range(klo, khi):
            col = k % ncx
            j = head[ry * ncx + col]
            while j >= 0:
                dx = min_image(px - x[j], width)
                dy = py - y[j]
                if dx * dx + dy * dy < lim2:
                    return True
                j = nxt[j]
    return False


@njit(cache=True)
def neighbours_within2(px, py, x, y, head, nxt, ncx, ncy, cw, width, out_j, out_dx):
    """Disks j with an image within distance < 2 of p: fills out_j and the image offset p - x_j
    (several images of one disk in a narrow box are all listed).  Returns the count."""
    cx, cy = cell_of(wrap(px, width), py, ncx, cw)
    m = 0
    if ncx >= 5:
        klo, khi = cx - 2, cx + 3
    else:
        klo, khi = 0, ncx
    for ry in range(max(cy - 2, 0), min(cy + 3, ncy)):
        for k in range(klo, khi):
            col = k % ncx
            j = head[ry * ncx + col]
            while j >= 0:
                d0 = min_image(px - x[j], width)
                dy = py - y[j]
                for s in (-1, 0, 1):
                    dx = d0 + s * width
                    if dx * dx + dy * dy < 4.0 and m < out_j.size:
                        out_j[m] = j
                        out_dx[m] = dx
                        m += 1
                j = nxt[j]
    return m


# --- the check of a move (check_mu < inf) -----------------------------------------------------------
def _move_verdict(wx, wy, wfree, wnew, width, mu):
    """Python side of move_balanced (object mode): the LP lives in checked.py, not in the kernels."""
    from rvlp_hpc.growth.checked import move_verdict
    return move_verdict(wx, wy, wfree, wnew, width, mu)


@njit(cache=True)
def move_balanced(x, y, lo, hi, head, nxt, ncx, ncy, cw, width, radius, mu, listed, win):
    """checked.move_verdict of the move that placed disks lo..hi-1: the window is the disks within
    ``radius`` of them (free) and within radius + 1 (fixed: their supports from outside).
    ``listed`` (all False on entry and on return) and ``win``: scratch of one entry per disk."""
    reach = radius + 1.0 + 1e-6
    nr = int(np.ceil(reach)) + 1
    m = 0
    for k in range(lo, hi):
        cx, cy = cell_of(x[k], y[k], ncx, cw)
        if 2 * nr + 1 >= ncx:
            klo, khi = 0, ncx
        else:
            klo, khi = cx - nr, cx + nr + 1
        for ry in range(max(cy - nr, 0), min(cy + nr + 1, ncy)):
            for kk in range(klo, khi):
                j = head[ry * ncx + kk % ncx]
                while j >= 0:
                    if not listed[j]:
                        dx = min_image(x[j] - x[k], width)
                        dy = y[j] - y[k]
                        if dx * dx + dy * dy <= reach * reach:
                            listed[j] = True
                            win[m] = j
                            m += 1
                    j = nxt[j]
    wx = np.empty(m)
    wy = np.empty(m)
    wfree = np.zeros(m, np.bool_)
    wnew = np.zeros(m, np.bool_)
    for q in range(m):
        j = win[q]
        listed[j] = False
        wx[q] = x[j]
        wy[q] = y[j]
        wnew[q] = j >= lo
        for k in range(lo, hi):
            dx = min_image(x[j] - x[k], width)
            dy = y[j] - y[k]
            if dx * dx + dy * dy <= radius * radius:
                wfree[q] = True
    with objmode(verdict="int64"):
        verdict = _move_verdict(wx, wy, wfree, wnew, width, mu)
    return verdict


# --- the growth -------------------------------------------------------------------------------
@njit(cache=True)
def grow_kernel(n, width, p_bridge, mu_max, kt_over_kn, max_tries, rng, paper_rule=False,
                n_min=0.0, start=None, check_mu=np.inf, check_radius=4.0, move_tries=1,
                resume_above=-np.inf):
    """Grow a pack of n disks.  Returns (x, y, kind, support1, support2, mu_req, stats).

    ``start``: None (an empty floor) or (x, y, kind, support1, support2, mu_req) of a pack to grow
    on (n0 >= 1 disks, kept as they are; growth resumes from every open position they offer: the
    same candidate set the uninterrupted growth would hold, up to ties in height).  ``resume_above``:
    only positions at y >= resume_above are offered (the repair's regrowth fills its holes and the
    front, not the pockets deep in the pack that the checked growth passed over, each of which would
    cost move_tries checks again).

    ``check_mu`` < inf: every move is checked as soon as it is made -- the balance of the disks
    within ``check_radius`` D of its new disks at friction check_mu, the disks around them fixed
    (checked.window_balanced, an LP called in object mode).  A move that fails is taken back
    (nothing rests on it yet) and drawn again at the same position, up to ``move_tries`` moves in
    all (an n = 1 move that failed is not drawn again: it is deterministic); if every draw fails
    the position waits and is put back after WAIT_MOVES kept moves (the pack around it has changed),
    or when no other position is left; the growth stops (jammed) when none is left and no move was
    kept since the waiting positions were last put back.

    stats = [moves_single, bridges, bridge_attempts, rejected_overlap_alpha, rejected_no_beta,
             rejected_unstable, candidates_created, candidates_stale, moves_rejected_by_check,
             positions_deferred, moves_kept_over_an_earlier_imbalance].
    """
    x = np.empty(n)
    y = np.empty(n)
    kind = np.empty(n, np.int8)
    sup1 = np.full(n, NONE, np.int64)
    sup2 = np.full(n, NONE, np.int64)
    mureq = np.zeros(n)
    stats = np.zeros(11, np.int64)
    checking = check_mu < np.inf
    # window gathering (checked growth only): which disks are listed, and the list
    listed = np.zeros(n if checking else 0, np.bool_)
    win = np.empty(n if checking else 0, np.int64)
    wait = np.empty(16, np.int64)       # positions whose every move failed the check, retried later
    nwait = 0
    since_wait = 0                      # moves kept since they were last put back

    ncx = max(1, int(np.floor(width)))
    cw = width / ncx
    ncy = 8
    head = np.full(ncx * ncy, -1, np.int64)
    nxt = np.full(n, -1, np.int64)

    cap = 64
    cx_ = np.empty(cap)
    cy_ = np.empty(cap)
    cs1 = np.empty(cap, np.int64)
    cs2 = np.empty(cap, np.int64)
    cmu = np.empty(cap)
    cseq = np.empty(cap, np.int64)
    free = np.empty(cap, np.int64)      # recycled candidate slots
    nfree = 0
    ncand = 0                           # slots ever used
    seq = 0
    heap = [(0.0, np.int64(0), np.int64(0))]    # (y, creation number, slot); typed by this entry
    heap.pop()

    nb_j = np.empty(256, np.int64)
    nb_dx = np.empty(256)
    opt_x = np.empty(512)
    opt_y = np.empty(512)
    opt_b = np.empty(512, np.int64)
    opt_bx = np.empty(512)

    if start is None:
        # the first disk rests on the floor at a random abscissa
        x[0] = rng.random() * width
        y[0] = 0.5
        kind[0] = KIND_FIRST
        sup1[0] = FLOOR
        head, ncy = cells_insert(head, nxt, ncx, ncy, cw, x, y, 0)
        placed = 1
    else:
        placed = start[0].size
        for i in range(placed):
            x[i] = start[0][i]
            y[i] = start[1][i]
            kind[i] = start[2][i]
            sup1[i] = start[3][i]
            sup2[i] = start[4][i]
            mureq[i] = start[5][i]
            head, ncy = cells_insert(head, nxt, ncx, ncy, cw, x, y, i)
    new_lo = 0          # disks [new_lo, placed) still have to spawn candidates

    while placed < n:
        # spawn candidate n = 1 positions around the newly placed disks
        for k in range(new_lo, placed):
            m = neighbours_within2(x[k], y[k], x, y, head, nxt, ncx, ncy, cw, width, nb_j, nb_dx)
            for q in range(m + 1):
                if q < m:
                    j = nb_j[q]
                    if j == k:
                        continue
                    ddx = nb_dx[q]           # x_k - x_j (image)
                    ddy = y[k] - y[j]
                    d2 = ddx * ddx + ddy * ddy
                    if d2 < 1e-12:
                        continue
                    d = np.sqrt(d2)
                    hh = np.sqrt(max(1.0 - 0.25 * d2, 0.0))
                    mx = x[k] - 0.5 * ddx
                    my = y[k] - 0.5 * ddy
                    ex = -ddy / d
                    ey = ddx / d
                else:
                    if y[k] - 0.5 >= 1.0:
                        continue
                    j = FLOOR
                    hh = np.sqrt(1.0 - (y[k] - 0.5) ** 2)
                    mx = x[k]
                    my = 0.5
                    ex = 1.0
                    ey = 0.0
                    ddx = 0.0
                for sgn in (-1.0, 1.0):
                    px = mx + sgn * hh * ex
                    py = my + sgn * hh * ey
                    if j == FLOOR:
                        py = 0.5
                    if py < resume_above:
                        continue
                    if overlaps_any(px, py, x, y, head, nxt, ncx, ncy, cw, width):
                        continue
                    if j == FLOOR:
                        mu = 0.0
                    else:
                        mu = support_required_mu(px, py, x[k], y[k], False,
                                                 x[k] - ddx, y[j], False, kt_over_kn)
                    if not (mu < np.inf and mu <= mu_max):
                        continue
                    if nfree > 0:
                        nfree -= 1
                        slot = free[nfree]
                    else:
                        if ncand == cap:
                            cap *= 2
                            cx_ = _grow_f(cx_, cap)
                            cy_ = _grow_f(cy_, cap)
                            cs1 = _grow_i(cs1, cap)
                            cs2 = _grow_i(cs2, cap)
                            cmu = _grow_f(cmu, cap)
                            cseq = _grow_i(cseq, cap)
                            free = _grow_i(free, cap)
                        slot = ncand
                        ncand += 1
                    cx_[slot] = wrap(px, width)
                    cy_[slot] = py
                    cs1[slot] = k
                    cs2[slot] = j
                    cmu[slot] = mu
                    cseq[slot] = seq
                    heapq.heappush(heap, (cy_[slot], cseq[slot], np.int64(slot)))
                    seq += 1
                    stats[6] += 1
        new_lo = placed

        if len(heap) == 0:
            if nwait == 0 or since_wait == 0:
                break   # no open position left (checked growth: the front is jammed); grow() reports it
            for q in range(nwait):
                heapq.heappush(heap, (cy_[wait[q]], cseq[wait[q]], wait[q]))
            nwait = 0
            since_wait = 0
        # the lowest valid candidate
        slot = heapq.heappop(heap)[2]
        if overlaps_any(cx_[slot], cy_[slot], x, y, head, nxt, ncx, ncy, cw, width):
            free[nfree] = slot
            nfree += 1
            stats[7] += 1
            continue

        # the floor row is completed by n = 1 moves (no bridge from a floor position): a disk on
        # the floor rolls freely unless its neighbours jam it, so the floor row must be a touching
        # chain for the pack above it to be rigid
        on_floor = cs2[slot] == FLOOR
        kept = False
        done = False            # (defined even if no draw is made)
        single_failed = False
        for move in range(move_tries if checking else 1):
            done = False
            if placed + 2 <= n and p_bridge > 0.0 and not on_floor and (single_failed or rng.random() < p_bridge):
                # n = 2: a bridge hung from A, one of the candidate's supports
                a1 = cs1[slot]
                a2 = cs2[slot]
                for attempt in range(max_tries):
                    stats[2] += 1
                    if a2 == FLOOR or (a1 != FLOOR and rng.random() < 0.5):
                        ia = a1
                    else:
                        ia = a2
                    th = (2.0 * rng.random() - 1.0) * np.pi
                    alx = x[ia] + np.sin(th)
                    aly = y[ia] + np.cos(th)
                    if overlaps_any(alx, aly, x, y, head, nxt, ncx, ncy, cw, width):
                        stats[3] += 1
                        continue
                    # positions of beta touching alpha and resting on a bed disk B != A, or the floor
                    m = neighbours_within2(alx, aly, x, y, head, nxt, ncx, ncy, cw, width, nb_j, nb_dx)
                    nopt = 0
                    for q in range(m + 1):
                        if q < m:
                            jb = nb_j[q]
                            if jb == ia:
                                continue
                            ddx = nb_dx[q]          # alpha - B (image)
                            ddy = aly - y[jb]
                            d2 = ddx * ddx + ddy * ddy
                            d = np.sqrt(d2)
                            if d < 1e-6:
                                continue
                            hh = np.sqrt(max(1.0 - 0.25 * d2, 0.0))
                            mx = alx - 0.5 * ddx
                            my = aly - 0.5 * ddy
                            ex = -ddy / d
                            ey = ddx / d
                        else:
                            if aly - 0.5 >= 1.0:
                                continue
                            jb = FLOOR
                            ddx = 0.0
                            hh = np.sqrt(1.0 - (aly - 0.5) ** 2)
                            mx = alx
                            my = 0.5
                            ex = 1.0
                            ey = 0.0
                        for sgn in (-1.0, 1.0):
                            px = mx + sgn * hh * ex
                            py = my + sgn * hh * ey
                            if jb == FLOOR:
                                py = 0.5
                            if overlaps_any(px, py, x, y, head, nxt, ncx, ncy, cw, width):
                                continue
                            if nopt < opt_x.size:
                                opt_x[nopt] = px
                                opt_y[nopt] = py
                                opt_b[nopt] = jb
                                opt_bx[nopt] = alx - ddx      # B's image next to alpha
                                nopt += 1
                    if nopt == 0:
                        stats[4] += 1
                        continue
                    o = int(rng.random() * nopt)
                    if o >= nopt:
                        o = nopt - 1
                    jb = opt_b[o]
                    bfloor = jb == FLOOR
                    byy = 0.0 if bfloor else y[jb]
                    mu = bridge_required_mu(x[ia], y[ia], alx, aly, opt_x[o], opt_y[o],
                                            opt_bx[o], byy, bfloor)
                    if not (mu < np.inf and mu <= mu_max):
                        stats[5] += 1
                        continue
                    if n_min > 0.0:
                        f = bridge_forces(x[ia], y[ia], alx, aly, opt_x[o], opt_y[o], opt_bx[o], byy, bfloor)
                        if min(f[0], min(f[2], f[4])) < n_min:
                            stats[5] += 1
                            continue
                    if paper_rule and not paper_bridge_rule_nb(x[ia], y[ia], alx, aly, opt_x[o], opt_y[o],
                                                               opt_bx[o], byy, bfloor):
                        stats[5] += 1
                        continue
                    # accept the bridge
                    x[placed] = wrap(alx, width)
                    y[placed] = aly
                    kind[placed] = KIND_ALPHA
                    sup1[placed] = ia
                    sup2[placed] = placed + 1
                    mureq[placed] = mu
                    head, ncy = cells_insert(head, nxt, ncx, ncy, cw, x, y, placed)
                    x[placed + 1] = wrap(opt_x[o], width)
                    y[placed + 1] = opt_y[o]
                    kind[placed + 1] = KIND_BETA
                    sup1[placed + 1] = placed
                    sup2[placed + 1] = jb
                    mureq[placed + 1] = mu
                    head, ncy = cells_insert(head, nxt, ncx, ncy, cw, x, y, placed + 1)
                    placed += 2
                    stats[1] += 1
                    done = True
                    break
            if not done:
                if single_failed:
                    break           # the n = 1 move failed the check already and no bridge fits
                # n = 1 (or every bridge attempt failed): the new disk takes the lowest position
                x[placed] = cx_[slot]
                y[placed] = cy_[slot]
                kind[placed] = KIND_SINGLE
                sup1[placed] = cs1[slot]
                sup2[placed] = cs2[slot]
                mureq[placed] = cmu[slot]
                head, ncy = cells_insert(head, nxt, ncx, ncy, cw, x, y, placed)
                placed += 1
                stats[0] += 1
            if checking:
                lo = placed - 2 if done else placed - 1
                verdict = move_balanced(x, y, lo, placed, head, nxt, ncx, ncy, cw, width, check_radius,
                                        check_mu, listed, win)
                if verdict == MOVE_UNBALANCED_BEFORE:
                    stats[10] += 1
                if verdict == MOVE_UNBALANCES:
                    for i in range(placed - 1, lo - 1, -1):     # take the move back
                        cx, cy = cell_of(x[i], y[i], ncx, cw)
                        head[cy * ncx + cx] = nxt[i]
                    placed = lo
                    if done:
                        stats[1] -= 1
                    else:
                        stats[0] -= 1
                        single_failed = True
                    stats[8] += 1
                    continue
            kept = True
            break
        if kept and done:
            # the popped candidate goes back; it is re-validated when it is popped again
            heapq.heappush(heap, (cy_[slot], cseq[slot], slot))
        elif kept:
            free[nfree] = slot
            nfree += 1
        else:
            # every move here failed the check: the position waits until the pack around it has grown
            stats[9] += 1
            if nwait == wait.size:
                wait = _grow_i(wait, 2 * nwait)
            wait[nwait] = slot
            nwait += 1
        if kept:
            since_wait += 1
        if nwait > 0 and since_wait >= WAIT_MOVES:
            for q in range(nwait):
                heapq.heappush(heap, (cy_[wait[q]], cseq[wait[q]], wait[q]))
            nwait = 0
            since_wait = 0
    return x[:placed], y[:placed], kind[:placed], sup1[:placed], sup2[:placed], mureq[:placed], stats


@njit(cache=True)
def _grow_f(a, cap):
    b = np.empty(cap)
    b[:a.size] = a
    return b


@njit(cache=True)
def _grow_i(a, cap):
    b = np.empty(cap, np.int64)
    b[:a.size] = a
    return b
