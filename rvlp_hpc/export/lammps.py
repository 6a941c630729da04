"""A LAMMPS data file plus an input deck that re-runs the sedimentation with our contact model.

The physics lines are those of the validated peer (:func:`rvlp_hpc.dem.lammps_peer.model_commands`:
``pair gran/hooke/history ... limit_damping``, the floor by ``fix wall/gran granular``,
``nve/sphere disc``), so the deck integrates the same trajectory as ``rvlp dem settle`` until
round-off differences grow (tests/export/test_lammps_deck.py: 10^-8 over 0.5 tau).

The rest test of the deck is simpler than rvlp's (docs/export.md): every ``chunk`` steps it
checks the largest translational kinetic energy of any disk against ``rest_ke``; ``rest_window``
tau of quiet checks in a row stop the run, ``max_steps`` at the latest.  Run it in the directory
of the data file: ``lmp -in sed.in`` (or ``lammps.lammps().file("sed.in")``); every setting is
an ``index`` variable that ``-var name value`` overrides.
"""
from __future__ import annotations

import os

import numpy as np

from rvlp_hpc.dem.lammps_peer import HEADER_COMMANDS, model_commands
from rvlp_hpc.errors import UserError
from rvlp_hpc.export.sources import Configuration

TOP_MARGIN = 50.0     # D above the highest disk: y is a fixed boundary in LAMMPS


def deck_path(data_path: str) -> str:
    stem, _ = os.path.splitext(data_path)
    return stem + ".in"


def data_text(config: Configuration) -> str:
    """LAMMPS data file, atom_style sphere (id type diameter density x y z), velocities if known."""
    pos = config.positions
    top = float(pos[:, 1].max()) + TOP_MARGIN
    lines = [f"rvlp-hpc export: {config.kind}, {config.source} (units: D, m, g = 1, tau = sqrt(D/g))", "",
             f"{config.n} atoms", "1 atom types", "",
             f"0.0 {float(config.width)!r} xlo xhi", f"0.0 {top!r} ylo yhi", "-0.5 0.5 zlo zhi", "",
             "Atoms # sphere", ""]
    # density is irrelevant: the deck sets every mass to 1 (LAMMPS' 2D density convention aside)
    lines += [f"{k + 1} 1 1.0 1.0 {float(x)!r} {float(y)!r} 0.0" for k, (x, y) in enumerate(pos)]
    if config.velocities is not None:
        w = config.omegas if config.omegas is not None else [0.0] * config.n
        lines += ["", "Velocities", ""]
        lines += [f"{k + 1} {float(v[0])!r} {float(v[1])!r} 0.0 0.0 0.0 {float(w[k])!r}"
                  for k, v in enumerate(config.velocities)]
    return "\n".join(lines) + "\n"


def deck_text(config: Configuration, data_file: str) -> str:
    model, params = config.model, config.params
    if model.law != "hooke":
        raise UserError(f"the LAMMPS deck is written for the hooke law only (the source uses {model.law!r})")
    stem = os.path.splitext(os.path.basename(data_file))[0]
    physics = model_commands(model, skin=params.skin)
    out = [
        f"# rvlp-hpc export: re-run the sedimentation of {config.kind}",
        f"#   {config.source}, mu = {model.mu:g}, N = {config.n}, width = {config.width:g} D",
        "# with the rvlp DEM's contact model (Silbert 2001, docs/dem.md) and floor at y = 0.",
        "# Units D, m, g = 1, tau = sqrt(D/g).  Run in this directory: lmp -in " + os.path.basename(deck_path(data_file)),
        "# Stops when the largest kinetic energy of a disk stayed below rest_ke for rest_window tau",
        "# (checked every chunk steps; rvlp's rest test also exempts floor rattlers, docs/dem.md),",
        "# or after max_steps.  LAMMPS has no disk angles: they start from 0.",
        f"# Tangential history: pair gran/hooke/history projects it (rvlp's history = project); this"
        f" source's is {model.history!r}",
        "# (rotate keeps its length: O(turn^2) per step apart, docs/dem.md).",
        "",
        f"variable data_file index {os.path.basename(data_file)}",
        f"variable dt index {params.dt!r}",
        f"variable max_steps index {params.max_steps}",
        "variable chunk index 2500",
        f"variable rest_ke index {params.rest_ke!r}",
        f"variable rest_window index {params.rest_window!r}",
        "variable dump_every index 2500",
        f"variable dump_file index {stem}.dump",
        f"variable final_data index {stem}_final.data",
        "",
        *HEADER_COMMANDS,
        "read_data ${data_file}",
        *physics,
        "timestep ${dt}",
        "",
        "compute ke_disk all ke/atom",
        "compute ke_max all reduce max c_ke_disk",
        "variable phi equal count(all)*PI/4/(lx*2*xcm(all,y))",
        "thermo_style custom step time ke c_ke_max v_phi",
        "thermo_modify norm no",
        "thermo ${chunk}",
        "dump traj all custom ${dump_every} ${dump_file} id xu y vx vy omegaz",
        "dump_modify traj sort id format float %.17g",
        "",
        "variable quiet equal 0",
        "variable need equal ceil(${rest_window}/(${dt}*${chunk}))",
        "variable chunks equal ceil(${max_steps}/${chunk})",
        "variable k loop ${chunks}",
        "run 0 post no",
        "label sediment",
        "run ${chunk} pre no post no",
        'if "$(c_ke_max) < ${rest_ke}" then "variable quiet equal $(v_quiet+1)" else "variable quiet equal 0"',
        'if "${quiet} >= ${need}" then "jump SELF done"',
        "next k",
        "jump SELF sediment",
        "label done",
        'print "rvlp-export: stopped after $(step) steps (t = $(time) tau), max kinetic energy per disk $(c_ke_max) mgD, phi = $(v_phi)"',
        "write_data ${final_data}",
    ]
    return "\n".join(out) + "\n"


def lammps_texts(config: Configuration, path: str) -> dict:
    """{path: the data file, deck_path(path): the input deck}."""
    return {path: data_text(config), deck_path(path): deck_text(config, path)}


def read_dump(path, n: int) -> np.ndarray:
    """(frames, n, 5): x (unwrapped), y, vx, vy, omega_z of every frame of the deck's dump
    (``dump custom id xu y vx vy omegaz``, sorted by id)."""
    lines = open(path).read().splitlines()
    frames, k = [], 0
    while k < len(lines):
        if lines[k] != "ITEM: TIMESTEP" or int(lines[k + 3]) != n:
            raise UserError(f"{path}: not a dump of {n} atoms written by the exported deck (line {k + 1})")
        rows = np.array([[float(v) for v in line.split()] for line in lines[k + 9:k + 9 + n]])
        frames.append(rows[:, 1:])
        k += 9 + n
    return np.array(frames)


def run_deck(deck, **variables) -> dict:
    """Run an exported deck through the ``lammps`` module (in the current directory); ``variables``
    override its index variables.  Returns the final steps, phi and ke_max (largest kinetic
    energy of a disk, mgD)."""
    import mpi4py.MPI  # noqa: F401  (must precede lammps)
    import lammps
    args = ["-log", "none", "-screen", "none", "-nocite"]
    for k, v in variables.items():
        args += ["-var", k, str(v)]
    lmp = lammps.lammps(cmdargs=args)
    try:
        lmp.file(str(deck))
        return {"steps": int(lmp.get_thermo("step")), "phi": float(lmp.extract_variable("phi")),
                "ke_max": float(lmp.get_thermo("c_ke_max"))}
    finally:
        lmp.close()
