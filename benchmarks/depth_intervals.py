"""How the intervals shrink with depth (issue 13): the store analysed on the first d draws of every
stratum, for each d of --draws (exact equal-allocation sub-campaigns: rvlp_analysis.depth).

    .venv/bin/python benchmarks/depth_intervals.py RUN_DIR --draws 125 250 500 [--mu MU ...]
        [--bootstrap 200] [--bin-width 0.01] [--seed 0] [--out-md DEPTH.md] [--out-png DEPTH.png]
        [--out-json DEPTH.json]

Per d and mu: the phi_rlp 95 % interval and its width, the bins with a two-sided interval (and the
occupied bins below the crystal without one), phi_rvlp with its interval or the reason it is null.
Writes a markdown table (stdout, and --out-md), a PNG (--out-png) and the rows as JSON (--out-json).
Uses only rvlp_analysis (no simulation imports). Bad flags: one line, exit 2."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from rvlp_analysis.depth import depth_figure, depth_point, depth_table, prefix_store
from rvlp_analysis.errors import AnalysisError
from runtools import machine_line, parse_and_open


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, exit 2 (docs/architecture.md, bad input)
        self.exit(2, f"depth_intervals: error: {message}\n")


def main(argv=None):
    ap = _Parser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--draws", type=_positive_int, nargs="+", required=True)
    ap.add_argument("--mu", type=float, action="append")
    ap.add_argument("--bootstrap", type=_positive_int, default=200)
    ap.add_argument("--bin-width", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out-md")
    ap.add_argument("--out-png")
    ap.add_argument("--out-json")
    try:
        a, store = parse_and_open(ap, argv)
        for path in (a.out_md, a.out_png, a.out_json):
            if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
                raise AnalysisError(f"{path}: its directory does not exist")
        mus = store.mus if a.mu is None else a.mu
        for m in mus:
            if m not in store.results:
                raise AnalysisError(f"store has no results for mu = {m:g}")
        t0 = time.process_time()
        rows = []
        for d in sorted(set(a.draws)):
            sub = prefix_store(store, d)
            for note in sub.warnings[len(store.warnings):]:
                print(f"depth_intervals: warning: {note}", file=sys.stderr)
            for m in mus:
                t1 = time.process_time()
                row = depth_point(sub, m, bin_width=a.bin_width, n_boot=a.bootstrap, seed=a.seed)
                row.update(draws=d, cpu_s=round(time.process_time() - t1, 1))
                rows.append(row)
                print(f"d = {d}, mu = {m:g}: {row['settled']} settled, {row['cpu_s']} CPU s", file=sys.stderr, flush=True)
    except AnalysisError as exc:
        print(f"depth_intervals: error: {exc}", file=sys.stderr)
        return 2
    cmd = "benchmarks/depth_intervals.py " + " ".join(sys.argv[1:] if argv is None else argv)
    head = [f"# Intervals against depth: `{store.campaign_id}`\n",
            f"`{cmd}` — {machine_line()}; {time.process_time() - t0:.0f} s CPU; store {os.path.abspath(store.path)}, "
            f"{a.bootstrap} bootstrap replicates, bins of {a.bin_width}. Each row analyses the first d draws of "
            f"every stratum (an exact equal-allocation campaign of d starts per stratum, capped by the stratum's "
            f"population; rvlp_analysis.depth).\n"]
    lines = head + depth_table(rows) + [""]
    print("\n".join(lines))
    if a.out_md:
        with open(a.out_md, "w") as fh:
            fh.write("\n".join(lines) + "\n")
    if a.out_png:
        depth_figure(a.out_png, rows)
    if a.out_json:
        with open(a.out_json, "w") as fh:
            json.dump({"command": cmd, "campaign_id": store.campaign_id, "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
