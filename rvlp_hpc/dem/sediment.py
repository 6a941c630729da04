"""Sedimentation runs: ``settle()``, its result, the stability certificate and mu_min."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from rvlp_hpc.dem import kernels as K
from rvlp_hpc.storeformat import STATUS_NAMES, phi_h2y
from rvlp_hpc.dem.model import ContactModel, SettleParams
from rvlp_hpc.errors import UserError

REASONS = ("", "non-finite state (NaN/inf)", "overlap beyond max_overlap", "energy growth")
BRUTE_MAX_N = 64          # all-pairs list build up to this N, cell list above
MIN_WIDTH = 2.5           # D; minimum image needs width > 2 (1 + skin)


@dataclass(frozen=True)
class Contacts:
    """Contacts of a state; ``j = -1`` is the floor. fn >= 0; ft signed along t = z x n."""

    i: np.ndarray
    j: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    normal: np.ndarray    # (c, 2) unit normal pointing from j (or the floor) to i

    def __len__(self) -> int:
        return int(self.i.shape[0])


@dataclass(frozen=True)
class SettleResult:
    positions: np.ndarray          # (n, 2), x wrapped into [0, width)
    angles: np.ndarray             # (n,)
    status: str                    # "settled" | "step_limit" | "unstable"
    phi: float
    steps: int
    sim_time: float
    wall_time: float
    contacts: Contacts
    mu_min: float
    coordination: float            # mean contacts per disk, floor contacts included
    max_force_residual: float      # max over disks of |net force| / mg, averaged over the rest window
    sliding_fraction: float        # fraction of contacts at the Coulomb cap
    max_torque_residual: float = 0.0     # max over disks of |net torque| / (mg D)
    rattlers: int = 0              # floor rattlers: disks whose only contact is the floor
    instant_force_residual: float = 0.0  # the same at the final step (includes spring ringing)
    instant_torque_residual: float = 0.0
    forces: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # net force per disk, final step
    torques: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contact_numbers: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    velocities: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    omegas: np.ndarray = field(default_factory=lambda: np.zeros(0))
    message: str = ""              # why a run is "unstable"
    width: float = 4.0
    scene: str = ""                # "brute" or "cells", "+rotation" when mu > 0
    rebuilds: int = 0

    @property
    def is_minimum(self) -> bool:
        return self.status == "settled"

    @property
    def status_code(self) -> int:
        return STATUS_NAMES.index(self.status)


phi_of = phi_h2y        # φ = N π/4 / (width h), h = 2⟨y⟩ (rvlp_hpc.storeformat)


def mu_min_of(contacts: Contacts) -> float:
    """Minimum friction that holds the state: max over contacts of |F_t| / F_n (supplement)."""
    ok = contacts.fn > 0
    if not np.any(ok):
        return 0.0
    return float(np.max(np.abs(contacts.ft[ok]) / contacts.fn[ok]))


def _check_positions(positions, width, params):
    pos = np.array(positions, dtype=np.float64, copy=True)
    if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 1:
        raise UserError(f"positions must have shape (N, 2) with N >= 1, got {np.shape(positions)}")
    if not np.all(np.isfinite(pos)):
        raise UserError("positions contain NaN or inf")
    if isinstance(width, bool) or not isinstance(width, (int, float, np.floating, np.integer)) \
            or not math.isfinite(width) or width < MIN_WIDTH:
        raise UserError(f"width must be a finite number >= {MIN_WIDTH} D, got {width!r}")
    width = float(width)
    pos[:, 0] = np.mod(pos[:, 0], width)
    pos[pos[:, 0] >= width, 0] = 0.0
    low = 0.5 - pos[:, 1]
    if np.max(low) > params.max_initial_overlap:
        i = int(np.argmax(low))
        raise UserError(f"disk {i} overlaps the floor by {low[i]:.3g} D (y = {pos[i, 1]:.6g}); "
                        f"max_initial_overlap is {params.max_initial_overlap} D")
    pi, pj = K.build_list(pos[:, 0], pos[:, 1], width, 0.0, choose_scene(pos.shape[0], width, 0.0))
    if pi.size:
        dx = pos[pi, 0] - pos[pj, 0]
        dx -= width * np.round(dx / width)
        r = np.hypot(dx, pos[pi, 1] - pos[pj, 1])
        k = int(np.argmin(r))
        if 1.0 - r[k] > params.max_initial_overlap:
            raise UserError(f"disks {pi[k]} and {pj[k]} overlap by {1.0 - r[k]:.3g} D in the start; "
                            f"max_initial_overlap is {params.max_initial_overlap} D")
    return pos, width


def _initial_state(positions, width, params, angles, velocities, omegas):
    pos, width = _check_positions(positions, width, params)
    n = pos.shape[0]
    th = np.zeros(n) if angles is None else np.array(angles, dtype=np.float64).reshape(-1).copy()
    if th.shape != (n,) or not np.all(np.isfinite(th)):
        raise UserError(f"angles must be {n} finite numbers")
    v = np.zeros((n, 2)) if velocities is None else np.array(velocities, dtype=np.float64)
    if v.shape != (n, 2) or not np.all(np.isfinite(v)):
        raise UserError(f"velocities must have shape ({n}, 2) and be finite")
    w = np.zeros(n) if omegas is None else np.array(omegas, dtype=np.float64).reshape(-1)
    if w.shape != (n,) or not np.all(np.isfinite(w)):
        raise UserError(f"omegas must be {n} finite numbers")
    return (np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]), th,
            np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]), np.ascontiguousarray(w), width)


def choose_scene(n: int, width: float, skin: float) -> bool:
    """The one rule for the pair-list builder: a cell list (True) for more than BRUTE_MAX_N disks in
    a box at least 3 cells of side 1 + skin wide, else all pairs (N = 20 has no use for cells)."""
    return n > BRUTE_MAX_N and width >= 3.0 * (1.0 + skin)


def scene_name(use_cells: bool, frictional: bool) -> str:
    return ("cells" if use_cells else "brute") + ("+rotation" if frictional else "")


def control(params: SettleParams, *, use_cells: bool, rest: bool = True, max_steps=None,
            rec_every: int = 1) -> K.Control:
    """The kernel's run control from the validated parameters (``rest`` False: no rest test)."""
    return K.Control(float(params.dt), int(params.max_steps if max_steps is None else max_steps),
                     int(params.check_interval), float(params.rest_ke) if rest else -1.0,
                     float(params.rest_force), float(params.rest_disp), int(params.window_checks),
                     float(params.max_overlap), float(params.energy_tol), float(params.skin),
                     bool(use_cells), int(rec_every))


