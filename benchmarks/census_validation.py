"""Validate the Omega_mu estimators on REAL sedimentation data with a known answer, under the
campaign's own sampling design.

    .venv/bin/python benchmarks/census_validation.py RUN_DIR [--starts 1 2 5 10] [--repeats 50]
        [--strata 40] [--subset FILE.npz] [--figure FILE.png] [--abundant 5 10 20]

RUN_DIR is a census campaign (every lattice-stable configuration sedimented, e.g. N = 6:
jobs/census_n6.toml): its deduplicated minima give the exact number of distinct states per phi bin
and the exact basin size of every state. Subsamples are drawn exactly as a campaign draws its
starts: the strata are those `rvlp_hpc.lattice.sampling.make_strata` builds from the census's
lattice histogram with `--strata` (the paper's campaign: 40), every stratum gets the same number
of starts (`--starts`, capped at its population), drawn uniformly without replacement. Each
subsample is analysed by `rvlp_analysis.omega.estimate_omega` (deduplication included) and every
estimator is compared with the census truth: per-bin est/truth, the phi of the maximum of S
(|error| <= 0.01 counted), and the coverage of its 95 % intervals. Prints markdown.
The design is built with the campaign's make_strata (the only simulation import: the design must
be exactly the campaign's); the estimators come from rvlp_analysis alone.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from rvlp_analysis import entropy as ent
from rvlp_analysis import heterogeneity as het
from rvlp_analysis import peak_systematic as psys
from rvlp_analysis.dedup import deduplicate
from rvlp_analysis.omega import DEFAULT_ABUNDANT_HITS, design_estimator_name, estimate_omega, with_design
from rvlp_analysis.store import Design
from runtools import machine_line, parse_and_open


def campaign_design(store, n_strata):
    """(Design with the campaign's strata, stratum of every census start)."""
    from rvlp_hpc.lattice.sampling import make_strata
    lat = store.lattice
    strata = make_strata(lat.height_sum, lat.count_exact, n_strata)
    lo = np.array([a for a, _, _ in strata])
    hi = np.array([b for _, b, _ in strata])
    pop = np.array([float(p) for _, _, p in strata])
    hs = store.starts.height_sum
    k = np.searchsorted(hi, hs, side="left")
    assert np.all((hs >= lo[k]) & (hs <= hi[k])), "a census start outside the campaign strata"
    design = Design("stratified-height-sum", -1, np.arange(len(strata)), lo, hi,
                    np.zeros(len(strata), np.int64), pop)
    return design, k


def subsample(store, mu, design, start_stratum, m, rng):
    """The campaign's allocation: min(m, N_k) starts of every stratum, without replacement."""
    res = store.results[mu]
    strat = start_stratum[res.start_id]
    keep = np.zeros(res.n_rows, bool)
    n_starts = np.zeros(len(design.population), np.int64)
    for k in range(len(design.population)):
        rows = np.nonzero(strat == k)[0]
        n_starts[k] = min(m, len(rows))
        keep[rng.choice(rows, size=n_starts[k], replace=False)] = True
    sub = dataclasses.replace(res, start_id=res.start_id[keep], status=res.status[keep], phi=res.phi[keep],
                              phi_lattice=res.phi_lattice[keep], positions=res.positions[keep],
                              extra={k: v[keep] for k, v in res.extra.items()})
    starts = dataclasses.replace(store.starts, stratum=start_stratum)
    return dataclasses.replace(store, results={mu: sub}, starts=starts,
                               design=dataclasses.replace(design, n_starts=n_starts))


def peak(phi, val, lo=None, hi=None):
    """The report's phi_rlp estimator on one series: peak_location of log(val), weighted by
    sigma_S = (hi - lo)/(2 x 1.96 val) where an interval is given (unit weights otherwise)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(np.isfinite(val) & (val > 0), np.log(np.where(val > 0, val, 1.0)), np.nan)
        e = np.ones_like(s) if lo is None else (hi - lo) / (2 * 1.96 * np.where(val > 0, val, np.nan))
    e = np.where(np.isfinite(e) & (e > 0), e, np.nan)
    return ent.peak_location(phi, s, e)


def true_maximum(phi, truth):
    """The census's maximum of S (the truth every locator is scored against, fixed since issue 11
    was filed): the pre-issue-11 locator `top_bin_peak` on the exact log D, unit weights."""
    with np.errstate(divide="ignore"):
        s = np.where(truth > 0, np.log(np.where(truth > 0, truth, 1.0)), np.nan)
    return ent.top_bin_peak(phi, s, np.ones_like(s))


LOCATORS = {"new": ent.peak_location, "old": ent.top_bin_peak}


def locator_rows(m, runs, hits, errors, covered, widths):
    """Markdown rows (one per locator, or design estimate scored with the `new` locator) and the
    calibration entry of one allocation (the LOCATORS on the default estimate only)."""
    rows, entry = [], {"starts_per_stratum": m, "runs": runs, "hits_per_minimum_median": round(hits, 4)}
    for name in errors:
        err = np.asarray(errors[name], float)
        fin = err[np.isfinite(err)]
        stats = {"replicates": len(err), "within_0.01": float(np.mean(np.abs(err) <= 0.01 + 1e-9)),
                 "median_error": float(np.median(fin)) if len(fin) else None,
                 "error_q025": float(np.percentile(fin, 2.5)) if len(fin) else None,
                 "error_q975": float(np.percentile(fin, 97.5)) if len(fin) else None,
                 "ci_coverage": float(np.mean(covered[name])),
                 "ci_width_median": float(np.nanmedian(widths[name]))}
        if name in LOCATORS:
            entry[name] = {k: (round(v, 5) if isinstance(v, float) else v) for k, v in stats.items()}
        rows.append(f"| {m} | {name} | {100 * stats['within_0.01']:.0f} % | {stats['median_error']:+.4f} | "
                    f"[{stats['error_q025']:+.3f}, {stats['error_q975']:+.3f}] | "
                    f"{100 * stats['ci_coverage']:.0f} % | {stats['ci_width_median']:.3f} |")
    return rows, entry


def intervals(est, name, cv_band=None, variants=None):
    """(value, lo, hi) per bin of one estimator: 95 % intervals (one-sided [lo, inf) where the
    estimator has no finite value but a lower limit). `abundA` / `abundA_cv`: the design estimate
    with the abundance split at A hits (variants[A], omega.with_design), uncorrected / corrected."""
    z = 1.96
    if name.startswith("abund"):
        a_, _, cv = name[5:].partition("_")
        return intervals(variants[int(a_)], "design_cv" if cv else "design", cv_band)
    if name == "design":
        return est.design, est.design_lo95, est.design_hi95
    if name == "design_cv":
        return het.corrected(est, cv_band)
    if name == "design_ht":
        return est.design_ht, est.design_ht_lo95, est.design_ht_hi95
    if name == "occ":
        v, e = est.occ, est.occ_err
        lo = np.where(np.isfinite(v), np.maximum(v - z * e, est.n_obs), est.occ_lo95)
        return v, lo, np.where(np.isfinite(v), v + z * e, np.inf)
    if name == "omega":
        return est.omega, np.maximum(est.omega - z * est.omega_err, 0), est.omega + z * est.omega_err
    if name == "eq1":
        return est.eq1, est.eq1 - z * est.eq1_err, est.eq1 + z * est.eq1_err
    if name == "chao":
        return est.chao, np.maximum(est.chao - z * est.chao_err, est.n_obs), est.chao + z * est.chao_err
    if name == "first":
        return est.first, est.first - z * est.first_err, est.first + z * est.first_err
    raise KeyError(name)


ESTIMATORS = ("design_cv", "design", "design_ht", "occ", "omega", "eq1", "chao", "first")


def abundance_names(thresholds):
    return tuple(n for a_ in thresholds for n in (f"abund{a_}_cv", f"abund{a_}"))


def bias_rows(m, phi, truth, logs):
    """Markdown rows: per occupied bin, mean ln(estimate / D) over the replicates where the
    estimate is finite (and the fraction of replicates where it is), one column per estimator."""
    rows = []
    for j in np.nonzero(truth > 0)[0]:
        cells = []
        for v in logs.values():
            col = np.asarray(v)[:, j]
            fin = np.isfinite(col)
            cells.append(f"{np.mean(col[fin]):+.2f} ({100 * fin.mean():.0f} %)" if fin.any() else f"— (0 %)")
        rows.append(f"| {m} | {phi[j]:.3f} | {int(truth[j])} | " + " | ".join(cells) + " |")
    return rows


def figure(path, phi, truth, hill, cv, vals, true_peak, hill_peak, title):
    """log of the true count, of the Hill-2 number and the replicates' median estimate per bin;
    CV of the basin sizes on a second axis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.6))
    good = truth > 0
    ax.semilogy(phi[good], truth[good], "ko-", label="true number of states D")
    ax.semilogy(phi[good], hill[good], "k--", label="Hill-2 number D/(1+CV²)")
    for (k, v), c in zip(vals.items(), ("C0", "C1")):
        v = np.asarray(v)
        med = np.nanmedian(v, axis=0)
        lo, hi = np.nanpercentile(v, 16, axis=0), np.nanpercentile(v, 84, axis=0)
        ok = np.isfinite(med)
        ax.errorbar(phi[ok] + (0.001 if k == "occ" else -0.001), med[ok],
                    yerr=[med[ok] - lo[ok], hi[ok] - med[ok]], fmt="s", ms=4, color=c, capsize=2,
                    label=f"{k}: median, 16–84 % of replicates")
    ax.axvline(true_peak, color="k", lw=0.8)
    ax.axvline(hill_peak, color="k", lw=0.8, ls=":")
    ax.set_xlabel("φ (h2y)")
    ax.set_ylabel("states per bin of width 0.01")
    ax2 = ax.twinx()
    ax2.plot(phi[good], cv[good], "^", color="C3", ms=5, label="CV of basin sizes")
    ax2.set_ylabel("CV of basin sizes", color="C3")
    ax2.set_ylim(0, max(2.5, 1.05 * float(np.nanmax(cv))))      # N = 10 has CV 2.59
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right")
    ax.set_title(f"{title}\nmaximum of S: true (solid) {true_peak:.3f}, Hill-2 (dotted) {hill_peak:.3f}",
                 fontsize=9)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def census_truth(store, mu, edges):
    """Labels, basin sizes, per-bin truth D, Hill-2 number and CV of the basin sizes."""
    res = store.results[mu]
    ok = res.settled
    lab = deduplicate(res.positions[ok], store.width, linkage="greedy").labels
    size = np.bincount(lab)
    sphi = np.bincount(lab, weights=res.phi[ok]) / size
    nb = len(edges) - 1
    sb = np.clip(np.searchsorted(edges, sphi, side="right") - 1, 0, nb - 1)
    return lab, size, sphi, sb


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--starts", type=int, nargs="+", default=[2, 5, 10, 20],
                    help="starts per stratum (the campaign's equal allocation)")
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--strata", type=int, default=40, help="strata of S, as jobs/paper.toml (40)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--bin-width", type=float, default=0.01)
    ap.add_argument("--n-boot", type=int, default=30, help="bootstrap replicates per subsample")
    ap.add_argument("--subset", help="write the compact census subset (npz) for the CI test")
    ap.add_argument("--figure", help="PNG: true S, Hill-2 and the estimators' median S per bin, CV(φ)")
    ap.add_argument("--figure-starts", type=int, default=40, help="starts per stratum shown in --figure")
    ap.add_argument("--subset-mu", type=float, default=1.0, help="mu of the subset (default 1)")
    ap.add_argument("--cv-json", help="write the census CV(phi) table (json) here")
    ap.add_argument("--abundant-hits", type=lambda t: None if t.lower() == "none" else int(t),
                    default=DEFAULT_ABUNDANT_HITS, metavar="A|none",
                    help="abundance threshold of the default design estimate scored as `design` (and "
                         f"calibrated by --peak-json); default {DEFAULT_ABUNDANT_HITS}, none = unsplit")
    ap.add_argument("--abundant", type=int, nargs="*", default=[],
                    help="also score the design estimate with the abundance split at these thresholds A "
                         "(states hit >= A times counted as seen; omega.design_estimate)")
    ap.add_argument("--peak-json", help="add this census's argmax-error calibration (the default "
                    "estimator, new and old locator) to this json table (analysis/rvlp_analysis/"
                    "phi_rlp_systematic.json)")
    a, store = parse_and_open(ap, argv)
    design, start_stratum = campaign_design(store, a.strata)
    print(f"{machine_line()}; default design estimate scored as `design`: "
          f"{design_estimator_name(a.abundant_hits)}; "
          f"census {a.run_dir}: N = {store.lattice.n}, {store.lattice.total:,} lattice configurations; "
          f"campaign design: {len(design.population)} strata (make_strata with {a.strata}), "
          f"populations {int(design.population.min())}–{int(design.population.max())}\n")
    for mu in store.mus:
        t0 = time.process_time()
        full = estimate_omega(store, mu, bin_width=a.bin_width, n_boot=2, single_linkage_check=False)
        if full.n_settled < 0.99 * store.lattice.total:
            print(f"mu = {mu:g}: not a census ({full.n_settled} settled of {store.lattice.total}), skipped")
            continue
        edges, phi = full.edges, full.centers
        truth = full.n_obs.astype(float)
        lab, size, sphi, sb = census_truth(store, mu, edges)
        nb = len(phi)
        cvb = het.basin_cv(size, sb, nb)
        hill = het.hill2(size, sb, nb)
        true_peak = true_maximum(phi, truth)
        print(f"## mu = {mu:g}: {full.n_settled:,} settled runs, {full.n_distinct:,} distinct minima; "
              f"truth: max of S at phi = {true_peak:.3f} (Hill-2 number: {true_maximum(phi, hill):.3f})\n")
        print("| phi bin | states D | configurations | mean basin | CV of basin size | Hill-2 = D/(1+CV²) |")
        print("|---|---|---|---|---|---|")
        for j in range(nb):
            c = size[sb == j]
            if len(c):
                print(f"| {phi[j]:.3f} | {len(c)} | {c.sum()} | {c.mean():.1f} | {cvb[j]:.2f} | {hill[j]:.1f} |")
        pooled = het.pooled_cv(size, sb, nb, truth)
        slope, slope_err, used = het.cv_trend(phi, truth, cvb)
        print(f"\nCV pooled over bins with >= 10 states (states-weighted): {pooled:.2f}; trend dCV/dφ = "
              f"{slope:.1f} ± {slope_err:.1f} over {used} bins; argmax of the Hill-2 number − argmax of D = "
              f"{true_maximum(phi, hill) - true_peak:+.3f}\n")
        if a.cv_json:
            het.write_cv_table(a.cv_json, store.lattice.n, mu, phi, truth, cvb)
        if a.subset and mu == a.subset_mu:
            run_stratum = start_stratum[store.results[mu].start_id[store.results[mu].settled]]
            np.savez_compressed(a.subset, stratum=run_stratum.astype(np.int16), label=lab.astype(np.int32),
                                state_phi=sphi.astype(np.float32), population=design.population,
                                n=store.lattice.n, mu=mu, edges=edges)
            print(f"(wrote {a.subset}: {os.path.getsize(a.subset)} bytes)\n")
        band = het.cv_band(a.cv_json) if a.cv_json else het.cv_band()
        # coverage of the design: expected hits per minimum
        res = store.results[mu]
        okr = res.settled
        rs = start_stratum[res.start_id[okr]]
        print("| starts per stratum | runs | expected hits per minimum: median [10 %, 90 %] |")
        print("|---|---|---|")
        for m in a.starts:
            f = np.minimum(m, design.population) / design.population
            lam = np.bincount(lab, weights=f[rs])
            print(f"| {m} | {int(np.minimum(m, design.population).sum())} | {np.median(lam):.2f} "
                  f"[{np.percentile(lam, 10):.2f}, {np.percentile(lam, 90):.2f}] |")
        print()
        names = ESTIMATORS + abundance_names(a.abundant)
        print("| starts/stratum | estimator | bins with a value (of occupied) | median est/truth | 16–84 % | "
              "φ of max S: mean ± s.d. | \\|error\\| ≤ 0.01 | 95 % interval covers truth (bins) |")
        print("|---|---|---|---|---|---|---|---|")
        rng = np.random.default_rng(a.seed)
        pair_rows = []
        fig_vals = {}
        loc_rows, loc_entries = [], []
        bias_names = ("design",) + tuple(f"abund{a_}" for a_ in a.abundant)
        bias_table = []
        for m in a.starts:
            rows = {k: {"lr": [], "peak": [], "cov": [], "n": []} for k in names}
            pairs = []
            loc_names = tuple(LOCATORS) + tuple(f"abund{a_}" for a_ in a.abundant)
            loc_err = {k: [] for k in loc_names}
            loc_cov = {k: [] for k in loc_names}
            loc_width = {k: [] for k in loc_names}
            logs = {k: [] for k in bias_names}
            for _ in range(a.repeats):
                sub = subsample(store, mu, design, start_stratum, m, rng)
                est = estimate_omega(sub, mu, edges=edges, n_boot=a.n_boot, single_linkage_check=False,
                                     abundant_hits=a.abundant_hits)
                pairs.extend(est.n_pairs[est.n_runs > 0])
                # phi_rlp exactly as the report computes it from the default estimate
                variants = {a_: with_design(est, sub, a_) for a_ in a.abundant}
                scored = [(name, est, locate) for name, locate in LOCATORS.items()]
                scored += [(f"abund{a_}", v, ent.peak_location) for a_, v in variants.items()]
                for name, e_, locate in scored:
                    s, e, boot, bad = ent.estimate_series(e_, "design")
                    pk, (lo, hi) = ent.peak_interval(phi, s, e, boot, bad, locator=locate)
                    loc_err[name].append(pk - true_peak)
                    loc_cov[name].append(bool(lo - 1e-9 <= true_peak <= hi + 1e-9))
                    loc_width[name].append(hi - lo)
                for name, e_ in [("design", est)] + [(f"abund{a_}", v) for a_, v in variants.items()]:
                    with np.errstate(divide="ignore", invalid="ignore"):
                        logs[name].append(np.where(np.isfinite(e_.design) & (e_.design > 0) & (truth > 0),
                                                   np.log(e_.design / np.where(truth > 0, truth, 1.0)), np.nan))
                if m == a.figure_starts:
                    for k in ("design", "occ"):
                        fig_vals.setdefault(k, []).append(np.where(np.isfinite(getattr(est, k)) & (getattr(est, k) > 0),
                                                                   getattr(est, k), np.nan))
                for k in names:
                    v, lo, hi = intervals(est, k, band, variants)
                    occupied = (truth > 0) & (est.n_runs > 0)
                    use = occupied & np.isfinite(v) & (v > 0)
                    rows[k]["lr"].extend(np.log10(v[use] / truth[use]))
                    rows[k]["peak"].append(peak(phi, np.where(use, v, np.nan), lo, hi))
                    rows[k]["cov"].extend(((lo <= truth) & (truth <= hi))[occupied])
                    rows[k]["n"].append((int(use.sum()), int(occupied.sum())))
            pair_rows.append(f"| {m} | {np.median(pairs):.0f} | {np.percentile(pairs, 75):.0f} |")
            f = np.minimum(m, design.population) / design.population
            hits = float(np.median(np.bincount(lab, weights=f[rs])))
            r_, entry = locator_rows(m, int(np.minimum(m, design.population).sum()), hits,
                                     loc_err, loc_cov, loc_width)
            loc_rows.extend(r_)
            loc_entries.append(entry)
            bias_table.extend(bias_rows(m, phi, truth, logs))
            for k in names:
                r = rows[k]
                lr = np.asarray(r["lr"])
                pk = np.asarray(r["peak"], float)
                hit = np.mean(np.abs(pk - true_peak) <= 0.01 + 1e-9)     # nan peaks count as misses
                pkf = pk[np.isfinite(pk)]
                med = f"{10 ** np.median(lr):.2f}" if len(lr) else "—"
                rr = f"[{10 ** np.percentile(lr, 16):.2f}, {10 ** np.percentile(lr, 84):.2f}]" if len(lr) else "—"
                pks = f"{pkf.mean():.3f} ± {pkf.std():.3f}" if len(pkf) else "—"
                nu = np.mean([u for u, _ in r["n"]])
                no = np.mean([o for _, o in r["n"]])
                print(f"| {m} | {k} | {nu:.1f} of {no:.1f} | {med} | {rr} | {pks} | {100 * hit:.0f} % | "
                      f"{100 * np.mean(r['cov']):.0f} % |", flush=True)
        print("\n| starts/stratum | coincident pairs per occupied bin: median | 75 % |\n|---|---|---|")
        print("\n".join(pair_rows))
        print(f"\nφ_rlp of the default (design) estimate, located as the report does: `new` = "
              f"entropy.peak_location (weighted parabola on ±0.02 around the bin of the largest S − 1.5σ_S), `old` = top_bin_peak "
              f"(parabola on ±0.035 around the largest S); error = located − true maximum ({true_peak:.3f}); "
              f"interval = 95 % percentile over the {a.n_boot} parametric bootstrap replicates\n")
        print("| starts/stratum | locator | \\|error\\| ≤ 0.01 | median error | 2.5–97.5 % of error | "
              "95 % interval covers the true maximum | median interval width |")
        print("|---|---|---|---|---|---|---|")
        print("\n".join(loc_rows))
        if a.abundant:
            print("\nBias of log D^ per bin: mean ln(D^/D) over the replicates where D^ is finite (in brackets: "
                  "the fraction of replicates where it is; design = the unsplit estimate, abundA = split at A hits)\n")
            print("| starts/stratum | phi bin | states D | " + " | ".join(bias_names) + " |")
            print("|---|---|---|" + "---|" * len(bias_names))
            print("\n".join(bias_table))
        if a.peak_json:
            psys.write_calibration(a.peak_json, store.lattice.n, mu, true_peak, true_maximum(phi, hill), loc_entries,
                                   estimator=design_estimator_name(a.abundant_hits))
        if a.figure and fig_vals:
            path = a.figure.replace(".png", f"_mu{mu:g}.png")
            figure(path, phi, truth, hill, cvb, fig_vals, true_peak, true_maximum(phi, hill),
                   f"N = {store.lattice.n}, μ = {mu:g}, {a.figure_starts} starts per stratum, {a.repeats} replicates")
            print(f"(figure: {path})")
        print(f"\n(mu = {mu:g}: {time.process_time() - t0:.0f} CPU s)\n")


if __name__ == "__main__":
    main()
