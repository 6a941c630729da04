"""Statics of rigid, frictional disks under gravity: when does a newly placed disk (n = 1) or a
bridge of two new disks (n = 2) stay put on a fixed bed?

Units: D = 1, m = 1, g = 1; forces in mg.  Every disk weighs (0, -1).  A contact k between a new
disk at P and a support (a bed disk at C, or the floor) has the unit normal ``n_k`` pointing from the
support into the new disk, the contact point ``P - n_k / 2`` and the tangent ``t_k = (-n_ky, n_kx)``.
The force of the support on the disk is ``F_k = N_k n_k + T_k t_k``; ``N_k > 0`` is compression.
Torque about the centre of a force F at the point P + r is ``r x F``; at a contact r = -n_k / 2,
so the torque is ``-(n_k x F_k) / 2 = -T_k / 2``.

The bridge A - alpha - beta - B (see docs/growth.md for the figure and the full derivation)
---------------------------------------------------------------------------------------------
alpha touches the bed disk A (contact 1, normal n1 from A to alpha) and beta (contact 2, normal
n2 from alpha to beta); beta touches B (contact 3, normal n3 from B to beta).  G is the force of beta
on alpha at the alpha-beta contact (alpha feels G, beta feels -G).  Balance of alpha and beta:

    force  alpha:  F1 + G = (0, 1)          force  beta:  F3 - G = (0, 1)
    torque alpha:  -F1.t1 + G.t2 = 0         torque beta:   G.t2 - F3.t3 = 0

(the alpha-beta contact point is alpha + n2/2 = beta - n2/2, so G's lever arm is +n2/2 on alpha
and -n2/2 on beta).  Eliminating F1 = y - G and F3 = y + G (y the unit vector up):

    G . (t1 + t2) = y . t1 ,      G . (t2 - t3) = y . t3 ,

a 2 x 2 linear system: six equations for six unknowns, so the bridge is *statically determinate*
and its contact forces are unique and independent of the disks' stiffness.  With infinite friction
any tangential force is admissible, so the bridge stands iff the three normal forces are
compressive:

    N1 = F1 . n1 > 0,   N2 = -G . n2 > 0,   N3 = F3 . n3 > 0,

and with a finite friction coefficient mu it needs in addition |T_k| <= mu N_k at every contact.
The minimum friction coefficient that holds the bridge is ``max_k |T_k| / N_k``.

The paper's geometrical rule ("alpha is stable if x_A < x_alpha < x_B and y_beta > y_P") is an
approximation of these inequalities; :func:`paper_bridge_rule` implements it literally so that the
two can be compared (docs/growth.md reports how often they agree).

One new disk on two supports (n = 1)
------------------------------------
Three balance equations, four unknowns (N1, T1, N2, T2): the single disk is statically
*indeterminate* and balance alone does not fix its forces.  We use the physical resolution that the
DEM (soft disks with normal and tangential springs, kt/kn fixed) reaches in the rigid limit: the
disk's small displacement u = (ux, uy, rotation) under its weight solves the linear elastic problem
K u = (0, -1, 0) with springs kn, kt at both contacts, and the forces follow from u.  They are
independent of the scale of kn, only the ratio kt/kn enters.  The disk stands iff both normal forces
are compressive (and |T| <= mu N for a finite mu).  Because the bridge is determinate, the same
elastic solve applied to the bridge reproduces the balance solution above exactly (tested), so one
principle -- the rigid limit of the soft contact model the pack is later relaxed with -- decides
both moves.  A disk resting on the floor is always stable (one flat contact carries its weight).
"""
from __future__ import annotations

import numpy as np
from numba import njit

# Normal forces below this (in mg) count as not compressive: the bridge must be stable with a margin
# against round-off.  Stable configurations carry forces of order mg.
NORMAL_FORCE_TOL = 1e-9


@njit(cache=True)
def _unit(ax, ay, bx, by):
    """Unit vector from a to b (the two centres are one diameter apart in all callers)."""
    dx = bx - ax
    dy = by - ay
    r = np.sqrt(dx * dx + dy * dy)
    return dx / r, dy / r


