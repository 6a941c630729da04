"""summary.json never says more than the evidence: fit_verdict gives the reason a fitted number is null."""
from types import SimpleNamespace

from rvlp_analysis.report import fit_verdict


def _fit(chi2_red, n_bins=20, at_bound=()):
    return SimpleNamespace(chi2_red=chi2_red, n_bins=n_bins, errors={"at_bound": list(at_bound)})


def test_acceptable_fit_gives_numbers():
    assert fit_verdict(_fit(1.1), "phi_rvlp") is None
    assert fit_verdict(_fit(1.1), "phi_max") is None


def test_rejected_fit_or_parameter_at_bound_is_null_with_reason():
    why = fit_verdict(_fit(11.0), "phi_rvlp")           # the paper campaign: chi2/dof 11-22
    assert why is not None and "rejected" in why and "11.00" in why
    assert "at its bound" in fit_verdict(_fit(1.0, at_bound=["phi_rvlp"]), "phi_rvlp")
    assert fit_verdict(_fit(1.0, at_bound=["phi_rcp"]), "phi_rvlp") is None
    assert "phi_rcp" in fit_verdict(_fit(1.0, at_bound=["phi_rcp"]), "phi_max")   # argmax uses all
    assert fit_verdict(None, "phi_rvlp") == "no fit"
    # p = 0.01 boundary: 15 dof, chi2/dof 2.04 -> p ~ 0.01
    assert fit_verdict(_fit(1.5), "phi_rvlp") is None and fit_verdict(_fit(2.5), "phi_rvlp") is not None
