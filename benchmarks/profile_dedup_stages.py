"""Per-stage CPU profile of `deduplicate` (single linkage, which includes the greedy search) on the
synthetic minima of bench_analysis.py (where the time of a large deduplication goes).

  python benchmarks/profile_dedup_stages.py N [HASH_DIMS]

Prints the CPU time (time.process_time) of the set-up, the grid builds, the grid queries, the
exact tests and the direct clustering, inside the greedy and the single-linkage searches, the
queries and pairs per search, and per grid query the bucket lookups, buckets hit and window
entries scanned (HeightGrid.stats). Results: docs/benchmarks.md, "Analysis".
"""
import os
import resource
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import bench_analysis as ba  # noqa: E402
from rvlp_analysis import dedup, heightgrid  # noqa: E402

phases = {}
cur = ["-"]
def timed(name, fn, outer=False):
    def w(*a, **kw):
        c0 = time.process_time()
        if outer:
            prev = cur[0]; cur[0] = name
        try:
            return fn(*a, **kw)
        finally:
            dt = time.process_time() - c0
            key = name if outer else (cur[0], name)
            t, c = phases.get(key, (0.0, 0))
            phases[key] = (t + dt, c + 1)
            if outer:
                cur[0] = prev
    return w

stats = {"queries": {}, "pairs": {}, "entries": {}, "verified": {}}
HG = heightgrid.HeightGrid
oinit, oquery = HG.__init__, HG.query
def init(self, *a, **kw):
    oinit(self, *a, **kw)
    stats["entries"][cur[0]] = stats["entries"].get(cur[0], 0) + len(self.ent_t)
def query(self, q, probe=None, max_pairs=-1):
    out = oquery(self, q, probe, max_pairs)
    stats["queries"][cur[0]] = stats["queries"].get(cur[0], 0) + len(q)
    if out is not None:
        stats["pairs"][cur[0]] = stats["pairs"].get(cur[0], 0) + len(out[0])
    g = stats.setdefault("grid", {}).setdefault(cur[0], np.zeros(6, np.int64))
    g += self.stats
    self.stats[:] = 0
    return out
HG.__init__ = timed("grid build", init)
HG.query = timed("grid query", query)
dedup._Search.verify = timed("exact verify", dedup._Search.verify)
dedup._Search.__init__ = timed("setup (regularity, sort, anchors)", dedup._Search.__init__, outer=True)
dedup._greedy_fast = timed("greedy", dedup._greedy_fast, outer=True)
dedup._single_fast = timed("single", dedup._single_fast, outer=True)
dedup._clustered_directly = timed("direct clustering", dedup._clustered_directly)

n = int(sys.argv[1])
HD = int(sys.argv[2]) if len(sys.argv) > 2 else None
c0 = time.process_time()
pos, idx, rng = ba._synthetic_minima(n, 0, 0.0)
gen = time.process_time() - c0
c0 = time.process_time()
res = dedup.deduplicate(pos, 4.0, linkage="single", hash_dims=HD)
tot = time.process_time() - c0
print(f"n={n} generation {gen:.1f} s CPU; dedup {tot:.1f} s CPU; states {res.n_states} true {len(np.unique(idx))}; "
      f"exact tests {res.n_candidates}; peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss/2**20:.2f} GiB; load {os.getloadavg()}")
for k, (t, c) in sorted(phases.items(), key=lambda kv: str(kv[0])):
    print(f"  {k}: {t:.2f} s ({c} calls)")
for k, d in stats.items():
    print(f"  {k}: {d}")
for k, g in stats.get("grid", {}).items():
    q = max(stats["queries"].get(k, 0), 1)      # g[0] counts a query once per x-grid pass
    print(f"  grid {k}: per query (all its x-grid passes): lookups {g[1]/q:.1f}, hits {g[2]/q:.1f}, window entries {g[3]/q:.1f}, "
          f"past the first test {g[4]/q:.1f}, past all filter columns {g[5]/q:.1f}; CPU per query "
          f"{1e6 * phases.get((k, 'grid query'), (0, 0))[0] / q:.2f} us")
print(f"  hash_dims {HD}")
