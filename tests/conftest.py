import os

# One Numba thread per process, as under MPI.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
