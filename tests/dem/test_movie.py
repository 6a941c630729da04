"""`rvlp dem movie`: the frames are the `rvlp dem settle` run, the budget holds, bad input refused."""
import h5py
import numpy as np
import pytest
from PIL import Image

from rvlp_hpc.cli import main
from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory
from rvlp_hpc.dem import movie as M

# a lattice-like start: 12 disks on lattice sites, not touching (free fall first)
START = np.array([[0.4 + 1.2 * (k % 3) + 0.2 * (k // 3 % 2), 0.7 + 1.1 * (k // 3)] for k in range(12)])


@pytest.fixture
def starts_file(tmp_path):
    p = tmp_path / "starts.h5"
    with h5py.File(p, "w") as f:
        f["starts/positions"] = START[None]
        f.create_group("lattice").attrs.update({"n": 12, "width": 4})
    return p


def test_frame_steps_are_quadratic_distinct_and_within_budget():
    s = M.frame_steps(100_000, 50)
    assert s[0] == 0 and s[-1] == 100_000 and s.size == 50 and np.all(np.diff(s) > 0)
    assert np.all(np.diff(s, 2) >= -1)                       # spacing grows (up to rounding)
    assert M.frame_steps(5, 50).size == 6                    # never more frames than steps


def test_frames_are_the_settle_run_and_kinetic_energy_is_exact_in_free_fall():
    model = ContactModel(mu=1.0)
    res, steps, states = M.sedimentation_frames(START, model, width=4.0, params=SettleParams(), n_frames=30)
    ref = settle(START, model)
    assert res.steps == ref.steps and np.array_equal(res.positions, ref.positions)
    # a frame is bitwise the state of an independent trajectory() of that many steps
    f = steps.size // 2
    _, one = trajectory(START, model, int(steps[f]), every=int(steps[f]))
    assert np.array_equal(states[f], one[0])
    # the whole run re-integrated without the rest test ends exactly where settle() stopped
    _, end = trajectory(START, model, ref.steps, every=ref.steps)
    assert np.array_equal(np.mod(end[0, :, 0], 4.0), ref.positions[:, 0])
    # before the first impact (0.2 D of fall: t < 0.63 tau) every disk is in free fall: E = N (g t)^2 / 2
    t = steps * SettleParams().dt
    early = (t > 0) & (t < 0.6)
    assert early.sum() >= 3
    assert np.allclose(M.kinetic_energy(states[early]), 12 * t[early] ** 2 / 2, rtol=1e-9, atol=0)


def test_movie_cli_writes_a_gif_within_the_frame_budget(starts_file, tmp_path, capsys):
    out = tmp_path / "sed.gif"
    assert main(["dem", "movie", "--in", str(starts_file), "--mu", "1", "--out", str(out),
                 "--frames", "8", "--hold", "2", "--dpi", "30"]) == 0
    assert "8 frames" in capsys.readouterr().out
    with Image.open(out) as im:
        assert 2 <= im.n_frames <= 8 and im.size[0] > 50
    before = out.read_bytes()
    argv = ["dem", "movie", "--in", str(starts_file), "--out", str(out), "--frames", "8", "--hold", "2", "--dpi", "30"]
    for extra, needle in [([], "refusing to overwrite"), (["--frames", "2", "--overwrite"], "frames must be"),
                          (["--hold", "7", "--overwrite"], "hold must be"), (["--index", "1", "--overwrite"], "--index 1 out of range"),
                          (["--dt", "0.01", "--overwrite"], "unstable")]:
        assert main(argv + extra) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
    assert out.read_bytes() == before
    for name, needle in [("sed.avi", "must be a .gif or an .mp4"), ("no/sed.gif", "does not exist")]:
        assert main(["dem", "movie", "--in", str(starts_file), "--out", str(tmp_path / name)]) == 2
        assert needle in capsys.readouterr().err


def test_mp4_without_ffmpeg_is_refused_before_any_work(starts_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(M.shutil, "which", lambda name: None)
    assert main(["dem", "movie", "--in", str(starts_file), "--out", str(tmp_path / "sed.mp4")]) == 2
    err = capsys.readouterr().err
    assert "needs ffmpeg" in err and err.count("\n") == 1
    assert not list(tmp_path.glob("sed*"))
