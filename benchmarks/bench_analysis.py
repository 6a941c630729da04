"""Benchmarks of the analysis package; prints markdown tables.

  python benchmarks/bench_analysis.py                  # dedup at 1e4, 1e5; quadrature; estimator
  python benchmarks/bench_analysis.py --sizes 1000000  # the 10^6-minima target
  python benchmarks/bench_analysis.py --report DIR     # `rvlp-analyze report` on ~10^6 synthetic minima

Deduplication data: `n` minima of 20 disks, drawn with replacement from n/2 independent
ballistic-deposition packings, every disk displaced by < 0.45 delta (so every draw of the same
packing is the same state). With --translates F, a fraction F of the packings come as a family
of 5 x-translates (offsets 0, 2.5, 5, 7.5, 10 delta, wrapped across the seam): distinct states with
identical heights, as the crystal in real DEM stores (a translate by 2.5 delta stays > delta from
every jittered disk: disks are >= 1 D apart). Exactness is checked against brute force on a random
subset (drawn from whole families when translates are on) and by the known number of states.
Single process, single thread (numpy/scipy only).

  python benchmarks/bench_analysis.py --store RUN_DIR/store.h5 --skip quad estimator

times both linkages of the default (edge-free) deduplication on the settled minima of every mu of
a real campaign store, and checks them on a subset (`--check-size`, half of it crystal-like
minima with phi_f >= 0.87, in index order) against the complete edge search (edges=True).
"""
from __future__ import annotations

import argparse
import importlib.util
import math
import os
import resource
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from rvlp_analysis import dedup, entropy, omega, store, synthetic  # noqa: E402


def _translated(base, frac, rng):
    """Replace a fraction of the packings by families of 5 x-translates (distinct states)."""
    nfam = int(frac * len(base) / 5)
    if nfam == 0:
        return base
    src = base[:nfam]          # their originals are overwritten by the families: no duplicates
    fam = np.repeat(src, 5, axis=0)
    fam[..., 0] = np.mod(fam[..., 0] + (np.tile(np.arange(5), nfam) * 2.5 * dedup.DELTA)[:, None], 4.0)
    out = base.copy()
    out[: len(fam)] = fam      # consecutive indices: members of a family are neighbours
    return out


