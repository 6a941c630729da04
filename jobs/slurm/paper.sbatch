#!/bin/bash
# The paper's campaign on a Slurm cluster. Submit from the repository root:
#     sbatch jobs/slurm/paper.sbatch
# Resubmit the same script after a time limit or a node failure: `rvlp run` resumes the run
# directory (runs/paper) and loses at most the work units in flight. Progress: rvlp status runs/paper
#
# Adapt the module lines to the site. With an h5py built against the site's parallel HDF5
# (h5py.get_config().mpi is True) backend "auto" writes one shared store.h5 through MPI-IO;
# with the PyPI wheels it writes per-rank shards stitched by virtual datasets.
#SBATCH --job-name=rvlp-paper
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=64
#SBATCH --cpus-per-task=1
#SBATCH --time=12:00:00
#SBATCH --output=rvlp-paper-%j.out
#SBATCH --signal=B:TERM@120

set -euo pipefail
# module load python/3.11 openmpi hdf5-parallel     # site specific
source .venv/bin/activate
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1

# Compile the Numba kernels once into the cache before 128 ranks would all do it.
python -c "from rvlp_hpc.dem import settle, ContactModel; import numpy as np; \
settle(np.array([[0.5, 0.5], [2.0, 0.5]]), ContactModel(mu=0.5), width=4.0)"

srun --mpi=pmi2 rvlp run jobs/paper.toml      # or: mpirun -n "$SLURM_NTASKS" rvlp run jobs/paper.toml
rvlp status runs/paper
