"""The same scenes in LAMMPS (PyPI ``lammps[mpi]``), for validation and the side-by-side benchmark.

Physics matched exactly to :mod:`rvlp_hpc.dem.kernels`:
``pair_style gran/hooke/history kn kt gamma_n gamma_t mu 1 limit_damping`` (m_eff-scaled damping,
normal force clipped at zero), ``fix nve/sphere disc`` (I = m r^2 / 2 = m D^2 / 8), ``fix enforce2d``,
``fix gravity``, the floor by ``fix wall/gran granular hooke kn gamma_n tangential linear_history kt
gamma_t/gamma_n mu damping mass_velocity limit_damping yplane 0 NULL`` (the ``wall/gran
hooke/history`` style has a tangential-cap bug).  The match is term by term for ``history =
"project"``; rvlp's default ``"rotate"`` keeps the history's length where gran/hooke/history
projects it, which differs by O(turn^2) per step (2e-10 D over the oblique collision of
tests/dem/test_lammps.py).  LAMMPS' ``pair_style granular ... linear_history`` rotates the history
too, but puts the torque at D/2 - delta/2 from the centre (differs by ~5e-4 in the same collision),
so gran/hooke/history is the nearer peer of both sub-models and the one used here (``pair =
"granular"`` gives the granular style with the floor's sub-models, for the side-by-side timing).  Masses are set to 1 explicitly with ``set mass``
(so LAMMPS' 2D density convention does not matter).  ``mpi4py.MPI`` is imported before ``lammps``.
"""
from __future__ import annotations

import time

import numpy as np

from rvlp_hpc.dem.model import ContactModel, SettleParams
from rvlp_hpc.storeformat import phi_h2y


def available() -> bool:
    try:
        import mpi4py.MPI  # noqa: F401
        import lammps  # noqa: F401
    except Exception:       # ImportError, or a broken MPI runtime
        return False
    return True


# Before the box exists (the export deck in rvlp_hpc/export/lammps.py shares these lines).
HEADER_COMMANDS = ["units lj", "dimension 2", "atom_style sphere", "boundary p f p",
                   "atom_modify map array sort 0 0", "comm_modify vel yes"]


PAIR_STYLES = ("gran/hooke/history", "granular")


def model_commands(model: ContactModel, *, skin: float, pair: str = "gran/hooke/history") -> list[str]:
    """The contact model, floor, gravity and integrator of :mod:`rvlp_hpc.dem.kernels` as LAMMPS
    commands, for a box whose atoms already exist (unit diameter and mass).  ``pair``: the disk-disk
    style, ``gran/hooke/history`` (the validated peer) or ``granular`` with the floor's sub-models
    (rotating history; its pair torque lever is D/2 - delta/2, see the module docstring)."""
    if model.law != "hooke":
        raise ValueError("the LAMMPS peer is set up for the hooke law only")
    if pair not in PAIR_STYLES:
        raise ValueError(f"pair must be one of {', '.join(PAIR_STYLES)}, got {pair!r}")
    kn, kt, gn, gt, mu = model.kn, model.kt, model.gamma_n, model.gamma_t, model.mu
    granular = (f"hooke {kn!r} {gn!r} tangential linear_history {kt!r} {(gt / gn if gn > 0 else 0.0)!r} "
                f"{mu!r} damping mass_velocity limit_damping")
    pair_lines = ([f"pair_style gran/hooke/history {kn!r} {kt!r} {gn!r} {gt!r} {mu!r} 1 limit_damping",
                   "pair_coeff * *"] if pair == "gran/hooke/history" else
                  ["pair_style granular", f"pair_coeff * * {granular}"])
    return [
        "set atom * diameter 1.0", "set atom * mass 1.0", *pair_lines,
        f"neighbor {skin!r} bin", "neigh_modify delay 0 every 1 check yes",
        "fix integ all nve/sphere disc", "fix twod all enforce2d",
        "fix grav all gravity 1.0 vector 0 -1 0",
        f"fix floor all wall/gran granular {granular} yplane 0.0 NULL",
    ]


