"""Numba kernels of the DEM: contact sub-models, neighbour lists, and the whole time loop.

Everything per step runs inside :func:`run` (one ``@njit`` call per sedimentation, no Python per
step; its step loop is :func:`advance`, called again after every list rebuild).  The contact law is written once, as small inlined sub-models in the style of LAMMPS'
``gran_sub_mod_*`` (:func:`normal_force`, :func:`tangential_force`, :func:`spring_energy`),
composed by :func:`contact_force` for a contact with unit normal n; a disk pair and the floor are
the same contact with different normals and effective masses (:func:`pair_term`,
:func:`floor_term`), and the forces, the energy and the contact list all use them.  The scenes
differ only in how the candidate pair list is built (the choice is made once, by
``sediment.choose_scene``):

* ``brute``  -- all pairs i < j within 1 + skin (O(N^2) build), for small N (the 20-disk campaign);
* ``cells``  -- a cell list of side >= 1 + skin, periodic in x, for large N / wide boxes.

Either list is a Verlet list: it is rebuilt when some disk has moved more than skin/2 since the
last build, so every pair that can touch is in it.  The tangential history lives with the list
entries and is carried over (merge of the old and new lists, both sorted by i*N + j) on rebuild.
Its form is the tangential sub-model (``ContactModel.history``), chosen by the list's record type:
:class:`RotatingPairList`, one signed number per entry along t = (-ny, nx), which turns with the
contact and keeps its length (``rotate``, LAMMPS' granular ``linear_history`` in 2D), or
:class:`PairList`, a 2-vector per entry projected onto the new tangent plane (``project``, LAMMPS'
``pair gran/hooke/history``; the arithmetic of every run before issue 12, bit for bit).

Parameters travel as two records: :class:`Coefficients` (the contact law; :class:`HertzCoefficients`
for the Hertz law, so each law gets its own compiled kernels) and :class:`Control`
(time step, rest criterion, bounds, scene); the state as :class:`Disks` and a pair list.

Conventions (identical to LAMMPS ``pair gran/hooke/history`` + ``fix nve/sphere``):
* all disks have D = 1 (radius 1/2), m = 1, I = 1/8; gravity -y with g = 1;
* velocity Verlet: v += dt/2 F/m; x += dt v; (forces at the new x with the *half-step* velocities,
  which therefore enter the damping terms and the tangential history); v += dt/2 F/m;
* the normal force is clipped at zero (never attractive; LAMMPS' ``limit_damping``), and the
  Coulomb cap uses that clipped normal force;
* the history is incremented by v_t dt (``project``: then projected onto the tangent plane); when
  the cap is hit it is reset to the elastic part of the capped force.
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, types
from numba.extending import overload

from rvlp_hpc.dem.model import MASS, MOMENT_OF_INERTIA

INV_I = 1.0 / MOMENT_OF_INERTIA
HALF_I = 0.5 * MOMENT_OF_INERTIA
PAIR_MEFF = 0.5 * MASS        # two equal disks
FLOOR_MEFF = MASS             # a disk against the wall of infinite mass
STATUS_SETTLED, STATUS_STEP_LIMIT, STATUS_UNSTABLE = 0, 1, 2
REASON_NONE, REASON_NAN, REASON_OVERLAP, REASON_ENERGY = 0, 1, 2, 3

# The contact law's coefficients (ContactModel.coefficients() builds it).
Coefficients = namedtuple("Coefficients", "kn kt gn gt mu frictional")
# The same record for the Hertz law, a type of its own: the kernels are compiled once per law, so the
# Hooke kernel has no branch on the law per contact and its Hertz factor s = 1 folds away.
HertzCoefficients = namedtuple("HertzCoefficients", Coefficients._fields)
# And for an undamped tangential spring (gamma_t = 0, the default), of either law: compiled without
# the damping terms m_eff gamma_t v_t (zero, but a multiply and an add per contact all the same).
UndampedCoefficients = namedtuple("UndampedCoefficients", Coefficients._fields)
HertzUndampedCoefficients = namedtuple("HertzUndampedCoefficients", Coefficients._fields)
# (law, tangential damping gamma_t > 0) -> record type.
COEFFICIENT_RECORDS = {("hooke", True): Coefficients, ("hertz", True): HertzCoefficients,
                       ("hooke", False): UndampedCoefficients, ("hertz", False): HertzUndampedCoefficients}


def coefficients(model):
    """The kernels' record of a ContactModel's law (``ContactModel.coefficients()``; sediment calls
    it from its own kernels module, so a code tree loaded by path gets its own record types)."""
    record = COEFFICIENT_RECORDS[(model.law, model.gamma_t > 0)]
    return record(model.kn, model.kt, model.gamma_n, model.gamma_t, model.mu, model.frictional)
# The run's numerical control (SettleParams + scene, see sediment._control); rest_ke < 0: no rest test.
Control = namedtuple("Control", "dt max_steps check_interval rest_ke rest_force rest_disp window_checks "
                                "max_overlap energy_tol skin use_cells rec_every")
# Per-disk state, updated in place: positions, angle, velocities, spin, floor history (along x: the
# floor's normal never turns, so both history sub-models keep it as this one number).
Disks = namedtuple("Disks", "x y th vx vy om fh")
# The Verlet list and the tangential history of its entries, one record type per history sub-model:
# a projected 2-vector ("project") or one rotating number along t = (-ny, nx) ("rotate").
PairList = namedtuple("PairList", "pi pj hx hy")
RotatingPairList = namedtuple("RotatingPairList", "pi pj h")
# What run() returns: the final list, the last forces, and the window-mean residuals (NaN unless settled).
RunOutcome = namedtuple("RunOutcome", "status reason steps pairs fx fy tq rebuilds mfx mfy mtq")


# ------------------------------------------------------------------------------------ sub-models
def is_hertz(c):
    """The law of a coefficient record; in compiled code a constant of its type."""
    return isinstance(c, (HertzCoefficients, HertzUndampedCoefficients))


@overload(is_hertz, inline="always")
def _is_hertz(c):
    hertz = getattr(c, "instance_class", None) in (HertzCoefficients, HertzUndampedCoefficients)
    return lambda c: hertz


def damps_tangentially(c):
    """Whether the record's tangential spring has a damping term; in compiled code a constant."""
    return not isinstance(c, (UndampedCoefficients, HertzUndampedCoefficients))


