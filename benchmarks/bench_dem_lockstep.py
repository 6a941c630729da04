"""Prototype (issue 12): R frictional 20-disk trajectories advanced in lockstep in one Numba call,
structure of arrays over the replicas (state[i, r], r innermost) so that LLVM can vectorise the
contact law across replicas; measured against the single-trajectory kernel on the same starts.

    NUMBA_NUM_THREADS=1 nice -n 3 .venv/bin/python benchmarks/bench_dem_lockstep.py [--R 4 8 16] [--same] [--lammps]
    NUMBA_NUM_THREADS=1 nice -n 3 .venv/bin/python benchmarks/bench_dem_lockstep.py --divider

Every replica runs over all N(N-1)/2 pairs (a pair touches in some replicas and not in others, so
there is no common Verlet list); a pair that touches in no replica is skipped after a cheap distance
test over the lanes, else the contact law (the kernels' own ``pair_term``/``floor_term``) is
evaluated on every lane without a branch (LLVM emits 4-wide AVX2 code: vsqrtpd, vdivpd) and its
outputs are selected by the touching mask.  A replica is wrapped at the
steps where its own Verlet list would be rebuilt (drift > skin/2), so that its x values, and
therefore its whole trajectory, are bitwise those of ``kernels.run`` (checked at the end).  No rest
test and no energy test (trajectory workload; they cost 2-10 % of a step in the single kernel).
`--same`: R copies of one start (every lane touches where the others do: the best case of lockstep).
`--divider`: what a square root and a division cost per element, 4-wide (LLVM's loop vectoriser)
against scalar (NUMBA_LOOP_VECTORIZE=0, a subprocess), next to a multiply-add for scale.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time

import numpy as np
from numba import njit

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from rvlp_hpc.dem import ContactModel, SettleParams  # noqa: E402
from rvlp_hpc.dem import kernels as K  # noqa: E402
from rvlp_hpc.dem.sediment import control  # noqa: E402
from rvlp_hpc.dem.starts import deposition_starts  # noqa: E402


@njit(cache=True, error_model="numpy")
def lockstep_forces(x, y, vx, vy, om, fh, hx, hy, pi, pj, fx, fy, tq, md, width, c, dt):
    n, R = x.shape
    hw = 0.5 * width
    for i in range(n):
        for r in range(R):
            fx[i, r] = 0.0
            fy[i, r] = -1.0
            tq[i, r] = 0.0
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        touching = 0
        for r in range(R):          # skip the lanes' contact law when the pair touches in no replica
            dx = K.min_image(x[i, r] - x[j, r], width, hw)
            dy = y[i, r] - y[j, r]
            touching += dx * dx + dy * dy < 1.0
        if touching == 0:
            for r in range(R):
                hx[p, r] = 0.0
                hy[p, r] = 0.0
            continue
        for r in range(R):
            dx = K.min_image(x[i, r] - x[j, r], width, hw)
            dy = y[i, r] - y[j, r]
            r2 = dx * dx + dy * dy
            cfx, cfy, tor, nh, fn, ft, delta = K.pair_term(      # the projected history (session 7)
                dx, dy, r2, vx[i, r] - vx[j, r], vy[i, r] - vy[j, r], om[i, r] + om[j, r],
                (hx[p, r], hy[p, r]), c, dt, True)
            nhx, nhy = nh
            t = r2 < 1.0
            cfx = cfx if t else 0.0
            cfy = cfy if t else 0.0
            tor = tor if t else 0.0
            hx[p, r] = nhx if t else 0.0
            hy[p, r] = nhy if t else 0.0
            fx[i, r] += cfx
            fy[i, r] += cfy
            fx[j, r] -= cfx
            fy[j, r] -= cfy
            tq[i, r] -= 0.5 * tor
            tq[j, r] -= 0.5 * tor
            d = delta if t else 0.0
            md[r] = d if d > md[r] else md[r]
    for i in range(n):
        for r in range(R):
            cfx, cfy, ctq, nh, fn, ft, delta = K.floor_term(y[i, r], vx[i, r], vy[i, r], om[i, r], fh[i, r],
                                                            c, dt, True)
            t = y[i, r] < 0.5
            fx[i, r] += cfx if t else 0.0
            fy[i, r] += cfy if t else 0.0
            tq[i, r] += ctq if t else 0.0
            fh[i, r] = nh if t else 0.0
            d = delta if t else 0.0
            md[r] = d if d > md[r] else md[r]


@njit(cache=True, error_model="numpy")
def lockstep_run(x, y, th, vx, vy, om, fh, hx, hy, pi, pj, width, c, dt, skin, steps):
    """``steps`` steps of every replica; returns the replicas' wrap counts (list rebuilds)."""
    n, R = x.shape
    fx = np.zeros((n, R))
    fy = np.zeros((n, R))
    tq = np.zeros((n, R))
    md = np.zeros(R)
    x0 = x.copy()
    y0 = y.copy()
    need = np.zeros(R, np.bool_)
    rebuilds = np.zeros(R, np.int64)
    hdt = 0.5 * dt
    hdti = 0.5 * dt * K.INV_I
    lim2 = (0.5 * skin) ** 2
    lockstep_forces(x, y, vx, vy, om, fh, hx, hy, pi, pj, fx, fy, tq, md, width, c, 0.0)
    for step in range(steps):
        for i in range(n):
            for r in range(R):
                vx[i, r] += hdt * fx[i, r]
                vy[i, r] += hdt * fy[i, r]
                x[i, r] += dt * vx[i, r]
                y[i, r] += dt * vy[i, r]
                om[i, r] += hdti * tq[i, r]
                th[i, r] += dt * om[i, r]
                ddx = x[i, r] - x0[i, r]
                ddy = y[i, r] - y0[i, r]
                if ddx * ddx + ddy * ddy > lim2:
                    need[r] = True
        for r in range(R):
            if need[r]:         # where kernels.run rebuilds this replica's list: wrap it the same way
                for i in range(n):
                    x[i, r] = x[i, r] - width * np.floor(x[i, r] / width)
                    if x[i, r] >= width:
                        x[i, r] = 0.0
                    x0[i, r] = x[i, r]
                    y0[i, r] = y[i, r]
                need[r] = False
                rebuilds[r] += 1
        lockstep_forces(x, y, vx, vy, om, fh, hx, hy, pi, pj, fx, fy, tq, md, width, c, dt)
        for i in range(n):
            for r in range(R):
                vx[i, r] += hdt * fx[i, r]
                vy[i, r] += hdt * fy[i, r]
                om[i, r] += hdti * tq[i, r]
    for i in range(n):
        for r in range(R):
            x[i, r] = x[i, r] - width * np.floor(x[i, r] / width)
            if x[i, r] >= width:
                x[i, r] = 0.0
    return rebuilds


