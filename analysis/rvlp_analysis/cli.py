"""`rvlp-analyze`: post-hoc analysis of rvlp-hpc campaign stores.

  rvlp-analyze report RUN_DIR                      figures, summary.json, report.md in RUN_DIR/analysis/
  rvlp-analyze tapping --entropy paper --dphi 0.05 [--json]
  rvlp-analyze tapping --entropy RUN_DIR [--mu MU] --dphi 0.05 [--json]
  rvlp-analyze eos --entropy paper|RUN_DIR [--json]
  rvlp-analyze dedup RUN_DIR [--mu MU] [--json]    distinct states per mu
  rvlp-analyze plan RUN_DIR --budget N [--target loose|peak|all] [--mu MU ...] [--out JOB.toml]
                    [--figure PLAN.png]            a job file extending the campaign where it pays
                                                   (N sedimentations; with --mu at those mu only)
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import warnings

import numpy as np

from . import __version__
from .errors import AnalysisError, AnalysisNote, AnalysisWarning


# Sizes refused up front (docs/analysis.md, "Limits"), each with the reason its message gives:
MAX_BOOTSTRAP = (10_000, "more replicates do not sharpen a 95 % interval: the Monte Carlo error of "
                         "its bounds, 2.7 sigma/sqrt(B) for a normal estimate, is 0.7 % of its width")
MAX_TAPS = (10_000, "0.13 ms per tap; a sequence reaches its steady state within ~100 taps")
MAX_POINTS = (1_000_000, "10^8 points took 35 s and 5.6 GB; 10^6 draw any curve smoothly")
BIN_WIDTH = (1e-3, 0.1)    # narrower: 10^3+ bins of single minima; wider: too few bins for a fit


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # "-1e-4", "-inf" are values, not flags (argparse's own pattern knows only "-1", "-.5")
        self._negative_number_matcher = re.compile(
            r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)

    def error(self, message):
        self.exit(2, f"rvlp-analyze: error: {message}\n")


def _number(text, *, minimum=None, maximum=None, positive=False, integer=False, why=""):
    """argparse type: a finite number (an integer if `integer`) in [minimum, maximum]."""
    try:
        v = int(text) if integer else float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {'an integer' if integer else 'a number'}: {text!r}") from None
    if not np.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    if positive and not v > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    if minimum is not None and v < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum:g}, got {text!r}")
    if maximum is not None and v > maximum:
        raise argparse.ArgumentTypeError(f"must be <= {maximum:,}{' (' + why + ')' if why else ''}, got {text!r}")
    return v


def _positive(text):
    return _number(text, positive=True)


def _count(limit):
    maximum, why = limit
    return lambda text: _number(text, minimum=1, maximum=maximum, integer=True, why=why)


def _bin_width(text):
    return _number(text, minimum=BIN_WIDTH[0], maximum=BIN_WIDTH[1],
                   why="wider bins leave too few across the phi range of the packs for a fit")


def _mu(text):
    return _number(text, minimum=0)


def _seed(text):
    return _number(text, minimum=0, integer=True)


def _abundant_hits(text):
    """--abundant-hits: an integer >= 2, or 'none' (no abundance split)."""
    if text.strip().lower() == "none":
        return None
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 2:
        raise argparse.ArgumentTypeError(f"must be an integer >= 2 or 'none', got {text!r}")
    return v


class _Default:
    """--abundant-hits not given: omega.DEFAULT_ABUNDANT_HITS (imported late: numba). Not a string,
    so argparse does not pass it through the type."""

    def __repr__(self):
        return "omega.DEFAULT_ABUNDANT_HITS"


_DEFAULT = _Default()


def _models(args):
    """{"label": model} for tapping: the paper's fit, or a run's measured S (and its fit)."""
    from . import entropy as ent
    from .report import entropy_from_run, measured_entropy
    if args.entropy == "paper":
        for flag, value in (("--mu", args.mu), ("--bin-width", args.bin_width)):
            if value is not None:
                raise AnalysisError(f"{flag} applies to the entropy of a run (--entropy RUN_DIR), "
                                    "not to --entropy paper")
        return "paper", ent.PAPER, ent.PAPER
    if not os.path.isdir(args.entropy):
        raise AnalysisError(f"--entropy must be 'paper' or a run directory, got {args.entropy!r}")
    store, mu, est, fit = entropy_from_run(args.entropy, args.mu,
                                           bin_width=0.01 if args.bin_width is None else args.bin_width)
    used = fit.estimator if fit is not None else "omega"
    return f"{args.entropy} (mu = {mu:g})", measured_entropy(est, store.lattice.n, store.width, used), \
        (fit.model if fit is not None else None)


def cmd_report(args):
    from .omega import DEFAULT_ABUNDANT_HITS
    from .report import run_report
    if args.abundant_hits is _DEFAULT:
        args.abundant_hits = DEFAULT_ABUNDANT_HITS
    s = run_report(args.run_dir, bin_width=args.bin_width, n_boot=args.bootstrap, seed=args.seed,
                   mus=args.mu, force=args.force, phi_convention=args.phi_convention,
                   abundant_hits=args.abundant_hits)
    out = os.path.join(args.run_dir, "analysis")
    if args.json:
        # exactly the summary.json just written, for pipelines (`... --json | jq .phi_peak`)
        with open(os.path.join(out, "summary.json")) as fh:
            sys.stdout.write(fh.read() + "\n")
    else:
        from .entropy import ESTIMATORS
        for m, p, ci, nd, est in zip(s["mu"], s["phi_rlp"], s["phi_rlp_ci"], s["n_distinct"], s["estimator"]):
            what = "phi_rlp (max of S)" if est in (None, "occupancy", "design") else f"peak of the {ESTIMATORS[est]} estimate"
            ps = "no estimate" if p is None else f"{what} = {p:.4f}" + (
                "" if ci is None or None in ci else f" [{ci[0]:.4f}, {ci[1]:.4f}]")
            print(f"mu = {m:g}: {nd} distinct states, {ps}")
        print(f"design estimate: {s['design_estimator']} (abundant_hits = {s['abundant_hits']})")
        print(f"wrote {out}/report.md, summary.json and {len(s['figures'])} figures")
    return 0


def cmd_tapping(args):
    from . import tapping as tap
    label, model, _ = _models(args)
    seq = tap.tap_sequence(model, args.dphi, phi0=args.phi0, n_taps=args.n_taps)
    steady = tap.steady_state(model, args.dphi)
    if args.json:
        print(json.dumps({"entropy": label, "dphi": args.dphi, "steady_phi": steady,
                          "sequence": seq.tolist()}))
    else:
        print(f"entropy: {label}; dphi = {args.dphi:g}; steady state phi = {steady:.6f}")
        print("taps: " + " ".join(f"{x:.4f}" for x in seq))
    return 0


def cmd_eos(args):
    from . import entropy as ent
    label, _, model = _models(args)
    if model is None:
        raise AnalysisError(f"the entropy of {args.entropy} could not be fitted: no equation of state")
    a, b = model.support
    u = np.linspace(-1, 1, args.points + 2)[1:-1]
    phi = a + (b - a) * 0.5 * (1 + np.sin(0.5 * np.pi * u))
    beta = ent.beta_conf(model, phi, args.convention)
    p0 = ent.beta_zero(model)
    if args.json:
        print(json.dumps({"entropy": label, "model": model.params(), "convention": args.convention,
                          "phi": phi.tolist(), "beta_conf": beta.tolist(), "phi_beta_zero": p0}))
    else:
        print(f"entropy: {label}; beta_conf = 0 at phi = {p0:.6f}")
        for x, y in zip(phi[:: max(1, len(phi) // 20)], beta[:: max(1, len(phi) // 20)]):
            print(f"{x:.5f} {y: .5g}")
    return 0


def cmd_dedup(args):
    from .dedup import deduplicate_linkages
    from .store import open_store
    store = open_store(args.run_dir)
    for w in store.warnings:
        warnings.warn(w, AnalysisWarning)
    mus = store.mus if args.mu is None else [args.mu]
    out = {}
    for m in mus:
        if m not in store.results:
            raise AnalysisError(f"store has no results for mu = {m:g}")
        r = store.results[m]
        ok = r.settled
        both = deduplicate_linkages(r.positions[ok], store.width, args.delta)
        res, single = both[args.linkage], both["single"]
        # edge-free search (no edge count): the pairs it tested exactly measure its work
        out[repr(m)] = {"settled": int(ok.sum()), "distinct": res.n_states,
                        "components_single_linkage": single.n_states, "pairs_tested": int(res.n_candidates),
                        "largest_state": int(np.bincount(res.labels).max()) if res.n_states else 0}
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"mu = {k}: {v['settled']} settled minima, {v['distinct']} distinct states "
                  f"({args.linkage}; largest: {v['largest_state']} minima; single-linkage "
                  f"components: {v['components_single_linkage']})")
    return 0


def cmd_plan(args):
    from . import planner
    from .store import open_store
    if args.out is not None:                                  # before any work
        planner.check_output(args.out, args.force)
    if args.figure is not None:
        planner.check_output(args.figure, args.force, "--figure", ".png")
        if args.out is not None and os.path.abspath(args.out) == os.path.abspath(args.figure):
            raise AnalysisError("--out and --figure name the same file")
    store = open_store(args.run_dir)
    for w in store.warnings:
        warnings.warn(w, AnalysisWarning)
    plan = planner.plan_allocation(store, args.budget, target=args.target, mus=args.mu,
                                   bin_width=args.bin_width)
    lines = planner.describe(store, plan)
    header = ["written by rvlp-analyze plan " + " ".join(
        [args.run_dir, "--budget", str(args.budget), "--target", args.target]
        + [f"--mu {m:g}" for m in (args.mu or [])] + ["--bin-width", f"{args.bin_width:g}"]),
        f"extends campaign {store.campaign_id} ({int(store.design.n_starts.sum()):,} starts) by the last "
        "design.extensions entry (new starts per stratum" + ("" if plan.only_mu is None else
                                                            ", sedimented at its mu only") + ")"] + lines
    text = planner.extension_job(store, plan, header)
    if args.figure is not None:
        planner.plan_figure(args.figure, store, plan)
    if args.out is None:
        sys.stdout.write(text)
    else:
        planner.write_text_atomic(args.out, text)
        print("\n".join(lines))
        print(f"wrote {args.out}: run it with `rvlp run {args.out}` from where the campaign was started")
    return 0


def _budget(text):
    from .planner import MAX_BUDGET
    return _number(text, minimum=1, maximum=MAX_BUDGET, integer=True,
                   why="sedimentations per plan: the campaign's maximum number of starts")


def build_parser():
    p = _Parser(prog="rvlp-analyze", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"rvlp-analysis {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("report", help="analyse a run directory into RUN_DIR/analysis/")
    r.add_argument("run_dir", metavar="RUN_DIR")
    r.add_argument("--bin-width", type=_bin_width, default=0.01, help="phi bin width (default 0.01)")
    r.add_argument("--bootstrap", type=_count(MAX_BOOTSTRAP), default=200, help="bootstrap replicates (default 200)")
    r.add_argument("--seed", type=_seed, default=0)
    r.add_argument("--mu", type=_mu, action="append", help="analyse only this mu (repeatable)")
    r.add_argument("--force", action="store_true", help="overwrite an analysis of another campaign")
    r.add_argument("--json", action="store_true", help="print summary.json to stdout (instead of the table)")
    r.add_argument("--phi-convention", choices=["h2y", "band", "surface"], default="h2y",
                   help="volume fraction of a pack: h = 2<y> (default), a band from the floor to the "
                        "surface's lowest point, or the mean free-surface height (docs/analysis.md)")
    r.add_argument("--abundant-hits", type=_abundant_hits, default=_DEFAULT, metavar="A|none",
                   help="abundance split of the default design estimate: states hit >= A times in a bin are "
                        "counted, the rest estimated (default: omega.DEFAULT_ABUNDANT_HITS; 'none' = the "
                        "unsplit equal-basin estimate of issue 11; docs/analysis.md)")
    r.set_defaults(func=cmd_report)

    for name, func, helptext in (("tapping", cmd_tapping, "tap sequence and steady state (Eq. 2)"),
                                 ("eos", cmd_eos, "equation of state beta_conf(phi)")):
        t = sub.add_parser(name, help=helptext)
        t.add_argument("--entropy", default="paper",
                       help="'paper' (the supplement's fit) or a RUN_DIR (its measured S)")
        t.add_argument("--mu", type=_mu, default=None, help="mu of the run's entropy (default: largest)")
        t.add_argument("--bin-width", type=_bin_width, default=None, help="phi bin width of the run's "
                       "entropy (default 0.01)")
        t.add_argument("--json", action="store_true")
        if name == "tapping":
            t.add_argument("--dphi", type=_positive, required=True, help="tap intensity delta phi")
            t.add_argument("--n-taps", type=_count(MAX_TAPS), default=60)
            t.add_argument("--phi0", type=_positive, default=None, help="initial phi (default phi_rvlp)")
        else:
            t.add_argument("--points", type=_count(MAX_POINTS), default=200)
            t.add_argument("--convention", choices=["paper", "derived"], default="paper",
                           help="dphi/dE: the supplement's -16 phi^2/(N^2 pi) or the derived -32 (see docs)")
        t.set_defaults(func=func)

    d = sub.add_parser("dedup", help="count distinct states (delta = D/5) per mu")
    d.add_argument("run_dir", metavar="RUN_DIR")
    d.add_argument("--mu", type=_mu, default=None)
    d.add_argument("--delta", type=_positive, default=0.2)
    d.add_argument("--linkage", choices=["greedy", "single"], default="greedy",
                   help="distinct states: greedy representatives (default) or connected components")
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=cmd_dedup)

    pl = sub.add_parser("plan", help="a job file that extends the campaign with new starts where they buy most")
    pl.add_argument("run_dir", metavar="RUN_DIR")
    pl.add_argument("--budget", type=_budget, required=True, help="number of new sedimentations (new starts "
                    "x the mu they are sedimented at: every mu of the job, or --mu)")
    pl.add_argument("--target", choices=["loose", "peak", "all"], default="loose",
                    help="bins looser than the maximum of S (default), those around it, or every bin")
    pl.add_argument("--mu", type=_mu, nargs="+", action="extend",
                    help="plan for these mu's bins and sediment the new starts only at them (--mu 1 2, "
                         "or repeated; default: every mu of the job)")
    pl.add_argument("--bin-width", type=_bin_width, default=0.01, help="phi bin width (default 0.01)")
    pl.add_argument("--out", metavar="JOB.toml", default=None, help="write the job file here (default: stdout)")
    pl.add_argument("--figure", metavar="PLAN.png", default=None,
                    help="draw the plan: relative errors per target bin now and after, starts per stratum")
    pl.add_argument("--force", action="store_true", help="replace an existing --out / --figure file")
    pl.set_defaults(func=cmd_plan)
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None):
    kind = "note" if issubclass(category, AnalysisNote) else "warning"
    print(f"rvlp-analyze: {kind}: {message}", file=sys.stderr)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    old = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", AnalysisWarning)
            warnings.showwarning = _show_warning
            return int(args.func(args) or 0)
    except AnalysisError as exc:
        print(f"rvlp-analyze: error: {' '.join(str(exc).split())}", file=sys.stderr)   # one line, also for HDF5's texts
        return 2
    except KeyboardInterrupt:
        print("rvlp-analyze: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = old


if __name__ == "__main__":
    sys.exit(main())
