"""The store reader: good synthetic stores open; bad files give one clear AnalysisError."""
import shutil

import h5py
import numpy as np
import pytest

from rvlp_analysis import store, synthetic
from rvlp_analysis.errors import AnalysisError


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    d = tmp_path_factory.mktemp("store")
    path, pops, rows, strata = synthetic.synthetic_campaign(str(d / "store.h5"), mus=(0.05, 2.0),
                                                            unsettled=0.1, seed=11)
    return path


def _copy(good, tmp_path):
    p = tmp_path / "store.h5"
    shutil.copy(good, p)
    return p


def test_good_store_roundtrip(good):
    s = store.open_store(good)
    assert s.mus == [0.05, 2.0]
    assert s.complete and s.warnings == []
    assert s.lattice.total == sum(s.lattice.count_exact)
    r = s.results[2.0]
    assert np.all(np.diff(r.start_id) > 0)            # readers sort by start_id
    with h5py.File(good) as f:
        raw = f["results/mu_2.0"]
        order = np.argsort(raw["start_id"][()])
        assert np.array_equal(raw["status"][()][order], r.status)
        assert np.allclose(raw["positions"][()][order], r.positions)
    assert r.positions.shape[1:] == (20, 2)
    assert 0 < (~r.settled).sum() < len(r.settled)


def test_not_hdf5(tmp_path):
    p = tmp_path / "store.h5"
    p.write_text("not hdf5\n")
    with pytest.raises(AnalysisError, match="not an HDF5 file"):
        store.open_store(p)


def test_missing_file(tmp_path):
    with pytest.raises(AnalysisError, match="no such file"):
        store.open_store(tmp_path / "nothing.h5")


