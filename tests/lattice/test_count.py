"""Exact counts: transfer count vs the independent brute-force enumerator, prefixes/subtrees."""
import pytest

from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice import LatticeModel, count, count_subtree, prefixes
from rvlp_hpc.lattice.brute import brute_histogram

_BRUTE = {}


def brute(model):
    if model not in _BRUTE:
        _BRUTE[model] = brute_histogram(model)
    return _BRUTE[model]


CASES = [LatticeModel(n=n) for n in (1, 2, 3, 4)] + [
    LatticeModel(n=n, resolution=6) for n in (1, 2, 3)] + [
    LatticeModel(n=n, resolution=7) for n in (1, 2, 3)] + [
    LatticeModel(n=3, resolution=4, tau=0.0), LatticeModel(n=3, tau=0.95),
    LatticeModel(n=3, width=2), LatticeModel(n=3, width=3), LatticeModel(n=3, floor_rows=1),
    LatticeModel(n=3, floor_rows=4), LatticeModel(n=4, resolution=3, width=3)]


@pytest.mark.parametrize("model", CASES, ids=lambda m: f"n{m.n}K{m.resolution}t{m.tau}"
                         f"w{m.width}f{m.floor_rows}")
def test_histogram_equals_brute_force(model, engine):
    h = count(model, engine=engine)
    assert h.as_dict() == brute(model)
    assert h.total == sum(brute(model).values())


@pytest.mark.slow
def test_n5_k5_equals_brute_force(engine):
    m = LatticeModel(n=5)
    assert count(m, engine=engine).as_dict() == brute(m)


def test_one_disk_analytic():
    # one disk is stable only on a floor row: floor_rows * width*K configurations, S = 0 .. f-1
    for k, f in [(5, 2), (7, 3), (4, 1)]:
        m = LatticeModel(n=1, resolution=k, floor_rows=f)
        assert count(m).as_dict() == {s: 4 * k for s in range(f)}


def test_two_disks_analytic_k5():
    # Both on floor rows (no overlap), or one on top of a floor disk, which needs a second
    # support: impossible with one disk below (bridges need two disks in the top row).
    m = LatticeModel(n=2)
    w = m.columns
    floor = [(i, j) for j in (0, 1) for i in range(w)]
    pairs = 0
    for a in range(len(floor)):
        for b in range(a + 1, len(floor)):
            (i1, j1), (i2, j2) = floor[a], floor[b]
            dx = min((i1 - i2) % w, (i2 - i1) % w)
            pairs += dx * dx + (j1 - j2) ** 2 >= 25
    assert count(m).total == pairs


def test_n20_k5_total_reference_equals_compiled():
    m = LatticeModel()
    ref = count(m, engine="reference").as_dict()      # cached: shared with the sampling tests
    assert count(m, engine="compiled").as_dict() == ref
    assert sum(ref.values()) == 944783200   # regression value of these rules (see docs/lattice.md)


@pytest.mark.parametrize("depth", [0, 1, 2, 3, 5])
def test_prefix_subtrees_add_up_and_are_disjoint(depth, engine):
    m = LatticeModel(n=6)
    ps = prefixes(m, depth, engine=engine)
    assert len({p.rows for p in ps}) == len(ps)              # distinct prefixes ...
    assert all(p.depth == depth for p in ps)                 # ... of equal depth: disjoint
    acc = {}
    for p in ps:
        for s, c in count_subtree(m, p, engine=engine).as_dict().items():
            acc[s] = acc.get(s, 0) + c
    assert acc == count(m, engine=engine).as_dict()


def test_prefixes_are_picklable_and_bad_prefix_rejected():
    import pickle
    m = LatticeModel(n=4)
    ps = prefixes(m, 2)
    q = pickle.loads(pickle.dumps(ps[7]))
    assert count_subtree(m, q).as_dict() == count_subtree(m, ps[7]).as_dict()
    from rvlp_hpc.lattice import Prefix
    with pytest.raises(UserError):
        count_subtree(m, Prefix(rows=(0b11,), n_disks=2, height_sum=0))   # overlapping disks
    with pytest.raises(UserError):
        prefixes(m, -1)


def test_totals_by_n_equal_separate_counts(engine):
    from rvlp_hpc.lattice.counting import totals_by_n
    m = LatticeModel(n=9, resolution=6)
    assert totals_by_n(m, engine=engine) == [count(LatticeModel(n=k, resolution=6)).total
                                             for k in range(1, 10)]


def test_n20_prefix_subtrees_add_up():
    m = LatticeModel(n=20)
    ps = prefixes(m, 3)
    assert len(ps) == len({p.rows for p in ps})
    total = sum(count_subtree(m, p).total for p in ps)
    assert total == count(m).total
