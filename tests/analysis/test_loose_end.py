"""phi_rvlp measured (rvlp_analysis.loose_end): the flank models on exact data, and synthetic
stores with a KNOWN Omega(phi) and a known zero of S (synthetic.omega_runs)."""
import math
import warnings

import numpy as np
import pytest

from rvlp_analysis import entropy as ent
from rvlp_analysis import loose_end as le
from rvlp_analysis import synthetic as syn
from rvlp_analysis.omega import estimate_omega
from rvlp_analysis.store import open_store


# ------------------------------------------------------------------ the flank models on exact data
def test_linear_flank_zero_and_no_scatter():
    phi = np.arange(0.66, 0.721, 0.01)
    s = 150.0 * (phi - 0.652)
    fit = le.select_flank(phi, s, np.full(len(phi), 0.1))
    assert fit.model == "linear" and fit.tau == 0.0
    assert le.flank_zero(fit, phi[0], phi[-1]) == pytest.approx(0.652, abs=1e-9)


def test_quadratic_chosen_only_when_the_curvature_is_significant():
    phi = np.arange(0.66, 0.731, 0.01)
    rng = np.random.default_rng(3)
    sig = np.full(len(phi), 0.1)
    curved = 9.0 - 4000.0 * (phi - 0.71) ** 2        # zero at 0.71 - sqrt(9/4000) = 0.66257
    fit = le.select_flank(phi, curved + sig * rng.standard_normal(len(phi)), sig)
    assert fit.model == "quadratic"
    assert le.flank_zero(fit, phi[0], phi[-1]) == pytest.approx(0.71 - math.sqrt(9 / 4000), abs=0.003)
    straight = 150.0 * (phi - 0.652) + sig * rng.standard_normal(len(phi))
    assert le.select_flank(phi, straight, sig).model == "linear"


def test_scatter_tau_is_estimated():
    """Residuals drawn with sigma 0.1 and an extra scatter 0.8: the ML tau is ~0.8 (mean over
    replicates within 25 %), and 0 when there is no extra scatter."""
    phi = np.arange(0.62, 0.741, 0.01)
    rng = np.random.default_rng(5)
    sig = np.full(len(phi), 0.1)
    taus = [le.fit_flank(phi, 100 * (phi - 0.6) + rng.normal(0, math.hypot(0.1, 0.8), len(phi)), sig,
                         "linear").tau for _ in range(40)]
    assert np.mean(taus) == pytest.approx(0.8, rel=0.25)
    flat = le.fit_flank(phi, 100 * (phi - 0.6), sig, "linear")
    assert flat.tau == 0.0 and flat.chi2 == pytest.approx(0.0, abs=1e-18)


def test_falling_flank_has_no_zero_and_too_few_bins_give_none():
    phi = np.arange(0.67, 0.711, 0.01)
    fit = le.select_flank(phi, 8.0 - 20 * (phi - 0.67), np.full(len(phi), 0.1))   # S rises towards loose
    assert math.isnan(le.flank_zero(fit, phi[0], phi[-1]))
    assert le.select_flank(phi[:3], np.ones(3), np.full(3, 0.1)) is None


# ---------------------------------------------------------------- synthetic stores, known answers
LINEAR_ZERO = 0.655


def _linear_s(x):
    return np.where(x < 0.705, 150 * (x - LINEAR_ZERO), 150 * (0.705 - LINEAR_ZERO) - 120 * (x - 0.705))


