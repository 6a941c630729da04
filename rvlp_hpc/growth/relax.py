"""Relax a grown pack with the DEM (soft disks, gravity, finite mu) and measure what changed.

The growth assumes hard disks; the DEM's disks are soft (kn = 2e5 mg/D) and their tangential forces
start from zero, so the pack compacts slightly while the friction builds up (supplement).  We report
the compaction in the same band the grown pack was measured in, and the minimum friction coefficient
that holds the relaxed pack, mu_min = max over contacts |F_t| / F_n.

Default contact model: the DEM's defaults except a tangential damping gamma_t = gamma_n.  Without
tangential damping the tangential springs of a suddenly loaded pack ring, and bridges that statics
(and a damped relaxation) find stable can be shaken loose; see docs/growth.md for the measurement.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rvlp_hpc.dem.sediment import periodic_displacement
from rvlp_hpc.errors import UserError
from rvlp_hpc.growth.pack import band_phi, surface_profile

DEFAULT_GAMMA_T = 50.0


@dataclass
class RelaxResult:
    mu: float
    status: str
    positions: np.ndarray
    angles: np.ndarray
    band: tuple
    phi_before: float
    phi_after: float
    mu_min: float
    max_displacement: float
    mean_displacement: float
    moved_fraction: float          # fraction of disks that moved more than 0.1 D
    coordination: float
    steps: int
    sim_time: float
    wall_time: float
    scene: str
    contacts_i: np.ndarray
    contacts_j: np.ndarray
    contacts_fn: np.ndarray
    contacts_ft: np.ndarray
    message: str = ""
    bridges_intact: float = math.nan   # fraction of grown bridges whose alpha-beta contact survives
    preload_mu: float = math.nan       # started from a force network admissible at this mu (NaN: unloaded)
    preload_residual: float = math.nan  # mg: total force the preloaded network leaves unbalanced

    @property
    def delta_phi(self) -> float:
        return self.phi_after - self.phi_before


def bridge_contacts_intact(positions, kind, width, tol=1e-4) -> float:
    """Fraction of the bridges (alpha = kind 2 followed by its beta) still touching (d < 1 + tol)."""
    from rvlp_hpc.growth.kernels import KIND_ALPHA
    a = np.flatnonzero(np.asarray(kind) == KIND_ALPHA)
    if a.size == 0:
        return math.nan
    d = periodic_displacement(positions[a], positions[a + 1], width)
    return float(np.mean(d < 1 + tol))


def common_band(before, after, width, band, top_margin=3.0):
    """The band both packs fill: the grown pack's (lo, hi), lowered to top_margin below the lowest
    point of the relaxed pack's top surface if the pack sank (a band reaching above the relaxed
    surface would count empty space as pores)."""
    lo, hi = band
    _, top = surface_profile(after, width)
    return float(lo), float(min(hi, top.min() - top_margin))


def compaction(before, after, width, band, top_margin=3.0):
    """(lo, hi, phi_before, phi_after) in the common band; NaNs if it is empty."""
    lo, hi = common_band(before, after, width, band, top_margin)
    if not hi > lo:
        return lo, hi, math.nan, math.nan
    return lo, hi, band_phi(before, width, lo, hi), band_phi(after, width, lo, hi)


PRELOAD_INTERIOR = 0.5    # mg: preloaded forces are kept this far inside their friction cones where they can be


def preloaded(positions, width: float, model, mu=None):
    """The DEM start of ``positions`` preloaded with a compatible force network admissible at
    ``mu`` (default: the model's; a smaller mu keeps every contact force further inside the DEM's
    friction cone) (preload.py): (start positions, tangential springs, total unbalanced force in mg)."""
    from rvlp_hpc.growth.certify import contact_network
    from rvlp_hpc.growth.preload import compatible_forces, preloaded_start

    net = contact_network(positions, width)
    fn, ft, u, slack = compatible_forces(net, model.mu if mu is None else mu, model.kn, interior=PRELOAD_INTERIOR)
    start, springs, _ = preloaded_start(net, fn, ft, model.kn, model.kt, u=u)
    return start, springs, float(slack.sum())


def relax(positions, width: float, mu: float, band: tuple, *, model=None, params=None,
          kind=None, top_margin: float = 3.0, preload: bool = False, preload_mu=None,
          velocities=None) -> RelaxResult:
    """Settle ``positions`` with the DEM at friction ``mu``; phi before/after in the grown pack's
    ``band`` (lo, hi), lowered if the relaxed pack's surface sank below it (:func:`common_band`).
    ``kind`` (the grown pack's move kinds) enables the count of surviving bridge contacts.
    ``preload``: start from the pack's compatible admissible force network (:func:`preloaded`)
    instead of unloaded contacts, with forces admissible at ``preload_mu`` (default mu); displacements
    are still measured from ``positions``.  ``velocities`` (N, 2): an initial kick (perturbation test)."""
    from rvlp_hpc.dem import ContactModel, SettleParams, settle

    if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not math.isfinite(mu) or mu <= 0:
        raise UserError(f"mu must be a finite number > 0 for the relaxation, got {mu!r}")
    if model is None:
        model = ContactModel(mu=float(mu), gamma_t=DEFAULT_GAMMA_T)
    if params is None:
        params = SettleParams()
    positions = np.asarray(positions, float)
    lo, hi = band
    start, springs, residual = positions, None, math.nan
    if preload:
        start, springs, residual = preloaded(positions, width, model, preload_mu)
    res = settle(start, model, width=float(width), params=params, springs=springs, velocities=velocities)
    disp = periodic_displacement(positions, res.positions, width)
    ok = np.all(np.isfinite(res.positions))
    c = res.contacts
    if ok:
        lo, hi, phi_b, phi_a = compaction(positions, res.positions, width, (lo, hi), top_margin)
    else:
        phi_b = band_phi(positions, width, lo, hi)
        phi_a = math.nan
    return RelaxResult(
        mu=float(model.mu), status=res.status, positions=res.positions, angles=res.angles,
        band=(float(lo), float(hi)), phi_before=phi_b, phi_after=phi_a,
        mu_min=float(res.mu_min), max_displacement=float(np.max(disp)) if ok else math.nan,
        mean_displacement=float(np.mean(disp)) if ok else math.nan,
        moved_fraction=float(np.mean(disp > 0.1)) if ok else math.nan,
        coordination=float(res.coordination), steps=int(res.steps), sim_time=float(res.sim_time),
        wall_time=float(res.wall_time), scene=str(getattr(res, "scene", "")),
        contacts_i=np.asarray(c.i), contacts_j=np.asarray(c.j), contacts_fn=np.asarray(c.fn),
        contacts_ft=np.asarray(c.ft), message=str(getattr(res, "message", "")),
        bridges_intact=(bridge_contacts_intact(res.positions, kind, width)
                        if kind is not None and ok else math.nan),
        preload_mu=float(model.mu if preload_mu is None else preload_mu) if preload else math.nan,
        preload_residual=float(residual))
