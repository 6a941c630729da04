"""Job-file validation: every bad file gets one line naming the key, exit 2, nothing written."""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from rvlp_hpc.campaign.jobfile import compare, load_job, parse_job
from rvlp_hpc.cli import main
from rvlp_hpc.errors import UserError

from .conftest import RVLP, env_for, mpiexec_cmd, own_lines, write_job

GOOD = """\
[run]
directory = "runs/x"
[lattice]
n = 6
resolution = 3
width = 3
[design]
seed = 1
[dem]
mu = [0.2, 1.0]
"""


def tree_digest(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(root.rglob("*"))}


def edit(text: str, table: str, line: str) -> str:
    """Insert `line` at the top of [table] (overriding nothing: keys there are unique)."""
    return text.replace(f"[{table}]\n", f"[{table}]\n{line}\n", 1)


BAD = [  # (id, job text, words the message must contain)
    ("unknown-key", edit(GOOD, "dem", "frction = 0.3"), ["dem.frction", "unknown"]),
    ("unknown-table", GOOD + "[extra]\na = 1\n", ["job.extra"]),
    ("wrong-type-n", edit(GOOD.replace("n = 6\n", ""), "lattice", 'n = "six"'), ["lattice.n"]),
    ("bool-for-int", edit(GOOD, "design", "strata = true"), ["design.strata", "integer"]),
    ("float-for-int", edit(GOOD, "run", "batch_size = 2.5"), ["run.batch_size", "integer"]),
    ("n-zero", GOOD.replace("n = 6", "n = 0"), ["lattice.n"]),
    ("n-negative", GOOD.replace("n = 6", "n = -3"), ["lattice.n"]),
    ("mu-negative", GOOD.replace("mu = [0.2, 1.0]", "mu = [0.2, -1.0]"), ["dem.mu[1]", ">= 0"]),
    ("mu-empty", GOOD.replace("mu = [0.2, 1.0]", "mu = []"), ["dem.mu"]),
    ("mu-not-list", GOOD.replace("mu = [0.2, 1.0]", "mu = 0.5"), ["dem.mu", "list"]),
    ("mu-duplicate", GOOD.replace("mu = [0.2, 1.0]", "mu = [0.2, 0.2]"), ["dem.mu", "twice"]),
    ("mu-missing", GOOD.replace("mu = [0.2, 1.0]\n", ""), ["dem.mu", "required"]),
    ("dt-zero", edit(GOOD, "dem", "dt = 0.0"), ["dem.dt", "> 0"]),
    ("dt-negative", edit(GOOD, "dem", "dt = -1e-4"), ["dem.dt"]),
    ("dt-unstable", edit(GOOD, "dem", "dt = 0.01"), ["dem.dt", "stability"]),
    ("kn-zero", edit(GOOD, "dem", "kn = 0"), ["dem.kn"]),
    ("law-unknown", edit(GOOD, "dem", 'law = "rubber"'), ["dem.law"]),
    ("history-unknown", edit(GOOD, "dem", 'history = "spin"'), ["dem.history", "rotate, project"]),
    ("max-steps-zero", edit(GOOD, "dem", "max_steps = 0"), ["dem.max_steps"]),
    ("tau-out-of-range", edit(GOOD, "lattice", "tau = 1.5"), ["lattice.tau"]),
    ("backend-unknown", edit(GOOD, "run", 'backend = "nfs"'), ["run.backend"]),
    ("checkpoint-zero", edit(GOOD, "run", "checkpoint_interval = 0"), ["run.checkpoint_interval"]),
    ("starts-zero", edit(GOOD, "design", "starts_per_stratum = 0"), ["design.starts_per_stratum"]),
    ("seed-negative", GOOD.replace("seed = 1", "seed = -1"), ["design.seed"]),
    ("directory-missing", GOOD.replace('directory = "runs/x"\n', ""), ["run.directory"]),
    ("directory-empty", GOOD.replace('"runs/x"', '""'), ["run.directory"]),
    ("not-toml", GOOD + "this is = = not toml\n", ["not valid TOML"]),
    ("table-is-value", "run = 3\n[dem]\nmu = [0.1]\n", ["run must be a table"]),
]


@pytest.mark.parametrize("name,text,words", BAD, ids=[b[0] for b in BAD])
def test_bad_job_file_one_line_exit_2_nothing_written(tmp_path, capsys, name, text, words):
    job = tmp_path / "bad.toml"
    job.write_text(text)
    before = tree_digest(tmp_path)
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        rc = main(["run", str(job)])
    finally:
        os.chdir(old)
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rvlp: error:"), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert tree_digest(tmp_path) == before     # nothing written (no run directory created)


