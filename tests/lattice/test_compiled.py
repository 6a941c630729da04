"""The compiled engine against the plain-Python reference: counts beyond 2^63, ring storage,
identical rank order, stratified sampling in compiled code."""
import numpy as np
import pytest

from rvlp_hpc.lattice import LatticeModel, Sampler, count, prefixes
from rvlp_hpc.lattice.brute import is_stable
from rvlp_hpc.lattice.compiled import PRIMES, CompiledTransfer, crt
from rvlp_hpc.lattice.reference import ReferenceTransfer

BIG = LatticeModel(n=60, resolution=3, width=3)   # total ≈ 4e26 > 2^64, reference takes ~1 s


def test_crt_reconstructs_large_integers():
    rng = np.random.default_rng(5)
    primes = PRIMES[:3]
    xs = [int(rng.integers(0, 2**62)) * 2**100 + int(rng.integers(0, 2**62)) for _ in range(20)]
    res = np.array([[x % p for p in primes] for x in xs], dtype=np.int64)
    assert crt(res, primes) == xs


@pytest.mark.parametrize("n_primes,keep_all", [(1, True), (2, True), (3, False)])
def test_counts_beyond_int64_are_exact(n_primes, keep_all):
    ref = ReferenceTransfer(BIG).poly((0,) * BIG.resolution, BIG.n, 0)
    ct = CompiledTransfer(BIG, keep_all=keep_all, n_primes=n_primes)
    assert sum(ref) > 2**64
    assert ct.poly(ct.empty, BIG.n, 0) == ref
    assert len(ct.primes) >= 2          # one prime cannot hold 4e26: more were added
    assert ct.total(ct.empty, BIG.n, 0) == sum(ref)


@pytest.mark.parametrize("model", [LatticeModel(n=9, resolution=7),
                                   LatticeModel(n=8, resolution=4, tau=0.0),
                                   LatticeModel(n=6, resolution=10),
                                   LatticeModel(n=12, width=3, floor_rows=4),
                                   LatticeModel(n=10, tau=0.99, floor_rows=1)],
                         ids=lambda m: f"n{m.n}K{m.resolution}t{m.tau}w{m.width}f{m.floor_rows}")
def test_compiled_histogram_equals_reference(model):
    assert count(model, engine="compiled").as_dict() == ReferenceTransfer(model).histogram()


def test_ring_storage_subtrees():
    m = LatticeModel(n=24)
    ring = CompiledTransfer(m, keep_all=False)
    assert ring.r_keep > 0
    full = CompiledTransfer(m, keep_all=True)
    assert ring.poly(ring.empty, m.n, 0) == full.poly(full.empty, m.n, 0)
    # subtrees of 2-row prefixes from the ring table add up to the total
    from rvlp_hpc.lattice.counting import replay_prefix
    total = 0
    for p in prefixes(m, 2, engine="compiled"):
        state, r, jc, _ = replay_prefix(ring, p.rows)
        total += ring.total(state, r, jc)
    assert total == full.total(full.empty, m.n, 0)


def test_rank_order_identical_between_engines():
    m = LatticeModel(n=12)
    a, b = Sampler(m, engine="compiled"), Sampler(m, engine="reference")
    assert a.compiled and not b.compiled and a.total == b.total
    rng = np.random.default_rng(2)
    for r in rng.integers(0, a.total, 40):
        ca, cb = a.unrank(int(r)), b.unrank(int(r))
        assert (ca == cb).all() and b.rank(ca) == a.rank(ca) == r
    hs = int(max(a._hist, key=a._hist.get))
    for r in rng.integers(0, a.count_height_sum(hs), 20):
        assert (a.unrank_in_height_sum(hs, int(r)) == b.unrank_in_height_sum(hs, int(r))).all()


def test_big_model_sampling_two_limbs_and_python_integers():
    s = Sampler(BIG, engine="compiled")
    ref = Sampler(BIG, engine="reference")
    assert s.compiled and s.total == ref.total > 2**64        # two 62-bit limbs in Numba
    ranks = [0, s.total // 3, s.total - 1, 2**70 + 12345, 2**62 - 1, 2**62, 2**62 + 1]
    confs = s.unrank_many(ranks)
    for r, c in zip(ranks, confs):
        assert is_stable(c, BIG) and s.rank(c) == r
        assert (ref.unrank(r) == c).all()
    hs = int(max(s._hist, key=s._hist.get))
    for r in (0, s.count_height_sum(hs) - 1, s.count_height_sum(hs) // 7):
        c = s.unrank_in_height_sum(hs, r)
        assert (ref.unrank_in_height_sum(hs, r) == c).all() and s.rank_in_height_sum(c) == r
    # the Python-integer walk over the compiled engine (used beyond 2^124) gives the same
    s._tables = None
    assert not s.compiled
    for r, c in zip(ranks, confs):
        assert (s.unrank(r) == c).all() and s.rank(c) == r


def test_compiled_batch_unrank_is_consistent():
    m = LatticeModel(n=20)
    s = Sampler(m)
    rng = np.random.default_rng(8)
    ranks = rng.integers(0, s.total, 3000)
    confs = s.unrank_many(ranks)
    assert len({c.tobytes() for c in confs}) == len(set(ranks.tolist()))
    assert all(s.rank(c) == r for c, r in zip(confs[:500], ranks[:500]))
    assert all(is_stable(c, m) for c in confs[:100])
    hs = 260
    pop = s.count_height_sum(hs)
    rr = rng.integers(0, pop, 500)
    cs = s.unrank_many(rr, hs)
    assert (cs[:, :, 1].sum(axis=1) == hs).all()
    assert all(s.rank_in_height_sum(c) == r for c, r in zip(cs, rr))
