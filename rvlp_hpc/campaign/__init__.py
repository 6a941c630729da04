"""rvlp_hpc.campaign — resumable MPI campaigns (`rvlp run`, `rvlp status`).

jobfile.py   TOML job files -> validated frozen dataclasses (before MPI, before any write)
executor.py  WorkQueue: dynamic work queue over MPI ranks, mpi4py.futures-like map()
helper.py    rank 0's local worker process (rank 0's core computes while its MPI process dispatches)
units.py     the work units' computations: lattice subtrees, stratified starts, sedimentations
store.py     the HDF5 store (docs/store-format.md) and its backends: shards (+ VDS) and mpio
campaign.py  the three stages, checkpoint and resume
progress.py  progress line, log.txt, checkpoint/progress.json, `rvlp status`
faults.py    fault injection for the kill -9 tests (RVLP_FAULT)
"""
