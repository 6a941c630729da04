"""`rvlp grow` end to end, and bad input -> one line, exit 2, nothing overwritten."""
import subprocess
import sys

import h5py
import numpy as np
import pytest

from rvlp_hpc.cli import main


def run(*args):
    return subprocess.run([sys.executable, "-m", "rvlp_hpc.cli", *args], capture_output=True, text=True)


def test_grow_writes_pack_and_png(tmp_path, capsys):
    out = tmp_path / "pack.h5"
    assert main(["grow", "--n", "400", "--width", "10", "--seed", "3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "phi = " in text and (tmp_path / "pack.png").stat().st_size > 10_000
    with h5py.File(out) as f:
        assert f.attrs["format"] == "rvlp-pack"
        pos = f["grown/positions"][...]
        assert pos.shape == (400, 2)
        lo, hi, phi = (f["grown"].attrs[k] for k in ("band_lo", "band_hi", "phi_band"))
    from rvlp_hpc.growth import band_phi
    assert band_phi(pos, 10.0, lo, hi) == pytest.approx(phi)
    # same seed, same pack
    out2 = tmp_path / "again.h5"
    assert main(["grow", "--n", "400", "--width", "10", "--seed", "3", "--out", str(out2), "--no-plot"]) == 0
    with h5py.File(out2) as f:
        assert np.array_equal(f["grown/positions"][...], pos)


def test_relax_small_pack(tmp_path, capsys):
    out = tmp_path / "p.h5"
    assert main(["grow", "--n", "60", "--width", "6", "--seed", "2", "--floor-margin", "1",
                 "--top-margin", "1", "--out", str(out), "--no-plot"]) == 0
    rc = main(["grow", "--relax", str(out), "--mu", "2", "--max-steps", "300000"])
    text = capsys.readouterr().out
    assert "mu_min = " in text and "delta phi" in text
    with h5py.File(out) as f:
        g = f["relaxed/mu_2.0"]
        assert g["positions"].shape == (60, 2)
        status = g.attrs["status"]
        mu_min = g.attrs["mu_min"]
        fn, ft = g["contacts_fn"][...], g["contacts_ft"][...]
    assert rc == (0 if status == "settled" else 1)
    ok = fn > 0
    assert mu_min == pytest.approx(np.max(np.abs(ft[ok]) / fn[ok]))
    assert mu_min <= 2.0 + 1e-9
    assert (tmp_path / "p_relaxed_mu_2.png").exists()
    # relaxing again at the same mu refuses to overwrite the stored result, before running the DEM
    r = run("grow", "--relax", str(out), "--mu", "2", "--no-plot")
    assert r.returncode == 2 and "refusing to overwrite" in r.stderr and "relaxing" not in r.stderr


@pytest.mark.parametrize("args, msg", [
    (["--n", "0", "--out", "X"], "n must be a positive"),
    (["--n", "-3", "--out", "X"], "n must be a positive"),
    (["--n", "100", "--width", "1.5", "--out", "X"], "width must be >= 2"),
    (["--n", "30", "--width", "10", "--out", "X"], "impossible measuring band"),
    (["--n", "500", "--width", "10", "--top-margin", "-1", "--out", "X"], "top_margin"),
    (["--n", "100", "--p-bridge", "2", "--out", "X"], "p_bridge"),
    (["--n", "100"], "--out is required"),
    (["--n", "100", "--check-moves", "--out", "X"], "finite admissible_mu"),
    (["--n", "100", "--check-moves", "--admissible-mu", "1", "--move-tries", "0", "--out", "X"], "move_tries"),
    # every position at mu_g = 0.02 fails its check once a bridge stands: the growth jams, nothing is written
    (["--n", "400", "--width", "10", "--check-moves", "--admissible-mu", "0.02", "--p-bridge", "1", "--out", "X"],
     "jammed"),
    (["--relax", "MISSING.h5", "--mu", "2"], "MISSING.h5 does not exist"),
    (["--relax", "NOTPACK", "--mu", "2"], "cannot read the pack file"),
    (["--relax", "NOTPACK", "--mu", "-1"], "--mu must be"),
    (["--relax", "NOTPACK"], "needs --mu"),
])
def test_bad_input_one_line_exit_2(tmp_path, args, msg):
    (tmp_path / "NOTPACK").write_text("not hdf5")
    args = [str(tmp_path / a) if a in ("X", "MISSING.h5", "NOTPACK") else a for a in args]
    r = run("grow", *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and msg in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "X").exists()


def test_existing_output_is_not_overwritten(tmp_path):
    out = tmp_path / "keep.h5"
    out.write_bytes(b"precious")
    r = run("grow", "--n", "200", "--width", "10", "--out", str(out))
    assert r.returncode == 2 and "refusing to overwrite" in r.stderr
    assert out.read_bytes() == b"precious"


def test_foreign_hdf5_is_refused(tmp_path):
    p = tmp_path / "other.h5"
    with h5py.File(p, "w") as f:
        f.attrs["format"] = "rvlp-store"
    r = run("grow", "--relax", str(p), "--mu", "2")
    assert r.returncode == 2 and "not an rvlp pack file" in r.stderr


def test_checked_grow_reports_the_front_repair(tmp_path, capsys):
    # test_checked.REPAIR_CASE through the command line: its front is repaired, nothing pruned
    out = tmp_path / "pack.h5"
    assert main(["grow", "--n", "800", "--width", "30", "--seed", "7", "--p-bridge", "0.47", "--admissible-mu", "1",
                 "--check-moves", "--check-radius", "2", "--out", str(out), "--no-plot"]) == 0
    text = capsys.readouterr().out
    assert "front repair: " in text and "front repair: 0 disks" not in text
    assert "after removing 0 disks" in text and "800 disks left" in text
    with h5py.File(out) as f:
        assert f["grown"].attrs["stat_front_disks_taken_back"] > 0 and f.attrs["param_repair_front"]
    from rvlp_hpc.growth.store import read_pack
    pk = read_pack(out)
    pk = pk[0] if isinstance(pk, tuple) else pk
    assert pk.params.repair_front and pk.params.check_radius == 2.0
    # a pack file written before the front repair existed reads as grown without it
    with h5py.File(out, "r+") as f:
        del f.attrs["param_repair_front"]
    pk = read_pack(out)
    assert not (pk[0] if isinstance(pk, tuple) else pk).params.repair_front


def test_grow_repairs_in_stages_and_refuses_a_staged_repair_without_checked_moves(tmp_path, capsys):
    out = tmp_path / "staged.h5"
    assert main(["grow", "--n", "300", "--width", "12.5", "--seed", "4", "--p-bridge", "0.47", "--admissible-mu", "1",
                 "--check-moves", "--check-radius", "2", "--repair-every", "100", "--repair-depth", "6",
                 "--out", str(out), "--no-plot"]) == 0
    assert "front repair in 3 stages: " in capsys.readouterr().out
    with h5py.File(out) as f:
        assert f.attrs["param_repair_every"] == 100 and f.attrs["param_repair_depth"] == 6.0
        assert f["grown"].attrs["stat_repair_stages"] == 3
    r = run("grow", "--n", "300", "--width", "12.5", "--admissible-mu", "1", "--repair-every", "100",
            "--out", str(tmp_path / "x.h5"))
    assert r.returncode == 2 and "repair_every needs check_moves" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.h5").exists()
