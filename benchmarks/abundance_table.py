"""Side-by-side table of the abundance split against the unsplit default, from the markdown that
`benchmarks/census_validation.py ... --abundant 3 5 10 20` prints (one file per census).

    .venv/bin/python benchmarks/abundance_table.py docs/reproduction/abundance/census_n6.md ...

Per census and mu, per allocation (one row; each cell: unsplit / A = 3 / 5 / ...): the fraction of replicates whose located maximum of S (the
report's locator, `new`) is within 0.01 of the true maximum; the per-bin coverage of the 95 %
intervals with the (1 + CV^2) band (design_cv / abundA_cv) and without it (design / abundA); the
median est/truth of the uncorrected estimates (the bias of log D^, as a factor). Prints markdown.
"""
from __future__ import annotations

import argparse
import os
import re


def cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def parse(path):
    """{mu: {"est": {(m, name): row}, "loc": {(m, name): row}, "truth": str}} of one output file."""
    out, mu = {}, None
    with open(path) as fh:
        for line in fh:
            h = re.match(r"## mu = ([0-9.]+):.*max of S at phi = ([0-9.]+)", line)
            if h:
                mu = h.group(1)
                out[mu] = {"est": {}, "loc": {}, "truth": h.group(2)}
                continue
            if mu is None or not line.startswith("| ") or not re.match(r"\| \d+ \| [a-z]", line):
                continue
            c = cells(line)
            key = (int(c[0]), c[1])
            if len(c) == 8:
                out[mu]["est"][key] = c
            elif len(c) == 7:
                out[mu]["loc"][key] = c
    return out


def table_rows(name, mu, data, thresholds):
    """One markdown row per allocation; every cell lists unsplit / A = thresholds..."""
    est, loc = data["est"], data["loc"]
    split = [f"abund{a}" for a in thresholds]
    keys = ["design"] + split
    pct = lambda c: c.replace(" %", "")
    lines = []
    for m in sorted({m for m, _ in loc}):
        near = " / ".join(pct(loc.get((m, "new" if k == "design" else k), ["", "", "—"])[2]) for k in keys)
        band = " / ".join(pct(est.get((m, f"{k}_cv"), ["—"] * 8)[7]) for k in keys)
        stat = " / ".join(pct(est.get((m, k), ["—"] * 8)[7]) for k in keys)
        bias = " / ".join(est.get((m, k), ["—"] * 8)[3] for k in keys)
        lines.append(f"| {name} | {mu} | {data['truth']} | {m} | {near} | {band} | {stat} | {bias} |")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outputs", nargs="+", help="census_validation.py outputs (markdown)")
    ap.add_argument("--abundant", type=int, nargs="+", default=[3, 5, 10, 20])
    a = ap.parse_args(argv)
    cols = " / ".join(["unsplit"] + [f"A = {x}" for x in a.abundant])
    print(f"| census | μ | true max | starts/stratum | max of S within 0.01, % ({cols}) | 95 % intervals "
          f"with the CV band cover D, % | statistical intervals cover D, % | median est/D (uncorrected) |")
    print("|---|---|---|---|---|---|---|---|")
    for path in a.outputs:
        name = os.path.splitext(os.path.basename(path))[0]
        for mu, data in parse(path).items():
            print("\n".join(table_rows(name, mu, data, a.abundant)))


if __name__ == "__main__":
    main()
