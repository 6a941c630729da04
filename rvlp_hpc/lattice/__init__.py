"""rvlp_hpc.lattice — the exact lattice model: counting, prefixes/subtrees, uniform sampling."""
import os

# One Numba thread per process, as under MPI.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from rvlp_hpc.lattice.model import LatticeModel  # noqa: E402
from rvlp_hpc.lattice.counting import Histogram, Prefix, count, count_subtree, prefixes  # noqa: E402
from rvlp_hpc.lattice.sampling import Sampler  # noqa: E402

__all__ = ["LatticeModel", "Histogram", "Prefix", "count", "count_subtree", "prefixes", "Sampler",
           "write_starts"]


def write_starts(*args, **kwargs):
    """See :func:`rvlp_hpc.lattice.store.write_starts` (imported lazily: h5py)."""
    from rvlp_hpc.lattice.store import write_starts as _w
    return _w(*args, **kwargs)
