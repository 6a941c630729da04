"""The exported LAMMPS data file + deck re-run `rvlp dem settle`'s sedimentation: run through the
`lammps` module (PyPI lammps[mpi]; skipped when absent), the deck's dump matches the rvlp
trajectory of the same start to 1e-8 over 0.5 tau (a touching pile) and through the first impacts of a
lattice start; afterwards chaos amplifies round-off (tests/dem/test_lammps.py, docs/export.md)."""
import h5py
import numpy as np
import pytest

from rvlp_hpc.cli import main
from rvlp_hpc.dem import ContactModel, SettleParams, trajectory
from rvlp_hpc.dem import lammps_peer
from rvlp_hpc.dem.io import read_minima
from rvlp_hpc.dem.starts import deposition_starts

pytestmark = pytest.mark.skipif(not lammps_peer.available(), reason="lammps (PyPI lammps[mpi]) not installed")


def read_dump(path, n):
    """(frames, n, 5) of x (unwrapped), y, vx, vy, omega_z from a `dump custom id xu y vx vy omegaz`."""
    lines = open(path).read().splitlines()
    frames, k = [], 0
    while k < len(lines):
        assert lines[k] == "ITEM: TIMESTEP"
        assert lines[k + 3] == str(n)
        rows = np.array([[float(v) for v in line.split()] for line in lines[k + 9:k + 9 + n]])
        assert np.array_equal(rows[:, 0], np.arange(1, n + 1))
        frames.append(rows[:, 1:])
        k += 9 + n
    return np.array(frames)


def run_deck(deck, **variables):
    import mpi4py.MPI  # noqa: F401
    import lammps
    args = ["-log", "none", "-screen", "none", "-nocite"]
    for k, v in variables.items():
        args += ["-var", k, str(v)]
    lmp = lammps.lammps(cmdargs=args)
    try:
        lmp.file(str(deck))
        return int(lmp.get_thermo("step")), float(lmp.extract_variable("phi"))
    finally:
        lmp.close()


def deck_against_rvlp(tmp_path, monkeypatch, export_argv, start, mu, steps, every=250):
    """Max |deck - rvlp trajectory| over x, y, vx, vy, omega and the rvlp record."""
    assert main(["export", *export_argv, "--out", str(tmp_path / "sed.data")]) == 0
    monkeypatch.chdir(tmp_path)                     # the deck names its files relative to its directory
    done, _ = run_deck("sed.in", max_steps=steps, chunk=1000, dump_every=every)
    assert done == steps
    n = start.shape[0]
    lmp = read_dump(tmp_path / "sed.dump", n)      # frame 0 is the start
    status, ref = trajectory(start, ContactModel(mu=mu), steps, every=every, width=4.0, params=SettleParams())
    assert status != "unstable" and lmp.shape[0] == ref.shape[0] + 1
    assert np.array_equal(lmp[0, :, :2], start)
    return float(np.max(np.abs(lmp[1:] - ref[..., :5]))), ref


@pytest.mark.parametrize("mu", [0.5, 2.0])
def test_deck_reruns_a_touching_pile_to_1e8_over_half_a_tau(tmp_path, monkeypatch, mu):
    """A deposition pile (every disk in contact from the first step), exported from a starts file:
    the deck and `rvlp dem settle`'s integrator agree to 1e-8 over 0.5 tau."""
    start = deposition_starts(1, 20, seed=3)[0]
    with h5py.File(tmp_path / "starts.h5", "w") as f:
        f["starts/positions"] = start[None]
        f.create_group("lattice").attrs.update({"n": 20, "width": 4})
    dev, ref = deck_against_rvlp(tmp_path, monkeypatch, [str(tmp_path / "starts.h5"), "--mu", str(mu)],
                                 start, mu, 5000)
    assert np.max(np.abs(ref[-1, :, :2] - ref[0, :, :2])) > 0.01      # the pile moved
    assert dev < 1e-8, dev


def test_deck_reruns_a_lattice_start_through_its_first_impacts(sources, tmp_path, monkeypatch):
    """The start of a `rvlp dem settle` run (minimum.h5 --start): 0.63 tau of free fall, then the
    bottom rows hit the floor; through 0.9 tau the deck matches to 1e-8 (afterwards the impact
    cascade amplifies round-off ~x10 per 0.04 tau, docs/export.md)."""
    m = read_minima(str(sources["minimum"]))
    start = m["start_positions"][0]
    dev, ref = deck_against_rvlp(tmp_path, monkeypatch, [str(sources["minimum"]), "--row", "0", "--start"],
                                 start, float(m["attrs"]["mu"]), 9000)
    free_fall_vy = -0.025 * np.arange(1, ref.shape[0] + 1)
    assert np.max(np.abs(ref[:, :, 3] - free_fall_vy[:, None])) > 0.5     # disks did hit the floor
    assert dev < 1e-8, dev


def test_deck_stops_at_rest_near_the_rvlp_minimum(sources, tmp_path, monkeypatch):
    """Run to rest (the deck's own rest test): the final phi is the rvlp minimum's when chaos has not
    separated the runs -- this start (two-row lattice start, mu = 1) settles the same way."""
    data = tmp_path / "sed.data"
    assert main(["export", str(sources["minimum"]), "--row", "0", "--start", "--out", str(data)]) == 0
    monkeypatch.chdir(tmp_path)
    steps, phi = run_deck("sed.in", dump_every=100000)
    m = read_minima(str(sources["minimum"]))
    assert steps < 2_000_000
    assert abs(phi - m["phi"][0]) < 1e-3, (phi, m["phi"][0])
    final = open(tmp_path / "sed_final.data").read()
    assert f"{n_atoms(final)} atoms" in final


def n_atoms(text):
    return int(text.splitlines()[2].split()[0])
