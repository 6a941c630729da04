"""rvlp-hpc: exact lattice counting, DEM sedimentation and MPI campaigns for random very loose packs.

Units throughout: lengths in disk diameters D, masses in disk masses m, gravity g = 1,
times in tau = sqrt(D/g).
"""

__version__ = "0.1.0"
