"""The sampling planner (rvlp_analysis.planner, `rvlp-analyze plan`) on synthetic stores whose best
allocation is known, its optimiser against brute force, and the job file it writes."""
import itertools
import tomllib

import numpy as np
import pytest
from scipy.optimize import brentq

from rvlp_analysis import cli, planner
from rvlp_analysis.store import open_store
from rvlp_analysis.synthetic import transition_store

JOB = """[run]
directory = "runs/x"
batch_size = 8

[lattice]
n = 20

[design]
seed = 4
strata = 3
starts_per_stratum = 40

[dem]
mu = [1.0]
kn = 2e5
"""


def peak_runs(n_runs, tag, n_states=12):
    """Dense, repeated runs around phi 0.76 (they locate the maximum of S there)."""
    return [(0.745 + 0.01 * (i % 4), f"{tag}-{i % n_states}") for i in range(n_runs)]


def loose_runs(n_runs, phi, tag):
    """Distinct states (no repeat) in the bin of `phi`."""
    return [(phi, f"{tag}-{i}") for i in range(n_runs)]


def write(tmp_path, runs, populations=(1000, 1000, 1000), name="run"):
    path = tmp_path / name / "store.h5"
    transition_store(str(path), populations=populations, runs=runs, job_toml=JOB)
    return open_store(path)


def test_loose_target_goes_to_the_only_stratum_that_reaches_the_loose_end(tmp_path):
    store = write(tmp_path, [loose_runs(10, 0.655, "a") + [(None, None)] * 2 + peak_runs(28, "p0"),
                             peak_runs(40, "p1"), peak_runs(40, "p2")])
    plan = planner.plan_allocation(store, 120, target="loose")
    assert plan.allocation.tolist() == [120, 0, 0]
    mp = plan.per_mu[0]
    assert abs(mp.phi_peak - 0.76) < 0.02
    b = int(np.flatnonzero(mp.target)[0])
    assert mp.target.sum() == 1 and abs(mp.centers[b] - 0.655) < 1e-9
    # the measured transition: 10 of stratum 0's 40 runs (2 unsettled count) end in the loose bin
    assert mp.gain[:, b].tolist() == [0.25, 0.0, 0.0]
    assert not mp.two_sided[b] and mp.states[b] >= 10 * 9 / 6         # no repeat: >= its 95 % lower limit
    # the peak target never pays for stratum 0's loose runs
    peak = planner.plan_allocation(store, 120, target="peak")
    assert peak.allocation.sum() == 120 and peak.objective_after < peak.objective_before


def test_peak_contenders_by_hand():
    """A bin far from the window joins the peak target when its 95 % upper end reaches the largest
    lower end of any bin; one-sided bins (no repeat) and empty bins do not."""
    lo = np.array([0.0, 12.0, 40.0, 300.0, 310.0, 100.0, 20.0])
    hi = np.array([0.0, np.inf, 900.0, 330.0, 340.0, 309.0, 30.0])
    assert planner.peak_contenders(lo, hi).tolist() == [False, False, True, True, True, False, False]
    centers = np.array([0.70, 0.72, 0.73, 0.76, 0.77, 0.78, 0.85])
    n = np.array([0, 5, 9, 500, 400, 200, 3])
    rivals = planner.peak_contenders(lo, hi)
    assert planner.target_bins(centers, n, 0.765, "peak", rivals).tolist() == \
        [False, False, True, True, True, True, False]             # the window 0.745-0.785, and 0.73
    assert planner.target_bins(centers, n, 0.765, "peak").tolist() == \
        [False, False, False, True, True, True, False]            # without contenders: the window only
    assert planner.target_bins(centers, n, 0.765, "loose", rivals).tolist() == \
        [False, True, True, False, False, False, False]           # `loose` ignores them
    assert not planner.peak_contenders([np.nan, 3.0], [np.inf, np.inf]).any()


def test_peak_target_serves_a_contender_outside_the_window(tmp_path):
    """Stratum 2 alone reaches a bin at 0.705 whose few runs (8, two repeats) leave its upper bound
    above the peak's: the peak plan must pay for it (the low-mu case of the deep scan)."""
    contender = [(0.705, f"c-{i}") for i in (0, 0, 1, 1, 2, 3, 4, 5)]
    store = write(tmp_path, [peak_runs(40, "p0"), peak_runs(40, "p1"), contender + peak_runs(32, "p2")])
    plan = planner.plan_allocation(store, 120, target="peak")
    mp = plan.per_mu[0]
    b = int(np.argmin(np.abs(mp.centers - 0.705)))
    assert abs(mp.phi_peak - 0.76) < 0.02 and mp.target[b] and mp.two_sided[b]
    assert plan.allocation.sum() == 120 and plan.allocation.argmax() == 2
    assert plan.objective_after < plan.objective_before


