"""Basin sizes measured directly (rvlp_hpc.basins): validation on exact censuses, cost, N = 20.

    # connectivity of the census basins under single-disk moves
    python benchmarks/basin_sizes.py components RUN_DIR --mu 1 --moves mixed local
    # the walk on census minima (census labels answer "does this start end in m?"; cost counted)
    python benchmarks/basin_sizes.py walk RUN_DIR --mu 1 --minima 200 [--steps 2000] [--enumerate-up-to 0]
    # the soft-restraint estimator (the walk may leave the basin) on census minima
    python benchmarks/basin_sizes.py soft RUN_DIR --mu 1 --minima 20 --steps 5000
    # Omega_hat = sum_i w_i / c_hat_i under the campaign design, per phi bin, against the census
    python benchmarks/basin_sizes.py omega RUN_DIR --mu 1 --starts 10 40 --repeats 50
    # the walk with live sedimentations: census starts (cross-check) or fresh N = 20 starts (cost)
    python benchmarks/basin_sizes.py dem RUN_DIR --mu 1 --start-ids 3 17 --steps 1000
    python benchmarks/basin_sizes.py dem jobs/paper.toml --mu 1 --sample 3 --steps 500

Results are cached in benchmarks/out/basins_<census>_mu<mu>_*.npz (components, walks) so that
`omega` reuses them. Prints markdown. The census is read with rvlp_analysis (labels = the greedy
dedup the estimators use); the walk needs the lattice and the DEM (rvlp_hpc).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from census_validation import campaign_design, census_truth, peak  # noqa: E402
from runtools import machine_line  # noqa: E402
from rvlp_analysis.omega import estimate_omega  # noqa: E402
from rvlp_analysis.store import open_store  # noqa: E402

from rvlp_hpc.basins import (DemBasin, LookupBasin, WalkParams, basin_components,  # noqa: E402
                             estimate_basin, same_minimum, transport_distance)
from rvlp_hpc.basins.walk import estimate_basin_soft  # noqa: E402
from rvlp_hpc.campaign.jobfile import load_job  # noqa: E402
from rvlp_hpc.dem.model import SettleParams  # noqa: E402
from rvlp_hpc.lattice import LatticeModel, Sampler  # noqa: E402
from rvlp_hpc.storeformat import phi_h2y  # noqa: E402

OUT = Path(__file__).parent / "out"


class Census:
    """A census run: every configuration by rank, its minimum's greedy label, the bins."""

    def __init__(self, run_dir, mu, bin_width=0.01):
        self.run_dir, self.mu = str(run_dir), float(mu)
        self.store = open_store(run_dir)
        lat = self.store.lattice
        self.model = LatticeModel(n=lat.n, resolution=lat.resolution, tau=lat.tau, width=int(lat.width),
                                  floor_rows=lat.floor_rows)
        self.sampler = Sampler(self.model)
        with h5py.File(self.store.path, "r") as f:
            ranks = np.array([int(r) for r in f["starts/lattice_rank"][:].astype(str)])
        self.rank_of_start = ranks
        res = self.store.results[self.mu]
        assert res.settled.all() and len(res.start_id) == self.sampler.total, "not a complete census"
        self.full = estimate_omega(self.store, self.mu, bin_width=bin_width, n_boot=2)
        lab, size, sphi, sb = census_truth(self.store, self.mu, self.full.edges)
        self.size, self.state_bin, self.state_phi = size, sb, sphi
        self.label = np.empty(self.sampler.total, np.int64)
        self.label[ranks[res.start_id]] = lab
        self.sites = self.sampler.unrank_many(np.arange(self.sampler.total, dtype=np.int64))
        self.tag = f"{Path(run_dir).name}_mu{self.mu:g}"

    def components(self, moves):
        path = OUT / f"basins_{self.tag}_components_{moves}.npz"
        if path.exists():
            return np.load(path)["comp"]
        t0 = time.process_time()
        comp = basin_components(self.sites, self.label, self.sampler, moves)
        OUT.mkdir(exist_ok=True)
        np.savez_compressed(path, comp=comp)
        print(f"(components under {moves} moves: {time.process_time() - t0:.0f} CPU s, cached in {path})")
        return comp