@njit(cache=True)
def _solve(a, b):
    """Small dense solve with partial pivoting (Numba-friendly, no LAPACK call overhead)."""
    n = a.shape[0]
    m = a.copy()
    x = b.copy()
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(m[i, k]) > abs(m[p, k]):
                p = i
        if m[p, k] == 0.0:
            x[:] = np.nan
            return x
        if p != k:
            for j in range(n):
                t = m[k, j]
                m[k, j] = m[p, j]
                m[p, j] = t
            t = x[k]
            x[k] = x[p]
            x[p] = t
        for i in range(k + 1, n):
            f = m[i, k] / m[k, k]
            for j in range(k, n):
                m[i, j] -= f * m[k, j]
            x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        s = x[k]
        for j in range(k + 1, n):
            s -= m[k, j] * x[j]
        x[k] = s / m[k, k]
    return x


@njit(cache=True)
def bridge_forces(ax, ay, alx, aly, bex, bey, bx, by, floor_b):
    """Unique contact forces of the bridge A-alpha-beta-B from force and torque balance.

    ``floor_b``: B is the floor (then bx, by are ignored and n3 = (0, 1)).
    Returns (N1, T1, N2, T2, N3, T3): normal and tangential force at contacts A-alpha, alpha-beta
    (as felt by beta, along n2 from alpha to beta), beta-B.  NaN if the system is singular.
    """
    n1x, n1y = _unit(ax, ay, alx, aly)
    n2x, n2y = _unit(alx, aly, bex, bey)
    if floor_b:
        n3x, n3y = 0.0, 1.0
    else:
        n3x, n3y = _unit(bx, by, bex, bey)
    t1x, t1y = -n1y, n1x
    t2x, t2y = -n2y, n2x
    t3x, t3y = -n3y, n3x
    # G . (t1 + t2) = t1y ;  G . (t2 - t3) = t3y
    a11 = t1x + t2x
    a12 = t1y + t2y
    a21 = t2x - t3x
    a22 = t2y - t3y
    det = a11 * a22 - a12 * a21
    if abs(det) < 1e-14:
        return np.nan, np.nan, np.nan, np.nan, np.nan, np.nan
    gx = (t1y * a22 - a12 * t3y) / det
    gy = (a11 * t3y - a21 * t1y) / det
    f1x, f1y = -gx, 1.0 - gy
    f3x, f3y = gx, 1.0 + gy
    n1 = f1x * n1x + f1y * n1y
    t1 = f1x * t1x + f1y * t1y
    # force on beta from alpha is -G, decomposed along n2 (from alpha to beta) and t2
    n2 = -(gx * n2x + gy * n2y)
    t2 = -(gx * t2x + gy * t2y)
    n3 = f3x * n3x + f3y * n3y
    t3 = f3x * t3x + f3y * t3y
    return n1, t1, n2, t2, n3, t3


@njit(cache=True)
def required_mu(n1, t1, n2, t2, n3, t3):
    """max_k |T_k| / N_k, +inf if a normal force is not compressive (or NaN)."""
    m = 0.0
    for nn, tt in ((n1, t1), (n2, t2), (n3, t3)):
        if not nn > NORMAL_FORCE_TOL:
            return np.inf
        r = abs(tt) / nn
        if r > m:
            m = r
    return m


@njit(cache=True)
def bridge_required_mu(ax, ay, alx, aly, bex, bey, bx, by, floor_b):
    """Minimum friction coefficient that holds the bridge; +inf if it cannot stand at any mu."""
    n1, t1, n2, t2, n3, t3 = bridge_forces(ax, ay, alx, aly, bex, bey, bx, by, floor_b)
    return required_mu(n1, t1, n2, t2, n3, t3)