def test_hdf5_but_not_a_store(tmp_path):
    p = tmp_path / "other.h5"
    with h5py.File(p, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(AnalysisError, match="not an rvlp campaign store"):
        store.open_store(p)


def test_truncated(good, tmp_path):
    data = open(good, "rb").read()
    for frac in (0.5, 0.9):
        p = tmp_path / f"trunc{frac}.h5"
        p.write_bytes(data[: int(len(data) * frac)])
        with pytest.raises(AnalysisError) as exc:
            store.open_store(p)
        assert "\n" not in str(exc.value)


def test_duplicate_start_ids(good, tmp_path):
    p = _copy(good, tmp_path)
    with h5py.File(p, "a") as f:
        sid = f["results/mu_2.0/start_id"]
        a = sid[()]
        a[1] = a[0]
        sid[...] = a
    with pytest.raises(AnalysisError, match="corrupt: start_id .* appears 2 times"):
        store.open_store(p)


@pytest.mark.parametrize("group", ["lattice", "design", "starts", "results"])
def test_missing_groups(good, tmp_path, group):
    p = _copy(good, tmp_path)
    with h5py.File(p, "a") as f:
        del f[group]
    with pytest.raises(AnalysisError, match=f"no group '/{group}'"):
        store.open_store(p)


def test_missing_dataset_and_bad_version(good, tmp_path):
    p = _copy(good, tmp_path)
    with h5py.File(p, "a") as f:
        del f["results/mu_0.05/phi"]
    with pytest.raises(AnalysisError, match="/results/mu_0.05 has no dataset 'phi'"):
        store.open_store(p)
    p = _copy(good, tmp_path)
    with h5py.File(p, "a") as f:
        f.attrs["format_version"] = 2
    with pytest.raises(AnalysisError, match="format_version 2"):
        store.open_store(p)


def test_inconsistent_lattice_total(good, tmp_path):
    p = _copy(good, tmp_path)
    with h5py.File(p, "a") as f:
        f["lattice"].attrs["total"] = "12345"
    with pytest.raises(AnalysisError, match="total 12345"):
        store.open_store(p)


def test_partial_campaign_is_read_with_warnings(tmp_path):
    path, *_ = synthetic.synthetic_campaign(str(tmp_path / "store.h5"), keep_fraction=0.5,
                                            complete=False, seed=3)
    s = store.open_store(path)
    assert not s.complete
    assert any("not complete" in w for w in s.warnings)
    assert any("partial campaign" in w for w in s.warnings)
    r = s.results[0.5]
    assert r.n_rows < r.planned


def test_partial_mpio_store_placeholder_rows_are_dropped(good, tmp_path):
    """A partial mpio store preallocates rows; unwritten ones carry start_id = -1 (store-format.md)."""
    p = _copy(good, tmp_path)
    with h5py.File(p, "a") as f:
        f.attrs["complete"] = False
        g = f["results/mu_2.0"]
        sid = g["start_id"][()]
        written = np.sort(sid)[len(sid) // 3:]          # the first third "not yet written"
        sid[np.isin(sid, written, invert=True)] = -1
        g["start_id"][...] = sid
    s = store.open_store(p)
    r = s.results[2.0]
    assert np.array_equal(r.start_id, written)
    assert r.n_rows == len(written)
    assert any("partial campaign" in w for w in s.warnings)
    ref = store.open_store(good).results[2.0]
    keep = np.isin(ref.start_id, written)
    assert np.array_equal(r.status, ref.status[keep])
    assert np.allclose(r.positions, ref.positions[keep])


def test_placeholder_rows_in_a_complete_store_are_corrupt(good, tmp_path):
    p = _copy(good, tmp_path)
    with h5py.File(p, "a") as f:
        g = f["results/mu_2.0"]
        sid = g["start_id"][()]
        sid[0] = -1
        g["start_id"][...] = sid
    with pytest.raises(AnalysisError, match="not in /starts"):
        store.open_store(p)


def _allocated(tmp_path, runs):
    path = tmp_path / "alloc.h5"
    synthetic.transition_store(str(path), populations=(50, 50, 50), runs=runs)
    return path


@pytest.mark.parametrize("change,message", [
    (lambda g: g.create_dataset("allocation", data=[[2, 2, 2]]), "order /design/allocation gives"),
    (lambda g: g.create_dataset("allocation", data=[[1, 1, 1]]), "end at n_starts"),
    (lambda g: g.create_dataset("allocation", data=[[2, 2], [2, 2]]), "shape"),
    (lambda g: g.create_dataset("allocation", data=[[2, 2, 2], [1, 2, 2]]), "non-decreasing"),
    (lambda g: g.create_dataset("inclusion_probability", data=[0.04, 0.04, 0.05]), "inclusion_probability"),
])
def test_design_allocation_is_checked(tmp_path, change, message):
    """/design/allocation fixes the stratum of every start id (layered, draw-major): a store
    whose starts are in another order, or whose layers or probabilities disagree, is refused."""
    path = _allocated(tmp_path, [[(0.7, i), (0.7, 10 + i)] for i in range(3)])   # stratum-major ids
    with h5py.File(path, "r+") as f:
        change(f["design"])
    with pytest.raises(AnalysisError, match=message):
        store.open_store(path)


def test_design_allocation_of_a_layered_store_is_read(tmp_path):
    path = _allocated(tmp_path, [[(0.7, i)] for i in range(3)])          # one start per stratum
    with h5py.File(path, "r+") as f:
        f["design"].create_dataset("allocation", data=[[1, 0, 1], [1, 1, 1]])
        f["design"].create_dataset("inclusion_probability", data=[0.02, 0.02, 0.02])
    with pytest.raises(AnalysisError, match="order"):                   # ids 0, 1, 2 = strata 0, 2, 1
        store.open_store(path)
    with h5py.File(path, "r+") as f:
        del f["design/allocation"]
        f["design"].create_dataset("allocation", data=[[1, 1, 0], [1, 1, 1]])
    s = store.open_store(path)
    assert s.design.allocation.tolist() == [[1, 1, 0], [1, 1, 1]]
    assert s.design.inclusion_probability.tolist() == [0.02, 0.02, 0.02]


# ---- stores stitched from shards (virtual datasets): read shard by shard -------------------------

def _virtual_store(good, tmp_path, n_shards=3, interleaved=(), campaign_id="synthetic"):
    """A copy of `good` whose /results datasets are virtual datasets over `n_shards` shard files
    (shards/rank-XXXX.h5, rows split in blocks as the campaign publishes them; the datasets named
    in `interleaved` mapped with a stride instead, which the reader leaves to HDF5)."""
    p = _copy(good, tmp_path)
    (tmp_path / "shards").mkdir()
    names = [f"shards/rank-{r:04d}.h5" for r in range(n_shards)]
    with h5py.File(p, "r+") as f:
        for r, name in enumerate(names):
            with h5py.File(tmp_path / name, "w") as sh:
                sh.attrs["campaign_id"] = campaign_id
        for gname, g in f["results"].items():
            for key in list(g):
                data = g[key][()]
                del g[key]
                n = len(data)
                layout = h5py.VirtualLayout(shape=data.shape, dtype=data.dtype)
                for r, name in enumerate(names):
                    rows = np.arange(r, n, n_shards) if key in interleaved else \
                        np.arange(n)[r * n // n_shards:(r + 1) * n // n_shards]
                    with h5py.File(tmp_path / name, "a") as sh:
                        sh[f"results/{gname}/{key}"] = data[rows]
                    src = h5py.VirtualSource(name, f"results/{gname}/{key}", shape=(len(rows),) + data.shape[1:])
                    if key in interleaved:
                        layout[r:n:n_shards] = src
                    elif len(rows):
                        layout[rows[0]:rows[-1] + 1] = src
                g.create_virtual_dataset(key, layout)
    return p


@pytest.mark.parametrize("interleaved", [(), ("phi", "positions")])
def test_virtual_store_reads_the_same_rows(good, tmp_path, interleaved):
    """Every value of a store stitched from 3 shards equals the plain store's: block mappings read
    shard by shard, interleaved ones through HDF5."""
    p = _virtual_store(good, tmp_path, interleaved=interleaved)
    with h5py.File(p) as f:
        assert f["results/mu_2.0/positions"].is_virtual
    a, b = store.open_store(good), store.open_store(p)
    for mu in a.mus:
        ra, rb = a.results[mu], b.results[mu]
        for key in ("start_id", "status", "phi", "phi_lattice", "positions"):
            assert np.array_equal(getattr(ra, key), getattr(rb, key), equal_nan=True), key
        assert ra.extra.keys() == rb.extra.keys()
        assert all(np.array_equal(ra.extra[k], rb.extra[k]) for k in ra.extra)


def test_virtual_store_shard_checks(good, tmp_path):
    """A shard missing, of another campaign, or with fewer rows than the store maps: one line
    naming it."""
    p = _virtual_store(good, tmp_path)
    shard = tmp_path / "shards/rank-0001.h5"
    with h5py.File(shard, "r+") as sh:
        data = sh["results/mu_2.0/phi"][()]
        del sh["results/mu_2.0/phi"]
        sh["results/mu_2.0/phi"] = data[:-1]
    with pytest.raises(AnalysisError, match=r"shards/rank-0001.h5 has no dataset results/mu_2.0/phi with the \d+ rows"):
        store.open_store(p)
    with h5py.File(shard, "r+") as sh:
        sh.attrs["campaign_id"] = "another"
    with pytest.raises(AnalysisError, match="shards/rank-0001.h5 belongs to campaign another, the store to synthetic"):
        store.open_store(p)
    shard.unlink()
    with pytest.raises(AnalysisError, match="refers to shards/rank-0001.h5, which is missing"):
        store.open_store(p)
