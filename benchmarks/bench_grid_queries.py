"""CPU per grid query of the edge-free deduplication against the size of the indexed set.

  python benchmarks/bench_grid_queries.py N [N_QUERIES] [NB,NSUB ...]

On the synthetic minima of bench_analysis.py (N minima from N/2 packings): the index is the first
draw of every packing (the representatives: what the single linkage's step 2 and the late greedy
blocks search), the queries a fixed random sample of N_QUERIES (default 2e5) of the other regular
minima; one HeightGrid per variant NB,NSUB (hashed heights, sub-cell columns; default: the
library's defaults). Prints the CPU time per query (time.process_time) and, per query over its
x-grid passes, the bucket lookups, buckets hit, window entries scanned and the entries past the
first (branch-free) test and past all filter columns (HeightGrid.stats). The query sample is
sparser than a real search's (shorter runs), so the per-window costs weigh more than there.

Another version of the package side by side (e.g. main's): put its analysis/ first on PYTHONPATH,
  git archive main analysis/rvlp_analysis | tar -x -C /tmp/main_pkg
  PYTHONPATH=/tmp/main_pkg/analysis python benchmarks/bench_grid_queries.py N
(versions without x words are run without them). Results: docs/benchmarks.md, "Analysis".
"""
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import bench_analysis as ba  # noqa: E402
from rvlp_analysis import dedup, heightgrid  # noqa: E402


def main(argv):
    n = int(argv[0])
    nq = int(argv[1]) if len(argv) > 1 else 200_000
    variants = argv[2:] or ["default"]
    pos, idx, _ = ba._synthetic_minima(n, 0, 0.0)
    s = dedup._Search(pos, 4.0, dedup.DELTA)
    xw = {"xw": s.xw} if hasattr(s, "xw") else {}
    _, first = np.unique(idx, return_index=True)
    reps = np.sort(first[s.regular[first]])
    is_rep = np.zeros(n, bool)
    is_rep[reps] = True
    others = np.nonzero(~is_rep & s.regular)[0]
    q = np.sort(np.random.default_rng(1).choice(others, min(nq, len(others)), replace=False))
    print(f"{n:,} minima, {len(reps):,} indexed (reps), {len(q):,} queries; x words: {bool(xw)}; "
          f"load {os.getloadavg()}")
    for v in variants:
        if v == "default":
            nb = getattr(heightgrid, "GROUPED_HASHED", 3) if xw else 3
            grid_kw = {}
        else:
            nb, nsub = map(int, v.split(","))
            grid_kw = {"nsub": nsub}
        c0 = time.process_time()
        g = heightgrid.HeightGrid(s.sig, reps, s.delta, nb, True, s.gptr, s.gkey, **grid_kw, **xw)
        build = time.process_time() - c0
        g.query(q[:1000], s.probe)              # compile
        g.stats[:] = 0
        c0 = time.process_time()
        a, _ = g.query(q, s.probe)
        cpu = time.process_time() - c0
        st = g.stats / len(q)
        print(f"  nb={nb} nsub={len(g.scols)}: build {build:.1f} s, {1e6 * cpu / len(q):.2f} us CPU per query, "
              f"{len(a):,} pairs, {len(g.ent_t):,} entries; per query: lookups {st[1]:.1f}, hits {st[2]:.1f}, "
              f"scanned {st[3]:.0f}, past the first test {st[4]:.1f}, past all filter columns {st[5]:.1f}",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
