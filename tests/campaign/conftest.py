"""Helpers of the campaign tests: tiny job files, launching `rvlp run` under mpiexec, reading stores.

The MPI launcher is $RVLP_MPIEXEC if set (the mpio CI stage sets Debian's `mpirun --oversubscribe`),
else the `mpiexec` next to this Python (the mpich wheel). The store backend of the generated jobs
is $RVLP_TEST_BACKEND (default "shards").
"""
from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

BIN = Path(sys.executable).parent
RVLP = [sys.executable, "-m", "rvlp_hpc.cli"]
BACKEND = os.environ.get("RVLP_TEST_BACKEND", "shards")


def mpiexec_cmd() -> list[str]:
    if os.environ.get("RVLP_MPIEXEC"):
        return shlex.split(os.environ["RVLP_MPIEXEC"])
    exe = BIN / "mpiexec"
    if not exe.exists():
        pytest.skip("no mpiexec next to this Python (pip install mpich)")
    return [str(exe)]


TINY = """\
[run]
directory = "{directory}"
backend = "{backend}"
batch_size = {batch_size}
prefix_depth = 2
checkpoint_interval = {checkpoint_interval}
progress_interval = 0.5
{run_extra}
[lattice]
n = {n}
resolution = 3
width = 3

[design]
seed = {seed}
strata = {strata}
starts_per_stratum = {starts}

[dem]
mu = {mu}
kn = 2e4
gamma_n = 30.0
dt = 2e-4
max_steps = {max_steps}
"""


def write_job(path: Path, directory, *, n=6, seed=7, strata=3, starts=3, mu=(0.2, 1.0), batch_size=2,
              checkpoint_interval=1e-6, max_steps=40000, backend=None, extra="",
              dispatcher_share=None) -> Path:
    run_extra = "" if dispatcher_share is None else f"dispatcher_share = {dispatcher_share!r}\n"
    text = TINY.format(directory=directory, n=n, seed=seed, strata=strata, starts=starts, run_extra=run_extra,
                       mu="[" + ", ".join(repr(float(m)) for m in mu) + "]", batch_size=batch_size,
                       checkpoint_interval=checkpoint_interval, max_steps=max_steps,
                       backend=backend or BACKEND)
    path.write_text(text + extra)
    return path


def env_for(fault=None, marker=None):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    env.pop("RVLP_FAULT", None)
    if fault:
        env["RVLP_FAULT"] = fault
    if marker:
        env["RVLP_FAULT_MARKER"] = str(marker)
    return env


def rvlp_run(job: Path, np_=2, *, cwd: Path, fault=None, timeout=180):
    """`mpiexec -n np_ rvlp run job` (np_=0: no launcher). Returns CompletedProcess."""
    cmd = (mpiexec_cmd() + ["-n", str(np_)] if np_ else []) + RVLP + ["run", str(job)]
    return subprocess.run(cmd, cwd=cwd, env=env_for(fault), capture_output=True, text=True,
                          timeout=timeout)


def descendants(pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


def kill_all(proc: subprocess.Popen) -> None:
    """SIGKILL the launcher and every rank at once (kill -9 of the whole job)."""
    for p in descendants(proc.pid):
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait(timeout=30)


def rvlp_run_killed_all(job: Path, np_: int, *, cwd: Path, fault: str, timeout=180):
    """Run until the fault point freezes a rank, then SIGKILL every process of the job."""
    marker = cwd / f"fault-{time.time_ns()}.marker"
    cmd = mpiexec_cmd() + ["-n", str(np_)] + RVLP + ["run", str(job)]
    proc = subprocess.Popen(cmd, cwd=cwd, env=env_for(fault + ":all", marker),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.time()
    while not marker.exists():
        if proc.poll() is not None:
            raise AssertionError(f"job ended (rc {proc.returncode}) before reaching fault {fault}")
        if time.time() - t0 > timeout:
            kill_all(proc)
            raise AssertionError(f"fault {fault} not reached in {timeout} s")
        time.sleep(0.02)
    kill_all(proc)
    return proc.returncode


def store_content(path: Path, *, skip=("wall_time",)) -> dict:
    """Everything a reader sees in a store, results sorted by start_id (row order is free)."""
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            for k, v in obj.attrs.items():
                out[f"{name}@{k}"] = v
            if isinstance(obj, h5py.Dataset) and not name.startswith("results/"):
                out[name] = obj[()]
        f.visititems(visit)
        for k, v in f.attrs.items():
            out[f"@{k}"] = v
        for g in f["results"]:
            ids = f[f"results/{g}/start_id"][()]
            assert len(np.unique(ids)) == len(ids), f"duplicate start_id in {g}"
            order = np.argsort(ids)
            for d in f[f"results/{g}"]:
                if d not in skip:
                    out[f"results/{g}/{d}"] = f[f"results/{g}/{d}"][()][order]
    return out


def assert_same_store(a: Path, b: Path, *, ignore=("@job_toml", "@git_revision")):
    ca, cb = store_content(a), store_content(b)
    assert ca.keys() == cb.keys(), sorted(set(ca) ^ set(cb))
    differ = [k for k in ca if k not in ignore and not np.array_equal(ca[k], cb[k])]
    assert not differ, f"stores differ in {differ}"


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """An uninterrupted 2-rank run of the tiny job: the result every other run must reproduce."""
    d = tmp_path_factory.mktemp("reference")
    job = write_job(d / "job.toml", "run")
    r = rvlp_run(job, 2, cwd=d)
    assert r.returncode == 0, r.stderr
    return d / "run" / "store.h5"


def pytest_configure(config):
    config.addinivalue_line("markers", "mpio: campaign tests the mpio CI stage reruns with the mpio backend")


def own_lines(stderr: str) -> list[str]:
    """stderr lines written by rvlp. MPICH's mpiexec adds nothing; Open MPI's mpirun adds its
    own box of lines about the non-zero exit code, which are not ours to suppress."""
    lines = stderr.strip().splitlines()
    if os.environ.get("RVLP_MPIEXEC", "").split()[:1] == ["mpirun"]:
        lines = [ln for ln in lines if ln.startswith("rvlp")]
    return lines
