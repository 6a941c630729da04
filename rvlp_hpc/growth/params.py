"""Parameters of the bridge growth and of the measuring band, as validated frozen dataclasses."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from rvlp_hpc.errors import UserError

BRIDGE_RULES = ("exact", "paper")
# Refused up front (docs/growth.md): the growth takes ~9 us and ~100 B per disk (measured: 5·10^6
# disks in 45 s, 0.5 GB resident) and its column grid ~60 B per D of width (10^7 D: 0.78 GB).
MAX_N = 10_000_000
MAX_WIDTH = 1_000_000.0


def _number(name, value, *, integer=False, allow_inf=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{name} must be a number, got {value!r}")
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise UserError(f"{name} must be finite, got {value!r}")
    if integer and int(value) != value:
        raise UserError(f"{name} must be an integer, got {value!r}")


@dataclass(frozen=True)
class GrowthParams:
    """What to grow (units: D = 1).  Defaults are documented in docs/growth.md.

    n          number of disks (> 0); the growth stops when n disks are placed (a bridge is not
               started when only one disk is left to place).
    width      box width in D, periodic in x (>= 2: a disk must not touch its own image).
    p_bridge   probability that a move tries an n = 2 bridge instead of an n = 1 disk; 0 gives
               pure n = 1 growth (a triangular crystal on a flat floor).
    mu_max     friction coefficient the moves may rely on: a disk or bridge is accepted only if it
               stands with |F_t| <= mu_max F_n at every contact; inf = the paper's infinite friction.
    max_tries  bridge attempts (A, theta, beta position) per move before falling back to n = 1.
    kt_over_kn tangential/normal stiffness ratio (used only by the elastic variant of the n = 1
               statics, kept equal to the DEM's default).
    seed       seed of the numpy SeedSequence driving the growth.
    bridge_rule "exact": a bridge is kept iff its force-and-torque balance is compressive (and
               within mu_max); "paper": in addition the supplement's geometric rule must hold
               (stricter: it accepts about 40 % of what the exact rule accepts; docs/growth.md).
    n_min      smallest normal force (mg) a bridge contact may carry (0: any compressive force).
               Bridges with small normal forces stand in statics but are the first to be shaken
               loose when the pack is relaxed with the DEM (docs/growth.md).
    admissible_mu  friction at which the grown pack is made statically admissible: the disks (and
               whole bridges) that the admissibility programme cannot balance are removed, round
               after round, until the rest is admissible (certify.prune_to_admissible); inf = no
               pruning.  The pack then has fewer than n disks.
    check_moves  check every move as it is made (growth/checked.py): the disks within
               ``check_radius`` D of the move must balance at admissible_mu (required finite), the
               disks around them fixed; a move that fails is taken back and drawn again, up to
               ``move_tries`` draws, and a position where every draw fails waits until the pack
               around it has grown.  The pruning above then only catches what the local checks
               missed.  False: the growth of every pack before issue 14's seventh pass.
    repair_front  with check_moves: at the end, the top 2 check_radius D must balance (the disks
               below fixed); the latest moves near a disk that does not are taken back and the holes
               grown again with windows of 2 check_radius (checked.front_unbalanced; docs/growth.md,
               ninth pass).  False: the growth before that pass.
    repair_every  with repair_front: also repair during the growth, after every ``repair_every``
               disks (the kernel resumed in stages), the top ``repair_depth`` D; an imbalance that
               forms below the front of a tall pack (measured at W 316.5: 21-153 D under the top of
               10^5 disks, docs/growth.md, tenth pass) is taken back while few disks rest on it.
               0: only at the end (the growth before the tenth pass).
    repair_depth  D of the top region a repair balances; 0: 2 check_radius.
    check_mu   friction the moves and the front repairs are checked at (0: admissible_mu); below
               admissible_mu it is a margin: the pack is grown balanced at check_mu and pruned at
               admissible_mu.  In a tall pack the growing load leaves tiny imbalances deep under the
               front that no bounded repair sees (0.026 mg, 111 D under the top of 10^5 disks checked at
               1; docs/growth.md, tenth pass), and pruning there at the check's own friction cascades.
    """

    n: int = 5000
    width: float = 50.0
    p_bridge: float = 0.5
    mu_max: float = math.inf
    max_tries: int = 50
    kt_over_kn: float = 2 / 7
    seed: int = 1
    bridge_rule: str = "exact"
    n_min: float = 0.0
    admissible_mu: float = math.inf
    check_moves: bool = False
    check_radius: float = 8.0
    move_tries: int = 8
    repair_front: bool = True
    repair_every: int = 0
    repair_depth: float = 0.0
    check_mu: float = 0.0

    def __post_init__(self):
        _number("n", self.n, integer=True)
        if self.n <= 0:
            raise UserError(f"n must be a positive number of disks, got {self.n!r}")
        if self.n > MAX_N:
            raise UserError(f"n = {self.n:,} disks exceeds the maximum {MAX_N:,} (~9 us and ~100 B per disk)")
        _number("width", self.width)
        if self.width < 2:
            raise UserError(f"width must be >= 2 D (a disk must not touch its own periodic image), got {self.width!r}")
        if self.width > MAX_WIDTH:
            raise UserError(f"width = {self.width:g} D exceeds the maximum {MAX_WIDTH:g} D "
                            "(the column grid costs ~60 B per D)")
        _number("p_bridge", self.p_bridge)
        if not 0 <= self.p_bridge <= 1:
            raise UserError(f"p_bridge must be in [0, 1], got {self.p_bridge!r}")
        _number("mu_max", self.mu_max, allow_inf=True)
        if not self.mu_max >= 0:
            raise UserError(f"mu_max must be >= 0 (inf = infinite friction), got {self.mu_max!r}")
        _number("max_tries", self.max_tries, integer=True)
        if self.max_tries < 1:
            raise UserError(f"max_tries must be >= 1, got {self.max_tries!r}")
        _number("kt_over_kn", self.kt_over_kn)
        if not self.kt_over_kn > 0:
            raise UserError(f"kt_over_kn must be > 0, got {self.kt_over_kn!r}")
        _number("seed", self.seed, integer=True)
        if self.seed < 0:
            raise UserError(f"seed must be >= 0, got {self.seed!r}")
        if self.bridge_rule not in BRIDGE_RULES:
            raise UserError(f"bridge_rule must be one of {', '.join(BRIDGE_RULES)}, got {self.bridge_rule!r}")
        for name in ("n", "max_tries", "seed"):
            object.__setattr__(self, name, int(getattr(self, name)))
        _number("n_min", self.n_min)
        if not self.n_min >= 0:
            raise UserError(f"n_min must be >= 0 (mg), got {self.n_min!r}")
        _number("admissible_mu", self.admissible_mu, allow_inf=True)
        if not self.admissible_mu > 0:
            raise UserError(f"admissible_mu must be > 0 (inf = no pruning), got {self.admissible_mu!r}")
        if not isinstance(self.check_moves, (bool, np.bool_)):
            raise UserError(f"check_moves must be true or false, got {self.check_moves!r}")
        object.__setattr__(self, "check_moves", bool(self.check_moves))
        if self.check_moves and not math.isfinite(self.admissible_mu):
            raise UserError("check_moves needs a finite admissible_mu (the friction the moves are checked at)")
        if not isinstance(self.repair_front, (bool, np.bool_)):
            raise UserError(f"repair_front must be true or false, got {self.repair_front!r}")
        object.__setattr__(self, "repair_front", bool(self.repair_front))
        _number("repair_every", self.repair_every, integer=True)
        if self.repair_every < 0:
            raise UserError(f"repair_every must be >= 0 disks (0: repair the front at the end only), "
                            f"got {self.repair_every!r}")
        if self.repair_every and not (self.check_moves and self.repair_front):
            raise UserError("repair_every needs check_moves and repair_front (it repairs the checked growth's front)")
        object.__setattr__(self, "repair_every", int(self.repair_every))
        _number("repair_depth", self.repair_depth)
        if not (self.repair_depth == 0 or 1 <= self.repair_depth <= 1000):
            raise UserError(f"repair_depth must be 0 (2 check_radius) or in [1, 1000] D, got {self.repair_depth!r}")
        _number("check_mu", self.check_mu)
        if self.check_mu != 0 and not (self.check_moves and 0 < self.check_mu <= self.admissible_mu):
            raise UserError(f"check_mu must be 0 (admissible_mu) or in (0, admissible_mu = {self.admissible_mu:g}] "
                            f"with check_moves, got {self.check_mu!r}")
        _number("check_radius", self.check_radius)
        if not 1 <= self.check_radius <= 100:
            raise UserError(f"check_radius must be in [1, 100] D, got {self.check_radius!r}")
        _number("move_tries", self.move_tries, integer=True)
        if self.move_tries < 1:
            raise UserError(f"move_tries must be >= 1, got {self.move_tries!r}")
        object.__setattr__(self, "move_tries", int(self.move_tries))
        for name in ("width", "p_bridge", "mu_max", "kt_over_kn", "n_min", "admissible_mu", "check_radius",
                     "repair_depth", "check_mu"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def move_check_mu(self) -> float:
        """The friction the checked growth balances its moves and repairs at."""
        return self.check_mu or self.admissible_mu

    @property
    def front_depth(self) -> float:
        """D of the top region a front repair balances (repair_depth, else 2 check_radius)."""
        return self.repair_depth or 2 * self.check_radius

    def as_attrs(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Band:
    """The horizontal band in which phi is measured (the supplement's two lines).

    floor_margin  the band starts this far above the floor (D): the first rows are ordered by it.
    top_margin    the band ends this far below the lowest point of the top surface (D); the top
                  surface is the upper envelope of the disks, taken per column of width 1 D.
    The band must be at least ``min_height`` D high, else the pack is too small to measure.
    """

    floor_margin: float = 5.0
    top_margin: float = 3.0
    min_height: float = 2.0

    def __post_init__(self):
        for name in ("floor_margin", "top_margin", "min_height"):
            _number(name, getattr(self, name))
            if getattr(self, name) < 0:
                raise UserError(f"{name} must be >= 0 D, got {getattr(self, name)!r}")
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.min_height <= 0:
            raise UserError(f"min_height must be > 0 D, got {self.min_height!r}")
