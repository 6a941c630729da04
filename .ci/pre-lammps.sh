#!/usr/bin/env bash
# Optional peer for the DEM validation: LAMMPS with the GRANULAR package from PyPI (a wheel, ~3 s).
# Runs after `make setup`; the LAMMPS tests skip themselves if this fails, so CI does not break.
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=${VENV:-.venv}/bin
if ! "$BIN/pip" install -q "lammps[mpi]"; then
    echo "pre-lammps: could not install lammps[mpi]; the LAMMPS comparison tests will be skipped"
    exit 0
fi
NUMBA_NUM_THREADS=1 "$BIN/python" -c "import mpi4py.MPI; import lammps; l = lammps.lammps(cmdargs=['-log', 'none', '-screen', 'none']); assert l.has_package('GRANULAR'); print('pre-lammps: LAMMPS', l.version(), 'with GRANULAR')" \
    || echo "pre-lammps: lammps installed but does not start; the LAMMPS comparison tests will be skipped"