def _synthetic_minima(n, seed, translates, chunk=1_000_000):
    """The benchmark's minima (module docstring), jittered in chunks (bounded temporaries at 10^7)."""
    rng = np.random.default_rng(seed)
    base = _translated(synthetic.ballistic_packings(n // 2, rng=rng), translates, rng)
    idx = rng.integers(0, len(base), n)
    pos = np.empty((n,) + base.shape[1:])
    for s in range(0, n, chunk):
        pos[s:s + chunk] = synthetic.jitter(base[idx[s:s + chunk]], 0.45 * dedup.DELTA, 4.0, rng)
    return pos, idx, rng


def _peak_rss_gib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20     # Linux: KiB


def _module_from(path):
    """A deduplication module from a file (e.g. `git show main:analysis/rvlp_analysis/dedup.py`),
    imported inside the package so that its relative imports resolve."""
    spec = importlib.util.spec_from_file_location("rvlp_analysis._compared_dedup", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod          # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def bench_dedup(sizes, seed=0, translates=0.0, edges=False, linkage="single", compare=None, check=1500):
    search = "complete edge search (edges=True)" if edges else "edge-free search"
    print(f"### Deduplication (delta = D/5, periodic x; x-translate families: {translates:.0%} of packings; "
          f"{search}, {linkage} linkage)\n")
    other = _module_from(compare) if compare else None
    print("| minima | true states | found states | pairs exactly tested | verified edges | time (s) | CPU time (s) "
          "| peak RSS (GiB) | brute-force check (subset) |" + (" compared module: CPU (s), same labels |" if other else ""))
    print("|---|---|---|---|---|---|---|---|---|" + ("---|" if other else ""))
    for n in sizes:
        pos, idx, rng = _synthetic_minima(n, seed, translates)
        t0, c0 = time.perf_counter(), time.process_time()
        res = dedup.deduplicate(pos, 4.0, edges=edges, linkage=linkage)
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0   # CPU: the load-independent one
        rss = _peak_rss_gib()
        true = len(np.unique(idx))
        if translates:      # whole families of the first 300 packings, then random draws
            sub = np.nonzero(idx < 300)[0][:check // 2]
            sub = np.unique(np.concatenate([sub, rng.choice(n, size=min(n, check) - len(sub), replace=False)]))
        else:
            sub = rng.choice(n, size=min(n, check), replace=False)
        bf = dedup.brute_force(pos[sub], 4.0, linkage=linkage)
        fast_sub = dedup.deduplicate(pos[sub], 4.0, edges=edges, linkage=linkage)
        same = np.array_equal(bf.labels, fast_sub.labels)
        row = (f"| {n:,} | {true:,} | {res.n_states:,} | {res.n_candidates:,} | "
               f"{'-' if res.edges is None else f'{len(res.edges):,}'} | {dt:.2f} | {cpu:.2f} | {rss:.1f} | "
               f"{'identical' if same else 'DIFFERENT'} ({len(sub):,}) |")
        if other:
            c0 = time.process_time()
            ores = other.deduplicate(pos, 4.0, edges=edges, linkage=linkage)
            row += f" {time.process_time() - c0:.2f}, {'yes' if np.array_equal(ores.labels, res.labels) else 'NO'} |"
        print(row)
        sys.stdout.flush()
        del pos
    print()


def bench_store(path, check_size=3000, seed=0):
    st = store.open_store(path)
    print(f"### Deduplication of a real campaign store: {path} (delta = D/5, edge-free search)\n")
    print("| mu | settled minima | phi_f >= 0.87 | greedy states | greedy CPU (s) | single-linkage states "
          "| single CPU (s) | check vs complete edge search (subset; its CPU s) |")
    print("|---|---|---|---|---|---|---|---|")
    for mu in st.mus:
        res = st.results[mu]
        ok = res.settled
        pos, phi = res.positions[ok], res.phi[ok]
        row = []
        for link in ("greedy", "single"):
            c0 = time.process_time()
            d = dedup.deduplicate(pos, st.width, linkage=link)
            row += [d.n_states, time.process_time() - c0]
        check = "-"
        if check_size:
            rng = np.random.default_rng(seed)
            crystal, rest = np.nonzero(phi >= 0.87)[0], np.nonzero(phi < 0.87)[0]
            nc = min(len(crystal), check_size // 2)
            sub = np.sort(np.concatenate([rng.choice(crystal, nc, replace=False),
                                          rng.choice(rest, min(len(rest), check_size - nc), replace=False)]))
            same = []
            c0 = time.process_time()
            full = dedup.deduplicate(pos[sub], st.width, edges=True)
            cpu_full = time.process_time() - c0
            for link in ("greedy", "single"):
                ref = dedup._label(len(sub), full.edges, link)[0]
                same.append(np.array_equal(ref, dedup.deduplicate(pos[sub], st.width, linkage=link).labels))
            check = (f"{'identical' if all(same) else 'DIFFERENT'} ({len(sub):,}, {nc:,} crystal-like; "
                     f"{len(full.edges):,} edges; {cpu_full:.1f})")
        print(f"| {mu:g} | {len(pos):,} | {int((phi >= 0.87).sum()):,} | {row[0]:,} | {row[1]:.1f} | "
              f"{row[2]:,} | {row[3]:.1f} | {check} |")
        sys.stdout.flush()
    print()


def bench_report(run_dir, scale=200, mus=(0.05, 0.2, 1.0, 2.0), seed=3):
    """`rvlp-analyze report` on a synthetic campaign of about 10^6 minima (`scale` x the default
    synthetic population: 2.5e5 starts per mu at 200), written first if `run_dir` has no store."""
    from rvlp_analysis import report
    path = os.path.join(run_dir, "store.h5")
    if not os.path.exists(path):
        svals = np.arange(260, 341, 4)
        counts = {int(s): scale * (int(round(400 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + 5) for s in svals}
        c0 = time.process_time()
        synthetic.synthetic_campaign(path, counts_by_s=counts, mus=mus, unsettled=0.01, seed=seed)
        print(f"wrote {path} ({time.process_time() - c0:.1f} CPU-s)\n")
    st = store.open_store(path)
    rows = sum(r.n_rows for r in st.results.values())
    print(f"### `rvlp-analyze report` on {rows:,} minima ({len(st.mus)} mu; {path})\n")
    print("| step | CPU (s) | wall (s) |")
    print("|---|---|---|")
    phases = {}

    def timed(name, fn):
        def wrapper(*a, **kw):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*a, **kw)
            finally:
                w, c = phases.get(name, (0.0, 0.0))
                phases[name] = (w + time.perf_counter() - t0, c + time.process_time() - c0)
        return wrapper

    saved = report.open_store, report.estimate_omega, omega.deduplicate_linkages
    report.open_store = timed("open_store", report.open_store)
    report.estimate_omega = timed("estimate_omega (all mu, incl. dedup)", report.estimate_omega)
    omega.deduplicate_linkages = timed("  of which deduplication (both linkages)", omega.deduplicate_linkages)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        report.run_report(run_dir, force=True)
    finally:
        report.open_store, report.estimate_omega, omega.deduplicate_linkages = saved
    total = (time.perf_counter() - t0, time.process_time() - c0)
    for name, (w, c) in phases.items():
        print(f"| {name} | {c:.1f} | {w:.1f} |")
    print(f"| **report, total** | **{total[1]:.1f}** | {total[0]:.1f} |")
    print(f"\npeak RSS {_peak_rss_gib():.1f} GiB; load average after {os.getloadavg()[0]:.1f}\n")


def bench_quadrature():
    print("### Eq. (2) integrals: tanh-sinh nodes against error (supplement entropy and a steep one)\n")
    print("| model | level | nodes | max abs error of log Z over 50 lower limits | time per 1000 integrals (ms) |")
    print("|---|---|---|---|---|")
    from scipy import integrate
    models = {"paper (A=7)": entropy.PAPER,
              "steep (A=60, S_max~20)": entropy.PowerLawEntropy(60.0, 0.70, 0.86, 0.5, 0.3)}
    for name, m in models.items():
        a, b = m.support
        los = np.linspace(a - 0.01, b - 1e-3, 50)
        smax = m.s_max
        ref = np.array([math.log(integrate.quad(lambda x: math.exp(float(m.S(x)) - smax), max(lo, a), b,
                                                epsabs=0, epsrel=1e-13, limit=1000)[0]) + smax for lo in los])
        saved = entropy._RULE
        for level in (3, 4, 5, 6, 7):
            entropy._RULE = entropy._tanh_sinh_rule(level)
            t0 = time.perf_counter()
            for _ in range(20):
                logz, _ = m.log_integrals(los)
            dt = (time.perf_counter() - t0) / (20 * len(los)) * 1e6
            print(f"| {name} | {level} | {len(entropy._RULE[0])} | {np.max(np.abs(logz - ref)):.1e} | {dt:.1f} |")
        entropy._RULE = saved
    print()


def bench_estimator(tmpdir="/tmp"):
    print("### Omega_mu estimator (Eq. 1 + Chao-Lin + 200 bootstrap replicates)\n")
    print("| settled runs | strata | bins | time (s) |")
    print("|---|---|---|---|")
    for scale in (1, 5):
        counts = {s: 200 * scale + (s % 13) for s in range(260, 341, 4)}
        path = os.path.join(tmpdir, f"bench_analysis_{scale}.h5")
        synthetic.synthetic_campaign(path, counts_by_s=counts, seed=1)
        st = store.open_store(path)
        t0 = time.perf_counter()
        est = omega.estimate_omega(st, 0.5, n_boot=200)
        dt = time.perf_counter() - t0
        print(f"| {est.n_settled:,} | {len(st.design.population)} | {len(est.omega)} | {dt:.2f} |")
        os.remove(path)
    print()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="*", default=[10_000, 100_000])
    ap.add_argument("--skip", nargs="*", default=[])
    ap.add_argument("--translates", type=float, default=0.0,
                    help="fraction of packings replaced by families of 5 x-translates")
    ap.add_argument("--edges", action="store_true",
                    help="synthetic dedup: time the complete edge search instead of the edge-free one")
    ap.add_argument("--linkage", choices=["single", "greedy"], default="single",
                    help="synthetic dedup: the linkage timed (single linkage includes the greedy search)")
    ap.add_argument("--compare", default=None, metavar="DEDUP_PY",
                    help="synthetic dedup: also time this dedup.py (e.g. main's) on the same minima")
    ap.add_argument("--check", type=int, default=1500,
                    help="synthetic dedup: size of the subset checked against brute force")
    ap.add_argument("--store", default=None,
                    help="a campaign store.h5: time the deduplication of its minima (both linkages)")
    ap.add_argument("--report", default=None, metavar="RUN_DIR",
                    help="time `rvlp-analyze report` on a synthetic ~10^6-minima campaign in RUN_DIR "
                         "(written first if it has no store.h5)")
    ap.add_argument("--report-scale", type=int, default=200,
                    help="--report: the synthetic population x this (200: 2.5e5 starts per mu)")
    ap.add_argument("--check-size", type=int, default=3000,
                    help="subset checked against the complete edge search with --store (0: none)")
    args = ap.parse_args()
    print(f"machine: {os.uname().nodename}, {os.cpu_count()} cores; python {sys.version.split()[0]}, "
          f"numpy {np.__version__}\n")
    if args.report:
        os.makedirs(args.report, exist_ok=True)
        bench_report(args.report, args.report_scale)
        return
    if args.store:
        bench_store(args.store, args.check_size)
    if "dedup" not in args.skip and not args.store:
        bench_dedup(args.sizes, translates=args.translates, edges=args.edges, linkage=args.linkage,
                    compare=args.compare, check=args.check)
    if "quad" not in args.skip:
        bench_quadrature()
    if "estimator" not in args.skip:
        bench_estimator()


if __name__ == "__main__":
    main()