# --- the same problems as linear elasticity (independent implementation, and the n = 1 rule) -----
@njit(cache=True)
def _add_contact(k, i, j, px, py, nx, ny, kt_over_kn):
    """Add one contact's stiffness to K (dofs 3i..3i+2 of body i; j < 0: a fixed support).

    Body i has its centre at p, the contact normal n points from the other body into i, the contact
    point is p - n/2.  With translation u and rotation w of body i, its material point at the
    contact moves by u + w z x r with r = -n/2.  Relative motion d = (that of i) - (that of j);
    force on i is -kn (d.n) n - kt (d.t) t.
    """
    tx, ty = -ny, nx
    # displacement of the contact point of body i per unit dof: ux -> (1,0), uy -> (0,1),
    # w -> z x r = (-ry, rx) with r = -n/2
    rx, ry = -0.5 * nx, -0.5 * ny
    ji = np.array([[1.0, 0.0, -ry], [0.0, 1.0, rx]])
    # for body j the contact point is at its centre + n/2 (r_j = +n/2)
    # (z x r_j = (-ny/2, nx/2))
    jj = np.array([[1.0, 0.0, -0.5 * ny], [0.0, 1.0, 0.5 * nx]])
    nrm = np.array([nx, ny])
    tan = np.array([tx, ty])
    # stiffness on the relative displacement: S = kn n n^T + kt t t^T  (kn = 1)
    s = np.outer(nrm, nrm) + kt_over_kn * np.outer(tan, tan)
    nb = 2 if j >= 0 else 1
    blocks = (ji, -jj)
    idx = (i, j)
    for a in range(nb):
        for b in range(nb):
            kab = blocks[a].T @ s @ blocks[b]
            for p in range(3):
                for q in range(3):
                    k[3 * idx[a] + p, 3 * idx[b] + q] += kab[p, q]


@njit(cache=True)
def _contact_force(u, i, j, nx, ny, kt_over_kn):
    """(N, T) on body i at the contact (normal n into i), from the displacement vector u."""
    rx, ry = -0.5 * nx, -0.5 * ny
    dx = u[3 * i] - u[3 * i + 2] * ry
    dy = u[3 * i + 1] + u[3 * i + 2] * rx
    if j >= 0:
        dx -= u[3 * j] - u[3 * j + 2] * (0.5 * ny)
        dy -= u[3 * j + 1] + u[3 * j + 2] * (0.5 * nx)
    tx, ty = -ny, nx
    return -(dx * nx + dy * ny), -kt_over_kn * (dx * tx + dy * ty)


@njit(cache=True)
def support_forces(px, py, s1x, s1y, s1_floor, s2x, s2y, s2_floor, kt_over_kn):
    """Forces on one disk at P resting on two fixed supports, in the elastic rigid limit.

    Supports are bed disks (centres s1, s2) or the floor (``s*_floor``).  Returns (N1, T1, N2, T2).
    """
    if s1_floor:
        n1x, n1y = 0.0, 1.0
    else:
        n1x, n1y = _unit(s1x, s1y, px, py)
    if s2_floor:
        n2x, n2y = 0.0, 1.0
    else:
        n2x, n2y = _unit(s2x, s2y, px, py)
    k = np.zeros((3, 3))
    _add_contact(k, 0, -1, px, py, n1x, n1y, kt_over_kn)
    _add_contact(k, 0, -1, px, py, n2x, n2y, kt_over_kn)
    f = np.array([0.0, -1.0, 0.0])
    # K u = f (gravity); contact forces are -K_contact u, so solve K u = f with K as assembled:
    # force on the body = -S d, and balance -S d + f = 0  ->  S d = f
    u = _solve(k, f)
    if np.isnan(u[0]):
        return np.nan, np.nan, np.nan, np.nan
    na, ta = _contact_force(u, 0, -1, n1x, n1y, kt_over_kn)
    nb, tb = _contact_force(u, 0, -1, n2x, n2y, kt_over_kn)
    return na, ta, nb, tb


@njit(cache=True)
def _normals(px, py, sx, sy, s_floor):
    if s_floor:
        return 0.0, 1.0
    return _unit(sx, sy, px, py)


