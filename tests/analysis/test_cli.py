"""`rvlp-analyze`: report, tapping, eos, dedup; bad input gives one line and exit 2."""
import json
import os
import subprocess
import sys

import h5py
import pytest

from rvlp_analysis import cli, entropy, synthetic, tapping

PY = sys.executable


def _run(*args):
    return subprocess.run([PY, "-m", "rvlp_analysis.cli", *args], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    synthetic.synthetic_campaign(str(d / "store.h5"), mus=(0.05, 2.0), unsettled=0.05, seed=21)
    (d / "job.toml").write_text("# synthetic store\n")
    return d


def test_report_writes_figures_summary_and_markdown(run_dir, capsys):
    assert cli.main(["report", str(run_dir), "--bootstrap", "25"]) == 0
    out = run_dir / "analysis"
    s = json.loads((out / "summary.json").read_text())
    for key in ("mu", "phi_rlp", "phi_rlp_ci", "phi_rlp_reason", "phi_rvlp", "phi_rvlp_reason", "power_law",
                "phi_convention", "n_starts", "n_settled", "n_distinct"):
        assert key in s, key
    assert s["mu"] == [0.05, 2.0] and s["phi_convention"] == "h2y"
    for m, p, ci, why in zip(s["mu"], s["phi_rlp"], s["phi_rlp_ci"], s["phi_rlp_reason"]):
        assert ci[0] <= p <= ci[1] and why is None
        # phi_rlp is the maximum of the measured S that the report quotes
        assert p == pytest.approx(s["phi_peak_by_estimator"][repr(m)][s["estimator"][0]]["peak"])
        pl = s["power_law"][repr(m)]
        f = pl["fit"]
        assert set(f) >= {"A", "phi_rvlp", "phi_rcp", "alpha", "beta"}
        assert f["phi_rvlp"]["value"] < p < f["phi_rcp"]["value"]
        assert (pl["phi_max"] is None) == (pl["reason"] is not None)     # null exactly with a reason
    assert (s["phi_rvlp"] is None) == (s["phi_rvlp_reason"] is not None)
    # every phi_rlp with a systematic band (offsets lo <= 0 <= hi) or null with the reason
    assert isinstance(s["phi_rlp_systematic_source"], str) and "census" in s["phi_rlp_systematic_source"]
    for p, est, band, comp, why in zip(s["phi_rlp"], s["estimator"], s["phi_rlp_systematic"],
                                       s["phi_rlp_systematic_components"], s["phi_rlp_systematic_reason"]):
        assert (band is None) == (why is not None)
        if est == "design":
            assert band[0] <= 0 <= band[1] and band[1] > band[0]
            parts = [comp["heterogeneity"], comp["convention"], comp.get("analysis", [0.0, 0.0])]
            assert band == pytest.approx([sum(x[0] for x in parts), sum(x[1] for x in parts)])
            assert comp["analysis"][0] <= 0 <= comp["analysis"][1]
            assert set(comp["analysis_peaks"]) == {"bin_width_half", "bin_width_double", "single_linkage"}
        else:
            assert "calibrated for the 'design'" in why
    assert all(n <= st for n, st in zip(s["n_settled"], s["n_starts"]))
    for name in s["figures"].values():
        assert (out / name).stat().st_size > 10_000
    md = (out / "report.md").read_text()
    assert "0.772" in md and "0.675" in md and "Ours against the paper" in md
    assert "systematic [lo, hi]" in md
    # phi_rvlp measured (issue 13): a number with its interval, or null with the reason, per mu
    assert "φ_rvlp: where the measured S reaches zero" in md
    for m, v, ci, why in zip(s["mu"], s["phi_rvlp_measured"], s["phi_rvlp_measured_ci"],
                             s["phi_rvlp_measured_reason"]):
        d = s["loose_end"][repr(m)]
        assert (v is None) == (why is not None) == (ci is None)
        assert d["phi_rvlp"] == v and d["paper"] == 0.675 and d["loosest_minimum"] > 0
        assert set(d["power_law"]) == {"phi_rvlp", "error", "reason"}
        assert (d["power_law"]["phi_rvlp"] is None) == (d["power_law"]["reason"] is not None)
        if v is not None:
            assert ci[0] <= v <= ci[1] and v <= d["loosest_minimum"] + d["bin_width"]


def test_report_refuses_store_of_another_campaign(run_dir, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    os.symlink(run_dir / "store.h5", other / "store.h5")
    (other / "job.toml").write_text("[campaign]\nname = 'different'\n")
    r = _run("report", str(other))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "another campaign" in r.stderr and "Traceback" not in r.stderr


def test_partial_campaign_is_analysed_with_a_warning(tmp_path):
    synthetic.synthetic_campaign(str(tmp_path / "store.h5"), keep_fraction=0.6, complete=False, seed=4)
    r = _run("report", str(tmp_path), "--bootstrap", "10")
    assert r.returncode == 0, r.stderr
    assert "rvlp-analyze: warning: campaign is not complete" in r.stderr
    assert (tmp_path / "analysis" / "summary.json").exists()


def test_tapping_and_eos_json():
    r = _run("tapping", "--entropy", "paper", "--dphi", "0.05", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert set(d) >= {"dphi", "steady_phi", "sequence"}
    assert d["steady_phi"] == pytest.approx(tapping.steady_state(entropy.PAPER, 0.05), abs=1e-12)
    assert d["sequence"][-1] == pytest.approx(d["steady_phi"], abs=1e-6)
    r = _run("eos", "--entropy", "paper", "--json")
    d = json.loads(r.stdout)
    assert d["phi_beta_zero"] == pytest.approx(entropy.PAPER.phi_max, abs=1e-10)
    assert len(d["phi"]) == len(d["beta_conf"]) == 200


def test_tapping_and_eos_from_a_run(run_dir, capsys):
    assert cli.main(["tapping", "--entropy", str(run_dir), "--dphi", "0.02", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert 0.6 < d["steady_phi"] < 0.95
    assert cli.main(["eos", "--entropy", str(run_dir), "--mu", "0.05", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["model"]["phi_rvlp"] < d["phi_beta_zero"] < d["model"]["phi_rcp"]
    assert cli.main(["dedup", str(run_dir), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["2.0"]["distinct"] <= d["2.0"]["settled"]


@pytest.mark.parametrize("kind", ["missing", "text", "hdf5", "truncated", "dupe", "nosettled", "flag", "convention",
                                  "abundant"])
def test_bad_input_one_line_exit_2(run_dir, tmp_path, kind):
    d = tmp_path / "bad"
    d.mkdir()
    args = ["report", str(d)]
    if kind == "missing":
        pass
    elif kind == "text":
        (d / "store.h5").write_text("hello")
    elif kind == "hdf5":
        with h5py.File(d / "store.h5", "w") as f:
            f["a"] = 1
    elif kind == "truncated":
        data = (run_dir / "store.h5").read_bytes()
        (d / "store.h5").write_bytes(data[: len(data) // 3])
    elif kind == "dupe":
        (d / "store.h5").write_bytes((run_dir / "store.h5").read_bytes())
        with h5py.File(d / "store.h5", "a") as f:
            a = f["results/mu_0.05/start_id"][()]
            a[-1] = a[0]
            f["results/mu_0.05/start_id"][...] = a
    elif kind == "nosettled":
        synthetic.synthetic_campaign(str(d / "store.h5"), unsettled=1.0, seed=2)
    elif kind == "flag":
        args = ["tapping", "--entropy", "paper", "--dphi", "-1"]
    elif kind == "convention":
        args = ["report", str(run_dir), "--phi-convention", "top"]
    elif kind == "abundant":                 # A = 1 would count every state seen: no rare part
        args = ["report", str(run_dir), "--abundant-hits", "1"]
    r = _run(*args)
    assert r.returncode == 2, (kind, r.stdout, r.stderr)
    lines = [l for l in r.stderr.splitlines() if not l.startswith("rvlp-analyze: warning:")]
    assert len(lines) == 1 and lines[0].startswith("rvlp-analyze: error: "), r.stderr
    assert "Traceback" not in r.stderr


def test_never_imports_the_simulation():
    # numba is a dependency of the analysis since issue 12 (the deduplication's grid hash); the
    # simulation and MPI never are
    code = ("import sys, rvlp_analysis.cli, rvlp_analysis.report, rvlp_analysis.synthetic;"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rvlp_hpc', 'mpi4py')];"
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
