"""Physical and numerical parameters of the DEM, as validated frozen dataclasses.

Units: lengths in D (disk diameter), masses in m (disk mass), g = 1, time tau = sqrt(D/g), forces mg.
All disks are identical (D = 1, m = 1, moment of inertia I = m D^2 / 8).

The contact law (Silbert et al., PRE 64, 051302 (2001)) is composed of three sub-models, in the
style of LAMMPS' ``gran_sub_mod_*``: a normal elastic law (``hooke`` = model L, ``hertz`` = model H),
normal viscous damping, and a tangential history spring with Coulomb cap.  Each sub-model checks
its own coefficients and raises :class:`rvlp_hpc.errors.UserError` naming the bad field.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from rvlp_hpc.errors import UserError

MASS = 1.0                 # m
DIAMETER = 1.0             # D
MOMENT_OF_INERTIA = 0.125  # m D^2 / 8 (uniform disk)
LAWS = ("hooke", "hertz")
# How the tangential history follows a turning contact: "rotate" keeps its length (one signed number
# along the tangent in 2D, as LAMMPS' granular linear_history does by projecting and rescaling),
# "project" projects the 2-vector onto the new tangent (shortened by cos of the turn, LAMMPS' pair
# gran/hooke/history; the default until issue 12, kept so that its runs resume bit for bit).
HISTORIES = ("rotate", "project")


def _finite(name: str, value, *, positive=False, nonnegative=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{name} must be a number, got {value!r}")
    if integer and int(value) != value:
        raise UserError(f"{name} must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise UserError(f"{name} must be finite, got {value!r}")
    if positive and not value > 0:
        raise UserError(f"{name} must be > 0, got {value!r}")
    if nonnegative and not value >= 0:
        raise UserError(f"{name} must be >= 0, got {value!r}")


# --- sub-models: each validates its own coefficients --------------------------------------------
def check_normal_law(law: str, kn: float) -> None:
    if law not in LAWS:
        raise UserError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
    _finite("kn", kn, positive=True)


def check_normal_damping(gamma_n: float) -> None:
    _finite("gamma_n", gamma_n, nonnegative=True)


def check_tangential(mu: float, kt_over_kn: float, gamma_t: float, history: str) -> None:
    if history not in HISTORIES:
        raise UserError(f"history must be one of {', '.join(HISTORIES)}, got {history!r}")
    _finite("mu", mu, nonnegative=True)
    _finite("kt_over_kn", kt_over_kn, nonnegative=True)
    _finite("gamma_t", gamma_t, nonnegative=True)
    if mu > 0 and kt_over_kn == 0:
        raise UserError("kt_over_kn must be > 0 when mu > 0 (a frictional contact needs a tangential spring)")


@dataclass(frozen=True)
class ContactModel:
    """Silbert et al. 2001 contact law, disk-disk and disk-floor (floor: m_eff = m)."""

    mu: float = 0.5                 # Coulomb friction (disk-disk and disk-floor)
    kn: float = 2e5                 # normal stiffness, mg/D
    kt_over_kn: float = 2 / 7
    gamma_n: float = 50.0           # normal damping, sqrt(g/D)
    gamma_t: float = 0.0            # tangential damping, sqrt(g/D)
    law: str = "hooke"              # "hooke" (model L) or "hertz" (model H)
    history: str = "rotate"         # tangential history on a turning contact (HISTORIES; "project"
                                    # until issue 12: docs/dem.md, the 1000-start table of benchmarks.md)

    def __post_init__(self):
        check_normal_law(self.law, self.kn)
        check_normal_damping(self.gamma_n)
        check_tangential(self.mu, self.kt_over_kn, self.gamma_t, self.history)
        for f in fields(self):      # store plain floats (numpy scalars, ints from TOML)
            if f.name not in ("law", "history"):
                object.__setattr__(self, f.name, float(getattr(self, f.name)))

    @property
    def kt(self) -> float:
        return self.kn * self.kt_over_kn

    @property
    def frictional(self) -> bool:
        """Whether the scene needs the tangential spring and rotation (mu > 0)."""
        return self.mu > 0.0

    def coefficients(self):
        """The kernels' record of this law, a type per law and tangential damping
        (rvlp_hpc.dem.kernels.COEFFICIENT_RECORDS: each combination compiles its own kernels)."""
        from rvlp_hpc.dem.kernels import coefficients
        return coefficients(self)

    @property
    def rotates_history(self) -> bool:
        """Whether the pair list carries one rotating number per entry (else a projected 2-vector)."""
        return self.history == "rotate"

    def stability_limit(self, overlap: float = 0.0) -> float:
        """Largest stable dt (tau) of the integrator for one damped contact of the lightest pair.

        Leapfrog with the damping evaluated at the half-step velocity (see kernels.py) is stable for
        an oscillator x'' = -w^2 x - g x' iff w^2 dt^2 + 2 g dt < 4.  The stiffest single contact is
        disk-disk (m_eff = m/2).  For the Hertz law the stiffness k_n sqrt(d/D) (tangent 3/2 of it)
        grows with the overlap d; it is evaluated at ``overlap``.
        """
        w2, g = 2.0 * self.kn, self.gamma_n
        if self.law == "hertz":
            s = math.sqrt(max(overlap, 0.0))
            w2, g = 1.5 * w2 * s, g * s
        if w2 == 0:
            return math.inf
        return (-2 * g + math.sqrt(4 * g * g + 16 * w2)) / (2 * w2)

    def as_attrs(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class SettleParams:
    """Numerical parameters of a sedimentation run (documented in docs/dem.md).

    Rest criterion, evaluated every ``check_interval`` steps: the largest translational kinetic
    energy of any disk, in the frame moving with the mean horizontal velocity, is below ``rest_ke``
    (mgD), and no disk has moved more than ``rest_disp`` (D), up to the mean horizontal shift, since
    the start of the quiet window.  Once this has held at every check for ``rest_window`` (tau),
    the run is ``settled`` if the net force (mg) and torque (mgD) of every disk, averaged over the
    checks of the window, are below ``rest_force`` (else a new window starts).  Floor rattlers (disks whose only contact is the floor, a neutral rolling
    direction of the model) are exempt except for their vertical motion (see docs/dem.md).
    """

    dt: float = 3e-4                # time step, tau (1e-4 until issue 12: the speed-against-error
                                    # table of docs/benchmarks.md, 1000 starts per mu, is the evidence)
    rest_ke: float = 1e-5           # kinetic energy per disk (max over disks), mgD
    rest_force: float = 1e-2        # net force (mg) and torque (mgD) per disk, max over disks
    rest_disp: float = 2e-3         # D, max displacement of any disk during the quiet window
    rest_window: float = 0.5        # tau the rest criterion must hold for (1.0 until issue 12)
    check_interval: int = 25        # steps between rest / stability checks
    max_steps: int = 2_000_000      # step limit -> status "step_limit"
    max_overlap: float = 0.05       # D; an overlap beyond this during the run -> "unstable"
    max_initial_overlap: float = 0.02   # D; larger overlaps in the start are refused (UserError)
    energy_tol: float = 0.05        # mgD per disk allowed above the start energy, else "unstable"
    skin: float = 0.15              # D, Verlet-list skin (list rebuilt after a move of skin/2)

    def __post_init__(self):
        _finite("dt", self.dt, positive=True)
        _finite("rest_ke", self.rest_ke, positive=True)
        _finite("rest_force", self.rest_force, positive=True)
        _finite("rest_disp", self.rest_disp, positive=True)
        _finite("rest_window", self.rest_window, nonnegative=True)
        _finite("check_interval", self.check_interval, positive=True, integer=True)
        _finite("max_steps", self.max_steps, positive=True, integer=True)
        _finite("max_overlap", self.max_overlap, positive=True)
        _finite("max_initial_overlap", self.max_initial_overlap, nonnegative=True)
        _finite("energy_tol", self.energy_tol, positive=True)
        _finite("skin", self.skin, positive=True)
        if self.max_overlap >= 0.5:
            raise UserError(f"max_overlap must be < 0.5 D, got {self.max_overlap!r}")
        if self.max_initial_overlap > self.max_overlap:
            raise UserError("max_initial_overlap must not exceed max_overlap")
        for f in fields(self):
            v = getattr(self, f.name)
            object.__setattr__(self, f.name, int(v) if f.name in ("check_interval", "max_steps") else float(v))

    @property
    def window_checks(self) -> int:
        """Number of consecutive quiet checks that make up ``rest_window``."""
        return max(1, int(math.ceil(self.rest_window / (self.dt * self.check_interval))))

    def as_attrs(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def check_time_step(contact: ContactModel, settle: SettleParams, name: str = "dt") -> None:
    """Refuse a time step at or above the integrator's stability limit (job files and `dem settle`)."""
    limit = contact.stability_limit(settle.max_overlap)
    if settle.dt >= limit:
        raise UserError(f"{name} = {settle.dt:g} tau exceeds the integrator's stability limit "
                        f"{limit:.3g} tau for kn = {contact.kn:g}, gamma_n = {contact.gamma_n:g}")