@overload(damps_tangentially, inline="always")
def _damps_tangentially(c):
    damped = getattr(c, "instance_class", None) not in (UndampedCoefficients, HertzUndampedCoefficients)
    return lambda c: damped


@njit(cache=True, inline="always", error_model="numpy")
def spring_force(ks, h, gs, v, c):
    """-(k_t xi + g v) of one component: xi the history, v the tangential velocity, g = m_eff gamma_t
    (times the Hertz factor); an undamped record has no damping term to add (bit for bit the same
    force, up to the sign of a zero)."""
    if damps_tangentially(c):
        return -(ks * h + gs * v)
    return -(ks * h)


@njit(cache=True, inline="always", error_model="numpy")
def elastic_history(f, ks, gs, v, c):
    """The history of one component whose spring and damping give the force f: -(f + g v) / k_t."""
    if damps_tangentially(c):
        return -(f + gs * v) / ks
    return -f / ks


@njit(cache=True, inline="always", error_model="numpy")
def rescaled_history(ratio, h, ks, gs, v, c):
    """The history of one component when the cap scales the force by ratio: the elastic part of
    ratio times the force, ratio (h + g v / k_t) - g v / k_t (ratio h when undamped)."""
    if damps_tangentially(c):
        return ratio * (h + gs * v / ks) - gs * v / ks
    return ratio * h


# The history of one contact is a tuple (hx, hy) ("project") or a float h ("rotate"); the helpers
# below (compiled code only: each is an overload) pick their code by that type or by the list's, so
# each sub-model compiles without the other.
def _rotating_list(pl):
    return getattr(pl, "instance_class", None) is RotatingPairList


def _compiled_only(*args):
    raise NotImplementedError("compiled code only")


def entry_history(pl, p):
    """The history of list entry p: h, or (hx, hy)."""
    _compiled_only()


@overload(entry_history, inline="always")
def _entry_history(pl, p):
    if _rotating_list(pl):
        return lambda pl, p: pl.h[p]
    return lambda pl, p: (pl.hx[p], pl.hy[p])


def set_entry_history(pl, p, h):
    """Store h (a float, or (hx, hy)) as the history of list entry p."""
    _compiled_only()


@overload(set_entry_history, inline="always")
def _set_entry_history(pl, p, h):
    if _rotating_list(pl):
        def store(pl, p, h):
            pl.h[p] = h
    else:
        def store(pl, p, h):
            pl.hx[p] = h[0]
            pl.hy[p] = h[1]
    return store


def clear_entry_history(pl, p):
    """A contact that opened forgets its history."""
    _compiled_only()


@overload(clear_entry_history, inline="always")
def _clear_entry_history(pl, p):
    if _rotating_list(pl):
        def clear(pl, p):
            pl.h[p] = 0.0
    else:
        def clear(pl, p):
            pl.hx[p] = 0.0
            pl.hy[p] = 0.0
    return clear


def history_sq(h):
    """|xi|^2 of a history h or (hx, hy)."""
    _compiled_only()


@overload(history_sq, inline="always")
def _history_sq(h):
    if isinstance(h, types.BaseTuple):
        return lambda h: h[0] ** 2 + h[1] ** 2
    return lambda h: h * h


@njit(cache=True, inline="always", error_model="numpy")
def normal_force(delta, vn, meff, c):
    """Elastic (Hooke k_n delta, or Hertz k_n delta sqrt(delta)) minus damping m_eff gamma_n v_n
    (times sqrt(delta) for Hertz), clipped at zero.  Returns (fn, s), s the Hertz factor."""
    s = math.sqrt(delta) if is_hertz(c) else 1.0
    fn = s * (c.kn * delta - meff * c.gn * vn)
    if fn < 0.0:
        fn = 0.0
    return fn, s