class LammpsScene:
    """N disks in a periodic-x box of ``width`` with a floor, in one LAMMPS instance."""

    def __init__(self, positions, model: ContactModel, *, width=4.0, dt=1e-4, skin=0.15,
                 velocities=None, omegas=None, height=None, pair="gran/hooke/history"):
        import mpi4py.MPI  # noqa: F401  (must precede lammps)
        import lammps

        pos = np.asarray(positions, float)
        n = pos.shape[0]
        self.n = n
        self.lmp = lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        top = float(pos[:, 1].max() + 50.0) if height is None else float(height)
        width = float(width)
        cmds = HEADER_COMMANDS + [
            f"region box block 0 {width!r} 0 {top!r} -0.5 0.5", "create_box 1 box",
        ]
        for x, y in pos:
            cmds.append(f"create_atoms 1 single {float(x % width)!r} {float(y)!r} 0.0")
        cmds += model_commands(model, skin=skin, pair=pair) + [f"timestep {dt!r}", "thermo 0"]
        for c in cmds:
            lmp.command(c)
        if velocities is not None or omegas is not None:
            v = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float)
            w = np.zeros(n) if omegas is None else np.asarray(omegas, float)
            for i in range(n):
                lmp.command(f"set atom {i + 1} vx {float(v[i, 0])!r} vy {float(v[i, 1])!r} omega 0.0 0.0 {float(w[i])!r}")
        self.width = width
        self.dt = dt
        self.steps = 0

    def state(self) -> np.ndarray:
        """(n, 6): x (unwrapped with image flags), y, vx, vy, omega_z, nan (LAMMPS has no angle)."""
        lmp = self.lmp
        n = lmp.extract_global("nlocal")
        if n != self.n:
            raise RuntimeError(f"LAMMPS lost atoms: {n} of {self.n} left")
        ids = np.array(lmp.numpy.extract_atom("id")).reshape(-1)[:n]
        order = np.argsort(ids)
        x = np.array(lmp.numpy.extract_atom("x"))[:n][order]
        v = np.array(lmp.numpy.extract_atom("v"))[:n][order]
        w = np.array(lmp.numpy.extract_atom("omega"))[:n][order]
        img = np.array(lmp.numpy.extract_atom("image")).reshape(-1)[:n][order]
        ix = (img & 1023) - 512          # LAMMPS IMGMASK/IMGMAX for 32-bit imageint
        out = np.empty((self.n, 6))
        out[:, 0] = x[:, 0] + ix * self.width
        out[:, 1] = x[:, 1]
        out[:, 2] = v[:, 0]
        out[:, 3] = v[:, 1]
        out[:, 4] = w[:, 2]
        out[:, 5] = np.nan
        return out

    def run(self, steps: int) -> None:
        first = self.steps == 0
        self.lmp.command(f"run {int(steps)} pre {'yes' if first else 'no'} post no")
        self.steps += int(steps)

    def trajectory(self, steps: int, every: int = 1) -> np.ndarray:
        rec = np.empty((steps // every, self.n, 6))
        for k in range(rec.shape[0]):
            self.run(every)
            rec[k] = self.state()
        return rec

    def close(self):
        self.lmp.close()


def lammps_trajectory(positions, model, steps, *, every=1, width=4.0, params=SettleParams(),
                      velocities=None, omegas=None, pair="gran/hooke/history"):
    scene = LammpsScene(positions, model, width=width, dt=params.dt, skin=params.skin,
                        velocities=velocities, omegas=omegas, pair=pair)
    try:
        return scene.trajectory(steps, every)
    finally:
        scene.close()


def lammps_settle(positions, model, *, width=4.0, params=SettleParams(), chunk=2500, max_steps=2_000_000):
    """Sediment in LAMMPS until the largest per-disk kinetic energy stays below ``params.rest_ke``
    for ``params.rest_window`` (checked every ``chunk`` steps; floor rattlers exempt from the rolling
    part as in rvlp). Returns (positions (n, 2) wrapped, phi, steps, wall seconds)."""
    scene = LammpsScene(positions, model, width=width, dt=params.dt, skin=params.skin)
    t0 = time.perf_counter()
    quiet = 0.0
    need = params.rest_window
    try:
        while scene.steps < max_steps:
            scene.run(chunk)
            s = scene.state()
            ke = 0.5 * (s[:, 2] ** 2 + s[:, 3] ** 2) + s[:, 4] ** 2 / 16
            on_floor_only = s[:, 1] < 0.5
            if on_floor_only.any():
                dx = s[:, None, 0] - s[None, :, 0]
                dx -= width * np.round(dx / width)
                r2 = dx ** 2 + (s[:, None, 1] - s[None, :, 1]) ** 2
                np.fill_diagonal(r2, 4.0)
                on_floor_only &= ~(r2 < 1.0).any(1)
                ke = np.where(on_floor_only, 0.5 * s[:, 3] ** 2, ke)
            quiet = quiet + chunk * params.dt if ke.max() < params.rest_ke else 0.0
            if quiet >= need:
                break
        wall = time.perf_counter() - t0
        pos = s[:, :2].copy()
        pos[:, 0] %= width
        return pos, phi_h2y(pos, width), scene.steps, wall
    finally:
        scene.close()


def lammps_throughput(positions, model, steps, *, width=4.0, dt=1e-4, skin=0.15) -> float:
    """Particle-steps per second of a plain ``run steps`` (setup excluded)."""
    scene = LammpsScene(positions, model, width=width, dt=dt, skin=skin)
    try:
        scene.run(1)
        t0 = time.perf_counter()
        scene.lmp.command(f"run {int(steps)} pre no post no")
        return scene.n * steps / (time.perf_counter() - t0)
    finally:
        scene.close()
