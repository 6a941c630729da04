"""rvlp_hpc.growth"""
