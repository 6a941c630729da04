"""The notebook example of docs/analysis.md runs as written (public API of rvlp_analysis only) and
gives the numbers the package gives; `rvlp-analyze report --json` prints exactly summary.json;
an unwritable analysis directory is refused with one line."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rvlp_analysis import synthetic
from rvlp_analysis.dedup import brute_force

DOC = Path(__file__).resolve().parents[2] / "docs" / "analysis.md"


def notebook_code() -> str:
    text = DOC.read_text()
    m = re.search(r"<!-- notebook-example -->\n```python\n(.*?)```", text, re.S)
    assert m, "docs/analysis.md lost its notebook example"
    return m.group(1)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("nb") / "runs" / "demo"
    svals = range(260, 341, 4)          # a small population: the whole analysis takes seconds
    counts = {s: int(round(60 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + 3 for s in svals}
    synthetic.synthetic_campaign(str(d / "store.h5"), counts_by_s=counts, mus=(0.2, 1.0), unsettled=0.05, seed=5)
    return d


def test_notebook_example_runs_and_agrees_with_the_package(run_dir, monkeypatch, capsys):
    import matplotlib
    matplotlib.use("Agg")
    code = notebook_code()
    imported = set(re.findall(r"^(?:from|import) (\w+)", code, re.M))
    assert imported <= {"rvlp_analysis", "matplotlib", "numpy"}, imported      # public API, no simulation
    monkeypatch.chdir(run_dir.parent.parent)
    ns = {}
    exec(compile(code, str(DOC), "exec"), ns)
    out = capsys.readouterr().out
    assert "mu = 1: " in out and "distinct states" in out and "phi_rlp (max of S) = 0." in out
    assert (run_dir.parent.parent / "S_phi.png").stat().st_size > 10_000
    # the deduplication of the example is the definition's (brute force, same linkage)
    ref = brute_force(ns["minima"], ns["store"].width, 0.2, linkage=ns["states"].linkage)
    assert ns["states"].n_states == ref.n_states
    assert np.isfinite(ns["fit"].phi_peak) and 0.5 < ns["fit"].phi_peak < 0.95
    assert np.sum(np.isfinite(ns["S"])) >= 6


def _strict(text):
    def no_constants(name):
        raise ValueError(f"non-JSON constant {name}")
    return json.loads(text, parse_constant=no_constants)


def test_report_json_prints_exactly_summary_json(run_dir, capsys):
    from rvlp_analysis import cli
    assert cli.main(["report", str(run_dir), "--json", "--bootstrap", "10", "--mu", "1.0"]) == 0
    out = capsys.readouterr().out
    written = (run_dir / "analysis" / "summary.json").read_text()
    assert out == written + "\n"                      # nothing else on stdout (warnings go to stderr)
    s = _strict(out)                                  # strict JSON: missing estimates are null, not NaN
    assert s["mu"] == [1.0] and "omega" in s and s["phi_rlp"][0] is not None


def test_report_refuses_an_unwritable_analysis_directory(tmp_path):
    synthetic.synthetic_campaign(str(tmp_path / "store.h5"), counts_by_s={300: 20, 304: 20}, seed=3)
    (tmp_path / "analysis").write_text("not a directory")
    r = subprocess.run([sys.executable, "-m", "rvlp_analysis.cli", "report", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "is not a directory" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "analysis").read_text() == "not a directory"


def test_a_demo_size_campaign_gets_one_note_instead_of_a_warning_per_mu(tmp_path):
    """Too few runs for a coincidence in 6 bins at any mu (the demo): one `note` line saying what
    such a campaign can show, no per-mu warnings on the terminal; report.md keeps the details."""
    synthetic.synthetic_campaign(str(tmp_path / "store.h5"), mus=(0.2, 1.0), seed=8,
                                 counts_by_s={s: 30 for s in range(260, 341, 4)},
                                 strata=[(260, 300), (304, 340)], n_per_stratum=[12, 12])
    r = subprocess.run([sys.executable, "-m", "rvlp_analysis.cli", "report", str(tmp_path), "--bootstrap", "5"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rvlp-analyze: note: a campaign this small (24 settled runs"), lines
    assert "peak of the max(Eq. (1), Hill-2 bound) estimate" in r.stdout
    md = (tmp_path / "analysis" / "report.md").read_text()
    assert md.count("fitted the max(Eq. (1), Hill-2 bound) estimate (") == 2     # one per mu