def pair_list(model, x, y, width, pi, pj, springs=None):
    """The list (pi, pj) with the history of ``model.history``: unloaded, or the preloaded springs
    (pair_i < pair_j sorted by i*N + j, their elongation vectors hx, hy; a rotating history keeps
    their component along t = (-ny, nx) at the current positions)."""
    m = pi.shape[0]
    hx, hy = np.zeros(m), np.zeros(m)
    if springs is not None:
        si, sj, shx, shy = (np.asarray(v, t) for v, t in zip(springs[:4], (np.int64, np.int64, float, float)))
        hx = K.carried_values(x.shape[0], si, sj, shx, pi, pj)
        hy = K.carried_values(x.shape[0], si, sj, shy, pi, pj)
    if not model.rotates_history:
        return K.PairList(pi, pj, hx, hy)
    dx = x[pi] - x[pj]
    dx -= width * np.round(dx / width)
    r = np.hypot(dx, y[pi] - y[pj])
    return K.RotatingPairList(pi, pj, (hy * dx - hx * (y[pi] - y[pj])) / np.where(r > 0, r, 1.0))


class Integration(NamedTuple):
    """What ``_integrate`` hands to ``settle`` / ``trajectory``."""

    status: int
    message: str
    steps: int
    disks: K.Disks
    pairs: K.PairList | K.RotatingPairList
    fx: np.ndarray
    fy: np.ndarray
    tq: np.ndarray
    rebuilds: int
    scene: str
    coefficients: K.Coefficients
    mean_fx: np.ndarray        # window means (NaN unless settled)
    mean_fy: np.ndarray
    mean_tq: np.ndarray