@njit(cache=True, inline="always", error_model="numpy")
def projected_tangential_force(vtx, vty, nx, ny, hx, hy, fn, s, meff, c, dt, update):
    """History spring -k_t xi - m_eff gamma_t v_t (times s) with the Coulomb cap mu fn, xi a 2-vector.

    ``update``: xi += v_t dt, projected onto the tangent plane (else xi is only read).  Under the
    cap xi is reset to the elastic part of the capped force.  Returns (fsx, fsy, hx, hy)."""
    if update:
        hx += vtx * dt
        hy += vty * dt
        rsht = hx * nx + hy * ny
        hx -= rsht * nx
        hy -= rsht * ny
    ks = c.kt * s
    gs = meff * c.gt * s
    fsx = spring_force(ks, hx, gs, vtx, c)
    fsy = spring_force(ks, hy, gs, vty, c)
    fs2 = fsx * fsx + fsy * fsy
    fcap = c.mu * fn
    if fs2 > fcap * fcap:          # (compare squares: the sqrt only when capped)
        if hx != 0.0 or hy != 0.0:
            ratio = fcap / math.sqrt(fs2)
            hx = rescaled_history(ratio, hx, ks, gs, vtx, c)
            hy = rescaled_history(ratio, hy, ks, gs, vty, c)
            fsx *= ratio
            fsy *= ratio
        else:
            fsx = 0.0
            fsy = 0.0
    return fsx, fsy, hx, hy


@njit(cache=True, inline="always", error_model="numpy")
def rotating_tangential_force(vt, h, fn, s, meff, c, dt, update):
    """The same spring and cap with xi = h t, h one signed number along the tangent t, which turns
    with the contact (|xi| kept, no projection); vt = v_t . t.

    The cap compares |f_t| with mu fn (no square, no root) and, when hit, sets f_t = +-mu fn and h to
    the elastic part of it (a division by k_t).  Returns (ft, h), f_t the force along t."""
    if update:
        h += vt * dt
    ks = c.kt * s
    gs = meff * c.gt * s
    ft = spring_force(ks, h, gs, vt, c)
    fcap = c.mu * fn
    if abs(ft) > fcap:
        if h != 0.0:
            ft = math.copysign(fcap, ft)
            h = elastic_history(ft, ks, gs, vt, c)
        else:
            ft = 0.0
    return ft, h


def tangential_force(dvx, dvy, vn, nx, ny, w, h, fn, s, meff, c, dt, update):
    """The tangential sub-model of the history h's type (compiled code only; see the overload):
    relative tangential velocity at the contact point, rotation included, then the spring and cap.
    Returns (fsx, fsy, tor, ft, h): the force, tor = n x F_t, f_t along t = (-ny, nx), the history."""
    _compiled_only()


@overload(tangential_force)
def _tangential_force(dvx, dvy, vn, nx, ny, w, h, fn, s, meff, c, dt, update):
    if isinstance(h, types.BaseTuple):
        def projected(dvx, dvy, vn, nx, ny, w, h, fn, s, meff, c, dt, update):
            vtx = dvx - vn * nx + w * ny
            vty = dvy - vn * ny - w * nx
            fsx, fsy, hx, hy = projected_tangential_force(vtx, vty, nx, ny, h[0], h[1], fn, s, meff,
                                                          c, dt, update)
            return fsx, fsy, nx * fsy - ny * fsx, fsy * nx - fsx * ny, (hx, hy)
        return projected

    def rotating(dvx, dvy, vn, nx, ny, w, h, fn, s, meff, c, dt, update):
        # (v_i - v_j) . t minus the contact point's rotational velocity: w (omega z) x (-n D/2) is
        # -w t per unit w; in the vector form this is (vtx, vty) . t
        ft, h = rotating_tangential_force(dvy * nx - dvx * ny - w, h, fn, s, meff, c, dt, update)
        return -ft * ny, ft * nx, ft, ft, h
    return rotating


@njit(cache=True, inline="always", error_model="numpy")
def spring_energy(delta, h2, c):
    """Energy in a contact's normal spring (overlap delta) and tangential spring (|xi|^2 = h2)."""
    if is_hertz(c):
        return 0.4 * c.kn * delta * delta * math.sqrt(delta) + 0.5 * c.kt * math.sqrt(delta) * h2
    return 0.5 * c.kn * delta * delta + 0.5 * c.kt * h2


