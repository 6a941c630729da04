"""design.extensions entries sedimented at some mu only ({starts = [...], mu = [...]}): parsing and
refusals, the per-mu /design record and `planned` of each mu, and campaigns that use them (an
extension equal to a fresh run of the final job, kill -9 and resume on other rank counts, rvlp
status per mu), plus the planner's restricted extension run by `rvlp run`."""
from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib

import h5py
import numpy as np
import pytest

from rvlp_hpc import storeformat as fmt
from rvlp_hpc.campaign.jobfile import allocation_change, compare, design_strata
from rvlp_hpc.errors import UserError

from .conftest import (RVLP, assert_same_store, env_for, rvlp_run, rvlp_run_killed_all, write_job)
from .test_allocation import tiny, with_design

RESTRICTED = "{ starts = [0, 4, 1], mu = [1.0] }"


# -- job files ---------------------------------------------------------------------------------------
def test_a_table_entry_is_sedimented_at_its_mu_only():
    job = tiny(f"extensions = [{RESTRICTED}, [1, 0, 1]]")      # dem.mu = [0.2, 1.0]
    pops = [p for _, _, p in design_strata(job.design, job.lattice)]
    assert job.design.extensions == ((0, 4, 1), (1, 0, 1)) and job.design.extension_mu == ((1.0,), None)
    assert job.design.layer_mu(job.mus) == [[True, True], [False, True], [True, True]]
    assert job.content()["design.extensions"] == [{"starts": [0, 4, 1], "mu": [1.0]}, [1, 0, 1]]
    layers = job.design.allocations(pops)
    added = [sum(layers[0]), sum(layers[1]) - sum(layers[0]), sum(layers[2]) - sum(layers[1])]
    assert added[1:] == [5, 2] and job.max_starts == sum(added)
    assert job.max_sedimentations == 2 * added[0] + added[1] + 2 * added[2]   # the table's starts at one mu
    assert job.campaign_id() == tiny().campaign_id()             # the allocation is not in the id
    # mu order and int/float spelling do not matter; the list form sediments at every mu
    same = tiny("extensions = [{ mu = [1, 0.2], starts = [0, 4, 1] }]").content()["design.extensions"]
    assert same == [{"starts": [0, 4, 1], "mu": [0.2, 1.0]}]
    # a mu appended to dem.mu later gets the plain layers only
    assert job.design.layer_mu((0.2, 1.0, 0.5)) == [[True] * 3, [False, True, False], [True] * 3]


# a bad table entry -> the words its one-line refusal must contain
BAD_ENTRIES = {
    "{ starts = [0, 1, 0] }": "design.extensions[0].mu|required",
    "{ mu = [1.0] }": "design.extensions[0].starts|required",
    "{ starts = [0, 1, 0], mu = [] }": "design.extensions[0].mu|non-empty",
    "{ starts = [0, 1, 0], mu = 1.0 }": "design.extensions[0].mu|list",
    '{ starts = [0, 1, 0], mu = ["x"] }': "design.extensions[0].mu[0]|number",
    "{ starts = [0, 1, 0], mu = [-1.0] }": "design.extensions[0].mu[0]|>= 0",
    "{ starts = [0, 1, 0], mu = [1.0, 1] }": "design.extensions[0].mu|twice",
    "[0, 0, 1], { starts = [0, 1, 0], mu = [3.0] }": "design.extensions[1].mu|mu = 3|dem.mu",
    "{ starts = [0, -1, 0], mu = [1.0] }": "design.extensions[0].starts[1]|>= 0",
    "{ starts = [0, 1], mu = [1.0] }": "design.extensions[0]|2 entries|3 strata",
    "{ starts = [0, 1, 0], mu = [1.0], bogus = 1 }": "design.extensions[0].bogus",
}


@pytest.mark.parametrize("entry", BAD_ENTRIES)
def test_bad_table_entries_name_the_key(entry):
    with pytest.raises(UserError) as exc:
        tiny(f"extensions = [{entry}]")
    msg = str(exc.value)
    assert all(w in msg for w in BAD_ENTRIES[entry].split("|")) and "\n" not in msg, msg