def _integrate(state, model, params, *, rest, max_steps, rec, rec_every, springs=None) -> Integration:
    x, y, th, vx, vy, om, width = state
    n = x.shape[0]
    use_cells = choose_scene(n, width, params.skin)
    scene = scene_name(use_cells, model.frictional)
    coeffs = K.coefficients(model)
    pi, pj = K.build_list(x, y, width, params.skin, use_cells)
    fh = np.zeros(n) if springs is None else np.array(springs[4], float)
    disks = K.Disks(x, y, th, vx, vy, om, fh)
    pairs = pair_list(model, x, y, width, pi, pj, springs)
    limit = model.stability_limit(params.max_overlap)
    if params.dt >= limit:
        fx, fy, tq = np.zeros(n), np.zeros(n), np.zeros(n)
        K.compute_forces(disks, pairs, fx, fy, tq, width, coeffs, params.dt, False)
        message = (f"dt = {params.dt:g} tau is above the stability limit {limit:.3g} tau of a "
                   f"contact with kn = {model.kn:g} mg/D, gamma_n = {model.gamma_n:g}")
        nan = np.full(n, np.nan)
        return Integration(K.STATUS_UNSTABLE, message, 0, disks, pairs, fx, fy, tq, 0, scene, coeffs,
                           nan, nan, nan)
    out = K.run(disks, pairs, width, coeffs,
                control(params, use_cells=use_cells, rest=rest, max_steps=max_steps, rec_every=rec_every), rec)
    message = REASONS[out.reason] if out.status == K.STATUS_UNSTABLE else ""
    return Integration(out.status, message, out.steps, disks, out.pairs, out.fx, out.fy, out.tq, out.rebuilds,
                       scene, coeffs, out.mfx, out.mfy, out.mtq)


def settle(positions, model: ContactModel, *, width: float = 4.0, params: SettleParams = SettleParams(),
           angles=None, velocities=None, omegas=None, springs=None) -> SettleResult:
    """Sediment ``positions`` (N, 2, in D) under gravity until at rest (see SettleParams).

    Starts from rest unless ``velocities`` (N, 2) / ``omegas`` (N,) are given (used by the
    perturbation test).  Initial overlaps up to ``params.max_initial_overlap`` are pushed out by the
    contact springs; larger ones are refused with a UserError.  A ``dt`` above the integrator's
    stability limit for ``model.kn`` returns status "unstable" without integrating.
    ``springs`` = (pair_i, pair_j, hx, hy, floor_h) preloads the tangential springs (elongation
    vectors of the disk pairs i < j, sorted by i*N + j, and of the floor contact of every disk);
    the default is unloaded springs.
    """
    if not isinstance(model, ContactModel):
        raise UserError("model must be a ContactModel")
    if not isinstance(params, SettleParams):
        raise UserError("params must be a SettleParams")
    state = _initial_state(positions, width, params, angles, velocities, omegas)
    x, y, th, vx, vy, om, width = state
    n = x.shape[0]
    t0 = time.perf_counter()
    run = _integrate(state, model, params, rest=True, max_steps=params.max_steps, rec=np.zeros((0, n, 6)),
                     rec_every=1, springs=springs)
    wall = time.perf_counter() - t0
    status, steps, fx, fy, tq = run.status, run.steps, run.fx, run.fy, run.tq

    positions_out = np.column_stack([x, y])
    if np.all(np.isfinite(positions_out)):
        ci, cj, cfn, cft, cnx, cny = K.contact_list(run.disks, run.pairs, width, run.coefficients)
        contacts = Contacts(ci, cj, cfn, cft, np.column_stack([cnx, cny]))
        numbers = np.bincount(ci, minlength=n) + np.bincount(cj[cj >= 0], minlength=n)
        phi = phi_of(positions_out, width)
    else:
        e = np.zeros(0, np.int64)
        contacts = Contacts(e, e, np.zeros(0), np.zeros(0), np.zeros((0, 2)))
        numbers = np.zeros(n, np.int64)
        phi = math.nan
    # floor rattlers (only contact: the floor) roll along a neutral direction; their horizontal
    # force (the ringing floor spring when gamma_t = 0) and torque are not residuals of the state
    rattler = np.zeros(n, bool)
    if len(contacts):
        rattler = (numbers == 1) & np.isin(np.arange(n), contacts.i[contacts.j < 0])
    fres = np.where(rattler, np.abs(fy), np.hypot(fx, fy))
    tres = np.where(rattler, 0.0, np.abs(tq))
    # the residual of the state: net forces averaged over the final quiet window (the undamped
    # tangential springs, gamma_t = 0, ring at ~0.05 mg around it); instantaneous values are kept too
    mfx, mfy, mtq = run.mean_fx, run.mean_fy, run.mean_tq
    if status == K.STATUS_SETTLED:
        mres = float(np.max(np.where(rattler, np.abs(mfy), np.hypot(mfx, mfy))))
        mtres = float(np.max(np.where(rattler, 0.0, np.abs(mtq))))
    else:
        mres, mtres = float(np.max(fres)), float(np.max(tres))
    sliding = 0.0
    if len(contacts) and model.frictional:
        cap = model.mu * contacts.fn
        sliding = float(np.mean((np.abs(contacts.ft) >= cap * (1 - 1e-9)) & (contacts.fn > 0)))
    return SettleResult(
        positions=positions_out, angles=th, status=STATUS_NAMES[status], phi=phi, steps=int(steps),
        sim_time=steps * params.dt, wall_time=wall, contacts=contacts, mu_min=mu_min_of(contacts),
        coordination=float(numbers.mean()), max_force_residual=mres,
        sliding_fraction=sliding, max_torque_residual=mtres, rattlers=int(rattler.sum()),
        instant_force_residual=float(np.max(fres)), instant_torque_residual=float(np.max(tres)),
        forces=np.column_stack([fx, fy]), torques=tq.copy(),
        contact_numbers=numbers, velocities=np.column_stack([vx, vy]), omegas=om, message=run.message,
        width=width, scene=run.scene, rebuilds=int(run.rebuilds))


