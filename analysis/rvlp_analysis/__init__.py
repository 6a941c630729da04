"""rvlp_analysis: post-hoc analysis of rvlp-hpc campaign stores.

Reads only the HDF5 store (docs/store-format.md); never imports rvlp_hpc, numba or mpi4py.

Modules
-------
store      read and validate a campaign store
dedup      deduplication of energy minima with tolerance delta = D/5 (periodic in x)
omega      Omega_mu(phi): the paper's Eq. (1) with design weights, pair term, bootstrap; Chao-Lin
entropy    S(phi) model, its fit, phi_rlp with a confidence interval
tapping    Eq. (2), tap sequences, steady states; the equation of state beta_conf(phi)
synthetic  writers of synthetic stores (tests, benchmarks)
report     `rvlp-analyze report RUN_DIR`
"""
__version__ = "0.1.0"
