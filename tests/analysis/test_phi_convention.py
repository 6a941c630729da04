"""phi conventions (rvlp_analysis.phi_convention) against closed forms."""
import numpy as np
import pytest

from rvlp_analysis import phi_convention as pc
from rvlp_analysis.errors import AnalysisError

S3 = np.sqrt(3.0)


def _crystal(rows=5, per_row=4, x0=0.25):
    return np.array([(i + 0.5 * (r % 2) + x0, 0.5 + r * S3 / 2) for r in range(rows) for i in range(per_row)])


def test_triangular_crystal_closed_forms():
    """5 rows x 4 touching disks, width 4: h2y 20 pi/4 / (4 * 2<y>); surface: the top row's arcs
    add pi/8 to its centre height; band: up to the top row's centres (its contact points, the
    lowest points of the surface): 16 disks + 4 half disks in 4 x y_top."""
    p = _crystal()
    yt = 0.5 + 4 * S3 / 2
    assert pc.phi_of(p, 4.0, "h2y") == pytest.approx(20 * np.pi / 4 / (4 * 2 * p[:, 1].mean()), rel=1e-14)
    assert pc.phi_of(p, 4.0, "h2y") == pytest.approx(0.879682, abs=1e-6)
    assert pc.phi_of(p, 4.0, "surface") == pytest.approx(5 * np.pi / (4 * (yt + np.pi / 8)), rel=1e-12)
    assert pc.phi_of(p, 4.0, "band") == pytest.approx((16 + 2) * np.pi / 4 / (4 * yt), rel=1e-12)


def test_monolayer_and_translation_invariance():
    """4 touching disks on the floor: h2y = band = pi/4; surface = pi/4 / (1/2 + pi/8). Shifting
    every x by any amount (across the periodic seam) changes nothing."""
    p = np.array([(i + 0.5, 0.5) for i in range(4)])
    assert pc.phi_of(p, 4.0, "h2y") == pytest.approx(np.pi / 4)
    assert pc.phi_of(p, 4.0, "band") == pytest.approx(np.pi / 4, rel=1e-12)
    assert pc.phi_of(p, 4.0, "surface") == pytest.approx(np.pi / 4 / (0.5 + np.pi / 8), rel=1e-12)
    rng = np.random.default_rng(0)
    c = _crystal()
    c[:, 1] += rng.uniform(0, 0.05, len(c))              # a disordered top: band < crystal
    for conv in pc.CONVENTIONS:
        ref = pc.phi_of(c, 4.0, conv)
        for shift in (0.123, 2.9, 3.999):
            q = c.copy()
            q[:, 0] = (q[:, 0] + shift) % 4.0
            assert pc.phi_of(q, 4.0, conv) == pytest.approx(ref, rel=1e-5)


def test_band_minimum_is_exact_between_separated_disks():
    """Top disk raised by t above a touching pair: the lowest surface point is the arc
    intersection of the two lower disks at their centre height, not a grid point."""
    p = np.array([(0.5, 0.5), (1.5, 0.5), (2.5, 0.5), (3.5, 0.5), (1.0, 0.5 + S3 / 2)])
    # surface minimum: where the floor disks touch away from the raised one (x = 3, 0): y = 0.5
    area = 4 * np.pi / 8 + 0.0      # band [0, 0.5]: 4 half disks; the raised disk lies above 0.5
    assert pc.phi_of(p, 4.0, "band") == pytest.approx(area / (4 * 0.5), rel=1e-12)
    assert pc._band_area(np.array([0.5]), 1.0) == pytest.approx(np.pi / 4, rel=1e-14)
    assert pc._band_area(np.array([0.5]), 0.75) == pytest.approx(np.pi / 8 + 0.25 * np.sqrt(0.1875)
                                                                 + 0.25 * np.arcsin(0.5), rel=1e-12)


def test_unknown_convention_is_an_error():
    with pytest.raises(AnalysisError, match="unknown phi convention"):
        pc.phi_of(_crystal(), 4.0, "top")


def test_with_convention_recomputes_minima_and_starts(tmp_path):
    """A store in another convention: every settled minimum's and every start's phi is the
    convention's phi of its stored positions; h2y returns the store itself."""
    from rvlp_analysis import store, synthetic
    path, *_ = synthetic.synthetic_campaign(str(tmp_path / "store.h5"), seed=3)
    st = store.open_store(path)
    assert pc.with_convention(st, "h2y") is st
    sv = pc.with_convention(st, "surface")
    for mu, res in sv.results.items():
        ok = res.settled
        pos = st.results[mu].positions[ok]
        assert np.allclose(res.phi[ok], [pc.phi_of(p, st.width, "surface") for p in pos], rtol=1e-12)
    assert np.allclose(sv.starts.phi_lattice[:5], [pc.phi_of(p, st.width, "surface") for p in st.starts.positions[:5]])
    with pytest.raises(AnalysisError, match="unknown phi convention"):
        pc.with_convention(st, "top")
