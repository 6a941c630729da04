"""rvlp_hpc.dem"""