@njit(cache=True, inline="always", error_model="numpy")
def contact_force(nx, ny, delta, dvx, dvy, w, h, meff, c, dt, update):
    """Force on disk i of a contact with unit normal n (from the partner to i), overlap delta,
    relative velocity dv and rotational contact-point velocity w = (omega_i + omega_partner)/2;
    h its tangential history, (hx, hy) or one number (the sub-model, see tangential_force).

    Returns (fx, fy, tor, h, fn, ft): the force on i, tor = n x F_t (torque on i and on a
    partner disk is -tor/2), the updated history, the normal force (>= 0) and the signed
    tangential force along t = (-ny, nx)."""
    vn = dvx * nx + dvy * ny
    fn, s = normal_force(delta, vn, meff, c)
    fx = fn * nx
    fy = fn * ny
    tor = 0.0
    ft = 0.0
    if c.frictional:
        fsx, fsy, tor, ft, h = tangential_force(dvx, dvy, vn, nx, ny, w, h, fn, s, meff, c, dt, update)
        fx += fsx
        fy += fsy
    return fx, fy, tor, h, fn, ft


@njit(cache=True, inline="always", error_model="numpy")
def pair_term(dx, dy, r2, dvx, dvy, wsum, h, c, dt, update):
    """Disk-disk contact (r2 < 1): dx, dy = r_i - r_j (minimum image), dv = v_i - v_j,
    wsum = omega_i + omega_j, h the entry's history.  Returns contact_force's tuple and the overlap."""
    r = math.sqrt(r2)
    rinv = 1.0 / r
    delta = 1.0 - r
    fx, fy, tor, h, fn, ft = contact_force(dx * rinv, dy * rinv, delta, dvx, dvy, 0.5 * wsum,
                                           h, PAIR_MEFF, c, dt, update)
    return fx, fy, tor, h, fn, ft, delta


@njit(cache=True, inline="always", error_model="numpy")
def floor_tangential_force(vt, h, fn, s, meff, c, dt, update):
    """The projected spring and cap (projected_tangential_force) on a contact whose normal never
    turns, the floor's n = (0, 1): xi = (h, 0) along x, so the projection does nothing and the
    terms along n are zero; the same operations without them, bit for bit (up to the sign of a
    zero).  vt = v_x of the contact point.  Returns (fs, h), the force along x."""
    if update:
        h += vt * dt
    ks = c.kt * s
    gs = meff * c.gt * s
    fs = spring_force(ks, h, gs, vt, c)
    fs2 = fs * fs
    fcap = c.mu * fn
    if fs2 > fcap * fcap:          # (the squares and the root as in the projected form)
        if h != 0.0:
            ratio = fcap / math.sqrt(fs2)
            h = rescaled_history(ratio, h, ks, gs, vt, c)
            fs *= ratio
        else:
            fs = 0.0
    return fs, h


@njit(cache=True, inline="always", error_model="numpy")
def floor_term(y, vx, vy, om, h, c, dt, update):
    """Disk-floor contact (y < 1/2): n = (0, 1), m_eff = m, the history h along x (the projected
    form: with a normal that never turns, projection and rotation are the same): contact_force
    with this n written out, its terms that are zero dropped (IEEE arithmetic keeps x * 0).
    Returns (fx, fy, torque on the disk, h, fn, ft, delta); ft is signed along t = z x n = (-1, 0)."""
    delta = 0.5 - y
    fn, s = normal_force(delta, vy, FLOOR_MEFF, c)
    fs = 0.0
    if c.frictional:
        # contact point velocity v_x + omega D/2 (omega z x (-n D/2))
        fs, h = floor_tangential_force(vx + 0.5 * om, h, fn, s, FLOOR_MEFF, c, dt, update)
    return fs, fn, 0.5 * fs, h, fn, -fs, delta

# ------------------------------------------------------------------------------ neighbour lists
@njit(cache=True, inline="always")
def min_image(dx, width, hw):
    """Minimum-image x separation in the periodic box (|dx| <= width/2 for |dx| < 1.5 width)."""
    if dx > hw:
        return dx - width
    if dx < -hw:
        return dx + width
    return dx


@njit(cache=True, error_model="numpy")
def wrap_x(x, width):
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            continue
        x[i] = x[i] - width * math.floor(x[i] / width)
        if x[i] >= width:      # floor rounding for x = -tiny
            x[i] = 0.0


@njit(cache=True, error_model="numpy")
def build_brute(x, y, width, rc2):
    """All pairs i < j closer than sqrt(rc2) (minimum image in x), sorted by (i, j)."""
    n = x.shape[0]
    hw = 0.5 * width
    cnt = 0
    for p in range(2):
        if p == 1:
            pi = np.empty(cnt, np.int64)
            pj = np.empty(cnt, np.int64)
            cnt = 0
        for i in range(n):
            for j in range(i + 1, n):
                dx = min_image(x[i] - x[j], width, hw)
                dy = y[i] - y[j]
                if dx * dx + dy * dy < rc2:
                    if p == 1:
                        pi[cnt] = i
                        pj[cnt] = j
                    cnt += 1
    return pi, pj