def single(starts, model, params, steps):
    """kernels.run on each start in turn (the production trajectory path); final states + CPU s."""
    n = starts.shape[1]
    ctl = control(params, use_cells=False, rest=False, max_steps=steps)
    c = model.coefficients()
    out = []
    t = time.process_time()
    for s in starts:
        x, y = s[:, 0].copy(), s[:, 1].copy()
        d = K.Disks(x, y, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))
        pi, pj = K.build_list(x, y, 4.0, params.skin, False)
        pl = K.PairList(pi, pj, np.zeros(pi.shape[0]), np.zeros(pi.shape[0]))
        o = K.run(d, pl, 4.0, c, ctl, np.zeros((0, n, 6)))
        out.append((d, o.rebuilds))
    return time.process_time() - t, out


def lockstep(starts, model, params, steps):
    R, n = starts.shape[0], starts.shape[1]
    x = np.ascontiguousarray(starts[:, :, 0].T)
    y = np.ascontiguousarray(starts[:, :, 1].T)
    z = lambda: np.zeros((n, R))           # noqa: E731
    th, vx, vy, om, fh = z(), z(), z(), z(), z()
    pi, pj = K.build_list(np.zeros(n), np.arange(n) * 0.0, 4.0, 1e9, False)     # all pairs
    hx, hy = np.zeros((pi.shape[0], R)), np.zeros((pi.shape[0], R))
    t = time.process_time()
    reb = lockstep_run(x, y, th, vx, vy, om, fh, hx, hy, pi, pj, 4.0, model.coefficients(), params.dt,
                       params.skin, steps)
    return time.process_time() - t, (x, y, th, vx, vy, om, fh, reb)


