"""Entropy models, fit, tapping (Eq. 2) and the equation of state, against independent numerics:
a Beta-function series (analytic), adaptive QUADPACK, and closed forms."""
import math

import numpy as np
import pytest
from scipy import integrate, special

from rvlp_analysis import entropy as ent
from rvlp_analysis import tapping as tap
from rvlp_analysis.errors import AnalysisError

STEEP = ent.PowerLawEntropy(A=60.0, phi_rvlp=0.70, phi_rcp=0.86, alpha=0.5, beta=0.3)  # Omega up to e^20


def _series(m, lo, moment):
    """int_lo^b phi^moment exp(A (phi-a)^al (b-phi)^be) dphi, phi = a + L t:
    exp(.) = sum_k (A L^(al+be))^k t^(k al) (1-t)^(k be) / k!, integrated with incomplete Beta
    functions (lower limit t0), for moment 0 and 1. Returns log of the integral."""
    a, b = m.support
    L = b - a
    t0 = (max(lo, a) - a) / L
    c = m.A * L ** (m.alpha + m.beta)
    total = 0.0
    for k in range(400):
        p, q = k * m.alpha + 1, k * m.beta + 1
        coef = math.exp(k * math.log(c) - math.lgamma(k + 1)) if k else 1.0
        # upper tails with the complementary regularised incomplete Beta (no cancellation)
        i0 = special.beta(p, q) * special.betaincc(p, q, t0)
        if moment:
            term = a * i0 + L * special.beta(p + 1, q) * special.betaincc(p + 1, q, t0)
        else:
            term = i0
        total += coef * term
        if k > 5 and coef * special.beta(p, q) < 1e-18 * total:
            break
    return math.log(total * L)


@pytest.mark.parametrize("m", [ent.PAPER, STEEP])
@pytest.mark.parametrize("lo", [0.5, 0.6751, 0.72, 0.80, 0.8599])
def test_integrals_against_beta_series_and_quadpack(m, lo):
    logz, mean = m.log_integrals([lo])
    z_ref = _series(m, lo, 0)
    m1_ref = _series(m, lo, 1)
    assert logz[0] == pytest.approx(z_ref, abs=1e-11)
    assert mean[0] == pytest.approx(math.exp(m1_ref - z_ref), rel=1e-12)
    a, b = m.support
    smax = m.s_max
    q, _ = integrate.quad(lambda x: math.exp(float(m.S(x)) - smax), max(lo, a), b, epsabs=0,
                          epsrel=1e-13, limit=500)
    assert logz[0] == pytest.approx(math.log(q) + smax, abs=1e-10)


def test_tabulated_integrals_exact_piecewise():
    phi = np.array([0.66, 0.68, 0.70, 0.74, 0.75, 0.80, 0.85])
    s = np.array([3.0, 12.0, 25.0, 25.0 + 1e-9, 30.0, 18.0, 2.0])   # flat segment: the k -> 0 branch
    m = ent.TabulatedEntropy(phi, s)
    for lo in [0.6, 0.66, 0.695, 0.7405, 0.84]:
        logz, mean = m.log_integrals([lo])
        f = lambda x: math.exp(float(np.interp(x, phi, s)) - 30.0)
        pts = [p for p in phi if p > max(lo, phi[0])]
        z = integrate.quad(f, max(lo, phi[0]), phi[-1], points=pts[:-1], epsabs=0, epsrel=1e-13, limit=200)[0]
        m1 = integrate.quad(lambda x: x * f(x), max(lo, phi[0]), phi[-1], points=pts[:-1], epsabs=0,
                            epsrel=1e-13, limit=200)[0]
        assert logz[0] == pytest.approx(math.log(z) + 30.0, abs=1e-10)
        assert mean[0] == pytest.approx(m1 / z, rel=1e-12)
    with pytest.raises(AnalysisError):
        ent.TabulatedEntropy([0.7], [1.0])


