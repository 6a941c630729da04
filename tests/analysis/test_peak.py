"""The phi_rlp locator (entropy.peak_location, peak_interval) on S curves with a known maximum, and
the systematic band (peak_systematic) computed from a calibration table."""
import json

import numpy as np
import pytest

from rvlp_analysis import entropy as ent
from rvlp_analysis import peak_systematic as psys

PHI = np.round(np.arange(0.605, 0.866, 0.01), 3)
TRUE_MAX = 0.7234


def _s(phi):
    return 10.0 - 400.0 * (phi - TRUE_MAX) ** 2


def test_exact_parabola_is_located_exactly():
    assert ent.peak_location(PHI, _s(PHI), np.full(len(PHI), 0.1)) == pytest.approx(TRUE_MAX, abs=1e-9)


def test_noisy_curve_mean_and_spread_of_the_located_maximum():
    rng = np.random.default_rng(5)
    sig = np.full(len(PHI), 0.15)
    got = [ent.peak_location(PHI, _s(PHI) + sig * rng.standard_normal(len(PHI)), sig) for _ in range(400)]
    assert abs(np.mean(got) - TRUE_MAX) < 0.002          # measured -0.0001
    # measured 0.0072; the old 7-bin window gives 0.0051 here: the price of the narrower window
    assert np.std(got) < 0.009


def test_outlier_bin_with_a_huge_error_bar_does_not_capture_the_peak():
    """A loose bin (0.655) whose S is 2 above the true maximum but with sigma_S = 1.5 (one
    coincidence): the old locator jumps to it, the new one stays at the true maximum."""
    s, e = _s(PHI), np.full(len(PHI), 0.1)
    k = int(np.argmin(np.abs(PHI - 0.655)))
    s[k], e[k] = _s(TRUE_MAX) + 2.0, 1.5
    assert abs(ent.top_bin_peak(PHI, s, e) - 0.655) < 0.01         # captured by the outlier
    assert ent.peak_location(PHI, s, e) == pytest.approx(TRUE_MAX, abs=0.002)
    # and its error bar is what decides: with a small error the outlier is believed
    e[k] = 0.05
    assert abs(ent.peak_location(PHI, s, e) - 0.655) < 0.021


def test_bins_without_an_error_are_not_used_and_nothing_usable_is_nan():
    s, e = _s(PHI), np.full(len(PHI), 0.1)
    k = int(np.argmin(np.abs(PHI - 0.805)))
    s[k], e[k] = 50.0, np.nan
    assert ent.peak_location(PHI, s, e) == pytest.approx(TRUE_MAX, abs=1e-9)
    assert np.isnan(ent.peak_location(PHI, np.full(len(PHI), np.nan), e))


def test_bootstrap_interval_covers_the_truth_at_about_the_nominal_rate():
    rng = np.random.default_rng(8)
    sig = np.full(len(PHI), 0.2)
    cover, widths = [], []
    for _ in range(60):
        s = _s(PHI) + sig * rng.standard_normal(len(PHI))
        boot = np.exp(s[None, :] + sig[None, :] * rng.standard_normal((100, len(PHI))))
        p, (lo, hi) = ent.peak_interval(PHI, s, sig, boot)
        assert lo <= p <= hi or abs(p - np.clip(p, lo, hi)) < 0.003
        cover.append(lo <= TRUE_MAX <= hi)
        widths.append(hi - lo)
    # measured 1.00: the replicates add noise to an already noisy S, so the interval is ~sqrt(2)
    # wider than needed (conservative)
    assert np.mean(cover) >= 0.9
    assert 0.01 < np.median(widths) < 0.05               # measured 0.033
    p, ci = ent.peak_interval(PHI, _s(PHI), sig, np.exp(_s(PHI))[None, :].repeat(10, 0))
    assert np.isnan(ci[0]) and np.isnan(ci[1])           # < 20 replicates: no interval


def _table(tmp_path):
    t = {"N=6,mu=1": {"n": 6, "mu": 1.0, "true_peak": 0.637, "hill2_peak": 0.637,
                      "allocations": [{"new": {"median_error": -0.003}}, {"new": {"median_error": 0.002}}]},
         "N=8,mu=1": {"n": 8, "mu": 1.0, "true_peak": 0.681, "hill2_peak": 0.638,
                      "allocations": [{"new": {"median_error": -0.006}}, {"new": {"median_error": None}}]},
         "N=6,mu=0.2": {"n": 6, "mu": 0.2, "true_peak": 0.625, "hill2_peak": 0.635,
                        "allocations": [{"new": {"median_error": 0.12}}]},
         "conventions": {"source": "test", "relative_shift": {"h2y": [0, 0], "band": [0.01, 0.02],
                                                               "surface": [0.04, 0.05]}}}
    path = tmp_path / "t.json"
    path.write_text(json.dumps(t))
    return psys.load(str(path))


