"""The store contract end to end: a store written by a real campaign (either backend) read by the
analysis package's own, independent reader, field by field."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from rvlp_hpc import storeformat as fmt

pytestmark = [pytest.mark.mpi, pytest.mark.mpio]


def test_the_analysis_reader_reads_a_campaign_store(reference):
    from rvlp_analysis.store import FORMAT, FORMAT_VERSION, open_store
    assert (FORMAT, FORMAT_VERSION) == (fmt.STORE, fmt.FORMAT_VERSION)   # the two sides agree
    store = open_store(reference.parent)
    assert store.complete and not store.warnings
    with h5py.File(reference, "r") as f:
        assert store.campaign_id == f.attrs["campaign_id"]
        assert store.attrs["units"] == fmt.UNITS
        assert store.lattice.total == sum(int(c) for c in f["lattice/count_exact"].asstr()[()])
        assert np.array_equal(store.lattice.height_sum, f["lattice/height_sum"][()])
        assert np.array_equal(store.design.n_starts, f["design/n_starts"][()])
        assert np.array_equal(store.starts.phi_lattice, f["starts/phi_lattice"][()])
        assert store.mus == sorted(float(f[f"results/{g}"].attrs["mu"]) for g in f["results"])
        for mu, res in store.results.items():
            g = f[f"results/{fmt.mu_group(mu)}"]
            order = np.argsort(g["start_id"][()])
            assert res.planned == g.attrs["planned"] == len(store.starts.start_id)
            assert np.array_equal(res.start_id, g["start_id"][()][order])
            assert np.array_equal(res.status, g["status"][()][order])
            assert np.array_equal(res.phi, g["phi"][()][order])
            assert np.array_equal(res.positions, g["positions"][()][order])
            assert np.array_equal(res.extra["coordination"], g["coordination"][()][order])
            names = [n for n, _, _ in fmt.result_fields(store.lattice.n)]
            assert sorted(g) == sorted(names)