def trajectory(positions, model: ContactModel, steps: int, *, every: int = 1, width: float = 4.0,
               params: SettleParams = SettleParams(), angles=None, velocities=None, omegas=None,
               springs=None):
    """Integrate exactly ``steps`` steps (no rest criterion, instability still detected) and return
    (status, record) with record[k] = (x, y, vx, vy, omega, theta) of every disk after step
    (k+1)*every; x is unwrapped (continuous across the seam).  For validation and comparisons."""
    state = _initial_state(positions, width, params, angles, velocities, omegas)
    n = state[0].shape[0]
    rec = np.full((steps // every, n, 6), np.nan)
    status = _integrate(state, model, params, rest=False, max_steps=int(steps), rec=rec,
                        rec_every=int(every), springs=springs).status
    w = state[6]
    if rec.shape[0] > 1:   # undo the wrapping done at list rebuilds
        jumps = np.round(np.diff(rec[:, :, 0], axis=0) / w)
        rec[1:, :, 0] -= w * np.cumsum(jumps, axis=0)
    return STATUS_NAMES[status], rec


def periodic_displacement(a: np.ndarray, b: np.ndarray, width: float) -> np.ndarray:
    """|a_k - b_k| per disk with the minimum image in x."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[:, 0] -= width * np.round(d[:, 0] / width)
    return np.hypot(d[:, 0], d[:, 1])


@dataclass(frozen=True)
class Certificate:
    """Stability certificate of a settled state."""

    settled: bool
    max_force_residual: float     # mg
    max_torque_residual: float    # mg D
    force_ok: bool
    contact_numbers: np.ndarray
    coordination: float
    sliding_fraction: float
    mu_min: float
    perturbation_max_displacement: float   # D, NaN if the perturbation test was not run
    perturbation_ok: bool | None           # None if not run

    @property
    def stable(self) -> bool:
        return self.settled and self.force_ok and self.perturbation_ok is not False


def perturbation_test(result: SettleResult, model: ContactModel, *, params: SettleParams = SettleParams(),
                      amplitude: float = 1e-3, seed: int = 0, delta: float = 0.2):
    """Kick every disk with a random velocity of rms ``amplitude`` sqrt(gD), re-settle from the
    settled state (histories reset), and return (max displacement, same state within ``delta``)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3,)))
    n = result.positions.shape[0]
    v = rng.normal(0.0, amplitude, size=(n, 2))
    again = settle(result.positions, model, width=result.width, params=params, angles=result.angles,
                   velocities=v)
    if again.status != "settled":
        return math.inf, False
    d = float(np.max(periodic_displacement(again.positions, result.positions, result.width)))
    return d, d < delta


def certify(result: SettleResult, model: ContactModel, *, force_tol: float = 1e-2, perturb: bool = False,
            params: SettleParams = SettleParams(), amplitude: float = 1e-3, seed: int = 0,
            delta: float = 0.2) -> Certificate:
    """Stability certificate: net force and torque of every disk below ``force_tol`` (mg, mgD),
    coordination, sliding fraction, mu_min, and optionally the perturbation test."""
    force_ok = result.max_force_residual < force_tol and result.max_torque_residual < force_tol
    d, ok = (math.nan, None)
    if perturb and result.status == "settled":
        d, ok = perturbation_test(result, model, params=params, amplitude=amplitude, seed=seed, delta=delta)
    return Certificate(settled=result.status == "settled", max_force_residual=result.max_force_residual,
                       max_torque_residual=result.max_torque_residual, force_ok=bool(force_ok),
                       contact_numbers=result.contact_numbers, coordination=result.coordination,
                       sliding_fraction=result.sliding_fraction, mu_min=result.mu_min,
                       perturbation_max_displacement=d, perturbation_ok=ok)