@njit(cache=True, error_model="numpy")
def build_cells(x, y, width, rc):
    """Pairs closer than rc from a cell list (periodic in x, open in y), sorted by (i, j).

    Needs at least 3 cell columns (width >= 3 rc); the caller falls back to ``build_brute``.
    """
    n = x.shape[0]
    ncx = int(width / rc)
    cs = width / ncx
    ymin = y.min()
    ymax = y.max()
    ncy = int((ymax - ymin) / rc) + 1
    if ncy > n + 1:            # a disk far away (unstable run): clamp into the top row, still correct
        ncy = n + 1
    head = -np.ones(ncx * ncy, np.int64)
    nxt = np.empty(n, np.int64)
    for i in range(n):
        cx = int(x[i] / cs)
        if cx >= ncx:
            cx = ncx - 1
        cy = int((y[i] - ymin) / rc)
        if cy >= ncy:
            cy = ncy - 1
        c = cy * ncx + cx
        nxt[i] = head[c]
        head[c] = i
    rc2 = rc * rc
    hw = 0.5 * width
    cnt = 0
    pi = np.empty(0, np.int64)
    pj = np.empty(0, np.int64)
    for p in range(2):
        if p == 1:
            pi = np.empty(cnt, np.int64)
            pj = np.empty(cnt, np.int64)
            cnt = 0
        for cy in range(ncy):
            for cx in range(ncx):
                c = cy * ncx + cx
                # half stencil: same cell, right, and the three cells above
                for k in range(5):
                    if k == 0:
                        ox, oy = 0, 0
                    elif k == 1:
                        ox, oy = 1, 0
                    else:
                        ox, oy = k - 3, 1
                    ny_ = cy + oy
                    if ny_ >= ncy:
                        continue
                    nx_ = (cx + ox) % ncx
                    c2 = ny_ * ncx + nx_
                    i = head[c]
                    while i >= 0:
                        j = head[c2] if k > 0 else nxt[i]
                        while j >= 0:
                            dx = min_image(x[i] - x[j], width, hw)
                            dy = y[i] - y[j]
                            if dx * dx + dy * dy < rc2:
                                if p == 1:
                                    if i < j:
                                        pi[cnt] = i
                                        pj[cnt] = j
                                    else:
                                        pi[cnt] = j
                                        pj[cnt] = i
                                cnt += 1
                            j = nxt[j]
                        i = nxt[i]
    key = pi * n + pj
    order = np.argsort(key)
    return pi[order], pj[order]


@njit(cache=True, error_model="numpy")
def carried_values(n, pi_old, pj_old, h_old, pi, pj):
    """One history array of the new list entries, copied from the old list (both sorted by
    i*n + j; 0 for a new entry)."""
    m = pi.shape[0]
    h = np.zeros(m)
    a = 0
    for b in range(m):
        kb = pi[b] * n + pj[b]
        while a < pi_old.shape[0] and pi_old[a] * n + pj_old[a] < kb:
            a += 1
        if a < pi_old.shape[0] and pi_old[a] * n + pj_old[a] == kb:
            h[b] = h_old[a]
    return h


def copy_history(n, pl, pi, pj):
    """The list (pi, pj) of pl's record type, its entries' history carried over from pl."""
    _compiled_only()


@overload(copy_history)
def _copy_history(n, pl, pi, pj):
    if _rotating_list(pl):
        return lambda n, pl, pi, pj: RotatingPairList(pi, pj, carried_values(n, pl.pi, pl.pj, pl.h, pi, pj))
    return lambda n, pl, pi, pj: PairList(pi, pj, carried_values(n, pl.pi, pl.pj, pl.hx, pi, pj),
                                          carried_values(n, pl.pi, pl.pj, pl.hy, pi, pj))


@njit(cache=True, error_model="numpy")
def carry_history(n, pl, pi, pj):
    """The new list (pi, pj) with the history of its entries copied from the old list ``pl``."""
    return copy_history(n, pl, pi, pj)


@njit(cache=True, error_model="numpy")
def build_list(x, y, width, skin, use_cells):
    """The Verlet list of cutoff 1 + skin; ``use_cells`` comes from ``sediment.choose_scene``."""
    rc = 1.0 + skin
    if use_cells:
        return build_cells(x, y, width, rc)
    return build_brute(x, y, width, rc * rc)