def lammps_rate(start, model, params, steps):
    """LAMMPS (PyPI lammps[mpi]) on one of the starts, same dt and skin: particle-steps per CPU-s."""
    from rvlp_hpc.dem import lammps_peer
    scene = lammps_peer.LammpsScene(start, model, dt=params.dt, skin=params.skin)
    scene.run(0)
    t = time.process_time()
    scene.lmp.command(f"run {steps} pre no post no")
    cpu = time.process_time() - t
    scene.close()
    return start.shape[0] * steps / cpu


@njit(error_model="numpy")
def _inv_sqrt(a, out, k):
    for _ in range(k):
        for i in range(a.shape[0]):
            out[i] = 1.0 / math.sqrt(a[i])


@njit(error_model="numpy")
def _mul_add(a, out, k):
    for _ in range(k):
        for i in range(a.shape[0]):
            out[i] = a[i] * 1.0001 + 0.5 * a[i] * a[i]


def divider(reps=20000):
    a = np.random.default_rng(0).random(1024) + 0.5
    out = np.empty_like(a)
    res = {}
    for f in (_inv_sqrt, _mul_add):
        f(a, out, 1)
        t = time.process_time()
        f(a, out, reps)
        res[f.__name__] = (time.process_time() - t) / reps / a.shape[0] * 1e9
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--R", type=int, nargs="+", default=[4, 8, 16])
    ap.add_argument("--mu", type=float, default=0.5)
    ap.add_argument("--same", action="store_true", help="R copies of one start (all lanes coherent: upper bound)")
    ap.add_argument("--lammps", action="store_true", help="LAMMPS on the first start in the same run")
    ap.add_argument("--divider", action="store_true", help="sqrt/div cost per element, 4-wide against scalar")
    a = ap.parse_args()
    if a.divider:
        if os.environ.get("NUMBA_LOOP_VECTORIZE") == "0":
            print(repr(divider()))
            return
        env = dict(os.environ, NUMBA_LOOP_VECTORIZE="0", NUMBA_SLP_VECTORIZE="0")
        scalar = eval(subprocess.run([sys.executable, __file__, "--divider"], env=env, capture_output=True,
                                     text=True, check=True).stdout.strip().splitlines()[-1])
        vec = divider()
        print(f"load average {os.getloadavg()[0]:.1f}; ns per element (1024 doubles, min of one run of 20000 passes)")
        for k, name in (("_inv_sqrt", "1 / sqrt(a)"), ("_mul_add", "a * c + 0.5 a^2")):
            print(f"  {name:16s} vectorised {vec[k]:.2f}, scalar {scalar[k]:.2f}, scalar / vectorised {scalar[k] / vec[k]:.2f}")
        return
    model, params = ContactModel(mu=a.mu), SettleParams(dt=1e-4)
    print(f"load average {os.getloadavg()[0]:.1f}; {time.strftime('%H:%M UTC', time.gmtime())}; "
          f"mu {a.mu}, {a.steps} steps, dt 1e-4")
    for R in a.R:
        starts = deposition_starts(R, 20, seed=3)
        if a.same:
            starts = np.repeat(starts[:1], R, axis=0)
        single(starts[:1], model, params, 10)
        lockstep(starts, model, params, 10)                # compile / load caches
        ts, tl, lr = [], [], []
        for _ in range(a.reps):
            cs, so = single(starts, model, params, a.steps)
            cl, lo = lockstep(starts, model, params, a.steps)
            ts.append(cs)
            tl.append(cl)
            if a.lammps:
                lr.append(lammps_rate(starts[0], model, params, a.steps))
        same = all(np.array_equal(getattr(so[r][0], f), lo[k][:, r])
                   for r in range(R) for k, f in enumerate(("x", "y", "th", "vx", "vy", "om", "fh")))
        same &= all(so[r][1] == lo[7][r] for r in range(R))
        ps = 20 * R * a.steps
        lam = f"; LAMMPS (start 0) {max(lr):.3e}, single / LAMMPS {ps / min(ts) / max(lr):.2f}, " \
              f"lockstep / LAMMPS {ps / min(tl) / max(lr):.2f}" if lr else ""
        print(f"R = {R:2d}: single {ps / min(ts):.3e}, lockstep {ps / min(tl):.3e} particle-steps/CPU-s "
              f"(best of {a.reps}); lockstep / single {min(ts) / min(tl):.3f}; bitwise identical: {same}{lam}")


if __name__ == "__main__":
    main()