def components_figure(path, c, comp):
    """Minima per φ bin (the truth), components per bin (what Σ w/ĉ of the walk counts), and the
    ratio, for one census."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    pairs = np.unique(np.stack([c.label, comp], 1), axis=0)
    nb = len(c.full.centers)
    ncomp = np.zeros(nb)
    np.add.at(ncomp, c.state_bin[pairs[:, 0]], 1)
    truth = np.bincount(c.state_bin, minlength=nb).astype(float)
    ok = truth > 0
    phi = c.full.centers
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6.5, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax.semilogy(phi[ok], truth[ok], "ko-", label="minima per bin (census truth D)")
    ax.semilogy(phi[ok], ncomp[ok], "s--", color="C3", label="single-disk-move components per bin\n(what Σ w/ĉ of the walk estimates)")
    ax.set_ylabel("count per bin of width 0.01")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax2.semilogy(phi[ok], ncomp[ok] / truth[ok], "^", color="C3")
    ax2.set_ylabel("components / minima")
    ax2.set_xlabel("φ of the minimum (h2y)")
    ax2.grid(alpha=0.3, which="both")
    ax.set_title(f"N = {c.model.n}, μ = {c.mu:g}: the basins fall apart under single-disk moves "
                 f"(×{ncomp.sum() / truth.sum():.1f} overall)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cmd_components(a):
    c = Census(a.run_dir, a.mu)
    print(f"{machine_line()}; census {a.run_dir}, mu = {a.mu:g}: {c.sampler.total:,} configurations, "
          f"{len(c.size):,} minima\n")
    for kind in a.moves:
        comp = c.components(kind)
        # components per basin, and the size of the component of every configuration
        pairs = np.unique(np.stack([c.label, comp], 1), axis=0)
        ncomp = np.bincount(pairs[:, 0], minlength=len(c.size))
        csize = np.bincount(comp)
        own = csize[comp]                       # |component of x|, x by rank
        frac_own = own / c.size[c.label]        # the share of its basin a walk from x can see
        multi = ncomp > 1
        print(f"### {kind} single-disk moves (rvlp_hpc.basins.Moves)\n")
        if a.figure and kind == a.moves[0]:
            components_figure(a.figure, c, comp)
            print(f"(figure: {a.figure})\n")
        print(f"* basins connected: {np.mean(~multi):.1%} of {len(c.size)} minima "
              f"({np.mean(~multi[c.size > 1]):.1%} of the {int((c.size > 1).sum())} with c > 1); "
              f"configurations in a connected basin: {np.mean(~multi[c.label]):.1%}")
        print(f"* share of its basin in the component of a configuration (uniform over configurations): "
              f"mean {frac_own.mean():.3f}, median {np.median(frac_own):.3f}, 10 % {np.percentile(frac_own, 10):.3f}")
        print(f"* components per minimum: total {int(ncomp.sum()):,} for {len(c.size):,} minima "
              f"(= the limit of sum_i w_i/|comp(x_i)|: x{ncomp.sum() / len(c.size):.2f})\n")
        print("| phi bin | minima D | components | components/D | connected basins (c = 1 included) | share of basin seen (config-weighted mean) |")
        print("|---|---|---|---|---|---|")
        for b in range(len(c.full.centers)):
            s = np.nonzero(c.state_bin == b)[0]
            if len(s) == 0:
                continue
            inb = np.isin(c.label, s)
            print(f"| {c.full.centers[b]:.3f} | {len(s)} | {int(ncomp[s].sum())} | {ncomp[s].sum() / len(s):.2f} | "
                  f"{np.mean(ncomp[s] == 1):.0%} | {frac_own[inb].mean():.2f} |")
        print()


def params_of(a):
    return WalkParams(moves=a.moves[0], steps=a.steps, burn_in=a.burn_in, target=a.target,
                      replicas=a.replicas, enumerate_up_to=a.enumerate_up_to)


def cmd_walk(a):
    c = Census(a.run_dir, a.mu)
    p = params_of(a)
    comp = c.components(p.moves)
    csize = np.bincount(comp)
    rng = np.random.default_rng(a.seed)
    states = np.arange(len(c.size))
    if a.minima < len(states):
        states = np.sort(rng.choice(states, a.minima, replace=False))
    print(f"{machine_line()}; census {a.run_dir}, mu = {a.mu:g}; {p}\n")
    rows = []
    t0 = time.process_time()
    for s in states:
        members = np.nonzero(c.label == s)[0]
        x0 = int(rng.choice(members))
        oracle = LookupBasin(c.label, s)
        est = estimate_basin(c.sites[x0], c.sampler, oracle, p, np.random.default_rng([a.seed, int(s)]))
        rows.append((s, x0, c.size[s], csize[comp[x0]], est.size, est.log_size, est.log_size_err,
                     est.evaluations, est.steps, est.cpu, len(est.levels), est.converged, est.enumerated,
                     est.quantile95))
    r = np.array(rows, float)
    OUT.mkdir(exist_ok=True)
    path = OUT / f"basins_{c.tag}_walk_{p.moves}_s{p.steps}_e{p.enumerate_up_to}.npz"
    np.savez_compressed(path, rows=r, columns=np.array("state x0 c comp c_hat log_c_hat sigma evaluations "
                                                       "steps cpu levels converged enumerated q95".split()))
    print(f"({len(states)} walks, {time.process_time() - t0:.0f} CPU s, cached in {path})\n")
    report_walks(r)


def report_walks(r):
    c, comp, lc, sig, ev, cpu, q = r[:, 2], r[:, 3], r[:, 5], r[:, 6], r[:, 7], r[:, 9], r[:, 13]
    print("| basin size c | minima | start's component / c | ĉ's 95 % interval covers c | covers its component | "
          "median \\|ln ĉ/c\\| | median σ(ln ĉ) | enumerated | sedimentations: median [max] | sedimentations / c | "
          "walk CPU s: median |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for lo, hi in ((1, 2), (2, 10), (10, 100), (100, 1000), (1000, 10 ** 9)):
        m = (c >= lo) & (c < hi)
        if not m.any():
            continue
        cov = np.abs(lc[m] - np.log(c[m])) <= q[m] * sig[m] + 1e-9
        covc = np.abs(lc[m] - np.log(comp[m])) <= q[m] * sig[m] + 1e-9
        print(f"| [{lo}, {hi}) | {int(m.sum())} | {np.mean(comp[m] / c[m]):.2f} | {np.mean(cov):.0%} | "
              f"{np.mean(covc):.0%} | {np.median(np.abs(lc[m] - np.log(c[m]))):.3f} | "
              f"{np.median(sig[m]):.3f} | {np.mean(r[m, 12]):.0%} | {np.median(ev[m]):.0f} [{ev[m].max():.0f}] | "
              f"{np.median(ev[m] / c[m]):.1f} | {np.median(cpu[m]):.2f} |")
    print(f"\nall: {len(c)} minima, converged {np.mean(r[:, 11]):.0%}; sedimentations/c: median "
          f"{np.median(ev / c):.1f}; total sedimentations {ev.sum():.0f} for Σc = {c.sum():.0f} "
          f"(the census: one per configuration)\n")


def cmd_soft(a):
    """The soft-restraint estimator on census minima: ball radius = the basin's extent from x0."""
    c = Census(a.run_dir, a.mu)
    p = params_of(a)
    rng = np.random.default_rng(a.seed)
    cols = c.model.columns
    cand = np.nonzero(c.size >= 2)[0]
    states = np.sort(rng.choice(cand, min(a.minima, len(cand)), replace=False))
    print(f"{machine_line()}; census {a.run_dir}, mu = {a.mu:g}; {p}\n")
    print("| c | pieces (components) | R = extent | \\|S ∩ B_R\\| (ŝ) | ĉ | 95 % interval | covers c | "
          "time in basin | sedimentations | walk CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    comp = c.components(p.moves)
    rows = []
    for s_ in states:
        members = np.nonzero(c.label == s_)[0]
        x0 = int(rng.choice(members))
        d_all = np.array([transport_distance(c.sites[r], c.sites[x0], cols) for r in range(len(c.sites))])
        radius = int(d_all[members].max())
        ball = int((d_all <= radius).sum())
        est = estimate_basin_soft(c.sites[x0], c.sampler, LookupBasin(c.label, s_), radius, p,
                                  np.random.default_rng([a.seed, int(s_)]))
        lo, hi = est.interval
        cov = bool(lo <= c.size[s_] <= hi)
        rows.append((c.size[s_], est.log_size, est.log_size_err, cov, est.evaluations, ball, est.cpu))
        value = f"{est.size:.1f} | [{lo:.1f}, {hi:.1f}] | {'yes' if cov else 'no'}" if not est.reason else \
            f"none: {est.reason} | — | no"
        print(f"| {c.size[s_]} | {len(np.unique(comp[members]))} | {radius} | {ball} ({np.exp(est.log_ball):.0f}) | "
              f"{value} | {est.fraction:.2f} | {est.evaluations} | {est.cpu:.1f} |", flush=True)
    r = np.array(rows, float)
    ok = np.isfinite(r[:, 1])
    print(f"\n{len(r)} minima: an estimate for {int(ok.sum())}; intervals cover c in {np.mean(r[:, 3]):.0%} "
          f"of all; median |ln ĉ/c| {np.median(np.abs(r[ok, 1] - np.log(r[ok, 0]))):.2f}, median σ "
          f"{np.median(r[ok, 2]):.2f} (those with an estimate); sedimentations: "
          f"median {np.median(r[:, 4]):.0f} = {np.median(r[:, 4] / r[:, 0]):.1f} c = "
          f"{np.median(r[:, 4] / r[:, 5]):.2f} of the ball (which a flood fill of the ball would sediment)\n")


def cmd_omega(a):
    c = Census(a.run_dir, a.mu)
    p = params_of(a)
    comp = c.components(p.moves)
    csize = np.bincount(comp)
    walks = np.load(OUT / f"basins_{c.tag}_walk_{p.moves}_s{p.steps}_e{p.enumerate_up_to}.npz")["rows"]
    # the walk's measured error against its own target (the start's component), by size class
    wc, wl = walks[:, 3], walks[:, 5] - np.log(walks[:, 3])
    klass = lambda v: np.minimum(np.floor(np.log2(np.maximum(v, 1))).astype(int), 30)  # noqa: E731
    wk = klass(wc)
    pools = {int(k): np.nonzero(wk == k)[0] for k in np.unique(wk)}
    all_walks = np.arange(len(wk))
    design, start_stratum = campaign_design(c.store, a.strata)
    res = c.store.results[c.mu]
    rank = c.rank_of_start[res.start_id]
    lab = c.label[rank]
    cbin = c.state_bin[lab]
    truth = c.full.n_obs.astype(float)
    phi = c.full.centers
    true_peak = peak(phi, truth)
    nb = len(phi)
    ncomp_bin = np.zeros(nb)
    pairs = np.unique(np.stack([c.label, comp], 1), axis=0)
    np.add.at(ncomp_bin, c.state_bin[pairs[:, 0]], 1)
    rng = np.random.default_rng(a.seed)
    print(f"{machine_line()}; census {a.run_dir}, mu = {a.mu:g}: truth max of S at {true_peak:.3f}; "
          f"{len(walks)} measured walks ({p}) give the noise model\n")
    print("| starts/stratum | c_hat from | median est/truth (bins) | 16–84 % | φ of max S: mean ± s.d. | "
          "\\|error\\| ≤ 0.01 | 95 % intervals cover (bins) | sedimentations per replicate: starts + walks |")
    print("|---|---|---|---|---|---|---|---|")
    strat_pop = design.population
    for m in a.starts:
        out = {k: {"lr": [], "pk": [], "cov": []} for k in ("exact c", "component", "walk")}
        cost = []
        for _ in range(a.repeats):
            idx, w, kk = [], [], []
            for k in range(len(strat_pop)):
                rows = np.nonzero(start_stratum[res.start_id] == k)[0]
                mk = min(m, len(rows))
                pick = rng.choice(rows, mk, replace=False)
                idx.append(pick)
                w.append(np.full(mk, strat_pop[k] / mk))
                kk.append(np.full(mk, k))
            idx, w, kk = np.concatenate(idx), np.concatenate(w), np.concatenate(kk)
            own = csize[comp[rank[idx]]].astype(float)
            # a walk from each sampled start: its component times the error of a measured walk of
            # that size class (log2), with that walk's sedimentations as its cost
            pick = np.array([rng.choice(pools.get(int(o), all_walks)) for o in klass(own)])
            eps = wl[pick]
            cost.append(len(idx) + walks[pick, 7].sum())
            for name, chat in (("exact c", c.size[lab[idx]].astype(float)), ("component", own),
                               ("walk", own * np.exp(eps))):
                y = np.zeros((len(idx), nb))
                y[np.arange(len(idx)), cbin[idx]] = 1.0 / chat
                est = np.zeros(nb)
                var = np.zeros(nb)
                for k in range(len(strat_pop)):
                    sel = kk == k
                    mk = sel.sum()
                    est += strat_pop[k] * y[sel].mean(axis=0)
                    if mk > 1:
                        var += strat_pop[k] ** 2 * (1 - mk / strat_pop[k]) * y[sel].var(axis=0, ddof=1) / mk
                occ = truth > 0
                hit = np.bincount(cbin[idx], minlength=nb) > 0
                use = occ & hit
                sd = np.sqrt(var)
                lo, hi = est - 1.96 * sd, est + 1.96 * sd
                out[name]["lr"].extend(np.log10(est[use] / truth[use]))
                out[name]["pk"].append(peak(phi, np.where(use, est, np.nan), np.maximum(lo, 1e-9), hi))
                out[name]["cov"].extend(((lo <= truth) & (truth <= hi))[occ])
        for name, r in out.items():
            lr, pk = np.asarray(r["lr"]), np.asarray(r["pk"], float)
            pkf = pk[np.isfinite(pk)]
            print(f"| {m} | {name} | {10 ** np.median(lr):.2f} | [{10 ** np.percentile(lr, 16):.2f}, "
                  f"{10 ** np.percentile(lr, 84):.2f}] | {pkf.mean():.3f} ± {pkf.std():.3f} | "
                  f"{np.mean(np.abs(pk - true_peak) <= 0.01 + 1e-9):.0%} | {np.mean(r['cov']):.0%} | "
                  f"{np.mean(cost):,.0f} |", flush=True)
    print(f"\n(components per bin / minima per bin, the walk's limit: "
          f"{', '.join(f'{phi[b]:.3f}: {ncomp_bin[b] / truth[b]:.2f}' for b in range(nb) if truth[b] > 0)})\n")


def cmd_dem(a):
    """Live sedimentations: the walk with DemBasin. RUN_DIR a census run (its starts `--start-ids`,
    compared with the census basins) or a job file (`--sample` fresh uniform lattice starts)."""
    census = None
    if a.run_dir.endswith(".toml"):
        job = load_job(a.run_dir)
        from rvlp_hpc.lattice.sampling import sample_starts
        _, starts, _, _ = sample_starts(job.lattice, a.sample, a.seed)
        starts = list(enumerate(starts))
    else:
        job = load_job(Path(a.run_dir) / "job.toml")
        census = Census(a.run_dir, a.mu)
        starts = [(sid, census.sites[census.rank_of_start[sid]]) for sid in a.start_ids]
    lat = job.lattice
    sampler = Sampler(lat) if census is None else census.sampler
    contact, settle_params = job.contact_for(a.mu), job.settle
    if census is not None:   # the parameters the census ran with (its /dem attributes), not today's defaults
        with h5py.File(census.store.path, "r", locking=False) as f:
            dem = dict(f["dem"].attrs)
        settle_params = SettleParams(**{k.name: type(getattr(settle_params, k.name))(dem[k.name])
                                        for k in dataclasses.fields(SettleParams)})
        contact = dataclasses.replace(contact, **{k.name: type(getattr(contact, k.name))(dem[k.name])
                                                  for k in dataclasses.fields(contact) if k.name != "mu"})
    p = params_of(a)
    print(f"{machine_line()}; {a.run_dir} (N = {lat.n}), mu = {a.mu:g}; {p}; dt = {settle_params.dt:g}, "
          f"rest_window = {settle_params.rest_window:g}\n")
    print("| start | phi of its minimum | c (census: greedy label / within delta of the reference; component) | ĉ | "
          "95 % interval | levels | sedimentations | CPU s DEM | CPU s total | CPU s per sedimentation |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for sid, sites in starts:
        oracle = DemBasin.from_start(lat, contact, settle_params, sites)
        ref_phi = phi_h2y(oracle.reference, float(lat.width))
        truth = "—"
        if census is not None:
            pos = census.store.results[float(a.mu)].positions
            near = sum(same_minimum(q, oracle.reference, float(lat.width)) for q in pos)
            comp = census.components(p.moves)
            r = census.rank_of_start[sid]
            truth = f"{census.size[census.label[r]]} / {near}; its component {np.bincount(comp)[comp[r]]}"
        est = estimate_basin(sites, sampler, oracle, p, np.random.default_rng([a.seed, sid]))
        lo, hi = est.interval
        print(f"| {sid} | {ref_phi:.3f} | {truth} | {est.size:.1f} | [{lo:.1f}, {hi:.1f}] | "
              f"{len(est.levels)} | {oracle.sedimentations} | {oracle.cpu:.0f} | {est.cpu:.0f} | "
              f"{oracle.cpu / max(oracle.sedimentations, 1):.3f} |", flush=True)
        if a.verbose:
            print(f"|   | replicas ln ĉ: {', '.join(f'{v:.2f}' for v in est.replica_log_sizes)}; first ladder: "
                  + "; ".join(f"r {lv.radius} -> {lv.inner}: p {lv.fraction:.3f}, acc {lv.acceptance:.2f}, "
                              f"max d {lv.max_distance}" for lv in est.levels) + " | | | | | | | | |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("components", "walk", "soft", "omega", "dem"):
        s = sub.add_parser(name)
        s.add_argument("run_dir")
        s.add_argument("--mu", type=float, default=1.0)
        s.add_argument("--moves", nargs="+", default=["mixed"], choices=["mixed", "relocate", "local"])
        s.add_argument("--replicas", type=int, default=4)
        s.add_argument("--enumerate-up-to", type=int, default=0)
        s.add_argument("--steps", type=int, default=2000)
        s.add_argument("--burn-in", type=int, default=200)
        s.add_argument("--target", type=float, default=0.25)
        s.add_argument("--seed", type=int, default=1)
        s.add_argument("--minima", type=int, default=10 ** 9)
        s.add_argument("--starts", type=int, nargs="+", default=[10, 40])
        s.add_argument("--repeats", type=int, default=50)
        s.add_argument("--strata", type=int, default=40)
        s.add_argument("--start-ids", type=int, nargs="+", default=[0])
        s.add_argument("--sample", type=int, default=3, help="dem with a job file: fresh lattice starts")
        s.add_argument("--verbose", action="store_true")
        s.add_argument("--figure", help="components: PNG of minima and components per phi bin")
    a = ap.parse_args(argv)
    {"components": cmd_components, "walk": cmd_walk, "soft": cmd_soft, "omega": cmd_omega,
     "dem": cmd_dem}[a.cmd](a)


if __name__ == "__main__":
    main()
