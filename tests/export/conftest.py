"""Real configuration sources for the export tests: 20 lattice starts (N = 20, seed 7), a minimum.h5 settled
from one of them, a campaign store holding that minimum, and a grown pack."""
import h5py
import numpy as np
import pytest

from rvlp_hpc.cli import main
from rvlp_hpc.dem.io import read_minima


@pytest.fixture(scope="session")
def sources(tmp_path_factory):
    d = tmp_path_factory.mktemp("sources")
    starts = d / "starts.h5"
    assert main(["lattice", "sample", "--n", "20", "--count", "20", "--seed", "7", "--out", str(starts)]) == 0
    minimum = d / "minimum.h5"
    assert main(["dem", "settle", "--in", str(starts), "--index", "0:2", "--mu", "1.0", "--out", str(minimum)]) == 0
    store = d / "run" / "store.h5"
    from rvlp_analysis.synthetic import write_store
    with h5py.File(starts, "r") as f:
        start_pos = f["starts/positions"][...]
        s = f["starts/height_sum"][...]
    m = read_minima(str(minimum))
    write_store(str(store), lattice_counts={int(v): 1 for v in s}, strata=[(int(s.min()), int(s.max()))],
                n_starts=[20], population=None, start_rows=list(s), start_stratum=[0] * 20, start_pos=start_pos,
                results={1.0: dict(start_id=[1, 0], status=[0, 0], phi=m["phi"][::-1],
                                   positions=m["positions"][::-1])})
    pack = d / "pack.h5"
    assert main(["grow", "--n", "60", "--width", "6", "--seed", "2", "--out", str(pack), "--no-plot"]) == 0
    return {"dir": d, "starts": starts, "minimum": minimum, "store": store, "pack": pack}