def test_model_derivative_maximum_and_eos():
    m = ent.PAPER
    x = np.linspace(0.68, 0.86, 7)
    h = 1e-6
    assert np.allclose(m.dS(x), (m.S(x + h) - m.S(x - h)) / (2 * h), rtol=1e-6)
    # argmax S in closed form, beta_conf = 0 there by root finding
    assert m.phi_max == pytest.approx((0.28 * 0.87 + 0.15 * 0.675) / 0.43, rel=1e-15)
    assert ent.beta_zero(m) == pytest.approx(m.phi_max, abs=1e-12)
    # dphi/dE: "derived" is the numerical derivative of phi(E) = N v / (l_x h), h = 2 E / (N m g)
    n, lx, v = 20, 4.0, math.pi / 4
    phi_of_e = lambda e: n * v / (lx * 2 * e / n)
    for p in (0.7, 0.8):
        e = n * v / (lx * p) * n / 2
        num = (phi_of_e(e + 1e-6) - phi_of_e(e - 1e-6)) / 2e-6
        assert ent.dphi_dE(p, convention="derived") == pytest.approx(num, rel=1e-8)
        assert ent.dphi_dE(p, convention="paper") == pytest.approx(-16 * p * p / (n * n * math.pi), rel=1e-15)
    b = ent.beta_conf(m, x)
    assert np.all(b[x < m.phi_max] < 0) and np.all(b[x > m.phi_max] > 0)   # negative T below phi_rlp


def test_eq2_distribution_and_survival():
    m = STEEP
    a, b = m.support
    for pi in (0.65, 0.75, 0.83):
        lo = max(pi, a)
        total = integrate.quad(lambda x: float(tap.transition_pdf(m, pi, [x])[0]), lo, b,
                               epsabs=0, epsrel=1e-11, limit=300)[0]
        assert total == pytest.approx(1.0, rel=1e-9)
        assert tap.transition_pdf(m, pi, [lo - 0.01])[0] == 0.0
        s = tap.survival(m, pi, np.array([lo - 0.01, lo, 0.5 * (lo + b), b]))
        assert s[0] == pytest.approx(1.0) and s[1] == pytest.approx(1.0) and s[-1] == 0.0
        half = integrate.quad(lambda x: float(tap.transition_pdf(m, pi, [x])[0]), 0.5 * (lo + b), b,
                              epsabs=0, epsrel=1e-11, limit=300)[0]
        assert s[2] == pytest.approx(half, rel=1e-8)


def test_tap_sequence_and_steady_state():
    m = ent.PAPER
    seq = tap.tap_sequence(m, 0.05, n_taps=80)
    steady = tap.steady_state(m, 0.05)
    assert seq[0] == m.phi_rvlp and np.all(np.diff(seq[:10]) > 0) and np.all(np.diff(seq) >= -1e-15)      # compaction from the loosest state
    assert seq[-1] == pytest.approx(steady, abs=1e-9)
    assert float(tap.mean_final(m, steady - 0.05)[0]) == pytest.approx(steady, abs=1e-11)
    ds = [0.005, 0.02, 0.05, 0.1, 0.15]
    phis = [tap.steady_state(m, d) for d in ds]
    assert np.all(np.diff(phis) < 0)                              # stronger taps, looser packs
    # a tap that always lands below phi_rvlp samples all states: phi = <phi> over Omega
    big = tap.steady_state(m, 0.3)
    logz, mean = m.log_integrals([0.0])
    assert big == pytest.approx(mean[0], abs=1e-10)
    with pytest.raises(AnalysisError):
        tap.tap_sequence(m, -0.1)


def test_fit_recovers_known_parameters():
    truth = ent.PowerLawEntropy(A=40.0, phi_rvlp=0.66, phi_rcp=0.88, alpha=0.4, beta=0.25)
    rng = np.random.default_rng(3)
    phi = np.arange(0.675, 0.871, 0.01)
    err = np.full(len(phi), 0.05)
    s = truth.S(phi) + err * rng.standard_normal(len(phi))
    model, errors, chi2, nb = ent.fit_power_law(phi, s, err, rel_floor=0.0)
    for k, v in truth.params().items():
        assert abs(model.params()[k] - v) < 4 * errors[k] + 1e-9, k
    assert 0.3 < chi2 < 2.5
    assert abs(model.phi_max - truth.phi_max) < 0.005
    with pytest.raises(AnalysisError, match="at least 6 bins"):
        ent.fit_power_law(phi[:4], s[:4], err[:4])
