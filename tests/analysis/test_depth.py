"""Depth (rvlp_analysis.depth): the first d draws of every stratum are an exact equal-allocation
sub-campaign, analysed with exact design weights; benchmarks/depth_intervals.py on a synthetic store."""
import importlib.util
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from rvlp_analysis import depth, synthetic as syn
from rvlp_analysis.errors import AnalysisError
from rvlp_analysis.omega import estimate_omega
from rvlp_analysis.store import open_store, start_strata
from rvlp_hpc.lattice.sampling import start_order

ROOT = Path(__file__).resolve().parents[2]


def test_draw_index_of_the_paper_to_deep_extension():
    """Within a stratum the ids increase with the draw (start_order; random layered allocations
    are checked in tests/campaign/test_allocation.py): the paper -> deep extension (500 -> 1250 per
    stratum), as one grown layer or as two, keeps the first 500 draws as the old ids."""
    for layers in (([500] * 3, [1250] * 3), ([1250] * 3,)):
        order = start_order(*layers)
        draws = depth.draw_index(start_strata(np.array(layers))).tolist()
        assert draws == [j for j, _ in order]
        assert draws[:1500] == [j for j, _ in start_order([500] * 3)]


def _edges():
    return np.round(np.arange(0.60, 0.80001, 0.01), 6)


def _runs(seed=2):
    s = lambda x: np.where(x < 0.705, 150 * (x - 0.655), 7.5 - 120 * (x - 0.705))
    return syn.omega_runs(s, _edges(), basin=4, fraction=0.3, seed=seed)[:2]


def _estimate(path, d=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        store = open_store(path)
        if d is not None:
            store = depth.prefix_store(store, d)
        return store, estimate_omega(store, 1.0, edges=_edges(), n_boot=20)


def test_prefix_equals_a_campaign_of_the_first_d_draws(tmp_path):
    """The prefix of d draws per stratum analyses exactly as a store holding only those runs:
    same per-bin design estimate (weights N_k/m_k of the subset), same runs; the design rewritten."""
    pops, runs = _runs()
    full = syn.transition_store(tmp_path / "full.h5", populations=pops, runs=runs, mu=1.0)
    # the smallest stratum is a census (capped), as a job file caps: d = 400 is above it
    assert min(len(r) for r in runs) == min(pops) < 400 < max(len(r) for r in runs)
    for d in (40, 400):
        cut = syn.transition_store(tmp_path / f"cut{d}.h5", populations=pops, runs=[r[:d] for r in runs], mu=1.0)
        sub, est = _estimate(full, d)
        _, ref = _estimate(cut)
        assert est.n_settled == ref.n_settled == sum(min(len(r), d) for r in runs)
        np.testing.assert_array_equal(est.n_runs, ref.n_runs)
        fin = np.isfinite(ref.design)
        assert fin.sum() >= 5
        np.testing.assert_array_equal(fin, np.isfinite(est.design))
        np.testing.assert_allclose(est.design[fin], ref.design[fin], rtol=1e-12)
        np.testing.assert_allclose(est.first, ref.first, rtol=1e-12)
        n = np.minimum([len(r) for r in runs], d)
        assert sub.design.n_starts.tolist() == n.tolist() and sub.design.allocation.tolist() == [n.tolist()]
        np.testing.assert_allclose(sub.design.inclusion_probability, n / np.asarray(pops, float))
    # d beyond every stratum: the whole store
    whole, est_all = _estimate(full, 10_000)
    _, est_full = _estimate(full)
    assert whole.results[1.0].n_rows == est_full.n_rows
    np.testing.assert_array_equal(est_all.n_runs, est_full.n_runs)
    with pytest.raises(AnalysisError, match=">= 1"):
        depth.prefix_store(whole, 0)


def _load_benchmark():
    spec = importlib.util.spec_from_file_location("depth_intervals", ROOT / "benchmarks" / "depth_intervals.py")
    mod = importlib.util.module_from_spec(spec)
    import sys
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    return mod


def test_depth_benchmark_table_figure_and_bad_input(tmp_path, capsys):
    pops, runs = _runs(3)
    run = tmp_path / "run"
    syn.transition_store(run / "store.h5", populations=pops, runs=runs, mu=1.0)
    bench = _load_benchmark()
    md, png, js = tmp_path / "d.md", tmp_path / "d.png", tmp_path / "d.json"
    assert bench.main([str(run), "--draws", "20", "200", "--bootstrap", "30", "--out-md", str(md),
                       "--out-png", str(png), "--out-json", str(js)]) == 0
    rows = json.loads(js.read_text())["rows"]
    assert [r["draws"] for r in rows] == [20, 200]
    small, big = rows
    assert small["settled"] < big["settled"] and big["bins_two_sided"] >= small["bins_two_sided"]
    assert big["phi_rvlp"] == pytest.approx(0.655, abs=0.005)       # the known zero at full depth
    assert "| 200 | 1 |" in md.read_text() and png.stat().st_size > 20_000
    capsys.readouterr()
    assert bench.main([str(run), "--draws", "5", "--mu", "0.3"]) == 2
    assert "no results for mu = 0.3" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        bench.main([str(run), "--draws", "0"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--draws: must be >= 1" in err