def test_missing_job_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_run_directory_below_a_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    job = tmp_path / "j.toml"
    job.write_text(GOOD.replace('"runs/x"', f'"{tmp_path}/afile/run"'))
    before = tree_digest(tmp_path)
    assert main(["run", str(job)]) == 2
    assert "is not a directory" in capsys.readouterr().err
    assert tree_digest(tmp_path) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_run_directory_unwritable(tmp_path, capsys):  # pragma: no cover - CI runs as root
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    job = tmp_path / "j.toml"
    job.write_text(GOOD.replace('"runs/x"', f'"{ro}/run"'))
    assert main(["run", str(job)]) == 2
    assert "not writable" in capsys.readouterr().err


def test_run_directory_read_only_filesystem(tmp_path, capsys):
    job = tmp_path / "j.toml"
    job.write_text(GOOD.replace('"runs/x"', '"/proc/rvlp-run"'))
    assert main(["run", str(job)]) == 2
    err = capsys.readouterr().err
    assert "run.directory" in err and len(err.strip().splitlines()) == 1


def test_run_directory_holding_other_files(tmp_path, capsys):
    d = tmp_path / "runs" / "x"
    d.mkdir(parents=True)
    (d / "precious.dat").write_text("do not touch")
    job = tmp_path / "j.toml"
    job.write_text(GOOD.replace('"runs/x"', f'"{d}"'))
    before = tree_digest(tmp_path)
    assert main(["run", str(job)]) == 2
    assert "holds no campaign" in capsys.readouterr().err
    assert tree_digest(tmp_path) == before


def test_compare_allows_only_extensions():
    base = parse_job(GOOD).content()
    more_starts = parse_job(edit(GOOD, "design", "starts_per_stratum = 20")).content()
    assert compare(base, more_starts) == ([], True)
    assert compare(more_starts, base) == (["design.starts_per_stratum"], False)
    more_mu = parse_job(GOOD.replace("[0.2, 1.0]", "[0.2, 1.0, 2.0]")).content()
    assert compare(base, more_mu) == ([], True)
    assert compare(more_mu, base) == (["dem.mu"], False)
    changed = parse_job(edit(GOOD, "dem", "kn = 1e5").replace("seed = 1", "seed = 2")).content()
    assert compare(base, changed) == (["dem.kn", "design.seed"], False)
    operational = parse_job(edit(GOOD, "run", "batch_size = 9\ncheckpoint_interval = 5.0")).content()
    assert compare(base, operational) == ([], False)


def test_campaign_id_ignores_extensions_and_operational_keys():
    a = parse_job(GOOD)
    b = parse_job(edit(GOOD.replace("[0.2, 1.0]", "[0.2, 1.0, 2.0]"), "design", "starts_per_stratum = 50"))
    c = parse_job(edit(GOOD, "run", "batch_size = 9"))
    d = parse_job(edit(GOOD, "dem", "gamma_n = 10.0"))
    e = parse_job(edit(GOOD, "run", "dispatcher_share = 0.0"))
    assert a.campaign_id() == b.campaign_id() == c.campaign_id() == e.campaign_id() != d.campaign_id()
    assert compare(a.content(), e.content()) == ([], False)


def test_campaign_id_of_the_paper_job_is_unchanged():
    """runs/paper was started (checkpoint/job.json) before run.dispatcher_share existed: a new
    operational key must neither change the id nor make the old content differ."""
    paper = load_job(Path(__file__).resolve().parents[2] / "jobs" / "paper.toml")
    assert paper.campaign_id() == "37e9cd22264ed734"
    old = {k: v for k, v in paper.content().items() if k != "run.dispatcher_share"}
    assert compare(old, paper.content()) == ([], False)


def test_good_job_values(tmp_path):
    job = write_job(tmp_path / "j.toml", "r", mu=(0.05, 2))
    j = load_job(job)
    assert j.mus == (0.05, 2.0) and j.lattice.n == 6 and j.settle.dt == 2e-4
    assert j.contact_for(2.0).mu == 2.0 and j.contact_for(2.0).kn == j.contact.kn == 2e4


