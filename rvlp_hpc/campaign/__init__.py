"""rvlp_hpc.campaign — resumable MPI campaigns (`rvlp run`, `rvlp status`).

jobfile.py     TOML job files -> validated frozen dataclasses (before MPI, before any write)
runlock.py     the run-directory lock (one `rvlp run` per run directory)
campaign.py    Campaign: takes the run directory (lock, new/resume, ownership), runs the stages
stages.py      the three stages: lattice count, stratified starts, sedimentation
checkpoint.py  checkpoint/: resume state stamped with the campaign id
executor.py    WorkQueue: dynamic work queue over MPI ranks, mpi4py.futures-like map()
helper.py      rank 0's local worker process (rank 0's core computes while its MPI process dispatches)
units.py       the work units' computations: lattice subtrees, stratified starts, sedimentations
unitsize.py    sedimentation units sized so that one dispatcher serves many ranks (+ the dispatch model)
store.py       the store's two parallel backends: shards (+ VDS) and mpio (format: rvlp_hpc.storeformat)
progress.py    progress line, log.txt, checkpoint/progress.json
status.py      `rvlp status`: what a run directory holds, read from its files and checked
faults.py      fault injection for the kill -9 tests (RVLP_FAULT)
"""
