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
