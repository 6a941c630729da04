"""Model parameters, geometry against the issue's definitions, validation of bad input."""
import math

import numpy as np
import pytest

from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice.model import LatticeModel, canonical_state, rotate, row_patterns


def test_left_sites_k5_match_the_issue():
    m = LatticeModel()
    assert set(m.left_offsets) == {(-5, -1), (-5, -2), (-4, -3), (-4, -4), (-3, -4), (-2, -5),
                                   (-1, -5)}
    assert set(m.right_offsets) == {(-dx, dy) for dx, dy in m.left_offsets}


@pytest.mark.parametrize("k,tau", [(4, 0.0), (5, 0.7), (7, 0.3), (10, 0.95)])
def test_supports_and_exclusion_by_definition(k, tau):
    m = LatticeModel(resolution=k, tau=tau)
    for dx in range(-k - 2, k + 3):
        for dy in range(-k - 2, 0):
            d2 = dx * dx + dy * dy
            assert ((dx, dy) in m.left_offsets) == (dx < 0 and k * k <= d2 < (k + tau) ** 2)
            assert ((dx, dy) in m.right_offsets) == (dx > 0 and k * k <= d2 < (k + tau) ** 2)
    assert all(dx * dx + dy * dy < k * k for dx, dy in m.exclusion_offsets)
    assert len([o for o in m.exclusion_offsets if o[1] == 0]) == 2 * k - 1


def _cyclic_ok(mask, w, k):
    cols = [c for c in range(w) if mask >> c & 1]
    return all(min((a - b) % w, (b - a) % w) >= k for a in cols for b in cols if a != b)


@pytest.mark.parametrize("k,width", [(2, 2), (3, 3), (4, 4), (5, 3)])
def test_row_patterns_are_all_admissible_rows(k, width):
    m = LatticeModel(resolution=k, width=width)
    w = m.columns
    expected = [mask for mask in range(1 << w) if _cyclic_ok(mask, w, k)]
    assert sorted(row_patterns(m)) == expected


def test_row_pattern_count_formula_k5():
    # number of k-subsets of a 20-cycle with gaps >= 5: n/(n-k(g-1)) * C(n-k(g-1), k)
    n, g = 20, 5
    total = 1 + sum(n * math.comb(n - d * (g - 1), d) // (n - d * (g - 1)) for d in range(1, 5))
    assert len(row_patterns(LatticeModel())) == total == 276


def test_canonical_state_is_rotation_invariant():
    w = 20
    rows = (0b1000010001, 0b100000000000001, 0, 1 << 19, 0b11)
    canon, t = canonical_state(rows, w)
    assert tuple(rotate(r, t, w) for r in rows) == canon
    for s in range(w):
        assert canonical_state(tuple(rotate(r, s, w) for r in rows), w)[0] == canon


def test_phi_and_positions():
    m = LatticeModel()
    # all 20 disks at j = 0 would give h = 1 D: phi = 20 pi/4 / 4
    assert m.phi(0) == pytest.approx(20 * math.pi / 16)
    s = 137
    h = 2 * np.mean(0.5 + np.array([s / 20] * 20) / 5)
    assert m.phi(s) == pytest.approx(20 * math.pi / 4 / (4 * h))
    assert m.height_sum_of_phi(m.phi(s)) == pytest.approx(s)
    pos = m.positions(np.array([[0, 0], [7, 3]]))
    np.testing.assert_allclose(pos, [[0.0, 0.5], [1.4, 1.1]])


@pytest.mark.parametrize("kwargs,word", [
    ({"n": 0}, "n"), ({"n": -3}, "n"), ({"resolution": 1}, "resolution"),
    ({"tau": 1.0}, "tau"), ({"tau": -0.1}, "tau"), ({"tau": "x"}, "tau"),
    ({"width": 1}, "width"), ({"floor_rows": 0}, "floor_rows"), ({"n": 2.5}, "n"),
    ({"resolution": 20}, "columns"),
])
def test_bad_parameters_raise_user_error(kwargs, word):
    with pytest.raises(UserError, match=word):
        LatticeModel(**kwargs)
