"""Campaigns under mpiexec: the store's content against independent computations, rank-count
independence, kill -9 and resume, corrupt shards, changed and extended job files."""
from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import time

import h5py
import numpy as np
import pytest

from rvlp_hpc.campaign.jobfile import load_job
from rvlp_hpc.storeformat import STATUS_CODE, result_fields

from .conftest import (BACKEND, RVLP, assert_same_store, env_for, kill_all, mpiexec_cmd, own_lines,
                       rvlp_run, rvlp_run_killed_all, store_content, write_job)

pytestmark = [pytest.mark.mpi, pytest.mark.mpio]


def test_store_matches_independent_computations(reference):
    """Every number in the store, recomputed serially without the campaign machinery."""
    from rvlp_hpc.dem import settle
    from rvlp_hpc.lattice import Sampler, count
    run_dir = reference.parent
    job = load_job(run_dir / "job.toml")
    model = job.lattice
    with h5py.File(reference, "r") as f:
        assert f.attrs["format"] == "rvlp-store" and f.attrs["format_version"] == 1
        assert bool(f.attrs["complete"]) is True
        assert f.attrs["job_toml"] == (run_dir / "job.toml").read_text()
        assert f.attrs["campaign_id"] == job.campaign_id()
        for key in ("units", "software_version", "git_revision"):
            assert isinstance(f.attrs[key], str) and f.attrs[key]
        # /lattice: the exact histogram of rvlp_hpc.lattice.count
        hist = count(model)
        lat = f["lattice"]
        assert lat.attrs["total"] == str(hist.total)
        assert np.array_equal(lat["height_sum"][()], hist.height_sum)
        assert [int(c) for c in lat["count_exact"].asstr()[()]] == [int(c) for c in hist.count]
        assert np.array_equal(lat["count"][()], np.array([float(c) for c in hist.count]))
        assert np.allclose(lat["phi"][()], model.phi(hist.height_sum), rtol=0, atol=0)
        # /design: strata partition the support, populations are exact sums of Ω_L(S)
        d = f["design"]
        by_s = hist.as_dict()
        pops = [int(p) for p in d["population_exact"].asstr()[()]]
        for lo, hi, n_k, pop in zip(d["s_lo"][()], d["s_hi"][()], d["n_starts"][()], pops):
            assert pop == sum(c for s, c in by_s.items() if lo <= s <= hi)
            assert n_k == min(job.design.starts_per_stratum, pop)
        assert sum(pops) == hist.total and d.attrs["seed"] == job.design.seed
        # /starts: each start is the stable configuration of its rank, in its stratum
        st = f["starts"]
        sampler = Sampler(model)
        S = st["start_id"].shape[0]
        assert S == int(np.sum(d["n_starts"][()])) and np.array_equal(st["start_id"][()], np.arange(S))
        ranks = [int(r) for r in st["lattice_rank"].asstr()[()]]
        assert len(set(ranks)) == S                                     # without replacement
        for sid in range(S):
            sites = sampler.unrank(ranks[sid])
            assert np.array_equal(model.positions(sites), st["positions"][sid])
            k = st["stratum"][sid]
            assert st["height_sum"][sid] == int(np.sum(sites[:, 1]))
            assert d["s_lo"][k] <= st["height_sum"][sid] <= d["s_hi"][k]
            assert st["phi_lattice"][sid] == model.phi(st["height_sum"][sid])
        # /dem attrs
        dem = f["dem"]
        assert dem.attrs["kn"] == job.contact.kn and dem.attrs["dt"] == job.settle.dt
        assert dem.attrs["max_steps"] == job.settle.max_steps and "mu" not in dem.attrs
        assert dem.attrs["moment_of_inertia"] == 0.125 and dem.attrs["width"] == model.width
        # /results: one group per μ, every start once, bitwise equal to a serial settle()
        assert sorted(f["results"]) == sorted(f"mu_{m!r}" for m in job.mus)
        for mu in job.mus:
            g = f[f"results/mu_{mu!r}"]
            assert g.attrs["mu"] == mu and g.attrs["planned"] == S
            for name, dtype, shape in result_fields(model.n):
                assert g[name].dtype == dtype and g[name].shape == (S, *shape), name
                if BACKEND == "shards":
                    assert g[name].is_virtual
            ids = g["start_id"][()]
            assert sorted(ids) == list(range(S))
            for row in range(0, S, 2):      # every other start, to keep the test quick
                sid = ids[row]
                res = settle(st["positions"][sid], job.contact_for(mu), width=float(model.width),
                             params=job.settle)
                assert np.array_equal(g["positions"][row], res.positions)
                assert np.array_equal(g["angles"][row], res.angles)
                assert g["status"][row] == STATUS_CODE[res.status] and g["steps"][row] == res.steps
                assert g["phi"][row] == res.phi and g["mu_min"][row] == res.mu_min
                assert g["coordination"][row] == res.coordination
                assert g["phi_lattice"][row] == st["phi_lattice"][sid]
                assert np.all((g["positions"][row][:, 0] >= 0) & (g["positions"][row][:, 0] < model.width))