@njit(cache=True)
def single_locked(n1x, n1y, n2x, n2y):
    """Whether a rigid disk held by two contacts with infinite friction cannot move downhill.

    Admissible first-order motions keep a contact closed without slip (the disk pivots about it) or
    open it.  Pivoting about contact 1 with angular velocity w moves the centre by w z x (n1/2), so
    it descends for w n1x < 0, and opens contact 2 at the rate w (n1 x n2) / 2.  The descending
    pivot about contact 1 is blocked iff -sign(n1x) (n1 x n2) <= 0, the one about contact 2 iff
    sign(n2x) (n1 x n2) <= 0.  Both are blocked iff the supports lie on opposite sides
    (n1x n2x < 0) with n1 x n2 of the sign of n1x; the disk must also not fall freely (no downward
    v with v.n1 >= 0 and v.n2 >= 0).  A contact directly below the centre (n_x = 0) allows a
    second-order roll and is counted as not locked.
    """
    c = n1x * n2y - n1y * n2x
    if not (n1x * n2x < 0.0):
        return False
    if not (c * n1x > 0.0):
        return False
    # free fall: the lowest direction of the cone {v.n1 >= 0, v.n2 >= 0} is -y or an edge ray
    eps = 1e-12
    for dx, dy in ((0.0, -1.0), (-n1y, n1x), (n1y, -n1x), (-n2y, n2x), (n2y, -n2x)):
        if dx * n1x + dy * n1y >= -eps and dx * n2x + dy * n2y >= -eps and dy < -eps:
            return False
    return True


@njit(cache=True)
def _single_feasible(n0a, dna, n0b, dnb, s, tol):
    """Is there a tangential force b with N_k(b) = n0_k + dn_k b >= max(|b| s, tol) for both k?"""
    for sg in (1.0, -1.0):          # b = sg * q with q >= 0
        lo = 0.0
        hi = np.inf
        ok = True
        for n0, dn in ((n0a, dna), (n0b, dnb)):
            # n0 + (sg dn - s) q >= tol
            a = n0 - tol
            b = sg * dn - s
            if b > 0:
                lo = max(lo, -a / b)
            elif b < 0:
                hi = min(hi, -a / b)
            elif a < 0:
                ok = False
        if ok and lo <= hi:
            return True
    return False


@njit(cache=True)
def single_forces_family(n1x, n1y, n2x, n2y):
    """Balance of one disk on two contacts: N_k(b) = n0_k + dn_k b for the tangential force b
    (T1 = b, T2 = -b by torque balance).  Returns (n0_1, dn_1, n0_2, dn_2); NaN if singular."""
    det = n1x * n2y - n2x * n1y
    if abs(det) < 1e-14:
        return np.nan, np.nan, np.nan, np.nan
    t1x, t1y = -n1y, n1x
    t2x, t2y = -n2y, n2x
    # [n1 n2] (N1, N2) = y - b (t1 - t2)
    r0x, r0y = 0.0, 1.0
    r1x, r1y = -(t1x - t2x), -(t1y - t2y)
    n0a = (r0x * n2y - n2x * r0y) / det
    n0b = (n1x * r0y - r0x * n1y) / det
    dna = (r1x * n2y - n2x * r1y) / det
    dnb = (n1x * r1y - r1x * n1y) / det
    return n0a, dna, n0b, dnb


@njit(cache=True)
def support_required_mu(px, py, s1x, s1y, s1_floor, s2x, s2y, s2_floor, kt_over_kn):
    """Minimum mu that holds one rigid disk at P on two fixed supports; +inf if it cannot stand.

    On the floor: 0 (a flat contact carries the weight).  Otherwise the disk must be locked
    (:func:`single_locked`), and some balancing forces (a one-parameter family, the disk being
    statically indeterminate) must be compressive with |T| <= mu N; the smallest such mu is found by
    bisection (the feasible set grows with mu).  ``kt_over_kn`` is unused (kept for the signature
    of the elastic variant :func:`support_forces`).
    """
    if s1_floor or s2_floor:
        return 0.0
    n1x, n1y = _unit(s1x, s1y, px, py)
    n2x, n2y = _unit(s2x, s2y, px, py)
    if not single_locked(n1x, n1y, n2x, n2y):
        return np.inf
    n0a, dna, n0b, dnb = single_forces_family(n1x, n1y, n2x, n2y)
    if np.isnan(n0a):
        return np.inf
    tol = NORMAL_FORCE_TOL
    if n0a >= tol and n0b >= tol:
        return 0.0          # the frictionless forces already balance
    if not _single_feasible(n0a, dna, n0b, dnb, 0.0, tol):
        return np.inf
    # bisection on s = 1/mu in [0, s_hi]: feasible at s = 0, infeasible at s_hi
    s_lo = 0.0
    s_hi = 1.0
    while _single_feasible(n0a, dna, n0b, dnb, s_hi, tol) and s_hi < 1e12:
        s_lo = s_hi
        s_hi *= 2.0
    for _ in range(60):
        sm = 0.5 * (s_lo + s_hi)
        if _single_feasible(n0a, dna, n0b, dnb, sm, tol):
            s_lo = sm
        else:
            s_hi = sm
    return np.inf if s_lo == 0.0 else 1.0 / s_lo