def test_two_equal_loose_bins_split_the_budget_evenly(tmp_path):
    store = write(tmp_path, [loose_runs(6, 0.655, "a") + peak_runs(34, "p0"),
                             loose_runs(6, 0.675, "b") + peak_runs(34, "p1"), peak_runs(40, "p2")])
    plan = planner.plan_allocation(store, 100, target="loose")
    assert plan.allocation.tolist() == [50, 50, 0]


def test_planning_states_by_hand():
    """The number of states a bin is planned with: D^ where a state was hit twice, else
    max(d, n (n - 1)/6, T^ / c^ of the nearest bin with a repeat)."""
    states, two_sided = planner.planning_states(
        centers=np.array([0.65, 0.66, 0.67, 0.70]), design=np.array([np.inf, np.inf, 50.0, np.inf]),
        basin=np.array([1.0, 1.0, 4.0, 1.0]), first=np.array([400.0, 40.0, 200.0, 4000.0]),
        n_runs=np.array([3.0, 5.0, 10.0, 30.0]), n_obs=np.array([3.0, 5.0, 8.0, 30.0]))
    assert states.tolist() == [100.0, 10.0, 50.0, 1000.0] and two_sided.tolist() == [False, False, True, False]
    states, _ = planner.planning_states(np.array([0.65, 0.7]), np.array([np.inf, np.inf]), np.ones(2),
                                        np.array([50.0, 60.0]), np.array([30.0, 2.0]), np.array([30.0, 2.0]))
    assert states.tolist() == [145.0, 60.0]                 # no repeat anywhere: c = 1


def test_unequal_bins_get_the_analytic_optimum(tmp_path):
    """Bin A: 4 runs of stratum 0 (P = 0.1), bin B: 8 runs of stratum 1 (P = 0.2), neither with a
    repeat, planned with D_A, D_B: F(a) = 2 D_A/(4 + 0.1 a)^2 + 2 D_B/(8 + 0.2 (B - a))^2."""
    store = write(tmp_path, [loose_runs(4, 0.655, "a") + peak_runs(36, "p0"),
                             loose_runs(8, 0.675, "b") + peak_runs(32, "p1"), peak_runs(40, "p2")])
    budget = 200
    plan = planner.plan_allocation(store, budget, target="loose")
    mp = plan.per_mu[0]
    (ba, bb), = [np.flatnonzero(mp.target)]
    assert mp.gain[:, ba].tolist() == [0.1, 0, 0] and mp.gain[:, bb].tolist() == [0, 0.2, 0]
    da, db = mp.states[ba], mp.states[bb]
    assert da >= 4 and db >= 8 * 7 / 6
    f = lambda a: 2 * da / (4 + 0.1 * a) ** 2 + 2 * db / (8 + 0.2 * (budget - a)) ** 2
    ints = np.arange(budget + 1)
    best = int(ints[np.argmin([f(a) for a in ints])])
    cont = brentq(lambda a: -2 * 0.1 * 2 * da / (4 + 0.1 * a) ** 3 + 2 * 0.2 * 2 * db / (8 + 0.2 * (budget - a)) ** 3,
                  0, budget)
    assert plan.allocation.tolist() == [best, budget - best, 0]
    assert abs(best - cont) <= 1 and 0 < best < budget
    assert plan.objective_after == pytest.approx(f(best), rel=1e-12)


def test_a_full_stratum_spills_over_to_the_next_best(tmp_path):
    """One loose bin fed by stratum 0 (P = 0.25) and stratum 1 (P = 0.05): every new start should go
    to stratum 0, but it holds only 5 more configurations."""
    store = write(tmp_path, [loose_runs(10, 0.655, "a") + peak_runs(30, "p0"),
                             loose_runs(2, 0.655, "b") + peak_runs(38, "p1"), peak_runs(40, "p2")],
                  populations=(45, 1000, 1000))
    plan = planner.plan_allocation(store, 50, target="loose")
    assert plan.capacity.tolist() == [5, 960, 960]
    assert plan.allocation.tolist() == [5, 45, 0]


