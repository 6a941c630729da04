"""rvlp_hpc.campaign"""
