"""Run under mpiexec by test_executor.py: every unit once, results to rank 0, rank 0 works too."""
import json
import sys
import time

from mpi4py import MPI

from rvlp_hpc.campaign.executor import WorkQueue

comm = MPI.COMM_WORLD
rank = comm.Get_rank()
n_units = int(sys.argv[1])


def work(unit):
    time.sleep(0.002 * (unit % 5))      # uneven unit costs: the queue must stay dynamic
    return unit, unit * unit + 1, rank


out = []
with WorkQueue(comm) as pool:
    for unit, result in pool.map(work, range(n_units) if rank == 0 else None):
        out.append([unit, result[0], result[1], result[2]])
if rank == 0:
    print(json.dumps(out))
else:
    assert out == []