@pytest.mark.mpi
@pytest.mark.mpio
@pytest.mark.parametrize("case", ["mu-negative", "unknown-key"])
def test_bad_job_under_mpiexec_every_rank_exits_cleanly(tmp_path, case):
    import subprocess
    text = dict((b[0], b[1]) for b in BAD)[case]
    job = tmp_path / "bad.toml"
    job.write_text(text)
    r = subprocess.run(mpiexec_cmd() + ["-n", "3"] + RVLP + ["run", str(job)], cwd=tmp_path,
                       env=env_for(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = own_lines(r.stderr)
    assert len(lines) == 1 and lines[0].startswith("rvlp: error:"), r.stderr
    assert "Traceback" not in r.stderr and "Abort" not in r.stderr + r.stdout
    assert not (tmp_path / "runs").exists()


def test_run_directory_left_by_a_kill_during_setup_counts_as_new(tmp_path):
    from rvlp_hpc.campaign.jobfile import check_run_directory
    d = tmp_path / "run"
    (d / "checkpoint").mkdir(parents=True)
    (d / "job.toml").write_text("whatever")
    job = parse_job(GOOD.replace('"runs/x"', f'"{d}"'))
    assert check_run_directory(job) == "new"
    (d / "checkpoint" / "lattice.json").write_text("{}")     # real campaign state: not new
    with pytest.raises(UserError, match="holds no campaign"):
        check_run_directory(job)


JOBS = Path(__file__).resolve().parents[2] / "jobs"


@pytest.mark.parametrize("name", sorted(p.name for p in JOBS.glob("*.toml")))
def test_shipped_job_files_are_valid(name):
    """Every job file in jobs/ parses and validates (a typo there would only surface on a cluster)."""
    job = load_job(JOBS / name)
    assert job.mus and job.lattice.n >= 1


def test_paper_job_is_the_papers_campaign():
    job = load_job(JOBS / "paper.toml")
    assert (job.lattice.n, job.lattice.resolution, job.lattice.width, job.lattice.floor_rows) == (20, 5, 4, 2)
    assert job.design.strata * job.design.starts_per_stratum == 20000
    assert job.mus == (0.05, 0.2, 1.0, 2.0)


def test_default_time_step_is_part_of_the_campaign_identity():
    """A changed DEM default is a changed campaign: a run directory stored under the old default
    time step (1e-4 tau before issue 12) refuses to resume with a job that leaves dem.dt to the default."""
    from rvlp_hpc.dem import SettleParams
    job = parse_job(GOOD)
    assert job.settle.dt == SettleParams().dt == 3e-4
    stored = dict(job.content(), **{"dem.dt": 1e-4})        # job.json written before the change
    bad, extends = compare(stored, job.content())
    assert bad == ["dem.dt"] and not extends
    explicit = parse_job(GOOD + "dt = 1e-4\n")               # stating the old step resumes it
    assert compare(stored, explicit.content()) == ([], False)
    assert job.campaign_id() != explicit.campaign_id()


def test_rotating_history_default_is_part_of_the_campaign_identity():
    """The tangential history's default became "rotate" (issue 12): a run directory stored before the
    key existed (its job.json content has no dem.history: it ran the projected history) refuses to
    resume with a job that leaves it to the default, naming dem.history; stating history = "project"
    gives the old content exactly (the key is omitted), so such directories resume bit for bit."""
    from rvlp_hpc.dem import ContactModel
    job = parse_job(GOOD)
    assert job.contact.history == ContactModel().history == "rotate"
    assert job.content()["dem.history"] == "rotate"
    old = parse_job(edit(GOOD, "dem", 'history = "project"'))
    assert "dem.history" not in old.content()
    stored = {k: v for k, v in job.content().items() if k != "dem.history"}     # job.json before the key
    assert stored == old.content()
    assert compare(stored, job.content()) == (["dem.history"], False)
    assert compare(stored, old.content()) == ([], False)
    assert job.campaign_id() != old.campaign_id()


def test_every_stored_campaign_keeps_its_identity():
    """Every job file of the repository names history = "project" (their run directories hold runs of
    the projected history): their campaign ids are the ones of before the key (as listed in docs)."""
    root = Path(__file__).resolve().parents[2] / "jobs"
    ids = {p.stem: load_job(str(p)).campaign_id() for p in sorted(root.glob("*.toml"))}
    assert ids["paper"] == ids["deep_tail"] == "37e9cd22264ed734"
    assert ids["demo"] == "4df217533d272f38" and ids["census_n8"] == "c5ea06d57019cf78"
    for p in root.glob("*.toml"):
        assert load_job(str(p)).contact.history == "project", p.name
