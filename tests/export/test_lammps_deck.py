"""The exported LAMMPS data file + deck re-run `rvlp dem settle`'s sedimentation: run through the
`lammps` module (PyPI lammps[mpi]; skipped when absent), the deck's dump matches the rvlp
trajectory of the same start to 1e-8 over 0.5 tau, for a lattice start and for a touching pile;
afterwards chaos amplifies round-off (tests/dem/test_lammps.py, docs/benchmarks.md#export)."""
import h5py
import numpy as np
import pytest

from rvlp_hpc.cli import main
from rvlp_hpc.dem import ContactModel, SettleParams, trajectory
from rvlp_hpc.dem import lammps_peer
from rvlp_hpc.dem.io import read_minima
from rvlp_hpc.dem.starts import deposition_starts
from rvlp_hpc.export.lammps import read_dump, run_deck

DT = 1e-4            # tau: 5000 steps = 0.5 tau

pytestmark = pytest.mark.skipif(not lammps_peer.available(), reason="lammps (PyPI lammps[mpi]) not installed")


def deck_against_rvlp(tmp_path, monkeypatch, export_argv, start, mu, steps, every=250):
    """Max |deck - rvlp trajectory| over x, y, vx, vy, omega and the rvlp record."""
    assert main(["export", *export_argv, "--out", str(tmp_path / "sed.data")]) == 0
    monkeypatch.chdir(tmp_path)                     # the deck names its files relative to its directory
    # 0.5 tau at dt = 1e-4 on both sides (the window the 1e-8 claim is about; the deck's -var dt
    # overrides the exported default, as any of its settings can be)
    assert run_deck("sed.in", max_steps=steps, chunk=1000, dump_every=every, dt=DT)["steps"] == steps
    n = start.shape[0]
    lmp = read_dump(tmp_path / "sed.dump", n)      # frame 0 is the start
    # the deck's pair gran/hooke/history is the peer of the projected history (lammps_peer.py)
    status, ref = trajectory(start, ContactModel(mu=mu, history="project"), steps, every=every, width=4.0,
                             params=SettleParams(dt=DT))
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


def test_deck_reruns_a_lattice_start_to_1e8_over_half_a_tau(sources, tmp_path, monkeypatch):
    """The start of a `rvlp dem settle` run (minimum.h5 --row 0 --start, lattice start 0 of seed 7):
    disks of the upper rows fall onto the floor row within 0.5 tau; the deck matches to 1e-8 (the
    impact cascade after ~0.7 tau amplifies round-off ~x10 per 0.04 tau: docs/benchmarks.md#export)."""
    m = read_minima(str(sources["minimum"]))
    start = m["start_positions"][0]
    dev, ref = deck_against_rvlp(tmp_path, monkeypatch, [str(sources["minimum"]), "--row", "0", "--start"],
                                 start, float(m["attrs"]["mu"]), 5000)
    free_fall_vy = -0.025 * np.arange(1, ref.shape[0] + 1)
    assert np.max(np.abs(ref[:, :, 3] - free_fall_vy[:, None])) > 0.3     # disks did collide
    assert dev < 1e-8, dev


def test_deck_runs_to_rest_and_writes_the_final_state(sources, tmp_path, monkeypatch):
    """Run to rest with the deck's own rest test: it stops well before max_steps with every disk's
    kinetic energy below rest_ke, in a mechanically plausible pack, and writes the final data file.
    (phi_f itself is not compared: chaos sends half of the starts elsewhere, docs/dem.md.)"""
    assert main(["export", str(sources["minimum"]), "--row", "1", "--start", "--out", str(tmp_path / "sed.data")]) == 0
    monkeypatch.chdir(tmp_path)
    end = run_deck("sed.in", dump_every=100000)
    assert end["steps"] < 1_000_000 and end["ke_max"] < 1e-5
    assert 0.6 < end["phi"] < 0.91
    final = (tmp_path / "sed_final.data").read_text().splitlines()
    assert "20 atoms" in final[2]