# ---------------------------------------------------------------------------------------- forces
@njit(cache=True, inline="always", error_model="numpy")
def force_pass(d, pl, fx, fy, tq, width, c, dt, update, check, free):
    """Net forces (gravity included) and torques; updates the histories.  Returns (max overlap, e).

    With ``check`` (a constant in each of the two functions below, so the compiler drops the extra
    work from the plain one) the same pass also clears ``free`` for every disk with a disk contact
    and sums the spring energy of the updated state (e, what ``elastic_energy`` gives): the rest
    and energy tests then need no pass of their own over the pair list."""
    x, y, vx, vy, om, fh = d.x, d.y, d.vx, d.vy, d.om, d.fh
    pi, pj = pl.pi, pl.pj
    n = x.shape[0]
    hw = 0.5 * width
    maxdel = 0.0
    e = 0.0
    for i in range(n):
        fx[i] = 0.0
        fy[i] = -1.0
        tq[i] = 0.0
        if check:
            free[i] = True
    for p in range(pi.shape[0]):
        i = np.uint64(pi[p])    # unsigned: no negative-index wraparound per array access
        j = np.uint64(pj[p])
        dx = min_image(x[i] - x[j], width, hw)
        dy = y[i] - y[j]
        r2 = dx * dx + dy * dy
        if r2 >= 1.0:
            clear_entry_history(pl, p)
            continue
        cfx, cfy, tor, h, fn, ft, delta = pair_term(
            dx, dy, r2, vx[i] - vx[j], vy[i] - vy[j], om[i] + om[j], entry_history(pl, p), c, dt, update)
        set_entry_history(pl, p, h)
        fx[i] += cfx
        fy[i] += cfy
        fx[j] -= cfx
        fy[j] -= cfy
        if c.frictional:
            tq[i] -= 0.5 * tor
            tq[j] -= 0.5 * tor
        if delta > maxdel:
            maxdel = delta
        if check:
            free[i] = False
            free[j] = False
            e += spring_energy(delta, history_sq(h), c)
    for i in range(n):
        if y[i] >= 0.5:
            fh[i] = 0.0
            continue
        cfx, cfy, ctq, fh[i], fn, ft, delta = floor_term(y[i], vx[i], vy[i], om[i], fh[i], c, dt, update)
        fx[i] += cfx
        fy[i] += cfy
        tq[i] += ctq
        if delta > maxdel:
            maxdel = delta
        if check:
            e += spring_energy(delta, fh[i] ** 2, c)
    return maxdel, e


@njit(cache=True, error_model="numpy")
def compute_forces(d, pl, fx, fy, tq, width, c, dt, update):
    """Net forces (gravity included) and torques; updates the histories. Returns the max overlap."""
    return force_pass(d, pl, fx, fy, tq, width, c, dt, update, False, fx)[0]   # (fx: unused flags)


@njit(cache=True, error_model="numpy")
def compute_forces_and_contacts(d, pl, fx, fy, tq, width, c, dt, free):
    """compute_forces (histories updated) on a check step: also the disk-contact flags ``free``
    (False: the disk touches another) and the spring energy.  Returns (max overlap, energy)."""
    return force_pass(d, pl, fx, fy, tq, width, c, dt, True, True, free)


@njit(cache=True, error_model="numpy")
def elastic_energy(d, pl, width, c):
    """Energy stored in the normal and tangential springs (mgD)."""
    x, y = d.x, d.y
    hw = 0.5 * width
    e = 0.0
    for p in range(pl.pi.shape[0]):
        i = pl.pi[p]
        j = pl.pj[p]
        dx = min_image(x[i] - x[j], width, hw)
        dy = y[i] - y[j]
        r2 = dx * dx + dy * dy
        if r2 < 1.0:
            e += spring_energy(1.0 - math.sqrt(r2), history_sq(entry_history(pl, p)), c)
    for i in range(x.shape[0]):
        if y[i] < 0.5:
            e += spring_energy(0.5 - y[i], d.fh[i] ** 2, c)
    return e


@njit(cache=True, error_model="numpy")
def add_kinetic_and_potential(d, e):
    """e plus the kinetic (translation and rotation) and potential energy of the disks (mgD)."""
    for i in range(d.x.shape[0]):
        e += 0.5 * (d.vx[i] * d.vx[i] + d.vy[i] * d.vy[i]) + HALF_I * d.om[i] * d.om[i] + d.y[i]
    return e


@njit(cache=True, error_model="numpy")
def total_energy(d, pl, width, c):
    return add_kinetic_and_potential(d, elastic_energy(d, pl, width, c))


@njit(cache=True, error_model="numpy")
def contact_list(d, pl, width, c):
    """Contacts of the current state: (i, j, fn, ft, nx, ny), j = -1 for the floor (n = (0, 1)).

    Uses the stored histories without updating them (a pure evaluation of the forces).
    """
    x, y, vx, vy, om = d.x, d.y, d.vx, d.vy, d.om
    pi, pj = pl.pi, pl.pj
    n = x.shape[0]
    hw = 0.5 * width
    m = 0
    for p in range(pi.shape[0]):
        dx = min_image(x[pi[p]] - x[pj[p]], width, hw)
        dy = y[pi[p]] - y[pj[p]]
        if dx * dx + dy * dy < 1.0:
            m += 1
    for i in range(n):
        if y[i] < 0.5:
            m += 1
    ci = np.empty(m, np.int64)
    cj = np.empty(m, np.int64)
    cfn = np.empty(m)
    cft = np.empty(m)
    cnx = np.empty(m)
    cny = np.empty(m)
    k = 0
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        dx = min_image(x[i] - x[j], width, hw)
        dy = y[i] - y[j]
        r2 = dx * dx + dy * dy
        if r2 < 1.0:
            fn, ft = pair_term(dx, dy, r2, vx[i] - vx[j], vy[i] - vy[j], om[i] + om[j], entry_history(pl, p),
                               c, 0.0, False)[4:6]
            r = math.sqrt(r2)
            ci[k] = i
            cj[k] = j
            cfn[k] = fn
            cft[k] = ft
            cnx[k] = dx / r
            cny[k] = dy / r
            k += 1
    for i in range(n):
        if y[i] < 0.5:
            res = floor_term(y[i], vx[i], vy[i], om[i], d.fh[i], c, 0.0, False)
            ci[k] = i
            cj[k] = -1
            cfn[k] = res[4]
            cft[k] = res[5]
            cnx[k] = 0.0
            cny[k] = 1.0
            k += 1
    return ci, cj, cfn, cft, cnx, cny