def test_optimiser_matches_brute_force():
    rng = np.random.default_rng(1)
    for _ in range(25):
        k, t, budget = 3, 4, int(rng.integers(5, 25))
        gain = rng.uniform(0, 0.3, (k, t)) * (rng.uniform(size=(k, t)) < 0.7)
        n = rng.integers(1, 20, t).astype(float)
        states = n * rng.uniform(0.5, 30, t)
        cap = rng.integers(0, budget, k)
        if ((gain > 0).any(axis=1) * cap).sum() < budget:
            cap[np.argmax((gain > 0).any(axis=1))] = budget
        a = planner.solve(gain, n, states, cap, budget)
        assert a.sum() == budget and np.all((0 <= a) & (a <= cap))
        best = min(planner.objective(np.array(c), gain, n, states)
                   for c in itertools.product(*(range(int(m) + 1) for m in cap)) if sum(c) == budget)
        assert planner.objective(a, gain, n, states) == pytest.approx(best, rel=1e-9)


def test_plan_writes_an_extension_of_the_stores_job(tmp_path, capsys):
    write(tmp_path, [loose_runs(10, 0.655, "a") + peak_runs(30, "p0"), peak_runs(40, "p1"),
                     peak_runs(40, "p2")])
    out = tmp_path / "plan.toml"
    assert cli.main(["plan", str(tmp_path / "run"), "--budget", "30", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "plan: 30 new starts" in said and f"wrote {out}" in said
    new, old = tomllib.loads(out.read_text()), tomllib.loads(JOB)
    assert new["design"].pop("extensions") == [[30, 0, 0]]
    assert new == old                                   # nothing else changed, types kept
    # once more: refused without --force, nothing changed; with --force it appends nothing twice
    before = out.read_bytes()
    assert cli.main(["plan", str(tmp_path / "run"), "--budget", "30", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and out.read_bytes() == before
    # stdout without --out: the same job text; --figure draws the plan
    fig = tmp_path / "plan.png"
    assert cli.main(["plan", str(tmp_path / "run"), "--budget", "30", "--figure", str(fig)]) == 0
    assert capsys.readouterr().out == out.read_text()
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_extension_job_keeps_earlier_extensions(tmp_path):
    job = JOB.replace("starts_per_stratum = 40", "starts_per_stratum = 40\nextensions = [[1, 2, 3]]")
    path = tmp_path / "run" / "store.h5"
    transition_store(str(path), populations=(1000,) * 3, job_toml=job,
                     runs=[loose_runs(10, 0.655, "a") + peak_runs(30, "p0"), peak_runs(40, "p1"), peak_runs(40, "p2")])
    store = open_store(path)
    text = planner.extension_job(store, planner.plan_allocation(store, 7), ["a header"])
    assert text.startswith("# a header\n")
    assert tomllib.loads(text)["design"]["extensions"] == [[1, 2, 3], [7, 0, 0]]


@pytest.mark.parametrize("argv,hint", [
    (["--budget", "0"], "--budget"),
    (["--budget", "2000000"], "--budget"),
    (["--budget", "5000"], "--budget"),                    # more than the configurations not drawn
    (["--budget", "10", "--target", "bogus"], "--target"),
    (["--budget", "10", "--mu", "3"], "mu"),
    (["--budget", "10", "--out", "x.txt"], "--out"),
    (["--budget", "10", "--out", "nodir/x.toml"], "--out"),
    (["--budget", "10", "--target", "peak"], "peak"),      # no repeat anywhere: no maximum of S
])
def test_bad_plans_are_one_line(tmp_path, capsys, monkeypatch, argv, hint):
    write(tmp_path, [loose_runs(10, 0.655, "a"), loose_runs(10, 0.745, "b"), loose_runs(10, 0.765, "c")])
    monkeypatch.chdir(tmp_path)
    try:
        code = cli.main(["plan", "run"] + argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and hint in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_store_without_a_campaign_job_is_refused(tmp_path, capsys):
    path = tmp_path / "run" / "store.h5"
    transition_store(str(path), populations=(100,) * 2, runs=[peak_runs(20, "p"), loose_runs(5, 0.655, "a")])
    assert cli.main(["plan", str(tmp_path / "run"), "--budget", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "job" in err[0]
