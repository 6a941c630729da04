"""`rvlp dem settle` / `rvlp dem show`: results, files, and one-line errors for bad input."""
import h5py
import numpy as np
import pytest

from rvlp_hpc.cli import main
from rvlp_hpc.dem import ContactModel, settle
from rvlp_hpc.dem.io import read_minima
from rvlp_hpc.dem.starts import deposition_starts

STARTS = deposition_starts(3, 20, seed=8)


@pytest.fixture
def starts_file(tmp_path):
    p = tmp_path / "starts.h5"
    with h5py.File(p, "w") as f:
        f["starts/positions"] = STARTS
        f["starts/start_id"] = np.arange(3)
        f.create_group("lattice").attrs.update({"n": 20, "width": 4})
    return p


def test_settle_range_writes_minimum_file_matching_the_library(starts_file, tmp_path, capsys):
    out = tmp_path / "minimum.h5"
    assert main(["dem", "settle", "--in", str(starts_file), "--index", "1:3", "--mu", "1.0",
                 "--out", str(out)]) == 0
    d = read_minima(str(out))
    assert list(d["start_id"]) == [1, 2]
    ref = settle(STARTS[2], ContactModel(mu=1.0))
    assert d["phi"][1] == ref.phi and d["steps"][1] == ref.steps
    assert np.array_equal(d["positions"][1], ref.positions)
    a, b = d["contact_offset"][1], d["contact_offset"][2]
    assert np.array_equal(d["contact_fn"][a:b], ref.contacts.fn)
    assert d["attrs"]["mu"] == 1.0 and d["attrs"]["kn"] == 2e5 and d["attrs"]["width"] == 4.0
    assert "ETA" in capsys.readouterr().out
    png = tmp_path / "m.png"
    assert main(["dem", "show", str(out), "--row", "1", "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000


def run_err(args, capsys):
    code = main(args)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("rvlp") and "\n" not in err and "Traceback" not in err
    return err


def test_bad_inputs_give_one_line_errors(starts_file, tmp_path, capsys):
    out = str(tmp_path / "m.h5")
    base = ["dem", "settle", "--in", str(starts_file), "--out", out]
    assert "does not exist" in run_err(["dem", "settle", "--in", str(tmp_path / "no.h5"), "--out", out], capsys)
    assert "mu" in run_err(base + ["--mu", "-0.5"], capsys)
    assert "kn" in run_err(base + ["--kn", "-1"], capsys)
    assert "out of range" in run_err(base + ["--index", "7"], capsys)
    assert "--index" in run_err(base + ["--index", "a"], capsys)
    bad = tmp_path / "bad.h5"
    with h5py.File(bad, "w") as f:
        f["starts/positions"] = np.zeros((2, 20, 3))
    assert "shape" in run_err(["dem", "settle", "--in", str(bad), "--out", out], capsys)
    mismatch = tmp_path / "mismatch.h5"
    with h5py.File(mismatch, "w") as f:
        f["starts/positions"] = STARTS
        f.create_group("lattice").attrs["n"] = 19
    assert "n = 19" in run_err(["dem", "settle", "--in", str(mismatch), "--out", out], capsys)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    assert "HDF5" in run_err(["dem", "settle", "--in", str(junk), "--out", out], capsys)
    assert "not an rvlp-dem-minimum" in run_err(["dem", "show", str(starts_file)], capsys)


def test_existing_output_is_never_overwritten(starts_file, tmp_path, capsys):
    out = tmp_path / "keep.h5"
    out.write_bytes(b"precious")
    assert "refusing to overwrite" in run_err(["dem", "settle", "--in", str(starts_file), "--out", str(out)], capsys)
    assert out.read_bytes() == b"precious"


def test_truncated_minimum_file_is_reported(starts_file, tmp_path, capsys):
    out = tmp_path / "m.h5"
    assert main(["dem", "settle", "--in", str(starts_file), "--out", str(out), "--mu", "0.0"]) == 0
    data = out.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    err = run_err(["dem", "show", str(cut)], capsys)
    assert "cut.h5" in err
