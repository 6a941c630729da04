"""Grow a pack, measure its volume fraction in a band, and keep it in an HDF5 file.

    pack = grow(GrowthParams(n=5000, width=50, seed=1))
    lo, hi = band_limits(pack.positions, pack.width, Band())
    phi = band_phi(pack.positions, pack.width, lo, hi)
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from rvlp_hpc.errors import UserError
from rvlp_hpc.growth.kernels import (FLOOR, KIND_ALPHA, KIND_BETA, KIND_FIRST, KIND_SINGLE, NONE,
                                     grow_kernel)
from rvlp_hpc.growth.params import Band, GrowthParams
from rvlp_hpc.storeformat import phi_h2y

KIND_NAMES = {KIND_FIRST: "first", KIND_SINGLE: "single", KIND_ALPHA: "alpha", KIND_BETA: "beta"}
STAT_NAMES = ("moves_single", "bridges", "bridge_attempts", "rejected_alpha_overlap",
              "rejected_no_beta_position", "rejected_unstable", "candidates_created",
              "candidates_stale", "moves_rejected_by_check", "positions_deferred",
              "moves_kept_over_an_earlier_imbalance")


@dataclass
class Pack:
    """A grown pack.  positions (n, 2) in D, x in [0, width); kind per disk (0 first disk on the
    floor, 1 n = 1 move, 2 bridge alpha, 3 bridge beta); supports (n, 2) the ids of the two disks a
    disk was placed against (-1 floor, -2 none); mu_required the friction its move relies on."""

    params: GrowthParams
    positions: np.ndarray
    kind: np.ndarray
    supports: np.ndarray
    mu_required: np.ndarray
    stats: dict = field(default_factory=dict)
    wall_time: float = 0.0

    @property
    def width(self) -> float:
        return self.params.width

    @property
    def n(self) -> int:
        return len(self.positions)

    def subset(self, keep) -> "Pack":
        """The pack of the disks where ``keep`` is True (ids renumbered; supports on removed disks
        become NONE).  Bridges must be kept or removed whole (alpha is followed by its beta)."""
        keep = np.asarray(keep, bool)
        alpha = np.flatnonzero(self.kind == KIND_ALPHA)
        if np.any(keep[alpha] != keep[alpha + 1]):
            raise ValueError("a bridge must be kept or removed whole")
        new_id = np.full(self.n, NONE, np.int64)
        new_id[keep] = np.arange(int(keep.sum()))
        sup = self.supports[keep].copy()
        disk = sup >= 0
        sup[disk] = new_id[sup[disk]]
        return Pack(params=self.params, positions=self.positions[keep], kind=self.kind[keep],
                    supports=sup, mu_required=self.mu_required[keep], stats=dict(self.stats),
                    wall_time=self.wall_time)

    def bridge_partner(self) -> np.ndarray:
        """For every disk the other disk of its bridge, -1 for disks not in a bridge."""
        partner = np.full(self.n, -1, np.int64)
        alpha = np.flatnonzero(self.kind == KIND_ALPHA)
        partner[alpha], partner[alpha + 1] = alpha + 1, alpha
        return partner

    @property
    def bridge_fraction(self) -> float:
        """Fraction of disks placed by n = 2 moves."""
        return float(np.mean((self.kind == KIND_ALPHA) | (self.kind == KIND_BETA)))


def rng_for(seed: int, *key: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


def grow(params: GrowthParams) -> Pack:
    """Grow ``params.n`` disks by n = 1 moves and n = 2 bridges, lowest open position first."""
    t0 = time.perf_counter()
    pack = _run_kernel(params, rng_for(params.seed, 6), None,
                       params.admissible_mu if params.check_moves else math.inf, params.check_radius)
    if pack.n != params.n:
        if params.check_moves:
            raise UserError(f"the checked growth jammed after {pack.n} of {params.n} disks: every open position "
                            f"fails the check at mu = {params.admissible_mu:g} (fewer bridges, a larger "
                            "admissible_mu, or no check_moves)")
        raise RuntimeError(f"growth stopped after {pack.n} of {params.n} disks: no open position")  # pragma: no cover
    if params.check_moves and params.repair_front:
        pack = _repair_front(pack)
    if math.isfinite(params.admissible_mu):
        from rvlp_hpc.growth.certify import WHOLE_PACK_MAX, prune_to_admissible
        from rvlp_hpc.growth.slabs import PRUNE_SLAB_DISKS, SlabPlan
        # large packs are checked slab by slab (linear cost; the pack left is admissible either way)
        plan = SlabPlan.auto(pack.width, PRUNE_SLAB_DISKS) if pack.n > WHOLE_PACK_MAX else None
        keep, rounds = prune_to_admissible(pack.positions, pack.width, params.admissible_mu,
                                           partner=pack.bridge_partner(), plan=plan)
        pack = pack.subset(keep)
        pack.stats.update(pruned_disks=int((~keep).sum()), prune_rounds=rounds)
    pack.wall_time = time.perf_counter() - t0
    return pack


def _run_kernel(p: GrowthParams, rng, start, check_mu: float, check_radius: float) -> Pack:
    """grow_kernel to p.n disks (from ``start``: a pack's arrays, or None for the empty floor), its
    moves checked at check_mu (inf: unchecked) in windows of check_radius D."""
    x, y, kind, s1, s2, mu, stats = grow_kernel(int(p.n), float(p.width), float(p.p_bridge), float(p.mu_max),
                                                float(p.kt_over_kn), int(p.max_tries), rng, p.bridge_rule == "paper",
                                                float(p.n_min), start, float(check_mu), float(check_radius),
                                                int(p.move_tries))
    return Pack(params=p, positions=np.column_stack([x, y]), kind=kind.astype(np.int8),
                supports=np.column_stack([s1, s2]), mu_required=mu,
                stats={k: int(v) for k, v in zip(STAT_NAMES, stats)})


def _repair_front(pack: Pack) -> Pack:
    """GrowthParams.repair_front: take back the latest moves near the unbalanced disks of the top
    2 check_radius D until it balances, grow the pack back to n with windows twice as wide, and
    again, up to checked.FRONT_CYCLES times (stats: front_disks_taken_back, front_regrowths)."""
    from rvlp_hpc.growth.checked import FRONT_CYCLES, front_unbalanced, latest_near

    p = pack.params
    radius, mu = float(p.check_radius), float(p.admissible_mu)
    taken = regrowths = 0
    for cycle in range(FRONT_CYCLES):
        while (bad := front_unbalanced(pack.positions, pack.width, mu, 2 * radius)).size:
            drop = latest_near(pack.positions, pack.width, bad, radius)
            mate = pack.bridge_partner()[drop]
            keep = np.ones(pack.n, bool)
            keep[drop], keep[mate[mate >= 0]] = False, False
            taken += int((~keep).sum())
            pack = pack.subset(keep)
        if pack.n == p.n or taken == 0:
            break
        start = (pack.positions[:, 0].copy(), pack.positions[:, 1].copy(), pack.kind.copy(),
                 pack.supports[:, 0].copy(), pack.supports[:, 1].copy(), pack.mu_required.copy())
        grown = _run_kernel(p, rng_for(p.seed, 6, cycle + 1), start, mu, 2 * radius)
        grown.stats = {k: pack.stats[k] + grown.stats[k] for k in STAT_NAMES}
        pack = grown
        regrowths += 1
        if pack.n < p.n:
            break           # the regrowth jammed: the pack keeps fewer disks (as after a pruning)
    pack.stats.update(front_disks_taken_back=taken, front_regrowths=regrowths)
    return pack


# --- the measuring band ---------------------------------------------------------------------------
def surface_profile(positions: np.ndarray, width: float, column: float = 1.0):
    """Upper envelope of the pack: per column of width ``column`` D, the highest disk top (y + 1/2)
    over disks overlapping the column.  Returns (column left edges, heights)."""
    ncol = max(1, int(math.floor(width / column)))
    cw = width / ncol               # >= column >= 1 D: a disk spans at most two columns
    top = np.zeros(ncol)
    x, y = positions[:, 0] % width, positions[:, 1]
    for side in (-0.5, 0.5):
        c = np.floor((x + side) / cw).astype(np.int64) % ncol
        np.maximum.at(top, c, y + 0.5)
    return np.arange(ncol) * cw, top


def band_limits(positions: np.ndarray, width: float, band: Band = Band()):
    """(lo, hi) of the measuring band: floor_margin above the floor, top_margin below the lowest
    point of the top surface.  UserError if the band is lower than band.min_height."""
    _, top = surface_profile(positions, width)
    lo = band.floor_margin
    hi = float(top.min()) - band.top_margin
    if hi - lo < band.min_height:
        raise UserError(
            f"impossible measuring band: [{lo:g}, {hi:.3g}] D is lower than {band.min_height:g} D "
            f"(pack surface at {top.min():.3g} D; floor_margin={band.floor_margin:g}, "
            f"top_margin={band.top_margin:g}); grow more disks or reduce the margins")
    return lo, hi


def _area_below(u):
    """Area of a unit-diameter disk below height u (in radii, clipped to [-1, 1]) of its centre."""
    u = np.clip(u, -1.0, 1.0)
    return 0.25 * (u * np.sqrt(1 - u * u) + np.arcsin(u) + np.pi / 2)


def band_phi(positions: np.ndarray, width: float, lo: float, hi: float) -> float:
    """Exact area fraction of the disks inside the slab lo <= y <= hi."""
    if not hi > lo:
        raise UserError(f"impossible measuring band [{lo:g}, {hi:g}]")
    y = positions[:, 1]
    area = _area_below((hi - y) / 0.5) - _area_below((lo - y) / 0.5)
    return float(area.sum() / (width * (hi - lo)))


phi_h = phi_h2y          # the project-wide φ, h = 2⟨y⟩ (rvlp_hpc.storeformat)