# ------------------------------------------------------------------------------------ time loop
# The loop is split at the list rebuilds: ``advance`` integrates with one pair list until a drift
# needs a new one (or the run ends), ``run`` rebuilds and calls it again.  A pair list reassigned
# inside the step loop is a loop-carried variable, and Numba then increments and decrements the
# reference counts of its four arrays on every step (16 atomic calls per step, 10 % of a frictional
# step, measured with perf); an argument of ``advance`` is never reassigned, so the step loop has none.
NEED_LIST = -1         # advance() stopped after a drift that needs a new pair list

# run()'s per-disk work arrays, allocated once per run and handed to every advance() call.
Work = namedtuple("Work", "fx fy tq x0 y0 free xw yw sfx sfy stq")


@njit(cache=True, error_model="numpy")
def advance(d, pl, width, c, ctl, rec, w, step, quiet, maxdel, elastic, emax, resume):
    """Steps of ``run`` with the pair list ``pl`` until a drift needs a new list (returns NEED_LIST
    with that step's drift done and its forces not yet computed: call again with ``resume`` after the
    rebuild), the run is at rest or unstable, or ``ctl.max_steps``.
    Returns (status, reason, step, quiet, maxdel, elastic), the loop state to carry to the next call."""
    x, y, th, vx, vy, om = d.x, d.y, d.th, d.vx, d.vy, d.om
    fx, fy, tq, x0, y0, free = w.fx, w.fy, w.tq, w.x0, w.y0, w.free
    xw, yw, sfx, sfy, stq = w.xw, w.yw, w.sfx, w.sfy, w.stq
    dt, max_steps, check_interval, rest_ke = ctl.dt, ctl.max_steps, ctl.check_interval, ctl.rest_ke
    rest_force, window_checks, max_overlap = ctl.rest_force, ctl.window_checks, ctl.max_overlap
    rec_every = ctl.rec_every
    frictional = c.frictional
    n = x.shape[0]
    lim2 = (0.5 * ctl.skin) ** 2
    hw = 0.5 * width
    hdt = 0.5 * dt
    hdti = 0.5 * dt * INV_I
    rest_disp2 = ctl.rest_disp * ctl.rest_disp
    status = STATUS_STEP_LIMIT
    reason = REASON_NONE
    while True:
        if not resume:
            if step >= max_steps:
                break
            step += 1
            need = False
            for i in range(n):
                vx[i] += hdt * fx[i]
                vy[i] += hdt * fy[i]
                x[i] += dt * vx[i]
                y[i] += dt * vy[i]
                ddx = x[i] - x0[i]
                ddy = y[i] - y0[i]
                if ddx * ddx + ddy * ddy > lim2:
                    need = True
            if frictional:
                for i in range(n):
                    om[i] += hdti * tq[i]
                    th[i] += dt * om[i]
            if need:
                status = NEED_LIST
                break
        resume = False
        check = step % check_interval == 0
        if check:      # the rest test's contact flags and the spring energy come with the forces
            dmax, elastic = compute_forces_and_contacts(d, pl, fx, fy, tq, width, c, dt, free)
        else:
            dmax = compute_forces(d, pl, fx, fy, tq, width, c, dt, True)
        if dmax > maxdel:
            maxdel = dmax
        for i in range(n):
            vx[i] += hdt * fx[i]
            vy[i] += hdt * fy[i]
        if frictional:
            for i in range(n):
                om[i] += hdti * tq[i]
        if rec.shape[0] > 0 and step % rec_every == 0:
            r = step // rec_every - 1
            if r < rec.shape[0]:
                for i in range(n):
                    rec[r, i, 0] = x[i]
                    rec[r, i, 1] = y[i]
                    rec[r, i, 2] = vx[i]
                    rec[r, i, 3] = vy[i]
                    rec[r, i, 4] = om[i]
                    rec[r, i, 5] = th[i]
        if check:
            if maxdel > max_overlap:
                status = STATUS_UNSTABLE
                reason = REASON_OVERLAP
                break
            maxdel = 0.0
            # floor rattlers (free[i] and on the floor; force_pass flagged the disk contacts): a disk
            # whose only contact is the floor rolls along a neutral direction without dissipation
            # (the model has no rolling resistance); it is exempt from the rest test
            # the box is periodic in x and the floor is flat: a uniform horizontal drift of the whole
            # pile (the floor row rolling, rows above turning like gears) is a neutral mode; the
            # rest test is done in the frame moving with the mean horizontal velocity u (and the
            # mean horizontal displacement), and on translational kinetic energy (spin that is not
            # rolling shows up as a torque residual)
            u = 0.0
            ushift = 0.0
            for i in range(n):
                u += vx[i]
                ddx = min_image(x[i] - xw[i], width, hw)
                ushift += ddx
            u /= n
            ushift /= n
            ke = 0.0
            fmax = 0.0
            moved = 0.0
            bad = False
            for i in range(n):
                k = 0.5 * ((vx[i] - u) * (vx[i] - u) + vy[i] * vy[i])
                if not (k < 1e300) or not (om[i] * om[i] < 1e300):          # NaN or inf
                    bad = True
                if free[i] and y[i] < 0.5:
                    # floor rattler: its rolling (vx, omega, x) is exempt, its vertical motion is not
                    k = 0.5 * vy[i] * vy[i]
                    if k > ke:
                        ke = k
                    continue
                if k > ke:
                    ke = k
                ddx = min_image(x[i] - xw[i], width, hw)
                ddx -= ushift
                ddy = y[i] - yw[i]
                d2 = ddx * ddx + ddy * ddy
                if d2 > moved:
                    moved = d2
            if bad:
                status = STATUS_UNSTABLE
                reason = REASON_NAN
                break
            if add_kinetic_and_potential(d, elastic) > emax:
                status = STATUS_UNSTABLE
                reason = REASON_ENERGY
                break
            # forces are judged by their mean over the quiet window: with gamma_t = 0 the tangential
            # springs ring (undamped, ~0.015 tau period) long after the positions are at rest
            if ke < rest_ke and quiet > 0 and moved < rest_disp2:
                quiet += 1
                for i in range(n):
                    if free[i] and y[i] < 0.5:
                        sfy[i] += fy[i]
                    else:
                        sfx[i] += fx[i]
                        sfy[i] += fy[i]
                        stq[i] += tq[i]
                if quiet > window_checks:
                    fmax = 0.0
                    for i in range(n):
                        f = max(math.sqrt(sfx[i] * sfx[i] + sfy[i] * sfy[i]), abs(stq[i])) / quiet
                        if f > fmax:
                            fmax = f
                    if fmax < rest_force:
                        status = STATUS_SETTLED
                        for i in range(n):
                            sfx[i] /= quiet
                            sfy[i] /= quiet
                            stq[i] /= quiet
                        break
                    quiet = 0      # balanced on average it is not: start a new window
            elif ke < rest_ke:
                quiet = 1          # start of a quiet window: displacements are measured from here
                xw[:] = x
                yw[:] = y
                for i in range(n):
                    sfx[i] = 0.0 if (free[i] and y[i] < 0.5) else fx[i]
                    sfy[i] = fy[i]
                    stq[i] = 0.0 if (free[i] and y[i] < 0.5) else tq[i]
            else:
                quiet = 0
    return status, reason, step, quiet, maxdel, elastic


