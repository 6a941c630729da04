"""A campaign nobody corrupts by accident: the run-directory lock, shards and checkpoints bound to
their campaign, `rvlp status` read from the store, the analysis reader's checks."""
from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from rvlp_hpc.campaign import runlock
from rvlp_hpc.campaign.runlock import LOCK_NAME, RunLock, lock_state
from rvlp_hpc.campaign.store import mpio_available
from rvlp_hpc.errors import UserError

from .conftest import (BACKEND, RVLP, assert_same_store, env_for, kill_all, mpiexec_cmd, own_lines,
                       rvlp_run, rvlp_run_killed_all, write_job)

pytestmark = [pytest.mark.mpi]
ANALYZE = [sys.executable, "-m", "rvlp_analysis.cli"]


def digest(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def one_line(stderr: str) -> str:
    lines = own_lines(stderr)
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.fixture(scope="module")
def foreign(tmp_path_factory):
    """A complete run of another campaign (another design seed): the source of foreign files."""
    d = tmp_path_factory.mktemp("foreign")
    r = rvlp_run(write_job(d / "job.toml", "run", seed=8), 2, cwd=d)
    assert r.returncode == 0, r.stderr
    return d / "run"


def copy_run(reference: Path, dest: Path) -> Path:
    shutil.copytree(reference.parent, dest / "run")
    write_job(dest / "job.toml", "run")
    return dest / "run"


def status(run_dir: Path):
    return subprocess.run(RVLP + ["status", str(run_dir)], capture_output=True, text=True, timeout=60)


# -- the run-directory lock -----------------------------------------------------------------------
def _start(job: Path, cwd: Path, fault=None, marker=None) -> subprocess.Popen:
    return subprocess.Popen(mpiexec_cmd() + ["-n", "2"] + RVLP + ["run", str(job)], cwd=cwd,
                            env=env_for(fault, marker), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


@pytest.mark.mpio
def test_second_run_started_later_is_refused_and_the_first_completes(tmp_path, reference):
    """The issue's case: a second `rvlp run` of the same job 3.5 s after the first. The first is
    held frozen at its first sedimentation so that it is certainly still running."""
    job = write_job(tmp_path / "job.toml", "run")
    marker = tmp_path / "frozen.marker"
    first = _start(job, tmp_path, fault="sediment.start:1:1:pause", marker=marker)
    t0 = time.time()
    while not marker.exists():
        assert first.poll() is None and time.time() - t0 < 120, "the first run never reached the DEM"
        time.sleep(0.02)
    time.sleep(max(0.0, 3.5 - (time.time() - t0)))
    second = subprocess.run(mpiexec_cmd() + ["-n", "2"] + RVLP + ["run", str(job)], cwd=tmp_path,
                            env=env_for(), capture_output=True, text=True, timeout=60)
    assert second.returncode == 2
    line = one_line(second.stderr)
    holder = runlock.read_holder(tmp_path / "run" / LOCK_NAME)     # rank 0 of the first run
    assert "is in use by another rvlp run" in line and f"pid {holder['pid']}" in line
    assert f"host {socket.gethostname()}" in line
    live = status(tmp_path / "run")
    assert "running: host" in live.stdout
    os.kill(int(marker.read_text().split()[1]), signal.SIGCONT)
    out, err = first.communicate(timeout=180)
    assert first.returncode == 0, err
    assert "campaign complete" in out
    assert_same_store(reference, tmp_path / "run" / "store.h5")
    assert "no live run" in status(tmp_path / "run").stdout
    # the refused run wrote nothing: one session, one start in the log (the first run's files
    # change meanwhile, so they cannot be compared byte for byte here; the foreign-file tests do)
    log = (tmp_path / "run" / "log.txt").read_text()
    assert log.count("starting campaign") == 1 and "resuming" not in log
    assert json.loads((tmp_path / "run" / "checkpoint" / "job.json").read_text())["sessions"] == 1


def test_two_runs_started_together_one_is_refused(tmp_path, reference):
    job = write_job(tmp_path / "job.toml", "run")
    a, b = _start(job, tmp_path), _start(job, tmp_path)
    results = [(p.returncode, out, err) for p in (a, b) for out, err in [p.communicate(timeout=240)]]
    codes = sorted(rc for rc, _, _ in results)
    assert codes == [0, 2], results
    refused = next(err for rc, _, err in results if rc == 2)
    assert "is in use by another rvlp run" in one_line(refused)
    assert_same_store(reference, tmp_path / "run" / "store.h5")


def test_a_killed_run_leaves_no_stale_lock(tmp_path, reference):
    job = write_job(tmp_path / "job.toml", "run")
    rvlp_run_killed_all(job, 2, cwd=tmp_path, fault="sediment.committed:1:1")
    assert (tmp_path / "run" / LOCK_NAME).exists()
    t0 = time.time()     # SIGKILL is delivered asynchronously: the kernel drops the lock on exit
    while lock_state(tmp_path / "run")[0] and time.time() - t0 < 10:
        time.sleep(0.05)
    assert lock_state(tmp_path / "run")[0] is False
    r = rvlp_run(job, 1, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_same_store(reference, tmp_path / "run" / "store.h5")


def test_run_lock_in_process(tmp_path):
    with RunLock(tmp_path / "d") as held:
        assert held.mode == "flock" and lock_state(tmp_path / "d") == (True, runlock.read_holder(held.path))
        with pytest.raises(UserError, match=f"pid {os.getpid()}"):
            RunLock(tmp_path / "d").acquire()
    assert lock_state(tmp_path / "d")[0] is False
    RunLock(tmp_path / "d").acquire().release()          # free again after release


def test_run_lock_without_flock_detects_stale_and_live_holders(tmp_path, monkeypatch):
    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")
    monkeypatch.setattr(runlock.fcntl, "flock", no_flock)
    d = tmp_path / "d"
    d.mkdir()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    record = {"host": socket.gethostname(), "pid": int(dead), "since": "then", "mode": "file"}
    (d / LOCK_NAME).write_text(json.dumps(record))
    lock = RunLock(d).acquire()                          # a dead holder of this host: taken over
    assert lock.mode == "file" and runlock.read_holder(d / LOCK_NAME)["pid"] == os.getpid()
    assert lock_state(d)[0] is True
    with pytest.raises(UserError, match="in use by another rvlp run"):
        RunLock(d).acquire()                             # a live holder (this process)
    lock.release()
    assert not (d / LOCK_NAME).exists()
    (d / LOCK_NAME).write_text(json.dumps({**record, "host": "elsewhere"}))
    with pytest.raises(UserError, match="if that process is gone, delete"):
        RunLock(d).acquire()                             # another host's holder is never broken


def test_report_lock_refuses_a_second_report(reference, tmp_path):
    from rvlp_analysis.cli import main as analyze
    from rvlp_analysis.reportlock import ReportLock
    run = copy_run(reference, tmp_path)
    with ReportLock(run):
        with pytest.raises(SystemExit) as exc:
            sys.exit(analyze(["report", str(run), "--bootstrap", "5"]))
        assert exc.value.code == 2
    assert not (run / "analysis" / "summary.json").exists()


@pytest.mark.skipif(mpio_available(), reason="h5py here has parallel HDF5")
def test_mpio_backend_without_parallel_h5py_creates_nothing(tmp_path):
    job = write_job(tmp_path / "job.toml", "run", backend="mpio")
    r = rvlp_run(job, 0, cwd=tmp_path)
    assert r.returncode == 2 and "needs h5py built with parallel HDF5" in one_line(r.stderr)
    assert not (tmp_path / "run").exists()


# -- files bound to their campaign ----------------------------------------------------------------
FOREIGN_FILES = ["shards/rank-0001.h5", "store.h5", "checkpoint/lattice.json", "checkpoint/static.h5",
                 "checkpoint/starts/stratum-0001.json"]


@pytest.mark.mpio
@pytest.mark.parametrize("name", FOREIGN_FILES)
def test_a_file_of_another_campaign_is_refused_by_run(tmp_path, reference, foreign, name):
    if name.startswith("shards") and BACKEND != "shards":
        pytest.skip("no shards with the mpio backend")
    run = copy_run(reference, tmp_path)
    shutil.copy(foreign / name, run / name)
    before = digest(run)
    r = rvlp_run(tmp_path / "job.toml", 2, cwd=tmp_path)
    assert r.returncode == 2
    line = one_line(r.stderr)
    assert "belongs to campaign" in line and Path(name).name in line
    assert digest(run) == before


@pytest.mark.skipif(BACKEND != "shards", reason="shards backend")
def test_a_foreign_shard_is_refused_by_the_reader_and_reported_by_status(tmp_path, reference, foreign):
    run = copy_run(reference, tmp_path)
    shutil.copy(foreign / "shards/rank-0001.h5", run / "shards/rank-0001.h5")
    r = subprocess.run(ANALYZE + ["report", str(run)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "belongs to campaign" in one_line(r.stderr)
    assert not (run / "analysis").exists()
    s = status(run)
    assert s.returncode == 1 and "PROBLEM: shards/rank-0001.h5 belongs to campaign" in s.stdout


def test_every_file_carries_the_campaign_id(reference):
    run = reference.parent
    cid = json.loads((run / "checkpoint" / "job.json").read_text())["campaign_id"]
    for name in ["lattice.json", "progress.json", *[f"starts/{p.name}" for p in (run / "checkpoint/starts").iterdir()]]:
        assert json.loads((run / "checkpoint" / name).read_text())["campaign_id"] == cid, name
    with h5py.File(run / "checkpoint" / "static.h5") as f:
        assert f.attrs["campaign_id"] == cid
    for shard in (run / "shards").glob("rank-*.h5"):
        with h5py.File(shard) as f:
            assert f.attrs["campaign_id"] == cid


# -- rvlp status reads the store ------------------------------------------------------------------
def _damage(run: Path, case: str):
    store = run / "store.h5"
    if case == "store deleted":
        store.unlink()
    elif case == "store truncated":
        store.write_bytes(store.read_bytes()[:300])
    elif case == "store random bytes":
        store.write_bytes(np.random.default_rng(0).bytes(4096))
    elif case == "store a directory":
        store.unlink()
        store.mkdir()
    elif case == "store empty":
        store.write_bytes(b"")
    elif case == "shard deleted":
        (run / "shards/rank-0001.h5").unlink()
    elif case == "shard truncated":
        p = run / "shards/rank-0001.h5"
        p.write_bytes(p.read_bytes()[:2000])
    elif case == "shard random bytes":
        (run / "shards/rank-0000.h5").write_bytes(np.random.default_rng(1).bytes(5000))
    elif case == "store of another campaign":
        with h5py.File(store, "r+") as f:
            f.attrs["campaign_id"] = "0123456789abcdef"
    elif case == "static.h5 truncated":
        p = run / "checkpoint/static.h5"
        p.write_bytes(p.read_bytes()[:1000])
    elif case == "lattice.json torn":
        p = run / "checkpoint/lattice.json"
        p.write_text(p.read_text()[:50])
    elif case == "mu group deleted":
        with h5py.File(store, "r+") as f:
            del f["results/mu_0.2"]
    else:
        raise ValueError(case)


DAMAGES = {  # case: words the PROBLEM line must contain
    "store deleted": "store.h5 is missing", "store truncated": "store.h5 is unreadable",
    "store random bytes": "store.h5 is unreadable", "store a directory": "store.h5 is a directory",
    "store empty": "store.h5 is unreadable", "shard deleted": "refers to shards/rank-0001.h5, which is missing",
    "shard truncated": "shards/rank-0001.h5 is truncated or corrupt",
    "shard random bytes": "shards/rank-0000.h5 is truncated or corrupt",
    "store of another campaign": "store.h5 belongs to campaign 0123456789abcdef",
    "static.h5 truncated": "checkpoint/static.h5 is unreadable",
    "lattice.json torn": "checkpoint/lattice.json is unreadable",
    "mu group deleted": "store.h5 says complete but has no results for mu = 0.2",
}


@pytest.mark.skipif(BACKEND != "shards", reason="the damages are those of a shards run directory")
@pytest.mark.parametrize("case", list(DAMAGES))
def test_status_finds_every_damage(tmp_path, reference, case):
    run = copy_run(reference, tmp_path)
    _damage(run, case)
    s = status(run)
    assert s.returncode == 1, s.stdout + s.stderr
    assert DAMAGES[case] in s.stdout and "complete: all" not in s.stdout, s.stdout
    assert "Traceback" not in s.stderr


@pytest.mark.parametrize("case", ["missing", "torn", "wrong types", "a list"])
def test_status_of_a_complete_campaign_does_not_depend_on_progress_json(tmp_path, reference, case):
    run = copy_run(reference, tmp_path)
    p = run / "checkpoint" / "progress.json"
    if case == "missing":
        p.unlink()
    elif case == "torn":
        p.write_text(p.read_text()[:40])
    elif case == "wrong types":
        p.write_text(json.dumps({"stages": {"sediment": {"total": "x", "done": None, "rate": "fast"}},
                                 "updated": "yesterday", "complete": "no"}))
    else:
        p.write_text("[1, 2, 3]")
    s = status(run)
    assert s.returncode == 0 and "Traceback" not in s.stderr, s.stderr
    assert "sediment  18/18 units" in s.stdout and "complete: all 18 planned" in s.stdout


@pytest.mark.skipif(BACKEND != "shards", reason="shards publish store.h5 at checkpoints")
def test_status_after_kill_counts_the_committed_rows_not_the_published(tmp_path):
    job = write_job(tmp_path / "job.toml", "run", checkpoint_interval=3600.0, batch_size=1)
    # rank 1's first commit: on a quiet machine the 18 fast sedimentations may end before rank 1's
    # fifth (the CI flake of session 6); one committed row not yet published is all the test needs
    rvlp_run_killed_all(job, 2, cwd=tmp_path, fault="sediment.committed:1:1")
    committed = 0
    for shard in (tmp_path / "run" / "shards").glob("rank-*.h5"):
        with h5py.File(shard, "r") as f:
            committed += sum(int(g.attrs["rows"]) for g in f["results"].values())
    with h5py.File(tmp_path / "run" / "store.h5", "r") as f:
        published = sum(f[f"results/{g}/start_id"].shape[0] for g in f["results"])
    assert committed > published
    s = status(tmp_path / "run")
    assert s.returncode == 0, s.stdout
    assert f"sediment  {committed}/18 units" in s.stdout
    assert f"store.h5 publishes {published} of the {committed} committed" in s.stdout
    assert "not complete" in s.stdout


# -- the analysis reader ------------------------------------------------------------------------------
def _open(path):
    from rvlp_analysis.errors import AnalysisError
    from rvlp_analysis.store import open_store
    with pytest.raises(AnalysisError) as exc:
        open_store(path)
    return str(exc.value)


@pytest.mark.parametrize("value", ["1", 1.5, True, np.float64(1.0)])
def test_reader_refuses_a_format_version_that_is_not_the_integer_1(tmp_path, reference, value):
    run = copy_run(reference, tmp_path)
    with h5py.File(run / "store.h5", "r+") as f:
        f.attrs["format_version"] = value
    assert "format_version" in _open(run)


@pytest.mark.skipif(BACKEND != "shards", reason="shards backend")
def test_reader_names_a_missing_shard(tmp_path, reference):
    run = copy_run(reference, tmp_path)
    (run / "shards/rank-0001.h5").unlink()
    msg = _open(run)
    assert "shards/rank-0001.h5, which is missing" in msg and "appears" not in msg


def test_reader_refuses_a_complete_store_with_a_mu_deleted(tmp_path, reference):
    run = copy_run(reference, tmp_path)
    with h5py.File(run / "store.h5", "r+") as f:
        del f["results/mu_0.2"]
    assert "marked complete but has no results for mu = 0.2" in _open(run)


def test_reader_refuses_rows_of_other_starts(tmp_path, reference):
    run = copy_run(reference, tmp_path)
    tmp = run / "flat.h5"
    with h5py.File(run / "store.h5", "r") as src, h5py.File(tmp, "w") as dst:   # a flat copy
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        for name in src:
            if name != "results":
                src.copy(src[name], dst, name=name)
        for g in src["results"]:
            out = dst.create_group(f"results/{g}")
            for k, v in src[f"results/{g}"].attrs.items():
                out.attrs[k] = v
            for d in src[f"results/{g}"]:
                out.create_dataset(d, data=src[f"results/{g}/{d}"][()])
        ds = dst["results/mu_1.0/phi_lattice"]
        ds[0] = ds[0] + 1e-3
    assert "was not sedimented from that start" in _open(tmp)


# -- a disk that fills during the run -------------------------------------------------------------
def test_a_shard_write_on_a_full_disk_is_refused_and_the_committed_rows_survive(tmp_path, monkeypatch):
    """HDF5 may crash instead of raising when the disk fills inside a write: the shard writer
    checks the free space first and refuses in one line, the committed rows intact."""
    from rvlp_hpc import storeformat as fmt
    from rvlp_hpc.campaign import store as store_mod
    from rvlp_hpc.campaign.store import ShardsBackend
    n = 6
    backend = ShardsBackend(tmp_path, None, n, "cid", rank=0)
    backend.open([1.0])
    row = {name: (np.zeros(shape, dtype) if shape else dtype(0)) for name, dtype, shape in fmt.result_fields(n)}
    backend.write_rows(1.0, [dict(row, start_id=0)])
    real = os.statvfs(tmp_path)

    class Full:
        f_bavail, f_frsize = 10, real.f_frsize
    monkeypatch.setattr(store_mod.os, "statvfs", lambda p: Full)
    with pytest.raises(UserError, match="disk full: .* every committed row is safe"):
        backend.write_rows(1.0, [dict(row, start_id=1)])
    backend.close()
    with h5py.File(tmp_path / "shards" / "rank-0000.h5", "r") as f:
        g = f["results/mu_1.0"]
        assert int(g.attrs["rows"]) == 1 and list(g["start_id"][:1]) == [0]


def test_a_published_store_stays_readable_while_the_shards_grow(tmp_path):
    """store.h5 maps the first `rows` rows of each shard; rows committed after the publish (a live
    run between checkpoints, or a kill -9) must not make it unreadable (they did: the virtual
    sources selected "all" of the shard, re-read as all of its grown rows)."""
    from rvlp_hpc import storeformat as fmt
    from rvlp_hpc.campaign.store import ShardsBackend
    n = 6
    backend = ShardsBackend(tmp_path, None, n, "cid", rank=0)
    backend.open([1.0])
    row = {name: (np.zeros(shape, dtype) if shape else dtype(0)) for name, dtype, shape in fmt.result_fields(n)}
    report = backend.write_rows(1.0, [dict(row, start_id=0), dict(row, start_id=1)])
    h5py.File(tmp_path / "static.h5", "w").close()
    backend.rows = {}
    backend.committed(1.0, report)
    backend.static_path, backend.mus, backend.root_attrs = tmp_path / "static.h5", [1.0], {}
    backend.planned = {1.0: np.arange(4)}
    backend.publish(complete=False)
    backend.write_rows(1.0, [dict(row, start_id=2)])             # committed after the publish
    backend.close()
    with h5py.File(tmp_path / "store.h5", "r") as f:
        assert f["results/mu_1.0/start_id"][()].tolist() == [0, 1]
        assert f["results/mu_1.0/positions"].shape == (2, n, 2) and f["results/mu_1.0/positions"][()].sum() == 0
