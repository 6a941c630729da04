"""`rvlp lattice` end to end: JSON output, the starts file layout, figures, bad input."""
import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from rvlp_hpc.cli import main
from rvlp_hpc.lattice import LatticeModel, Sampler, count
from rvlp_hpc.lattice.brute import brute_histogram


def run(capsys, *argv):
    code = main(["lattice", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_count_json_matches_brute_force(capsys):
    code, out, _ = run(capsys, "count", "--n", "4", "--resolution", "5", "--tau", "0.7", "--json")
    assert code == 0
    d = json.loads(out)
    assert {"n", "resolution", "tau", "total", "histogram", "seconds"} <= set(d)
    b = brute_histogram(LatticeModel(n=4))
    assert d["total"] == sum(b.values()) and isinstance(d["total"], int)
    assert {h["height_sum"]: h["count"] for h in d["histogram"]} == b
    m = LatticeModel(n=4)
    assert all(abs(h["phi"] - m.phi(h["height_sum"])) < 1e-12 for h in d["histogram"])


def test_count_human_summary(capsys):
    code, out, _ = run(capsys, "count", "--n", "20")
    assert code == 0 and "944783200" in out


def test_sample_writes_the_store_layout(tmp_path, capsys):
    path = tmp_path / "starts.h5"
    code, out, _ = run(capsys, "sample", "--n", "20", "--count", "300", "--seed", "7",
                       "--phi-min", "0.55", "--phi-max", "0.62", "--out", str(path))
    assert code == 0
    m = LatticeModel(n=20)
    s = Sampler(m)
    with h5py.File(path) as f:
        assert f.attrs["format_version"] == 1
        lat = f["lattice"]
        assert int(lat.attrs["total"]) == s.total and lat.attrs["n"] == 20
        h = count(m)
        np.testing.assert_array_equal(lat["height_sum"][()], h.height_sum)
        assert [int(x) for x in lat["count_exact"].asstr()[()]] == h.count
        st = f["starts"]
        pos = st["positions"][()]
        assert pos.shape == (300, 20, 2)
        ranks = [int(x) for x in st["lattice_rank"].asstr()[()]]
        assert len(set(ranks)) == 300
        phi = st["phi_lattice"][()]
        assert (phi >= 0.55).all() and (phi <= 0.62).all()
        np.testing.assert_array_equal(st["start_id"][()], np.arange(300))
        for q in (0, 150, 299):
            assert np.allclose(pos[q], m.positions(s.unrank(ranks[q])))
            assert st["height_sum"][q] == s.unrank(ranks[q])[:, 1].sum()
        d = f["design"]
        pop = sum(c for hs, c in h.as_dict().items() if 0.55 <= m.phi(hs) <= 0.62)
        assert int(d["population_exact"].asstr()[0]) == pop and d["n_starts"][0] == 300
    # an existing file is never overwritten
    before = path.read_bytes()
    code, _, err = run(capsys, "sample", "--n", "20", "--count", "3", "--out", str(path))
    assert code == 2 and "exists" in err and path.read_bytes() == before


def test_show_and_plot_write_pngs(tmp_path, capsys):
    a, b, c = tmp_path / "show.png", tmp_path / "omega.png", tmp_path / "tot.png"
    assert run(capsys, "show", "--n", "12", "--rank", "12345", "--out", str(a))[0] == 0
    assert run(capsys, "plot", "--n", "10", "--out-omega", str(b), "--out-totals", str(c))[0] == 0
    for p in (a, b, c):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv,word", [
    (["count", "--n", "0"], "n (number of disks)"),
    (["count", "--n", "-4"], "n (number of disks)"),
    (["count", "--resolution", "1"], "resolution"),
    (["count", "--tau", "1.0"], "tau"),
    (["count", "--tau", "-0.5"], "tau"),
    (["sample", "--n", "5", "--count", "10", "--phi-min", "0.6", "--phi-max", "0.5",
      "--out", "X"], "empty phi window"),
    (["sample", "--n", "5", "--count", "10", "--phi-min", "0.9", "--out", "X"], "no stable"),
    (["sample", "--n", "2", "--count", "441", "--out", "X"], "exceeds"),
    (["sample", "--n", "2", "--count", "0", "--out", "X"], "--count"),
    (["show", "--n", "3", "--rank", "1660", "--out", "P"], "outside"),
    (["show", "--n", "3", "--rank", "abc", "--out", "P"], "integer"),
])
def test_bad_input_is_one_line_exit_2(argv, word, tmp_path, capsys):
    argv = [str(tmp_path / "o.h5") if a == "X" else str(tmp_path / "o.png") if a == "P" else a
            for a in argv]
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert word in err and err.count("\n") == 1 and "Traceback" not in err
    assert not os.path.exists(tmp_path / "o.h5") and not os.path.exists(tmp_path / "o.png")


def test_console_script_bad_flag_no_traceback():
    exe = os.path.join(os.path.dirname(sys.executable), "rvlp")
    p = subprocess.run([exe, "lattice", "count", "--n", "abc"], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and p.stderr.count("\n") == 1
    p = subprocess.run([exe, "lattice", "count", "--n", "0"], capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.strip() == \
        "rvlp: error: lattice: n (number of disks) must be positive, got 0"


def test_show_rejects_foreign_or_truncated_files(tmp_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not an hdf5 file at all")
    code, _, err = run(capsys, "show", "--in", str(bad), "--out", str(tmp_path / "x.png"))
    assert code == 2 and "cannot read starts file" in err and err.count("\n") == 1
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_group("results")
    code, _, err = run(capsys, "show", "--in", str(other), "--out", str(tmp_path / "x.png"))
    assert code == 2 and "no /lattice and /starts" in err
    good = tmp_path / "good.h5"
    assert run(capsys, "sample", "--n", "6", "--count", "5", "--out", str(good))[0] == 0
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    code, _, err = run(capsys, "show", "--in", str(trunc), "--out", str(tmp_path / "x.png"))
    assert code == 2 and err.count("\n") == 1
