"""Statics against the DEM, both ways: bridges (and single disks) judged stable stay put when
relaxed with high friction; bridges judged unstable collapse.

The bed is a floor row of touching disks with a second row, with vacancies, in its pockets: rigid
enough not to yield under one bridge.  The DEM runs at mu = 10 with tangential damping (see
rvlp_hpc/growth/relax.py: without it, the ringing tangential springs of a suddenly loaded bridge can
shake loose bridges with small normal forces).
"""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from bridges_dem import random_bridge, rough_bed  # noqa: E402

from rvlp_hpc.growth.relax import DEFAULT_GAMMA_T  # noqa: E402

dem = pytest.importorskip("rvlp_hpc.dem")

WIDTH = 8
MU = 10.0
# The elastic settling of a bridge is ~ mg/kn = 5e-6 D.  A stable bridge moves less than STAY; an
# unstable one moves more than FALL (some fall a long way, some are caught by a bed disk after a
# short roll: both are a collapse of the bridge as built, a thousand times the elastic scale).
STAY = 1e-3
FALL = 5e-3
# Judged-stable bridges are drawn with a margin: the DEM starts them from rest with unloaded
# tangential springs, and bridges with small normal forces (min N < ~0.2 mg) can be shaken loose by
# that transient although their statics is fine (measured in docs/growth.md).
NMIN_STABLE = 0.25
MU_STABLE = 1.5


def _settle(points):
    model = dem.ContactModel(mu=MU, gamma_t=DEFAULT_GAMMA_T)
    res = dem.settle(points, model, width=float(WIDTH))
    d = res.positions - points
    d[:, 0] -= WIDTH * np.round(d[:, 0] / WIDTH)
    return res, np.hypot(d[:, 0], d[:, 1])


def _collect(rng, bed, want_stable, k):
    out = []
    while len(out) < k:
        al, be, f, mu = random_bridge(bed, WIDTH, rng)
        nmin = min(f[0], f[2], f[4])
        if want_stable and nmin > NMIN_STABLE and mu < MU_STABLE:
            out.append((al, be, f))
        if not want_stable and nmin < -0.05:
            out.append((al, be, f))
    return out


@pytest.fixture(scope="module")
def bed():
    rng = np.random.default_rng(5)
    b = rough_bed(WIDTH, rng)
    res, disp = _settle(b)
    assert res.status == "settled" and disp.max() < 1e-3      # the bed alone stands
    return b


@pytest.mark.parametrize("case", range(6))
def test_judged_stable_bridges_stay_put(bed, case):
    rng = np.random.default_rng(100 + case)
    (al, be, f), = _collect(rng, bed, True, 1)
    res, disp = _settle(np.vstack([bed, al, be]))
    assert res.status == "settled"
    assert disp[-2:].max() < STAY, (f, disp[-2:])
    # the relaxed bridge carries the statics forces: its contacts need at most the predicted mu
    mu_pred = max(abs(f[1]) / f[0], abs(f[3]) / f[2], abs(f[5]) / f[4])
    n = len(bed)
    c = res.contacts
    sel = (c.i >= n) | (c.j >= n)
    ratio = np.abs(c.ft[sel]) / c.fn[sel]
    assert ratio.max() == pytest.approx(mu_pred, rel=0.05, abs=0.02)


@pytest.mark.parametrize("case", range(6))
def test_judged_unstable_bridges_collapse(bed, case):
    rng = np.random.default_rng(200 + case)
    (al, be, f), = _collect(rng, bed, False, 1)
    res, disp = _settle(np.vstack([bed, al, be]))
    assert disp[-2:].max() > FALL, (f, disp[-2:])
