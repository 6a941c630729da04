"""The DEM against LAMMPS (PyPI lammps[mpi]) on the same starts; skipped when lammps is absent.

The physics is matched term by term (see rvlp_hpc/dem/lammps_peer.py), so single collisions agree
to round-off and chaotic 20-disk trajectories agree until round-off differences (~1e-14, other
summation order) have grown: ~x10 per 0.1 tau.  The peer is term by term for the projected
tangential history (ContactModel.history = "project", LAMMPS' pair gran/hooke/history); the
rotating default agrees with it to 2e-10 on the collision below (tests/dem/test_history.py)."""
import numpy as np
import pytest

from rvlp_hpc.dem import ContactModel, SettleParams, trajectory
from rvlp_hpc.dem import lammps_peer
from rvlp_hpc.dem.starts import deposition_starts

pytestmark = pytest.mark.skipif(not lammps_peer.available(), reason="lammps (PyPI lammps[mpi]) not installed")

FINE = SettleParams(dt=1e-5)
PROJECT = dict(history="project")


def both(pos, model, steps, every, width, params, **kw):
    st, a = trajectory(pos, model, steps, every=every, width=width, params=params, **kw)
    b = lammps_peer.lammps_trajectory(pos, model, steps, every=every, width=width, params=params, **kw)
    return a[..., :5], b[..., :5]


@pytest.mark.parametrize("mu,gamma_t", [(0.0, 0.0), (0.5, 0.0), (0.3, 20.0)])
def test_oblique_spinning_collision_agrees_with_lammps(mu, gamma_t):
    model = ContactModel(mu=mu, gamma_t=gamma_t, **PROJECT)
    pos = np.array([[3.0, 30.0], [3.9, 30.6]])
    vel = np.array([[0.8, 0.3], [-0.5, -0.4]])
    a, b = both(pos, model, 20000, 50, 10.0, FINE, velocities=vel, omegas=[2.0, -1.0])
    assert abs(a[-1, 0, 2] - 0.8) > 0.5                  # the disks did collide
    assert np.max(np.abs(a - b)) < 1e-12


@pytest.mark.parametrize("mu", [0.1, 1.0])
def test_floor_impact_slide_and_roll_agrees_with_lammps(mu):
    model = ContactModel(mu=mu, **PROJECT)
    a, b = both(np.array([[2.0, 0.6]]), model, 60000, 100, 10.0, FINE,
                velocities=np.array([[0.7, -0.5]]), omegas=[3.0])
    assert np.max(np.abs(a - b)) < 1e-11


@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_twenty_disk_pile_short_trajectory_agrees_with_lammps(mu):
    start = deposition_starts(1, 20, seed=3)[0]
    a, b = both(start, ContactModel(mu=mu, **PROJECT), 5000, 250, 4.0, SettleParams(dt=1e-4))
    assert np.max(np.abs(a[-1] - a[0])) > 0.01          # the pile moved
    assert np.max(np.abs(a - b)) < 1e-8
