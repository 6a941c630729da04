"""`rvlp export`: extended XYZ read back by ASE exactly, the contact network, and refusals."""
import os

import numpy as np
import pytest

from rvlp_hpc.cli import main
from rvlp_hpc.dem import ContactModel, settle
from rvlp_hpc.dem.io import read_minima, read_starts
from rvlp_hpc.export import read_configuration
from rvlp_hpc.export.sources import geometric_contacts
from rvlp_hpc.growth.store import read_pack

ase_io = pytest.importorskip("ase.io")
pytestmark = pytest.mark.filterwarnings("ignore:MPI was initialized in ase.parallel:FutureWarning")

# (CLI selection, how to get the expected positions from the source files)
CASES = {
    "lattice start": (lambda s: [str(s["starts"]), "--index", "2"],
                      lambda s: read_starts(str(s["starts"]))[0][2]),
    "minimum.h5 row": (lambda s: [str(s["minimum"]), "--row", "1"],
                       lambda s: read_minima(str(s["minimum"]))["positions"][1]),
    "minimum.h5 start": (lambda s: [str(s["minimum"]), "--row", "1", "--start"],
                         lambda s: read_minima(str(s["minimum"]))["start_positions"][1]),
    "store minimum": (lambda s: [str(s["store"].parent), "--start-id", "1", "--mu", "1"],
                      lambda s: read_minima(str(s["minimum"]))["positions"][1]),
    "store start": (lambda s: [str(s["store"]), "--start-id", "2", "--start"],
                    lambda s: read_starts(str(s["starts"]))[0][2]),
    "grown pack": (lambda s: [str(s["pack"])], lambda s: read_pack(str(s["pack"]))[0].positions),
}


@pytest.mark.parametrize("case", list(CASES))
def test_extxyz_read_back_by_ase_is_exact(case, sources, tmp_path, capsys):
    select, expected = CASES[case]
    out = tmp_path / "c.xyz"
    assert main(["export", *select(sources), "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    atoms = ase_io.read(str(out), format="extxyz")
    want = expected(sources)
    assert np.array_equal(atoms.positions[:, :2], want)           # bit for bit (x already in [0, width))
    assert np.all(atoms.positions[:, 2] == 0.0)
    assert np.all(atoms.arrays["radius"] == 0.5)
    assert list(atoms.pbc) == [True, False, False]
    assert atoms.cell[0, 0] == 4.0 if case != "grown pack" else atoms.cell[0, 0] == 6.0
    assert atoms.info["floor_y"] == 0.0
    z = atoms.arrays["coordination"]
    c = np.loadtxt(out.with_suffix(".contacts.txt"), ndmin=2)
    assert atoms.info["n_contacts"] == c.shape[0]
    i, j = c[:, 0].astype(int), c[:, 1].astype(int)
    assert np.array_equal(z, np.bincount(i, minlength=len(atoms)) + np.bincount(j[j >= 0], minlength=len(atoms)))
    if "start" in case:
        assert np.all(atoms.arrays["velo"] == 0.0)                 # a start is at rest


def test_minimum_network_and_coordination_are_the_dems(sources, tmp_path):
    """The exported contacts of a minimum.h5 row are the DEM's, with forces, and the coordination
    is the contact_numbers of a fresh settle() of the same start."""
    out = tmp_path / "m.xyz"
    assert main(["export", str(sources["minimum"]), "--row", "0", "--out", str(out)]) == 0
    atoms = ase_io.read(str(out))
    data = read_minima(str(sources["minimum"]))
    ref = settle(data["start_positions"][0], ContactModel(mu=1.0))
    assert np.array_equal(atoms.positions[:, :2], ref.positions)
    assert np.array_equal(atoms.arrays["coordination"], ref.contact_numbers)
    assert np.array_equal(atoms.arrays["angle"], ref.angles)
    c = np.loadtxt(out.with_suffix(".contacts.txt"), ndmin=2)
    assert np.array_equal(c[:, 2], ref.contacts.fn) and np.array_equal(c[:, 3], ref.contacts.ft)
    assert np.sum(c[c[:, 1] < 0, 2]) + np.sum(c[c[:, 1] >= 0, 2] * 0) > 0


def test_geometric_contacts_of_a_minimum_are_its_dem_contacts(sources):
    """Without stored forces a network is found geometrically (overlap > 0): on a DEM minimum it is
    exactly the set of contacts the DEM reports (the DEM's own force loop, independent code)."""
    cfg = read_configuration(sources["minimum"], row=1)
    geo = geometric_contacts(cfg.positions, cfg.width, 0.0)
    dem = cfg.contacts
    key = lambda c: sorted(zip(c.i.tolist(), c.j.tolist()))
    assert key(geo) == key(dem) and len(dem) > 20
    og, od = np.lexsort((geo.j, geo.i)), np.lexsort((dem.j, dem.i))
    assert np.max(np.abs(geo.normal[og] - dem.normal[od])) < 1e-12      # and the DEM's normals


def _fails(argv, capsys, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rvlp: error:") and needle in err[0], err


def test_bad_inputs_are_refused_with_one_line_and_nothing_overwritten(sources, tmp_path, capsys):
    out = tmp_path / "x.xyz"
    s, m, st = str(sources["starts"]), str(sources["minimum"]), str(sources["store"])
    _fails(["export", m, "--row", "5", "--out", str(out)], capsys, "--row 5 out of range")
    _fails(["export", s, "--index", "20", "--out", str(out)], capsys, "--index 20 out of range")
    _fails(["export", st, "--start-id", "29", "--mu", "1", "--out", str(out)], capsys, "no start with start_id 29")
    _fails(["export", st, "--start-id", "5", "--mu", "1", "--out", str(out)], capsys, "has no result at mu = 1")
    _fails(["export", st, "--start-id", "1", "--mu", "0.3", "--out", str(out)], capsys, "no group /results/mu_0.3")
    _fails(["export", str(sources["pack"]), "--mu", "2", "--out", str(out)], capsys, "no /relaxed/mu_2.0")
    _fails(["export", s, "--row", "0", "--out", str(out)], capsys, "--row does not apply to a starts file")
    _fails(["export", str(tmp_path / "none.h5"), "--out", str(out)], capsys, "does not exist")
    _fails(["export", s, "--out", str(tmp_path / "x.pdb")], capsys, "unknown extension")
    _fails(["export", s, "--out", str(tmp_path / "no" / "x.xyz")], capsys, "does not exist")
    assert not os.listdir(tmp_path)                                  # nothing written by any of them
    # an existing companion file is refused before the main file is written
    (tmp_path / "x.contacts.txt").write_text("keep")
    _fails(["export", s, "--out", str(out)], capsys, "refusing to overwrite")
    assert not out.exists() and (tmp_path / "x.contacts.txt").read_text() == "keep"
    assert main(["export", s, "--out", str(out), "--force"]) == 0
    assert (tmp_path / "x.contacts.txt").read_text().startswith("# rvlp-hpc contact network")
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(open(st, "rb").read()[:4000])
    _fails(["export", str(trunc), "--start-id", "0", "--start", "--out", str(tmp_path / "t.xyz")], capsys, "trunc.h5")