def test_which_changes_of_table_entries_extend_a_campaign():
    def c(a, b):
        return compare(tiny(a).content(), tiny(b).content())
    assert c("extensions = [[0, 2, 0]]", f"extensions = [[0, 2, 0], {RESTRICTED}]") == ([], True)
    assert c(f"extensions = [{RESTRICTED}]", f"extensions = [{RESTRICTED}, [1, 1, 1]]") == ([], True)
    for a, b in [(f"extensions = [{RESTRICTED}]", "extensions = [[0, 4, 1]]"),           # now at every mu
                 (f"extensions = [{RESTRICTED}]", "extensions = [{ starts = [0, 4, 1], mu = [0.2] }]"),
                 (f"extensions = [{RESTRICTED}]", "extensions = [{ starts = [0, 4, 1], mu = [0.2, 1.0] }]")]:
        bad, extends = c(a, b)
        assert bad == ["design.extensions"] and not extends, (a, b)
        assert "entry 0" in allocation_change(tiny(a).content(), tiny(b).content())[0]


def test_per_mu_design_record():
    """storeformat's per-mu allocation and planned ids, by hand: layers [2, 1] -> +[1, 2] at mu 1 only
    -> +[1, 0] at every mu; start ids 0-2, 3-5, 6."""
    layers, at = [[2, 1], [3, 3], [4, 3]], [[1, 1], [0, 1], [1, 1]]
    assert fmt.layer_start_ids(layers).tolist() == [0, 3, 6, 7]
    assert fmt.mu_allocations(layers, at).tolist() == [[[2, 1], [2, 1], [3, 1]], [[2, 1], [3, 3], [4, 3]]]
    assert [ids.tolist() for ids in fmt.planned_start_ids(layers, at)] == [[0, 1, 2, 6], list(range(7))]


# -- campaigns ---------------------------------------------------------------------------------------
FINAL_MU = (0.2, 1.0, 0.5)
FINAL = f"extensions = [{RESTRICTED}, [1, 0, 1]]"
# the final design: 9 starts (session 0) at every mu, 5 at mu 1 only, 2 more at every mu (also the
# appended 0.5): planned 11, 16, 11 sedimentations
PLANNED = {0.2: [*range(9), 14, 15], 1.0: list(range(16)), 0.5: [*range(9), 14, 15]}


def job_with(path, line, mu=(0.2, 1.0)):
    job = write_job(path, "run", mu=mu)
    job.write_text(with_design(job.read_text(), line))
    return job


@pytest.fixture(scope="module")
def final_fresh(tmp_path_factory):
    """The final job (a table extension, a list extension, an appended mu) run from scratch on 3 ranks."""
    d = tmp_path_factory.mktemp("mu_extension")
    r = rvlp_run(job_with(d / "job.toml", FINAL, FINAL_MU), 3, cwd=d)
    assert r.returncode == 0, r.stderr
    return d / "run" / "store.h5"


def status(run_dir):
    return subprocess.run(RVLP + ["status", str(run_dir)], capture_output=True, text=True, env=env_for())


def check_per_mu_store(path):
    with h5py.File(path, "r") as f:
        g = f["design"]
        assert g["mu"][()].tolist() == list(FINAL_MU)
        assert g["layer_mu"][()].tolist() == [[1, 1, 1], [0, 1, 0], [1, 1, 1]]
        assert g["allocation"][()].tolist() == [[3, 3, 3], [3, 7, 4], [4, 7, 5]]
        assert g["allocation_mu"][()][:, -1].tolist() == [[4, 3, 4], [4, 7, 5], [4, 3, 4]]
        assert np.array_equal(g["inclusion_probability_mu"][()],
                              g["allocation_mu"][()][:, -1] / g["population"][()][None, :])
        for mu, ids in PLANNED.items():
            rg = f[f"results/{fmt.mu_group(mu)}"]
            assert rg.attrs["planned"] == len(ids) and sorted(rg["start_id"][()].tolist()) == ids
    from rvlp_analysis.store import open_store
    store = open_store(path)
    assert {mu: r.planned for mu, r in store.results.items()} == {mu: len(i) for mu, i in PLANNED.items()}
    assert store.design.n_starts_at(1.0).tolist() == [4, 7, 5] and store.design.n_starts_at(0.5).tolist() == [4, 3, 4]