def _measure(tmp_path, s_of_phi, width, seed=1, **kw):
    edges = np.round(np.arange(0.60, 0.80001, width), 6)
    pops, runs, truth = syn.omega_runs(s_of_phi, edges, basin=4, fraction=0.3, seed=seed, **kw)
    path = syn.transition_store(tmp_path / "store.h5", populations=pops, runs=runs, mu=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        store = open_store(path)
        est = estimate_omega(store, 1.0, edges=edges, n_boot=200)
    s, sig, _, _ = ent.estimate_series(est, "design")
    r = store.results[1.0]
    return le.measure_phi_rvlp(est, ent.peak_location(est.centers, s, sig), float(r.phi[r.settled].min())), truth


def test_store_with_a_linear_flank_recovers_the_known_zero(tmp_path):
    got, truth = _measure(tmp_path, _linear_s, 0.01)
    assert truth[np.searchsorted(np.arange(0.60, 0.8, 0.01), 0.65)] == 1      # one state in the zero's bin
    assert got.status == "measured" and got.model == "linear", got.reason
    assert got.phi_rvlp == pytest.approx(LINEAR_ZERO, abs=0.002)
    assert got.ci[0] - 0.001 <= LINEAR_ZERO <= got.ci[1] + 0.001
    d = got.as_dict(power_law={"phi_rvlp": None, "error": None, "reason": "x"})
    assert d["within_width_target"] is True and d["ci_width"] <= 0.02 and d["paper"] == 0.675
    assert d["loosest_minimum"] >= 0.65 and d["power_law"]["reason"] == "x"


def test_store_with_a_concave_flank_chooses_the_quadratic(tmp_path):
    zero = 0.705 - math.sqrt(9 / 4000)
    got, _ = _measure(tmp_path, lambda x: 9 - 4000 * (x - 0.705) ** 2, 0.005)
    assert got.status == "measured" and got.model == "quadratic", got.reason
    assert got.phi_rvlp == pytest.approx(zero, abs=0.002)
    # the linear flank would put it looser (the chord of a concave S): that is the systematic
    assert got.systematic[0] < -0.003 and got.systematic[1] == 0.0


def test_store_where_s_does_not_reach_zero_before_the_loosest_minima(tmp_path):
    """S = 5 (150 states per bin of 0.005) down to 0.675, no state looser: phi_rvlp null, and the
    reason states it with the lower bound on S where the minima end."""
    flat = lambda x: np.where(x < 0.675, -np.inf, np.where(x < 0.735, 5.0, 5 - 100 * (x - 0.735)))
    got, _ = _measure(tmp_path, flat, 0.005)
    assert got.phi_rvlp is None and got.status in ("no_zero", "open_interval")
    assert "does not reach zero before the loosest minima" in got.reason or got.status == "open_interval"
    d = got.as_dict()
    assert d["loosest_minimum"] >= 0.675
    assert d["loosest_resolved_lower"]["s_lower95"] > 4.0       # S >= ~4.8 at the loose end, not ~0
    assert "S >= " in d["loose_end_bounds"]


def test_store_with_loose_isolated_minima_reports_the_contradiction(tmp_path):
    """The flank falls to zero at 0.655, but twelve isolated minima (one configuration each, so
    never resolved) lie at 0.612-0.632: S >= 0 there, so the extrapolated zero is a contradiction."""
    got, _ = _measure(tmp_path, _linear_s, 0.005, extra_phi=np.linspace(0.612, 0.632, 12), extra_basin=1)
    assert got.status == "contradiction" and got.phi_rvlp is None
    assert "contradiction" in got.reason and got.zero_extrapolated == pytest.approx(LINEAR_ZERO, abs=0.003)
    assert got.loosest_minimum < 0.633
    assert any(r["model_below_bound"] for r in got.unresolved)


def test_zero_far_below_every_minimum_is_an_extrapolation(tmp_path):
    """The same linear flank (zero at 0.655), but no state looser than 0.685: the fitted zero lies
    0.03 below the loosest minimum, across bins without a run -- null, status extrapolated, the
    value kept for diagnosis; with the states down to the zero it is measured (test above)."""
    cut = lambda x: np.where(x < 0.685, -np.inf, _linear_s(x))
    got, _ = _measure(tmp_path, cut, 0.005)
    assert got.loosest_minimum >= 0.685
    assert got.status == "extrapolated" and got.phi_rvlp is None and got.ci is None
    assert got.zero_extrapolated == pytest.approx(LINEAR_ZERO, abs=0.006)
    assert "extrapolation over bins without a single run" in got.reason and "S >= " in got.reason


def test_no_peak_gives_null():
    class Est:
        mu, edges = 1.0, np.array([0.6, 0.61])
        centers = np.array([0.605])
    got = le.measure_phi_rvlp(Est(), float("nan"), 0.6)
    assert got.phi_rvlp is None and got.status == "no_peak"
