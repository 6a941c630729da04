"""Extensions sedimented at some mu only: the store's per-mu design record as the reader checks it,
the estimators' per-mu allocations (m_k = the settled runs of stratum k at that mu) on a synthetic
store whose answer is known, and the planner's restricted extensions (budget = sedimentations)."""
import tomllib

import h5py
import numpy as np
import pytest

from rvlp_analysis import cli, planner
from rvlp_analysis.errors import AnalysisError
from rvlp_analysis.omega import estimate_omega
from rvlp_analysis.store import open_store, start_strata
from rvlp_analysis.synthetic import ballistic_packings, jitter, transition_store, write_store

from . import test_planner

MU_A, MU_B = 0.5, 2.0
ALLOCATION = np.array([[2, 2], [6, 4]])       # session 0 at both mu; session 1 (a census) at MU_B only
LAYER_MU = np.array([[1, 1], [0, 1]])


def per_mu_store(path, *, rows_at=None, planned_at=None, allocation_mu=None):
    """Two strata of 6 and 4 lattice configurations, in states of exactly 2 configurations each
    (stratum 0: states 0-2, stratum 1: states 3-4; every state in one phi bin). Session 0 draws
    2 starts per stratum, sedimented at both mu; session 1 draws the rest (a census), sedimented
    at MU_B only. The draws of stratum 0 are configurations 0..5 (draws 0 and 1 of one state),
    those of stratum 1 configurations 0, 2, 1, 3 (draws 0 and 1 of two states).

    Exact answers (omega.design_estimate): at MU_B (census) T^ = 10 configurations and D^ = 5
    states; at MU_A (m = 2, 2) T^ = 2 * 6/2 + 2 * 4/2 = 10, and the two runs of one state in
    stratum 0 each see the other with weight (6 - 1)/(2 - 1) = 5: c^ = 1 + (5 + 5 + 0 + 0)/4 = 3.5,
    D^ = 10/3.5 (equal run weights); with the run weights 3, 3, 2, 2 c^ = 1 + 30/10 = 4, D^ = 2.5
    (= T^2/(T^ + 2 P^), P^ = 15). With the global n_starts = (6, 4) instead of the runs at MU_A,
    T^ would be 4."""
    strata_of = start_strata(ALLOCATION)                  # [0, 1, 0, 1, 0, 1, 0, 1, 0, 0]
    draws = {0: iter([0, 1, 2, 3, 4, 5]), 1: iter([0, 2, 1, 3])}
    state = np.array([c // 2 if k == 0 else 3 + c // 2 for k in strata_of for c in [next(draws[int(k)])]])
    rng = np.random.default_rng(5)
    packing = ballistic_packings(5, 20, 4.0, rng)
    n_ids = len(strata_of)
    bounds = [0, int(ALLOCATION[0].sum()), n_ids]
    planned = {MU_A: np.arange(bounds[0], bounds[1]), MU_B: np.arange(n_ids)}
    results = {}
    for mu, ids in planned.items():
        ids = np.asarray(rows_at.get(mu, ids) if rows_at else ids)
        results[mu] = dict(start_id=ids, status=np.zeros(len(ids), np.int8), phi=np.full(len(ids), 0.80),
                           positions=np.stack([jitter(packing[state[i]], 0.05, 4.0, rng) for i in ids]),
                           planned=(planned_at or {}).get(mu, len(planned[mu])))
    write_store(path, lattice_counts={260: 6, 264: 4}, strata=[(260, 260), (264, 264)], n_starts=ALLOCATION[-1],
                population=None, start_rows=[260 + 4 * int(k) for k in strata_of], start_stratum=strata_of,
                start_pos=np.zeros((n_ids, 20, 2)), results=results,
                job_toml=f"[dem]\nmu = [{MU_A!r}, {MU_B!r}]\n")
    per_mu = np.cumsum(np.diff(ALLOCATION, axis=0, prepend=0)[None] * LAYER_MU.T[:, :, None], axis=1)
    with h5py.File(path, "a") as f:
        g = f["design"]
        g["allocation"] = ALLOCATION
        g["mu"] = np.array([MU_A, MU_B])
        g["layer_mu"] = LAYER_MU.astype(np.int8)
        g["allocation_mu"] = per_mu if allocation_mu is None else allocation_mu
        g["inclusion_probability_mu"] = per_mu[:, -1] / np.array([6.0, 4.0])
    return path


def test_estimators_use_the_runs_of_each_mu(tmp_path):
    store = open_store(per_mu_store(tmp_path / "store.h5"))
    assert store.design.n_starts_at(MU_A).tolist() == [2, 2] and store.design.n_starts_at(MU_B).tolist() == [6, 4]
    assert store.design.inclusion_probability_mu.tolist() == [[2 / 6, 2 / 4], [1.0, 1.0]]
    assert store.results[MU_A].planned == 4 and store.results[MU_B].planned == 10
    assert not store.warnings                             # both mu complete: nothing partial
    census = estimate_omega(store, MU_B, n_boot=2)
    assert np.nansum(census.first) == pytest.approx(10.0, rel=1e-12)
    assert np.nansum(census.design) == pytest.approx(5.0, rel=1e-12)
    assert np.nansum(census.design_ht) == pytest.approx(5.0, rel=1e-12)
    sample = estimate_omega(store, MU_A, n_boot=2)
    assert sample.stratum_runs.tolist() == [2, 2]
    assert np.nansum(sample.first) == pytest.approx(10.0, rel=1e-12)
    assert np.nansum(sample.design) == pytest.approx(10 / 3.5, rel=1e-12)
    assert np.nansum(sample.design_ht) == pytest.approx(2.5, rel=1e-12)
    # the planner's transitions per stratum are those of the mu planned for
    mp = planner.mu_plan(store, MU_A, "all", 0.01)
    assert mp.gain.sum(axis=1).tolist() == [1.0, 1.0]


@pytest.mark.parametrize("kwargs,words", [
    ({"rows_at": {MU_A: [0, 1, 2, 3, 5]}}, ["mu_0.5", "start_id 5", "not planned"]),
    ({"planned_at": {MU_A: 10}}, ["planned", "10", "4 starts"]),
    ({"allocation_mu": np.array([[[2, 2], [6, 4]], [[2, 2], [6, 4]]])}, ["allocation_mu"]),
])
def test_the_reader_refuses_an_inconsistent_per_mu_record(tmp_path, kwargs, words):
    with pytest.raises(AnalysisError) as exc:
        open_store(per_mu_store(tmp_path / "store.h5", **kwargs))
    assert all(w in str(exc.value) for w in words), str(exc.value)


JOB = test_planner.JOB.replace("mu = [1.0]", "mu = [0.5, 1.0, 2.0]").replace("[dem]", "{extra}[dem]")


def plan_store(tmp_path, extra=""):
    runs = [[(0.655, f"a-{i}") for i in range(10)] + [(0.745 + 0.01 * (i % 4), f"p-{i % 12}") for i in range(30)],
            [(0.745 + 0.01 * (i % 4), f"q-{i % 12}") for i in range(40)],
            [(0.745 + 0.01 * (i % 4), f"r-{i % 12}") for i in range(40)]]
    transition_store(str(tmp_path / "run" / "store.h5"), populations=(1000,) * 3, runs=runs,
                     job_toml=JOB.format(extra=extra), mus=(0.5, 1.0, 2.0))
    return tmp_path / "run"


@pytest.mark.parametrize("flags,entry", [
    (["--mu", "1", "2"], {"starts": [30, 0, 0], "mu": [1.0, 2.0]}),      # 60 sedimentations / 2 mu
    (["--mu", "1", "--mu", "2"], {"starts": [30, 0, 0], "mu": [1.0, 2.0]}),
    ([], [20, 0, 0]),                                                   # / the job's 3 mu
    (["--mu", "2", "1", "0.5"], [20, 0, 0]),                            # every mu: a plain entry
])
def test_the_budget_counts_sedimentations_at_the_mu_planned(tmp_path, capsys, flags, entry):
    run = plan_store(tmp_path, "extensions = [[1, 2, 3]]\n")
    out = tmp_path / "plan.toml"
    assert cli.main(["plan", str(run), "--budget", "60", "--out", str(out)] + flags) == 0
    said = capsys.readouterr().out
    assert ("only" in said) == isinstance(entry, dict), said
    ext = tomllib.loads(out.read_text())["design"]["extensions"]
    assert ext == [[1, 2, 3], entry]
    # planned again from a store whose job holds the table entry: it is written back unchanged
    run2 = plan_store(tmp_path / "again", "extensions = [[1, 2, 3], { starts = [30, 0, 0], mu = [1.0, 2.0] }]\n")
    store = open_store(run2)
    text = planner.extension_job(store, planner.plan_allocation(store, 61, mus=[1.0, 2.0]))
    assert tomllib.loads(text)["design"]["extensions"] == [[1, 2, 3], {"starts": [30, 0, 0], "mu": [1.0, 2.0]},
                                                          {"starts": [30, 0, 0], "mu": [1.0, 2.0]}]


def test_a_budget_below_one_start_is_one_line(tmp_path, capsys):
    run = plan_store(tmp_path)
    assert cli.main(["plan", str(run), "--budget", "2"]) == 2            # 3 mu per new start
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--budget" in err[0] and "3 mu" in err[0], err