@pytest.mark.mpi
@pytest.mark.mpio
def test_a_restricted_extension_equals_a_fresh_run_of_the_final_job(tmp_path, reference, final_fresh):
    check_per_mu_store(final_fresh)
    shutil.copytree(reference.parent, tmp_path / "run")
    r = rvlp_run(job_with(tmp_path / "job.toml", FINAL, FINAL_MU), 2, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "38 units, 18 already done" in r.stdout
    assert "38 sedimentations of 16 starts (mu = 0.2: 11, mu = 1: 16, mu = 0.5: 11)" in r.stdout
    assert_same_store(final_fresh, tmp_path / "run" / "store.h5")
    s = status(tmp_path / "run")
    assert s.returncode == 0 and "sediment  38/38 units" in s.stdout and "per mu: 0.2: 11/11, 1: 16/16, 0.5: 11/11" \
        in s.stdout and "complete: all 38 planned" in s.stdout, s.stdout


@pytest.mark.mpi
@pytest.mark.mpio
def test_kill_during_a_restricted_extension_resumes_to_the_fresh_store(tmp_path, reference, final_fresh):
    """Session 2 adds the table entry alone and is killed (-9, every process) mid-sedimentation;
    rvlp status counts what survives per mu; 1 rank resumes it; session 3 (the final job, 2 ranks)
    adds the list entry and mu 0.5: the store equals the fresh 3-rank run of the final job."""
    shutil.copytree(reference.parent, tmp_path / "run")
    job = job_with(tmp_path / "job.toml", f"extensions = [{RESTRICTED}]")
    rvlp_run_killed_all(job, 2, cwd=tmp_path, fault="sediment.committed:1:1")
    s = status(tmp_path / "run")
    done = int(s.stdout.split("sediment  ")[1].split("/")[0])
    assert s.returncode == 0 and "/23 units" in s.stdout and 18 <= done <= 23, s.stdout
    r = rvlp_run(job, 1, cwd=tmp_path)
    assert r.returncode == 0, r.stderr + r.stdout
    s = status(tmp_path / "run")
    assert "sediment  23/23 units" in s.stdout and "per mu: 0.2: 9/9, 1: 14/14" in s.stdout, s.stdout
    r = rvlp_run(job_with(tmp_path / "job.toml", FINAL, FINAL_MU), 2, cwd=tmp_path)
    assert r.returncode == 0, r.stderr + r.stdout
    assert_same_store(final_fresh, tmp_path / "run" / "store.h5")


@pytest.mark.mpi
def test_the_planners_restricted_job_extends_the_campaign(tmp_path, reference):
    """`rvlp-analyze plan --mu 1` writes a table entry; `rvlp run` sediments its starts at mu 1 only."""
    shutil.copytree(reference.parent, tmp_path / "run")
    plan = tmp_path / "plan.toml"
    p = subprocess.run([sys.executable, "-m", "rvlp_analysis.cli", "plan", "run", "--budget", "4", "--target", "all",
                        "--mu", "1", "--out", str(plan)], cwd=tmp_path, capture_output=True, text=True, env=env_for())
    assert p.returncode == 0, p.stderr
    entry = tomllib.loads(plan.read_text())["design"]["extensions"][-1]
    assert entry["mu"] == [1.0] and sum(entry["starts"]) == 4             # 4 sedimentations at one mu
    r = rvlp_run(plan, 0, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "run" / "store.h5", "r") as f:
        assert f["design/layer_mu"][()].tolist() == [[1, 1], [0, 1]]
        assert sorted(f["results/mu_0.2/start_id"][()]) == list(range(9))
        assert sorted(f["results/mu_1.0/start_id"][()]) == list(range(13))
        assert np.bincount(f["starts/stratum"][()][9:], minlength=3).tolist() == entry["starts"]
