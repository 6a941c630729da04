"""The compiled shortcuts of the contact law give the same numbers as the general form: the
undamped coefficient records (gamma_t = 0, compiled without the damping terms) against the damped
records holding gamma_t = 0, and the floor's written-out contact against contact_force with
n = (0, 1), both sub-models of the history, bit for bit (== , so up to the sign of a zero)."""
import numpy as np
import pytest
from numba import njit

from rvlp_hpc.dem import ContactModel
from rvlp_hpc.dem import kernels as K
from rvlp_hpc.dem.starts import deposition_starts


def damped_twin(c):
    """The same coefficients in the record type of a damped tangential spring."""
    twin = K.HertzCoefficients if K.is_hertz(c) else K.Coefficients
    return twin(*c)


@pytest.mark.parametrize("law,kn", [("hooke", 2e5), ("hertz", 2e6)])
@pytest.mark.parametrize("history", ["rotate", "project"])
def test_undamped_record_runs_bit_for_bit_as_the_damped_one_at_zero_damping(law, kn, history):
    model = ContactModel(mu=0.5, law=law, kn=kn, history=history)
    c = model.coefficients()
    assert type(c) is {"hooke": K.UndampedCoefficients, "hertz": K.HertzUndampedCoefficients}[law]
    assert not K.damps_tangentially(c) and K.damps_tangentially(damped_twin(c))
    assert type(ContactModel(mu=0.5, law=law, kn=kn, gamma_t=1.0).coefficients()) is type(damped_twin(c))
    start = deposition_starts(1, 20, seed=3)[0]
    n = 20
    ctl = K.Control(1e-4, 30000, 25, -1.0, 1e-2, 1e-3, 10, 0.05, 0.05, 0.15, False, 1)
    out = []
    for record in (c, damped_twin(c)):
        x, y = start[:, 0].copy(), start[:, 1].copy()
        pi, pj = K.build_list(x, y, 4.0, 0.15, False)
        m = len(pi)
        pl = (K.RotatingPairList(pi, pj, np.zeros(m)) if model.rotates_history
              else K.PairList(pi, pj, np.zeros(m), np.zeros(m)))
        d = K.Disks(x, y, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))
        res = K.run(d, pl, 4.0, record, ctl, np.zeros((0, n, 6)))
        out.append((res, d))
    (a, da), (b, db) = out
    assert a.steps == b.steps == 30000 and a.rebuilds == b.rebuilds > 0
    for f in da._fields:
        assert np.array_equal(getattr(da, f), getattr(db, f)), f
    for f in ("fx", "fy", "tq"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert np.max(np.abs(da.om)) > 1e-3 and np.any(da.fh != 0.0)     # friction at work, floor too


@njit(cache=True)
def floor_both(y, vx, vy, om, h, c, dt, update):
    """floor_term and the general contact with n = (0, 1) and the history (h, 0) it writes out."""
    a = K.floor_term(y, vx, vy, om, h, c, dt, update)
    fx, fy, tor, hv, fn, ft = K.contact_force(0.0, 1.0, 0.5 - y, vx, vy, 0.5 * om, (h, 0.0),
                                              K.FLOOR_MEFF, c, dt, update)
    return a, (fx, fy, -0.5 * tor, hv[0], fn, ft, 0.5 - y)


@pytest.mark.parametrize("gamma_t", [0.0, 30.0])
@pytest.mark.parametrize("law,kn,mu", [("hooke", 2e5, 0.5), ("hooke", 2e5, 0.0), ("hertz", 2e6, 1.0)])
def test_floor_term_is_the_general_contact_with_the_floors_normal(gamma_t, law, kn, mu):
    c = ContactModel(mu=mu, law=law, kn=kn, gamma_t=gamma_t).coefficients()
    rng = np.random.default_rng(5)
    capped = 0
    for k in range(3000):
        y = 0.5 - rng.uniform(0, 2e-3)
        vx, vy, om = rng.normal(0, 0.3, 3)
        h = rng.normal(0, 2e-4) if k % 7 else 0.0
        for update in (True, False):
            a, b = floor_both(y, vx, vy, om, h, c, 1e-4, update)
            assert a == b, (y, vx, vy, om, h, update)
        capped += mu > 0 and abs(a[0]) == pytest.approx(mu * a[1], rel=1e-12)
    assert mu == 0 or capped > 20                                   # the cap was exercised
