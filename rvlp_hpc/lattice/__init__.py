"""rvlp_hpc.lattice"""
