"""Grow a pack, measure its volume fraction in a band, and keep it in an HDF5 file.

    pack = grow(GrowthParams(n=5000, width=50, seed=1))
    lo, hi = band_limits(pack.positions, pack.width, Band())
    phi = band_phi(pack.positions, pack.width, lo, hi)
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from rvlp_hpc.errors import UserError
from rvlp_hpc.growth.kernels import (FLOOR, KIND_ALPHA, KIND_BETA, KIND_FIRST, KIND_SINGLE, NONE,
                                     grow_kernel)
from rvlp_hpc.growth.params import Band, GrowthParams
from rvlp_hpc.storeformat import phi_h2y

log = logging.getLogger("rvlp_hpc.growth.pack")     # growth progress: one line per repair stage (INFO)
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
    """Grow ``params.n`` disks by n = 1 moves and n = 2 bridges, lowest open position first; with a
    finite admissible_mu, then prune what is not admissible (grow_unpruned, then prune)."""
    t0 = time.perf_counter()
    pack = grow_unpruned(params)
    if math.isfinite(params.admissible_mu):
        pack = prune(pack)
    pack.wall_time = time.perf_counter() - t0
    return pack


def grow_unpruned(params: GrowthParams) -> Pack:
    """The growth (checked, and its front repaired, as params ask) without the final pruning."""
    t0 = time.perf_counter()
    p = params
    check_mu = p.move_check_mu if p.check_moves else math.inf
    rng = rng_for(p.seed, 6)
    stage = p.repair_every if p.repair_every else p.n
    pack, stage_no, taken, regrowths = None, 0, 0, 0
    while True:
        n_next = min(p.n, (pack.n if pack is not None else 0) + stage)
        grown = _run_kernel(p, rng, _arrays(pack) if pack is not None else None, check_mu, p.check_radius, n=n_next)
        if pack is not None:
            grown.stats = {k: pack.stats[k] + grown.stats[k] for k in STAT_NAMES}
        pack = grown
        if pack.n != n_next:
            if p.check_moves:
                raise UserError(f"the checked growth jammed after {pack.n} of {p.n} disks: every open position "
                                f"fails the check at mu = {p.move_check_mu:g} (fewer bridges, a larger "
                                "admissible_mu, or no check_moves)")
            raise RuntimeError(f"growth stopped after {pack.n} of {p.n} disks: no open position")  # pragma: no cover
        if p.check_moves and p.repair_front:
            if n_next < p.n:
                # during the growth only take back: the next stage fills the holes first (lowest open
                # position first) with the growth's own windows, and its repair checks them again
                pack, t, _ = _take_back(pack, p.front_depth)
                r = 0
            else:
                pack, t, r = _repair_front(pack, n_next, stage_no)
            taken, regrowths = taken + t, regrowths + r
            if p.repair_every:
                log.info("stage %d: %d disks, top %.1f D; repair took back %d disks (%d regrowths); %.0f s",
                         stage_no + 1, pack.n, float(pack.positions[:, 1].max()), t, r, time.perf_counter() - t0)
        if n_next == p.n:
            break           # (a last regrowth that jammed leaves fewer disks, as after a pruning)
        stage_no += 1
    if p.check_moves and p.repair_front:
        pack.stats.update(front_disks_taken_back=taken, front_regrowths=regrowths)
        if p.repair_every:
            pack.stats.update(repair_stages=stage_no + 1)
    pack.wall_time = time.perf_counter() - t0
    return pack


def prune(pack: Pack) -> Pack:
    """The pack made admissible at params.admissible_mu: the disks (whole bridges) the programme cannot
    balance removed (certify.prune_to_admissible; slab by slab above certify.WHOLE_PACK_MAX disks)."""
    from rvlp_hpc.growth.certify import WHOLE_PACK_MAX, prune_to_admissible
    from rvlp_hpc.growth.slabs import PRUNE_SLAB_DISKS, SlabPlan
    # large packs are checked slab by slab (linear cost; the pack left is admissible either way)
    plan = SlabPlan.auto(pack.width, PRUNE_SLAB_DISKS) if pack.n > WHOLE_PACK_MAX else None
    keep, rounds = prune_to_admissible(pack.positions, pack.width, pack.params.admissible_mu,
                                       partner=pack.bridge_partner(), plan=plan)
    out = pack.subset(keep)
    out.stats.update(pruned_disks=int((~keep).sum()), prune_rounds=rounds)
    return out


def _arrays(pack: Pack):
    """The kernel's ``start``: copies of a pack's arrays."""
    return (pack.positions[:, 0].copy(), pack.positions[:, 1].copy(), pack.kind.copy(),
            pack.supports[:, 0].copy(), pack.supports[:, 1].copy(), pack.mu_required.copy())


def _run_kernel(p: GrowthParams, rng, start, check_mu: float, check_radius: float, n: int | None = None,
                resume_above: float = -math.inf) -> Pack:
    """grow_kernel to n (default p.n) disks (from ``start``: a pack's arrays, or None for the empty
    floor, offering only positions at y >= resume_above), its moves checked at check_mu (inf:
    unchecked) in windows of check_radius D."""
    x, y, kind, s1, s2, mu, stats = grow_kernel(int(p.n if n is None else n), float(p.width), float(p.p_bridge),
                                                float(p.mu_max), float(p.kt_over_kn), int(p.max_tries), rng,
                                                p.bridge_rule == "paper", float(p.n_min), start, float(check_mu),
                                                float(check_radius), int(p.move_tries), float(resume_above))
    return Pack(params=p, positions=np.column_stack([x, y]), kind=kind.astype(np.int8),
                supports=np.column_stack([s1, s2]), mu_required=mu,
                stats={k: int(v) for k, v in zip(STAT_NAMES, stats)})


def resting_on(supports: np.ndarray, drop) -> np.ndarray:
    """Mask: the disks of ``drop`` and every disk placed (transitively) on one of them -- the disks
    whose placement supports (``supports``: the kernel's two ids per disk) lead down to a dropped
    disk.  Supports are older disks, except within a bridge (alpha and beta are placed against each
    other), so only the disks from the one before the first dropped one on can join."""
    out = np.zeros(len(supports), bool)
    out[np.asarray(drop, np.int64)] = True
    if not out.any():
        return out
    first = max(0, int(np.flatnonzero(out)[0]) - 1)
    s = supports[first:]
    real = s >= 0
    sidx = np.where(real, s, 0)
    while True:     # settles within the longest support chain
        hit = out[first:] | (real & out[sidx]).any(axis=1)
        if np.array_equal(hit, out[first:]):
            return out
        out[first:] = hit


def _take_back(pack: Pack, depth: float):
    """Take back the latest move near each group of unbalanced disks of the top ``depth`` D
    (checked.front_unbalanced, latest_near), with every disk placed on it and whole bridges, until
    that region balances.  Between two programmes of the whole region, the disks around what was
    taken back are checked alone (checked.unbalanced_near, ~100 times smaller; measured: a deep
    imbalance at W 316.5 took ~45 rounds of 1-2 disks each, 4.7 s per whole-region programme).
    Returns (pack, disks taken back, lowest y taken back or inf)."""
    from rvlp_hpc.growth.checked import front_unbalanced, latest_near, unbalanced_near

    p = pack.params
    mu, radius = p.move_check_mu, p.check_radius
    taken, lowest, rounds, whole = 0, math.inf, 0, 0
    c0 = time.process_time()
    floor_y = float(pack.positions[:, 1].max()) - depth
    bad = front_unbalanced(pack.positions, pack.width, mu, depth)
    whole += 1
    while bad.size:
        out = resting_on(pack.supports, latest_near(pack.positions, pack.width, bad, radius))
        mate = pack.bridge_partner()
        while True:      # whole bridges, and what rests on a partner
            more = out.copy()
            more[mate[out & (mate >= 0)]] = True
            if np.array_equal(more, out):
                break
            out = resting_on(pack.supports, np.flatnonzero(more))
        taken += int(out.sum())
        rounds += 1
        lowest = min(lowest, float(pack.positions[out, 1].min()))
        centres = np.vstack([pack.positions[bad], pack.positions[out]])
        pack = pack.subset(~out)
        bad = unbalanced_near(pack.positions, pack.width, mu, centres, 2 * radius, floor_y)
        if bad.size == 0:      # balanced around it: the whole region decides
            bad = front_unbalanced(pack.positions, pack.width, mu, depth)
            whole += 1
    if taken:
        log.info("take-back (top %g D): %d disks in %d rounds, %d whole-region programmes, %.1f s CPU",
                 depth, taken, rounds, whole, time.process_time() - c0)
    return pack, taken, lowest


def _repair_front(pack: Pack, n_target: int, stage_no: int = 0):
    """GrowthParams.repair_front at the end of the growth: take back (_take_back) in the top
    repair_depth D (2 check_radius by default), grow the pack back to n_target with windows of
    2 check_radius, and again, up to checked.FRONT_CYCLES times.  Returns (pack, disks taken back,
    regrowths)."""
    from rvlp_hpc.growth.checked import FRONT_CYCLES

    p = pack.params
    radius = float(p.check_radius)
    taken = regrowths = 0
    for cycle in range(FRONT_CYCLES):
        pack, t, lowest = _take_back(pack, p.front_depth)
        taken += t
        if pack.n == n_target or taken == 0:
            break
        key = (6, cycle + 1) + ((stage_no,) if stage_no else ())
        # positions from 1 D under the lowest disk taken back up: its hole, and the front
        grown = _run_kernel(p, rng_for(p.seed, *key), _arrays(pack), p.move_check_mu, 2 * radius, n=n_target,
                            resume_above=lowest - 1.0 if math.isfinite(lowest) else -math.inf)
        grown.stats = {k: pack.stats[k] + grown.stats[k] for k in STAT_NAMES}
        pack = grown
        regrowths += 1
        if pack.n < n_target:
            break           # the regrowth jammed: the pack keeps fewer disks (as after a pruning)
    return pack, taken, regrowths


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
