"""Unequal allocations: per-stratum starts, extensions of any shape, their start ids, the /design
record, and campaigns that use them (extension, kill -9 and resume, rank-count independence), plus
the planner's job file run as an extension."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from rvlp_analysis.depth import draw_index
from rvlp_analysis.store import start_strata
from rvlp_hpc.campaign.jobfile import allocation_change, check_run_directory, compare, design_strata, parse_job
from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice.sampling import start_order

from .conftest import (assert_same_store, env_for, rvlp_run, rvlp_run_killed_all, store_content,
                       write_job)
from .test_campaign import digest
from .test_jobfile import GOOD


def with_design(text: str, line: str) -> str:
    return text.replace("[design]\n", f"[design]\n{line}\n", 1)


# -- the order of start ids --------------------------------------------------------------------------
def test_layered_start_order_only_appends():
    rng = np.random.default_rng(2)
    for _ in range(200):
        k = int(rng.integers(1, 6))
        layers = [rng.integers(1, 5, k)]
        for _ in range(int(rng.integers(1, 4))):
            layers.append(layers[-1] + rng.integers(0, 5, k))
        for n in range(1, len(layers) + 1):
            full, part = start_order(*layers), start_order(*layers[:n])
            assert full[:len(part)] == part                          # every old id kept
            assert sorted(full) == sorted((j, s) for s in range(k) for j in range(int(layers[-1][s])))
        # the analysis reader's own implementation (it checks /starts/stratum with it) agrees
        assert start_strata(np.array(layers)).tolist() == [s for _, s in start_order(*layers)]
        # and within a stratum the ids follow the draws: the rank of an id in its stratum is its
        # draw, so the first d ids of every stratum are its first d draws (rvlp_analysis.depth)
        assert draw_index(start_strata(np.array(layers))).tolist() == [j for j, _ in start_order(*layers)]
    # one equal layer grown = the same layer plus an equal increment (jobs before extensions)
    assert start_order([7, 3, 7]) == start_order([4, 3, 4], [7, 3, 7])
    with pytest.raises(ValueError):
        start_order([3, 3], [4, 2])
    # the draw-major order inside a layer, and the new layer's draws after every old one
    assert start_order([2, 1], [2, 3]) == [(0, 0), (0, 1), (1, 0), (1, 1), (2, 1)]


# -- job files ---------------------------------------------------------------------------------------
def tiny(line=""):
    return parse_job(with_design(GOOD.replace("seed = 1", "seed = 1\nstrata = 3"), line))


def test_per_stratum_allocation_and_extensions_parse_and_cap():
    pops = [p for _, _, p in design_strata(tiny().design, tiny().lattice)]
    assert len(pops) == 3
    job = tiny("starts_per_stratum = [2, 5, 3]\nextensions = [[1, 0, 2], [0, 1000000000, 0]]")
    layers = job.design.allocations(pops)
    assert layers == [[2, 5, 3], [3, 5, 5], [3, pops[1], 5]]            # capped by the population
    assert job.max_starts == 3 + pops[1] + 5
    assert job.content()["design.starts_per_stratum"] == [2, 5, 3]
    assert job.content()["design.extensions"] == [[1, 0, 2], [0, 1000000000, 0]]
    # the campaign id ignores the allocation: every start is fixed by (seed, stratum, draw)
    assert job.campaign_id() == tiny().campaign_id() == tiny("starts_per_stratum = 7").campaign_id()
    assert "design.extensions" not in tiny().content()                  # jobs from before: same content


@pytest.mark.parametrize("line,words", [
    ("starts_per_stratum = [2, 5]", ["design.starts_per_stratum", "2 entries", "3 strata"]),
    ("starts_per_stratum = [2, 0, 3]", ["design.starts_per_stratum[1]", ">= 1"]),
    ("starts_per_stratum = []", ["design.starts_per_stratum", "non-empty"]),
    ('starts_per_stratum = [2, "x", 3]', ["design.starts_per_stratum[1]", "integer"]),
    ("starts_per_stratum = [2, 1.5, 3]", ["design.starts_per_stratum[1]", "integer"]),
    ("extensions = [[1, -1, 0]]", ["design.extensions[0][1]", ">= 0"]),
    ("extensions = [1, 2, 3]", ["design.extensions[0]", "list"]),
    ("extensions = 3", ["design.extensions", "list of lists"]),
    ("extensions = [[1, 2]]", ["design.extensions[0]", "2 entries", "3 strata"]),
])
def test_bad_allocations_name_the_key(line, words):
    with pytest.raises(UserError) as exc:
        tiny(line)
    msg = str(exc.value)
    assert all(w in msg for w in words), msg
    assert "\n" not in msg


def test_too_many_starts_in_an_unequal_allocation_are_refused():
    n20 = GOOD.replace("n = 6\nresolution = 3\nwidth = 3", "n = 20").replace("seed = 1", "seed = 1\nstrata = 2")
    with pytest.raises(UserError, match="design.starts_per_stratum and design.extensions allocate 1,200,000"):
        parse_job(with_design(n20, "starts_per_stratum = [1, 1]\nextensions = [[600000, 599998]]"))


def test_which_allocation_changes_extend_a_campaign():
    def c(a, b):
        return compare(tiny(a).content(), tiny(b).content())
    assert c("starts_per_stratum = 3", "starts_per_stratum = 5") == ([], True)
    assert c("starts_per_stratum = 3", "starts_per_stratum = 5\nextensions = [[0, 2, 0]]") == ([], True)
    assert c("extensions = [[0, 2, 0]]", "extensions = [[0, 2, 0], [1, 1, 1]]") == ([], True)
    assert c("starts_per_stratum = [2, 5, 3]", "starts_per_stratum = [2, 5, 3]\nextensions = [[4, 0, 0]]") == ([], True)
    refused = [("starts_per_stratum = 3", "starts_per_stratum = [3, 4, 3]", "in place"),
               ("starts_per_stratum = [2, 5, 3]", "starts_per_stratum = [2, 6, 3]", "in place"),
               ("starts_per_stratum = 5", "starts_per_stratum = 3", "decrease"),
               ("extensions = [[0, 2, 0]]", "extensions = [[0, 3, 0]]", "entry 0"),
               ("extensions = [[0, 2, 0], [1, 1, 1]]", "extensions = [[0, 2, 0]]", "entry 1"),
               ("extensions = [[0, 2, 0]]", "starts_per_stratum = 20\nextensions = [[0, 2, 0]]", "another")]
    for a, b, why in refused:
        bad, extends = c(a, b)
        assert bad and set(bad) <= {"design.starts_per_stratum", "design.extensions"} and not extends, (a, b)
        reason, _ = allocation_change(tiny(a).content(), tiny(b).content())
        assert why in reason, (a, b, reason)


def test_refused_change_of_a_stored_campaign_is_one_line(tmp_path):
    d = tmp_path / "run"
    (d / "checkpoint").mkdir(parents=True)
    at = lambda line: parse_job(with_design(GOOD.replace('"runs/x"', f'"{d}"').replace("seed = 1", "seed = 1\nstrata = 3"), line))
    old = at("starts_per_stratum = 3")
    (d / "checkpoint" / "job.json").write_text(json.dumps({"content": old.content(), "campaign_id": old.campaign_id()}))
    with pytest.raises(UserError) as exc:
        check_run_directory(at("starts_per_stratum = [3, 4, 3]"))
    msg = str(exc.value)
    assert "design.starts_per_stratum" in msg and "design.extensions entry" in msg and "\n" not in msg
    assert check_run_directory(at("starts_per_stratum = 3\nextensions = [[0, 1, 2]]")) == "resume"


# -- campaigns ---------------------------------------------------------------------------------------
EXTENSION = "extensions = [[0, 4, 1]]"


def extended_job(path, directory="run"):
    job = write_job(path, directory)
    job.write_text(with_design(job.read_text(), EXTENSION))
    return job


@pytest.fixture(scope="module")
def extended_fresh(tmp_path_factory):
    """The extended job run from scratch on 3 ranks: what every extended run must equal."""
    d = tmp_path_factory.mktemp("extended")
    r = rvlp_run(extended_job(d / "job.toml"), 3, cwd=d)
    assert r.returncode == 0, r.stderr
    return d / "run" / "store.h5"


def _design(path):
    with h5py.File(path, "r") as f:
        g = f["design"]
        return {k: g[k][()] for k in ("allocation", "inclusion_probability", "n_starts", "population")} | \
            {"stratum": f["starts/stratum"][()], "draw_scheme": g.attrs["draw_scheme"]}


@pytest.mark.mpi
@pytest.mark.mpio
def test_unequal_extension_keeps_every_row_and_equals_a_fresh_run(tmp_path, reference, extended_fresh):
    shutil.copytree(reference.parent, tmp_path / "run")
    r = rvlp_run(extended_job(tmp_path / "job.toml"), 2, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_same_store(extended_fresh, tmp_path / "run" / "store.h5")
    assert "28 units, 18 already done" in r.stdout              # 9 + 5 starts x 2 mu, 9 x 2 kept
    old, new = store_content(reference), store_content(tmp_path / "run" / "store.h5")
    assert np.array_equal(new["starts/positions"][:9], old["starts/positions"])
    d = _design(tmp_path / "run" / "store.h5")
    assert d["allocation"].tolist() == [[3, 3, 3], [3, 7, 4]]
    assert np.array_equal(d["inclusion_probability"], d["n_starts"] / d["population"])
    assert d["stratum"].tolist() == [k for _, k in start_order([3, 3, 3], [3, 7, 4])]
    assert "without replacement" in d["draw_scheme"]
    assert (tmp_path / "run" / "job.toml.session-1").exists()
    # the analysis reader accepts it and checks the order of the start ids against /design
    from rvlp_analysis.store import open_store
    store = open_store(tmp_path / "run")
    assert store.design.allocation.tolist() == [[3, 3, 3], [3, 7, 4]]


@pytest.mark.mpi
@pytest.mark.mpio
def test_kill_during_an_unequal_extension_resumes_to_the_fresh_store(tmp_path, reference, extended_fresh):
    shutil.copytree(reference.parent, tmp_path / "run")
    job = extended_job(tmp_path / "job.toml")
    # rank 1's first commit (a later one may never come when the few new units run fast)
    rvlp_run_killed_all(job, 2, cwd=tmp_path, fault="sediment.committed:1:1")
    r = rvlp_run(job, 1, cwd=tmp_path)                         # and another number of ranks
    assert r.returncode == 0, r.stderr + r.stdout
    assert_same_store(extended_fresh, tmp_path / "run" / "store.h5")


@pytest.mark.mpi
def test_per_stratum_campaign_from_the_start(tmp_path):
    """A first session with a list allocation (rank-count independence of unequal designs: the
    extension tests above, 3, 2 and 1 ranks)."""
    job = write_job(tmp_path / "job.toml", "run", mu=(1.0,))
    job.write_text(job.read_text().replace("starts_per_stratum = 3", "starts_per_stratum = [1, 4, 2]"))
    r = rvlp_run(job, 0, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    d = _design(tmp_path / "run" / "store.h5")
    assert d["n_starts"].tolist() == [1, 4, 2] and d["allocation"].tolist() == [[1, 4, 2]]
    assert d["stratum"].tolist() == [0, 1, 2, 1, 2, 1, 1]
    with h5py.File(tmp_path / "run" / "store.h5", "r") as f:
        assert "starts_per_stratum" not in f["design"].attrs
        assert sorted(f["results/mu_1.0/start_id"][()]) == list(range(7))


@pytest.mark.mpi
def test_allocation_changed_in_place_is_refused_and_nothing_changes(tmp_path, reference):
    shutil.copytree(reference.parent, tmp_path / "run")
    before = digest(tmp_path / "run")
    job = write_job(tmp_path / "job.toml", "run")
    job.write_text(job.read_text().replace("starts_per_stratum = 3", "starts_per_stratum = [3, 5, 3]"))
    r = rvlp_run(job, 0, cwd=tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "design.starts_per_stratum" in lines[0] and "design.extensions" in lines[0]
    assert digest(tmp_path / "run") == before


@pytest.mark.mpi
def test_the_planners_job_extends_the_campaign(tmp_path, reference):
    """`rvlp-analyze plan` on a real store writes a job that `rvlp run` takes as an extension; the
    new starts land where the plan put them."""
    shutil.copytree(reference.parent, tmp_path / "run")
    plan = tmp_path / "plan.toml"
    p = subprocess.run([sys.executable, "-m", "rvlp_analysis.cli", "plan", "run", "--budget", "8", "--target",
                        "all", "--out", str(plan)], cwd=tmp_path, capture_output=True, text=True, env=env_for())
    assert p.returncode == 0, p.stderr
    import tomllib
    added = tomllib.loads(plan.read_text())["design"]["extensions"][-1]
    assert sum(added) == 4                     # 8 sedimentations: 4 new starts at each of the 2 mu
    r = rvlp_run(plan, 0, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    d = _design(tmp_path / "run" / "store.h5")
    assert d["allocation"].tolist() == [[3, 3, 3], [3 + a for a in added]]
    assert np.bincount(d["stratum"][9:], minlength=3).tolist() == added
