"""The preloaded start of a stored pack (issue 14): equilibrium at the first DEM step (net force per disk)
and contacts the displacement created outside the network.

    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/check_preload.py PACK.h5 MU MU_G
"""
import sys, time, numpy as np
from rvlp_hpc.growth.store import read_pack
from rvlp_hpc.growth.certify import contact_network
from rvlp_hpc.growth.relax import DEFAULT_GAMMA_T, preloaded
from rvlp_hpc.dem import ContactModel, SettleParams, settle
pk = read_pack(sys.argv[1])[0]; mu, mug = float(sys.argv[2]), float(sys.argv[3])
model = ContactModel(mu=mu, gamma_t=DEFAULT_GAMMA_T)
t = time.process_time()
pos, springs, slack = preloaded(pk.positions, pk.width, model, mug)
print(f"N {pk.n}: preload {time.process_time() - t:.0f} s CPU, unbalanced {slack:.3g} mg", flush=True)
net = contact_network(pk.positions, pk.width)
d = np.hypot(*(pos - net.positions).T)
first = settle(pos, model, width=pk.width, params=SettleParams(max_steps=1), springs=springs)
f = np.hypot(first.forces[:, 0], first.forces[:, 1])
key = set(zip(np.minimum(net.i, net.j).tolist(), np.maximum(net.i, net.j).tolist()))
new = [float(fn) for i, j, fn in zip(first.contacts.i, first.contacts.j, first.contacts.fn) if (min(i, j), max(i, j)) not in key]
print(f"displacement max {d.max():.3g} D; DEM step 1: max |F| {f.max():.3g} mg, mean {f.mean():.3g}, > 0.01 mg {np.mean(f > 0.01):.3f}, "
      f"max |torque| {np.abs(first.torques).max():.3g}; contacts not in the network: {len(new)} (largest {max(new, default=0):.3g} mg)", flush=True)