@pytest.mark.parametrize("ranks", [1, 3])
def test_results_do_not_depend_on_the_number_of_ranks(tmp_path, reference, ranks):
    job = write_job(tmp_path / "job.toml", "run")
    r = rvlp_run(job, ranks, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_same_store(reference, tmp_path / "run" / "store.h5")


def test_serial_without_launcher_and_status(tmp_path, reference):
    job = write_job(tmp_path / "job.toml", "run", batch_size=5)     # batch size is operational
    r = rvlp_run(job, 0, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_same_store(reference, tmp_path / "run" / "store.h5")
    assert "[sediment] 18/18 units (100.0%)" in r.stdout
    log = (tmp_path / "run" / "log.txt").read_text()
    assert "campaign complete" in log and "ETA" in log
    s = subprocess.run(RVLP + ["status", str(tmp_path / "run")], capture_output=True, text=True)
    assert s.returncode == 0
    assert "lattice   114/114 units" in s.stdout and "sediment  18/18 units" in s.stdout
    assert "complete" in s.stdout
    # running a complete campaign again recomputes nothing and changes nothing
    r2 = rvlp_run(job, 2, cwd=tmp_path)
    assert r2.returncode == 0 and "18 already done" in r2.stdout
    assert_same_store(reference, tmp_path / "run" / "store.h5")


def test_status_of_a_non_campaign_directory(tmp_path):
    s = subprocess.run(RVLP + ["status", str(tmp_path)], capture_output=True, text=True)
    assert s.returncode == 2 and "not a campaign run directory" in s.stderr
    assert len(s.stderr.strip().splitlines()) == 1


# -- kill -9 and resume -------------------------------------------------------------------------
# (fault point, nth passage, rank, kill every process at once?)
KILLS = [  # every rank (and rank 0's local worker) is handed 2 units up front: nth <= 2 units fire
    ("lattice.unit", 2, 1, False),
    ("lattice.unit", 2, 0, True),
    ("checkpoint.lattice_saved", 10, 0, False),
    ("starts.unit", 1, 1, False),
    ("starts.unit", 1, 0, True),
    ("checkpoint.tmp_written", 1, 0, False),
    ("sediment.start", 3, 1, False),
    ("sediment.row_written", 2, 1, False),
    ("sediment.row_written", 2, 0, True),
    ("sediment.committed", 2, 0, False),
    ("sediment.committed", 2, 1, True),
    ("store.published", 2, 0, True),
]


@pytest.mark.parametrize("point,nth,rank,everyone", KILLS,
                         ids=[f"{p}-{n}-rank{r}{'-all' if a else ''}" for p, n, r, a in KILLS])
def test_kill_and_resume_gives_the_uninterrupted_store(tmp_path, reference, point, nth, rank, everyone):
    if point == "store.published" and BACKEND != "shards":
        pytest.skip("the mpio backend publishes nothing while running")
    job = write_job(tmp_path / "job.toml", "run")
    fault = f"{point}:{nth}:{rank}"
    if everyone:
        rvlp_run_killed_all(job, 2, cwd=tmp_path, fault=fault)
    else:
        r = rvlp_run(job, 2, cwd=tmp_path, fault=fault)
        assert r.returncode != 0, "the fault did not fire"
    assert not (tmp_path / "run" / "checkpoint" / "progress.json").exists() or \
        not json.loads((tmp_path / "run" / "checkpoint" / "progress.json").read_text()).get("complete")
    r = rvlp_run(job, 2, cwd=tmp_path)
    assert r.returncode == 0, r.stderr + r.stdout
    assert "resuming campaign" in r.stdout
    assert_same_store(reference, tmp_path / "run" / "store.h5")
    if point.startswith("sediment") and nth >= 2:
        done = int(r.stdout.split("(one start at one mu): 18 units, ")[1].split()[0])
        assert done >= 1       # committed results survived the kill: only units in flight are lost


def test_kill_everything_at_an_arbitrary_moment(tmp_path, reference):
    """A real external kill -9 of the launcher and all ranks once some results are stored."""
    job = write_job(tmp_path / "job.toml", "run")
    proc = subprocess.Popen(mpiexec_cmd() + ["-n", "2"] + RVLP + ["run", str(job)], cwd=tmp_path,
                            env=env_for(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    prog = tmp_path / "run" / "checkpoint" / "progress.json"
    t0 = time.time()
    while time.time() - t0 < 120 and proc.poll() is None:
        try:
            st = json.loads(prog.read_text())["stages"].get("sediment")
        except (OSError, ValueError, KeyError):
            st = None
        if st and st["done"] >= 4:
            break
        time.sleep(0.01)
    kill_all(proc)
    r = rvlp_run(job, 3, cwd=tmp_path)          # and resume with another number of ranks
    assert r.returncode == 0, r.stderr
    assert_same_store(reference, tmp_path / "run" / "store.h5")


# -- corrupt and truncated shards ---------------------------------------------------------------
@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_corrupt_shard_is_reported_and_recomputed(tmp_path, reference, damage):
    shutil.copytree(reference.parent, tmp_path / "run")
    if BACKEND == "shards":
        target, message = tmp_path / "run" / "shards" / "rank-0001.h5", \
            "shard shards/rank-0001.h5 is truncated or corrupt"
    else:
        target, message = tmp_path / "run" / "store.h5", "store.h5 is truncated or corrupt"
    data = target.read_bytes()
    if damage == "truncate":
        target.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        target.write_bytes(data[:512] + bytes(len(data) - 1024) + data[-512:])
    else:
        target.write_bytes(b"")
    job = write_job(tmp_path / "job.toml", "run")
    r = rvlp_run(job, 2, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert message in r.stdout
    assert list(target.parent.glob(target.name + ".corrupt-*"))
    assert "18 already done" not in r.stdout            # its units were recomputed ...
    assert_same_store(reference, tmp_path / "run" / "store.h5")   # ... to the same results


# -- changed and extended jobs --------------------------------------------------------------------
def digest(root):
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def test_changed_job_is_refused_naming_the_keys(tmp_path, reference):
    shutil.copytree(reference.parent, tmp_path / "run")
    before = digest(tmp_path / "run")
    job = write_job(tmp_path / "job.toml", "run", seed=8, extra="")
    text = job.read_text().replace("kn = 2e4", "kn = 3e4").replace("mu = [0.2, 1.0]", "mu = [1.0]")
    job.write_text(text)
    r = subprocess.run(mpiexec_cmd() + ["-n", "2"] + RVLP + ["run", str(job)], cwd=tmp_path,
                       env=env_for(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = own_lines(r.stderr)
    assert len(lines) == 1 and "dem.kn" in lines[0] and "dem.mu" in lines[0] and "design.seed" in lines[0]
    assert "Traceback" not in r.stderr
    assert digest(tmp_path / "run") == before


def test_extension_more_starts_and_another_mu(tmp_path, reference):
    shutil.copytree(reference.parent, tmp_path / "run")
    job = write_job(tmp_path / "job.toml", "run", starts=5, mu=(0.2, 1.0, 0.05))
    r = rvlp_run(job, 2, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    rf = rvlp_run(write_job(fresh / "job.toml", "run", starts=5, mu=(0.2, 1.0, 0.05)), 2, cwd=fresh)
    assert rf.returncode == 0, rf.stderr
    assert_same_store(fresh / "run" / "store.h5", tmp_path / "run" / "store.h5")
    # the old rows are kept, not recomputed: 18 of the 3 x 15 sedimentations were done
    assert "45 units, 18 already done" in r.stdout
    old, new = store_content(reference), store_content(tmp_path / "run" / "store.h5")
    n_old = old["starts/positions"].shape[0]
    assert np.array_equal(new["starts/positions"][:n_old], old["starts/positions"])
    assert (tmp_path / "run" / "job.toml.session-1").exists()


def test_shards_and_mpio_stores_read_the_same(tmp_path, reference):
    """Readers see one layout: a shards run equals the reference of the backend under test
    (in the mpio CI stage the reference is an mpio store)."""
    job = write_job(tmp_path / "job.toml", "run", backend="shards")
    r = rvlp_run(job, 2, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_same_store(reference, tmp_path / "run" / "store.h5")


# -- adaptive work units ------------------------------------------------------------------------
def unit_sizes(run_dir) -> list[tuple[int, int]]:
    """(smallest, largest) unit size of each session, from the log's summary lines."""
    out = []
    for line in (run_dir / "log.txt").read_text().splitlines():
        if "[sediment]" in line and " units of " in line and " starts (median" in line:
            lo, hi = line.split(" units of ")[1].split(" starts")[0].split("..")
            out.append((int(lo), int(hi)))
    return out


@pytest.mark.parametrize("ranks,batch_size,share", [(2, 1, 1e-6), (3, 1, 1e-6), (1, 3, 0.0), (2, 1, 0.0)])
def test_store_does_not_depend_on_the_unit_sizes(tmp_path, reference, ranks, batch_size, share):
    """Units as large as the tail rule allows (share 1e-6: the dispatcher is 'expensive'), fixed
    units of 1 or 3, on 1, 2, 3 ranks: every column but wall_time equals the reference."""
    job = write_job(tmp_path / "job.toml", "run", batch_size=batch_size, dispatcher_share=share)
    r = rvlp_run(job, ranks, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_same_store(reference, tmp_path / "run" / "store.h5")
    (lo, hi), = unit_sizes(tmp_path / "run")
    if share == 0:
        assert (lo, hi) == (batch_size, batch_size)
    elif ranks == 2:            # (3 ranks: 18 starts leave no room above 1 for 2 x 3 processes)
        assert lo == 1 < hi     # the first units (nothing measured yet) and the grown ones


def test_kill_with_adaptive_units_and_resume_with_fixed_ones(tmp_path, reference):
    job = write_job(tmp_path / "job.toml", "run", batch_size=1, dispatcher_share=1e-6)
    # the first commit of rank 1: with adaptive units rank 1 may get only two units of the 18
    # sedimentations when they run fast (the mpio stage on a quiet machine ended before a third)
    rvlp_run_killed_all(job, 2, cwd=tmp_path, fault="sediment.committed:1:1")
    assert unit_sizes(tmp_path / "run") == []            # killed before the stage's end
    job = write_job(tmp_path / "job.toml", "run", batch_size=2, dispatcher_share=0.0)
    r = rvlp_run(job, 3, cwd=tmp_path)
    assert r.returncode == 0, r.stderr + r.stdout
    assert "resuming campaign" in r.stdout
    done = int(r.stdout.split("(one start at one mu): 18 units, ")[1].split()[0])
    assert done >= 1        # a unit of rank 1 was committed before the kill
    assert_same_store(reference, tmp_path / "run" / "store.h5")
