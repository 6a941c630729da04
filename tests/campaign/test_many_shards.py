"""A shards store with many shards (benchmarks/bench_store_shards.py at a small count): every row
written through the shard writer is recovered, published into the virtual datasets and read back
by the analysis reader, bitwise; the republish replaces the store atomically."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from rvlp_hpc.lattice import LatticeModel

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_store_shards.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_store_shards", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_many_shards_are_published_and_read_back(tmp_path, bench):
    model = LatticeModel(n=6, resolution=3, width=3)
    r = bench.measure(tmp_path, shards=96, n_starts=300, mus=[0.2, 1.0, 2.0], unit=2, model=model)
    assert r["rows"] == 900 and r["sources"] == 96          # one virtual source per shard
    assert r["same"], "the reader's rows differ from the rows written"
    assert not list((tmp_path / "run").glob("store.h5.*.tmp"))