@njit(cache=True, error_model="numpy")
def run(d, pl, width, c, ctl, rec):
    """Integrate until at rest, unstable, or ``ctl.max_steps``; the arrays of ``d`` are updated in place.

    ``rec`` (R, n, 6) receives (x, y, vx, vy, omega, theta) after every ``ctl.rec_every`` steps,
    until full (pass shape (0, n, 6) for none; x is not wrapped in the record).
    Returns a RunOutcome; its mfx, mfy, mtq are the net forces and torques averaged over the final
    quiet window (when settled; rattlers' horizontal force and torque excluded).
    """
    x, y = d.x, d.y
    n = x.shape[0]
    w = Work(np.zeros(n), np.zeros(n), np.zeros(n), x.copy(), y.copy(), np.ones(n, np.bool_),
             x.copy(), y.copy(), np.zeros(n), np.zeros(n), np.zeros(n))
    e0 = total_energy(d, pl, width, c)
    emax = e0 + ctl.energy_tol * n
    maxdel = compute_forces(d, pl, w.fx, w.fy, w.tq, width, c, ctl.dt, False)
    quiet = 0
    rebuilds = 0
    elastic = 0.0
    step = 0
    resume = False
    while True:
        status, reason, step, quiet, maxdel, elastic = advance(d, pl, width, c, ctl, rec, w, step, quiet,
                                                               maxdel, elastic, emax, resume)
        if status != NEED_LIST:
            break
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            status = STATUS_UNSTABLE
            reason = REASON_NAN
            break
        wrap_x(x, width)   # wrapped by whole widths: the minimum image keeps xw, x0 valid
        npi, npj = build_list(x, y, width, ctl.skin, ctl.use_cells)
        pl = carry_history(n, pl, npi, npj)
        w.x0[:] = x
        w.y0[:] = y
        rebuilds += 1
        resume = True
    wrap_x(x, width)
    if status != STATUS_SETTLED:
        w.sfx[:] = np.nan
        w.sfy[:] = np.nan
        w.stq[:] = np.nan
    return RunOutcome(status, reason, step, pl, w.fx, w.fy, w.tq, rebuilds, w.sfx, w.sfy, w.stq)