@njit(cache=True)
def bridge_forces_elastic(ax, ay, alx, aly, bex, bey, bx, by, floor_b, kt_over_kn):
    """The bridge's contact forces from the 6 x 6 elastic problem (same sign conventions as
    :func:`bridge_forces`).  Determinacy makes the result independent of kt/kn."""
    n1x, n1y = _unit(ax, ay, alx, aly)
    n2x, n2y = _unit(alx, aly, bex, bey)
    if floor_b:
        n3x, n3y = 0.0, 1.0
    else:
        n3x, n3y = _unit(bx, by, bex, bey)
    k = np.zeros((6, 6))
    _add_contact(k, 0, -1, alx, aly, n1x, n1y, kt_over_kn)     # A on alpha
    _add_contact(k, 1, 0, bex, bey, n2x, n2y, kt_over_kn)      # alpha on beta (normal into beta)
    _add_contact(k, 1, -1, bex, bey, n3x, n3y, kt_over_kn)     # B on beta
    f = np.array([0.0, -1.0, 0.0, 0.0, -1.0, 0.0])
    u = _solve(k, f)
    n1, t1 = _contact_force(u, 0, -1, n1x, n1y, kt_over_kn)
    n2, t2 = _contact_force(u, 1, 0, n2x, n2y, kt_over_kn)
    n3, t3 = _contact_force(u, 1, -1, n3x, n3y, kt_over_kn)
    return n1, t1, n2, t2, n3, t3


def paper_bridge_rule(a, alpha, beta, b) -> bool:
    """The supplement's geometrical rule, taken literally (for comparison only).

    The text reads "alpha is stable if x_A < x_alpha < x_B and y_beta > y_P, P the point where the
    line A-beta meets the vertical through alpha".  With x_A < x_alpha < x_beta the point P lies on
    the segment A-beta, so "y_beta > y_P" would only say y_beta > y_A; the evident intent (an arch:
    alpha above the chord of its two neighbours) is y_alpha > y_P, which is what we implement.
    "A similar condition holds for beta": x_A < x_beta < x_B and y_beta > y_Q, Q where the line
    alpha-B meets the vertical through beta.  The rule is stated for A on the left; mirrored
    configurations are reflected first.
    """
    a, alpha, beta, b = (np.asarray(p, float) for p in (a, alpha, beta, b))
    if a[0] > b[0]:
        a, alpha, beta, b = (p * np.array([-1.0, 1.0]) for p in (a, alpha, beta, b))

    def y_on_line(p, q, x):
        if q[0] == p[0]:
            return np.nan
        return p[1] + (q[1] - p[1]) * (x - p[0]) / (q[0] - p[0])

    alpha_ok = a[0] < alpha[0] < b[0] and alpha[1] > y_on_line(a, beta, alpha[0])
    beta_ok = a[0] < beta[0] < b[0] and beta[1] > y_on_line(alpha, b, beta[0])
    return bool(alpha_ok and beta_ok)


@njit(cache=True)
def _y_on_line(px, py, qx, qy, x):
    if qx == px:
        return np.nan
    return py + (qy - py) * (x - px) / (qx - px)


@njit(cache=True)
def paper_bridge_rule_nb(ax, ay, alx, aly, bex, bey, bx, by, floor_b):
    """:func:`paper_bridge_rule` for the growth kernel (B on the floor: B directly below beta)."""
    if floor_b:
        bx, by = bex, bey - 1.0
    if ax > bx:
        ax, alx, bex, bx = -ax, -alx, -bex, -bx
    if not (ax < alx < bx and ax < bex < bx):
        return False
    if not aly > _y_on_line(ax, ay, bex, bey, alx):
        return False
    return bey > _y_on_line(alx, aly, bx, by, bex)