def test_systematic_band_from_a_calibration_table(tmp_path):
    table = _table(tmp_path)
    band, comp, why = psys.systematic(0.72, 2.0, "design", "h2y", table)
    assert why is None
    # truth - estimate: 0 (included), +0.003, -0.002, +0.043 (Hill-2), +0.006
    assert comp["heterogeneity"] == pytest.approx([-0.002, 0.043])
    assert comp["censuses"] == ["N=6,mu=1", "N=8,mu=1"]
    assert comp["convention"] == pytest.approx([0.0, 0.72 * 0.05])
    assert band == pytest.approx([-0.002, 0.043 + 0.036])
    # a low-friction phi_rlp is calibrated on the low-friction census only
    _, comp, _ = psys.systematic(0.72, 0.05, "design", "h2y", table)
    assert comp["censuses"] == ["N=6,mu=0.2"] and comp["heterogeneity"] == pytest.approx([-0.12, 0.0])    # 0, -0.12, -0.01
    _, comp, _ = psys.systematic(0.75, 1.0, "design", "surface", table)      # surface is the high end
    assert comp["convention"] == pytest.approx([0.75 * (1 / 1.045 - 1), 0.75 * (1.05 / 1.045 - 1)])


def test_split_estimate_is_calibrated_on_its_own_entries_without_the_hill2_offset(tmp_path):
    """Entries of the abundance-split estimate (key suffix, "estimator") serve that estimate only;
    its band has no Hill-2 offset (the split tends to the true count at full coverage)."""
    table = dict(_table(tmp_path))
    table["N=8,mu=1,design_abund5"] = {"n": 8, "mu": 1.0, "estimator": "design_abund5", "true_peak": 0.681,
                                       "hill2_peak": 0.638, "allocations": [{"new": {"median_error": -0.004}},
                                                                           {"new": {"median_error": 0.002}}]}
    band, comp, why = psys.systematic(0.74, 1.0, "design_abund5", "h2y", table)
    assert why is None and comp["censuses"] == ["N=8,mu=1,design_abund5"]
    assert comp["heterogeneity"] == pytest.approx([-0.002, 0.004])
    _, comp, _ = psys.systematic(0.74, 1.0, "design", "h2y", table)        # the unsplit entries as before
    assert "N=8,mu=1,design_abund5" not in comp["censuses"] and comp["heterogeneity"][1] == pytest.approx(0.043)
    why = psys.systematic(0.74, 1.0, "design_abund3", "h2y", table)[2]
    assert why.startswith("the band is calibrated for") and "design_abund5" in why
    path = tmp_path / "w.json"
    psys.write_calibration(str(path), 8, 1.0, 0.681, 0.638, [], estimator="design_abund5")
    psys.write_calibration(str(path), 8, 1.0, 0.681, 0.638, [])
    assert set(psys.load(str(path))) == {"N=8,mu=1,design_abund5", "N=8,mu=1"}


def test_systematic_is_null_with_a_reason_where_it_cannot_be_computed(tmp_path):
    table = _table(tmp_path)
    assert psys.systematic(0.7, 1.0, "omega", "h2y", table)[2].startswith("the band is calibrated for")
    assert psys.systematic(None, 1.0, "design", "h2y", table)[0] is None
    assert psys.systematic(0.7, 1.0, "design", "h2y", None)[2] == "no calibration table"
    assert "unusable" in psys.systematic(0.7, 1.0, "design", "nonsense", table)[2]


def test_committed_calibration_table_has_the_censuses_and_the_conventions():
    table = psys.load()
    assert {"N=6,mu=1", "N=8,mu=1"} <= set(table)
    assert set(table["conventions"]["relative_shift"]) == {"h2y", "band", "surface"}
    for key in ("N=6,mu=1", "N=8,mu=1"):
        assert len(table[key]["allocations"]) >= 4
        for a in table[key]["allocations"]:
            assert a["new"]["replicates"] >= 50 and 0 <= a["new"]["within_0.01"] <= 1
    band, comp, why = psys.systematic(0.74, 1.0, "design", "h2y", table)
    assert why is None and band[0] <= 0 < band[1]
    from rvlp_analysis.omega import DEFAULT_ABUNDANT_HITS, design_estimator_name
    default = design_estimator_name(DEFAULT_ABUNDANT_HITS)        # the report's default is calibrated
    band, comp, why = psys.systematic(0.74, 1.0, default, "h2y", table)
    assert why is None and band[0] <= 0 < band[1] and all(k.endswith(default) for k in comp["censuses"])


def test_analysis_choices_add_to_the_band(tmp_path):
    """The report's third part: phi_rlp re-located under other bin widths and linkage widens the
    band by exactly those offsets (lo <= 0 <= hi), named per choice in the components."""
    from rvlp_analysis import choices
    table = _table(tmp_path)
    peaks = {"bin_width_half": 0.70, "bin_width_double": 0.725, "single_linkage": None}
    off = choices.offsets(0.72, peaks)
    assert off == pytest.approx([-0.02, 0.005])
    assert choices.offsets(0.72, {"a": None}) == [0.0, 0.0]
    base, comp0, _ = psys.systematic(0.72, 2.0, "design", "h2y", table)
    band, comp, why = psys.systematic(0.72, 2.0, "design", "h2y", table, {"offsets": off, "peaks": peaks})
    assert why is None and "analysis" not in comp0
    assert band == pytest.approx([base[0] - 0.02, base[1] + 0.005])
    assert comp["analysis"] == pytest.approx(off) and comp["analysis_peaks"] == peaks
