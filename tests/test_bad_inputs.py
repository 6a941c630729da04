"""Fuzz suite: a catalogue of bad inputs replayed against every CLI (issue 16, "Clean refusals").

Every case must end with exit status 2 and exactly one stderr line that names the problem (the
flag, job-file key, value or file), without a traceback, within seconds, with every file of the
working directory byte-identical afterwards and no new file (lock files aside). The catalogue is
built systematically: every flag x {negative, zero, nan, inf, huge, wrong type, missing value},
every path x {missing, directory, under a file, unwritable, existing output, wrong extension},
HDF5 inputs that are foreign, truncated, random bytes, empty or a directory, and every job-file
key x bad values. The console entry points run in-process (the whole catalogue takes well under a
minute); the few cases that need a launcher or a full disk run as subprocesses (bottom).

To add cases: append `Case(...)` to CASES (ids must be unique); files a case needs go into
`_build_world` (or, for job files, `job(...)`, which writes them).
"""
from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pytest

from rvlp_analysis import cli as analyze_cli
from rvlp_analysis import synthetic
from rvlp_hpc import cli as rvlp_cli

# Files a refused command may leave: locks held while it looked (their content names no result).
LOCK_FILES = {"rvlp.lock", "analysis.lock"}
SECONDS = 10.0       # "within seconds": generous for a loaded CI machine


@dataclass(frozen=True)
class Case:
    id: str
    tool: str                        # "rvlp" or "rvlp-analyze"
    argv: tuple
    hints: tuple                     # the message must name one of these (whole words, any case)
    files: tuple = field(default=())  # (relative path, text) written into the world before any case


CASES: list[Case] = []


def case(id, tool, argv, hints, files=()):
    CASES.append(Case(id, tool, tuple(argv), tuple(h for h in hints if h), tuple(files)))


def with_flag(argv, flag, value):
    """`argv` with `flag` set to `value` (replaced if present); value None: the flag without its value."""
    argv = list(argv)
    if flag in argv:
        i = argv.index(flag)
        del argv[i:i + 2]
    return argv + ([flag] if value is None else [flag, value])


def without(argv, *flags):
    argv = list(argv)
    for flag in flags:
        i = argv.index(flag)
        del argv[i:i + (1 if flag.startswith("--no-") else 2)]
    return argv


def flag_cases(prefix, tool, base, flag, values, missing_value=True):
    name = flag.lstrip("-")
    for v in values:
        case(f"{prefix}{flag}={v!s}", tool, with_flag(base, flag, v), [flag, name, name.replace("-", "_")])
    if missing_value:
        case(f"{prefix}{flag}=<missing>", tool, with_flag(base, flag, None), [flag])


# -- value classes -----------------------------------------------------------------------------
NOT_A_NUMBER = ["abc", "", "1,5"]
POSITIVE = ["0", "-1", "-1e-4", "nan", "inf", "-inf"] + NOT_A_NUMBER
NONNEGATIVE = ["-1", "-1e-4", "nan", "inf", "-inf"] + NOT_A_NUMBER
COUNT = ["0", "-1", "1.5", "1e3", "nan"] + NOT_A_NUMBER
SEED = ["-1", "1.5", str(2**64 + 1)] + NOT_A_NUMBER
BAD_H5 = ["missing.h5", "adir", "foreign.h5", "trunc.h5", "random.h5", "empty.h5", "afile/x.h5"]
BAD_OUT_H5 = ["nodir/x.h5", "afile/x.h5", "adir", "existing.h5"]
BAD_OUT_PNG = ["nodir/x.png", "afile/x.png", "adir", "existing.png", "x.txt", "noext", "x.h5"]
BAD_RUN_DIRS = ["missing_run", "afile", "emptydir", "bad_runs/foreign", "bad_runs/trunc", "bad_runs/random",
                "bad_runs/empty", "bad_runs/dir"]


def path_hints(p):
    return [p, os.path.basename(p), os.path.dirname(p)]


# -- rvlp lattice ------------------------------------------------------------------------------
MODEL_FLAGS = {"--n": POSITIVE[:2] + COUNT + ["101", "1000000000"],
               "--resolution": ["1", "0", "-1", "100"] + NOT_A_NUMBER,
               "--tau": ["-1", "1", "1.5", "nan", "inf"] + NOT_A_NUMBER,
               "--width": ["1", "0", "-1", "100"] + NOT_A_NUMBER,
               "--floor-rows": ["0", "-1"] + NOT_A_NUMBER,
               "--engine": ["bogus"]}
COUNT_BASE = ["lattice", "count", "--n", "6"]
for flag, values in MODEL_FLAGS.items():
    flag_cases("lattice-count", "rvlp", COUNT_BASE, flag, sorted(set(values)))

SAMPLE_BASE = ["lattice", "sample", "--n", "6", "--count", "5", "--out", "new.h5"]
flag_cases("lattice-sample", "rvlp", SAMPLE_BASE, "--count", ["0", "-1", "1000000000", "abc"])
case("lattice-sample--count-above-the-limit", "rvlp", ["lattice", "sample", "--n", "20", "--count", "2000000", "--out", "new.h5"],
     ["--count"])   # below the 944,783,200 configurations of N = 20, above the memory limit
flag_cases("lattice-sample", "rvlp", SAMPLE_BASE, "--seed", SEED)
for flag, values in (("--phi-min", ["2", "nan", "inf", "abc"]), ("--phi-max", ["-1", "0", "nan", "-inf", "abc"])):
    for v in values:   # an empty window is named by its bounds: "no stable configuration has phi in [2.0, None]"
        case(f"lattice-sample{flag}={v}", "rvlp", with_flag(SAMPLE_BASE, flag, v), [flag, "phi in"])
for p in BAD_OUT_H5:
    case(f"lattice-sample--out={p}", "rvlp", with_flag(SAMPLE_BASE, "--out", p), ["--out"] + path_hints(p))
case("lattice-sample-no-out", "rvlp", without(SAMPLE_BASE, "--out"), ["--out"])

SHOW_BASE = ["lattice", "show", "--n", "6", "--seed", "1", "--out", "new.png"]
for p in BAD_OUT_PNG:
    case(f"lattice-show--out={p}", "rvlp", with_flag(SHOW_BASE, "--out", p), ["--out"] + path_hints(p))
flag_cases("lattice-show", "rvlp", SHOW_BASE, "--seed", SEED)
flag_cases("lattice-show", "rvlp", without(SHOW_BASE, "--seed"), "--rank", ["abc", "-1", "1.5", "1e9", str(10**30)])
flag_cases("lattice-show", "rvlp", SHOW_BASE, "--disk", ["-1", "6", "abc"])
case("lattice-show-seed-and-rank", "rvlp", SHOW_BASE + ["--rank", "3"], ["--rank", "--seed"])
IN_BASE = ["lattice", "show", "--in", "starts.h5", "--out", "new.png"]
for p in BAD_H5 + ["pack.h5", "min.h5"]:
    case(f"lattice-show--in={p}", "rvlp", with_flag(IN_BASE, "--in", p), ["--in"] + path_hints(p))
for flag, v in (("--n", "6"), ("--width", "4"), ("--resolution", "5"), ("--tau", "0.5"), ("--floor-rows", "2")):
    case(f"lattice-show--in-ignores{flag}", "rvlp", IN_BASE + [flag, v], [flag])   # issue: --in starts.h5 --n 6
flag_cases("lattice-show--in", "rvlp", IN_BASE, "--start", ["-1", "12", "100000", "abc"])

PLOT_BASE = ["lattice", "plot", "--n", "6", "--out-omega", "o_new.png", "--out-totals", "t_new.png"]
flag_cases("lattice-plot", "rvlp", PLOT_BASE, "--n-max", ["0", "-1", "101", "100000", "abc", "1.5"])
for flag in ("--out-omega", "--out-totals"):
    for p in BAD_OUT_PNG:
        case(f"lattice-plot{flag}={p}", "rvlp", with_flag(PLOT_BASE, flag, p), [flag] + path_hints(p))
case("lattice-plot-same-file", "rvlp", with_flag(PLOT_BASE, "--out-totals", "o_new.png"), ["--out-totals", "same file"])
case("lattice-plot-same-file-2", "rvlp", with_flag(PLOT_BASE, "--out-totals", "./o_new.png"), ["--out-totals", "same file"])
for a in (["lattice", "bogus"], ["bogus"], ["lattice", "count", "--bogus"], ["lattice", "count", "extra"]):
    case("argv-" + "-".join(a), "rvlp", a, ["bogus", "extra", "invalid choice", "unrecognized"])

# -- rvlp dem ----------------------------------------------------------------------------------
SETTLE_BASE = ["dem", "settle", "--in", "starts.h5", "--out", "new.h5", "--kn", "2e4", "--gamma-n", "30",
               "--dt", "2e-4"]
for p in BAD_H5 + ["pack.h5"]:
    case(f"dem-settle--in={p}", "rvlp", with_flag(SETTLE_BASE, "--in", p), ["--in", "starts"] + path_hints(p))
for p in BAD_OUT_H5:
    case(f"dem-settle--out={p}", "rvlp", with_flag(SETTLE_BASE, "--out", p), ["--out"] + path_hints(p))
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--index", ["-1", "12", "5:2", "1,abc", "abc", ""])
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--mu", NONNEGATIVE)
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--kn", POSITIVE + ["1e30"])
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--kt-over-kn", ["-1", "nan", "inf", "abc"])
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--gamma-n", NONNEGATIVE)
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--gamma-t", NONNEGATIVE)
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--law", ["bogus", ""])
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--dt", POSITIVE + ["1", "0.01"])   # issue: --dt 1, --dt -1e-4
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--max-steps", COUNT)
flag_cases("dem-settle", "rvlp", SETTLE_BASE, "--width", ["1", "0", "-1", "nan", "inf", "abc"])
DSHOW_BASE = ["dem", "show", "min.h5", "--out", "new.png"]
for p in BAD_H5 + ["starts.h5", "pack.h5"]:
    case(f"dem-show-file={p}", "rvlp", ["dem", "show", p, "--out", "new.png"], path_hints(p))
for p in BAD_OUT_PNG:
    case(f"dem-show--out={p}", "rvlp", with_flag(DSHOW_BASE, "--out", p), ["--out"] + path_hints(p))
case("dem-show-default-png-exists", "rvlp", ["dem", "show", "min.h5"], ["min-0.png"])
flag_cases("dem-show", "rvlp", DSHOW_BASE, "--row", ["-1", "1", "abc"])

# -- rvlp grow ---------------------------------------------------------------------------------
GROW_BASE = ["grow", "--n", "300", "--width", "10", "--out", "new.h5", "--no-plot"]
flag_cases("grow", "rvlp", GROW_BASE, "--n", ["0", "-1", "1.5", "1e9", "1000000000", "abc", ""])
flag_cases("grow", "rvlp", GROW_BASE, "--width", ["1", "0", "-1", "nan", "inf", "1e9", "abc"])
flag_cases("grow", "rvlp", GROW_BASE, "--seed", SEED)
flag_cases("grow", "rvlp", GROW_BASE, "--p-bridge", ["-0.1", "1.5", "nan", "abc"])
flag_cases("grow", "rvlp", GROW_BASE, "--mu-max", ["-1", "nan", "abc"])
flag_cases("grow", "rvlp", GROW_BASE, "--max-tries", ["0", "-1", "abc"])
flag_cases("grow", "rvlp", GROW_BASE, "--admissible-mu", ["0", "-1", "nan", "abc"])
flag_cases("grow", "rvlp", GROW_BASE, "--n-min", ["-1", "nan", "inf", "abc"])
flag_cases("grow", "rvlp", GROW_BASE, "--bridge-rule", ["bogus"])
for p in BAD_OUT_H5:
    case(f"grow--out={p}", "rvlp", with_flag(GROW_BASE, "--out", p), ["--out"] + path_hints(p))
for p in BAD_OUT_PNG[:-1] + ["new.h5"]:   # issue: grow --plot used to fail *after* writing the pack
    case(f"grow--plot={p}", "rvlp", with_flag(without(GROW_BASE, "--no-plot"), "--plot", p),
         ["--plot"] + path_hints(p))
case("grow-default-png-exists", "rvlp", ["grow", "--n", "300", "--width", "10", "--out", "newpack.h5"],
     ["newpack.png"])
case("grow-mu-without-relax", "rvlp", GROW_BASE + ["--mu", "2"], ["--mu"])
case("grow-no-n", "rvlp", without(GROW_BASE, "--n"), ["--n"])
case("grow-no-out", "rvlp", without(GROW_BASE, "--out"), ["--out"])
RELAX_BASE = ["grow", "--relax", "pack.h5", "--mu", "2", "--no-plot"]
for p in BAD_H5 + ["starts.h5", "min.h5"]:
    case(f"grow--relax={p}", "rvlp", with_flag(RELAX_BASE, "--relax", p), ["--relax", "pack"] + path_hints(p))
flag_cases("grow--relax", "rvlp", RELAX_BASE, "--mu", ["0"] + NONNEGATIVE)
flag_cases("grow--relax", "rvlp", RELAX_BASE, "--gamma-t", ["-1", "nan", "abc"])
flag_cases("grow--relax", "rvlp", RELAX_BASE, "--max-steps", ["0", "-1", "abc"])
for p in ("nodir/p.png", "p.txt", "existing.png", "pack.h5"):
    case(f"grow--relax--plot={p}", "rvlp", with_flag(without(RELAX_BASE, "--no-plot"), "--plot", p),
         ["--plot", "--relax"] + path_hints(p))
case("grow--relax-with-n", "rvlp", RELAX_BASE + ["--n", "5"], ["--n"])
case("grow--relax-no-mu", "rvlp", without(RELAX_BASE, "--mu"), ["--mu"])

# -- rvlp run: job files -----------------------------------------------------------------------
JOB = {"run": {"directory": "newrun", "prefix_depth": 2, "batch_size": 2},
       "lattice": {"n": 6, "resolution": 3, "width": 3},
       "design": {"seed": 7, "strata": 3, "starts_per_stratum": 3},
       "dem": {"mu": [0.2, 1.0], "kn": 2e4, "gamma_n": 30.0, "dt": 2e-4}}


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return '"' + v + '"'
    return str(v)


def job_text(changes=None, raw_extra=""):
    out = []
    for table, keys in JOB.items():
        out.append(f"[{table}]")
        for k, v in {**keys, **(changes or {}).get(table, {})}.items():
            if v is not DROP:
                out.append(f"{k} = {toml_value(v)}")
    return "\n".join(out) + "\n" + raw_extra


DROP = object()


def job(id, text, hints):
    name = f"jobs/{re.sub(r'[^A-Za-z0-9_.=-]', '_', id)}.toml"
    case(f"run-{id}", "rvlp", ["run", name], hints, files=[(name, text)])


NAN, INF = float("nan"), float("inf")
JOB_BAD = {
    "run.backend": ["bogus", 1],
    "run.checkpoint_interval": [0, -1, "x", NAN, INF, True],
    "run.progress_interval": [0, -1.0, "x", NAN],
    "run.batch_size": [0, -1, 1.5, "x", True],
    "run.dispatcher_share": [-0.01, 0.5, 2, NAN, INF, "x", True],
    "run.prefix_depth": [-1, 1.5, 100, "x"],                  # issue: prefix_depth = 100
    "run.directory": ["", 1, "afile", "afile/sub", "loop1", "loop1/sub", "dangling", "dangling/sub",
                      "run", "/proc/rvlp-run"],                # issue: symlink loop, under one, dangling
    "lattice.n": [0, -1, 200, 1000000000, 1.5, "x", True],     # issue: lattice.n = 200
    "lattice.resolution": [1, 0, 100, "x"],
    "lattice.tau": [-0.1, 1.0, NAN, "x"],
    "lattice.width": [1, 0, 100, "x"],
    "lattice.floor_rows": [0, -1, "x"],
    "design.seed": [-1, 2**64 + 1, 1.5, "x", True],            # issue: design.seed = 2**64 + 1
    "design.strata": [0, -1, 1.5, "x"],
    "design.starts_per_stratum": [0, -1, "x", [], [1, 2], [1, 0, 1], [1, "x", 1], [1.5, 1, 1]],
    "design.extensions": [3, "x", [1, 2, 3], [[1, -1, 0]], [[1, 2]], [[]]],
    "dem.mu": [[], [-1.0], [NAN], [INF], "x", 0.2, [0.2, 0.2], ["x"]],
    "dem.kn": [0, -1, NAN, INF, "x", 1e30],
    "dem.kt_over_kn": [-1, NAN, "x"],
    "dem.gamma_n": [-1, NAN, INF, "x"],
    "dem.gamma_t": [-1, NAN, "x"],
    "dem.law": ["bogus", 1],
    "dem.dt": [0, -1e-4, 1.0, NAN, INF, "x"],
    "dem.max_steps": [0, -1, 1.5, "x"],
    "dem.max_overlap": [0, 0.5, -1, NAN],
    "dem.rest_ke": [0, -1, NAN],
}
for key, values in JOB_BAD.items():
    table, name = key.split(".")
    for v in values:
        hints = [key, name]
        if key == "run.directory" and isinstance(v, str) and v:
            hints += path_hints(v)
        job(f"{key}={toml_value(v)}", job_text({table: {name: v}}), hints)
job("missing-run.directory", job_text({"run": {"directory": DROP}}), ["run.directory"])
job("missing-dem.mu", job_text({"dem": {"mu": DROP}}), ["dem.mu"])
job("unknown-key", job_text({"dem": {"bogus": 1}}), ["dem.bogus"])
job("unknown-table", job_text(raw_extra="[bogus]\nx = 1\n"), ["bogus"])
job("table-not-a-table", "run = 1\n" + job_text()[job_text().index("[lattice]"):], ["run"])
job("invalid-toml", job_text(raw_extra="this is = = not toml\n"), ["TOML"])
job("empty-file", "", ["run.directory"])
job("width-times-k", job_text({"lattice": {"width": 13, "resolution": 5}}), ["width", "resolution", "columns"])
N20 = {"n": 20, "resolution": 5, "width": 4}    # 944,783,200 configurations: more starts than allowed
for design in ({"starts_per_stratum": 1_000_000_000}, {"strata": 1_000_000_000},   # issue: 10^9 starts
               {"strata": 2000, "starts_per_stratum": 1000}):
    job("design." + ",".join(f"{k}={v}" for k, v in design.items()) + "-N=20",
        job_text({"design": design, "lattice": N20}), ["design.strata", "starts_per_stratum"])
case("run-census-of-N=6-is-not-too-many-starts", "rvlp", ["run", "jobs/census.toml"], ["afile"],
     files=[("jobs/census.toml", job_text({"design": {"starts_per_stratum": 1_000_000_000},
                                           "run": {"directory": "afile"}}))])   # refused for its directory only
case("run-job-missing", "rvlp", ["run", "jobs/missing.toml"], ["missing.toml"])
case("run-job-directory", "rvlp", ["run", "adir"], ["adir"])
case("run-job-random-bytes", "rvlp", ["run", "random.h5"], ["random.h5"])
case("run-no-job", "rvlp", ["run"], ["job"])

# -- rvlp status (the lead's data-integrity checks append their damaged stores here) ------------
for p in ("missing_run", "afile", "emptydir", "run"):
    case(f"status-{p}", "rvlp", ["status", p], path_hints(p))

# -- rvlp-analyze ------------------------------------------------------------------------------
REPORT_BASE = ["report", "run", "--bootstrap", "5"]
for p in BAD_RUN_DIRS:
    case(f"report-{p}", "rvlp-analyze", ["report", p, "--bootstrap", "5"], path_hints(p) + ["store.h5"])
case("report-analysis-is-a-file", "rvlp-analyze", ["report", "afile_run", "--bootstrap", "5"], ["analysis"])
flag_cases("report", "rvlp-analyze", REPORT_BASE, "--bin-width", ["1e-9", "10"] + POSITIVE)
flag_cases("report", "rvlp-analyze", REPORT_BASE, "--bootstrap", COUNT + ["1000000000"])
flag_cases("report", "rvlp-analyze", REPORT_BASE, "--seed", SEED[:2] + NOT_A_NUMBER)   # issue: --seed -1
flag_cases("report", "rvlp-analyze", REPORT_BASE, "--mu", ["7"] + NONNEGATIVE)
TAP_BASE = ["tapping", "--dphi", "0.05"]
flag_cases("tapping", "rvlp-analyze", TAP_BASE, "--dphi", POSITIVE)
flag_cases("tapping", "rvlp-analyze", TAP_BASE, "--n-taps", COUNT + ["1000000000"])
flag_cases("tapping", "rvlp-analyze", TAP_BASE, "--phi0", POSITIVE)
flag_cases("tapping", "rvlp-analyze", TAP_BASE, "--mu", ["0.5"] + NONNEGATIVE)   # issue: --mu nan, --mu -1
flag_cases("tapping", "rvlp-analyze", TAP_BASE, "--bin-width", ["0.01", "1e-9"] + POSITIVE)
flag_cases("tapping-run", "rvlp-analyze", TAP_BASE + ["--entropy", "run"], "--bin-width", ["1e-9"])
flag_cases("tapping-run", "rvlp-analyze", TAP_BASE + ["--entropy", "run"], "--mu", ["7", "-1", "nan"])
for p in BAD_RUN_DIRS:
    case(f"tapping--entropy={p}", "rvlp-analyze", TAP_BASE + ["--entropy", p], ["--entropy", "store.h5"] + path_hints(p))
case("tapping-no-dphi", "rvlp-analyze", ["tapping"], ["--dphi"])
EOS_BASE = ["eos"]
flag_cases("eos", "rvlp-analyze", EOS_BASE, "--points", COUNT + ["1000000000"])
flag_cases("eos", "rvlp-analyze", EOS_BASE, "--convention", ["bogus"])
flag_cases("eos", "rvlp-analyze", EOS_BASE, "--mu", ["0.5", "nan", "-1"])
for p in BAD_RUN_DIRS[:4]:
    case(f"eos--entropy={p}", "rvlp-analyze", ["eos", "--entropy", p], ["--entropy", "store.h5"] + path_hints(p))
DEDUP_BASE = ["dedup", "run"]
for p in BAD_RUN_DIRS:
    case(f"dedup-{p}", "rvlp-analyze", ["dedup", p], path_hints(p) + ["store.h5"])
flag_cases("dedup", "rvlp-analyze", DEDUP_BASE, "--mu", ["7"] + NONNEGATIVE)
flag_cases("dedup", "rvlp-analyze", DEDUP_BASE, "--delta", POSITIVE)
flag_cases("dedup", "rvlp-analyze", DEDUP_BASE, "--linkage", ["bogus"])
PLAN_BASE = ["plan", "run", "--budget", "5"]
for p in BAD_RUN_DIRS:
    case(f"plan-{p}", "rvlp-analyze", ["plan", p, "--budget", "5"], path_hints(p) + ["store.h5"])
case("plan-store-without-a-job", "rvlp-analyze", PLAN_BASE, ["job_toml"])
case("plan-no-budget", "rvlp-analyze", ["plan", "run"], ["--budget"])
flag_cases("plan", "rvlp-analyze", PLAN_BASE, "--budget", COUNT + ["1000000000"])
flag_cases("plan", "rvlp-analyze", PLAN_BASE, "--target", ["bogus", "PEAK"])
flag_cases("plan", "rvlp-analyze", PLAN_BASE, "--mu", ["7"] + NONNEGATIVE)
flag_cases("plan", "rvlp-analyze", PLAN_BASE, "--bin-width", ["1e-9"] + POSITIVE)
for out in ("nodir/x.toml", "afile/x.toml", "adir", "x.txt", "existing.toml"):
    case(f"plan--out={out}", "rvlp-analyze", PLAN_BASE + ["--out", out], ["--out"], files=[("existing.toml", "x = 1\n")])
for out in BAD_OUT_PNG:
    case(f"plan--figure={out}", "rvlp-analyze", PLAN_BASE + ["--figure", out], ["--figure"])
case("plan--out-is--figure", "rvlp-analyze", PLAN_BASE + ["--out", "same.png", "--figure", "same.png"], ["--out"])
for a in (["bogus"], ["report"], ["report", "run", "--bogus"]):
    case("analyze-argv-" + "-".join(a), "rvlp-analyze", a, ["bogus", "RUN_DIR", "invalid choice", "unrecognized"])


# -- the world every case runs in ----------------------------------------------------------------
def _build_world(d: Path) -> None:
    def rvlp(*argv):
        assert rvlp_cli.main(list(argv)) == 0, argv
    cwd = os.getcwd()
    os.chdir(d)
    try:
        rvlp("lattice", "sample", "--n", "6", "--count", "12", "--seed", "1", "--out", "starts.h5")
        rvlp("dem", "settle", "--in", "starts.h5", "--index", "0", "--out", "min.h5", "--kn", "2e4",
             "--gamma-n", "30", "--dt", "2e-4")
        rvlp("grow", "--n", "300", "--width", "10", "--out", "pack.h5", "--no-plot")
    finally:
        os.chdir(cwd)
    synthetic.synthetic_campaign(str(d / "run" / "store.h5"), mus=(0.5, 2.0), seed=3)
    with h5py.File(d / "foreign.h5", "w") as f:
        f.create_group("something_else").attrs["x"] = 1
    raw = (d / "starts.h5").read_bytes()
    (d / "trunc.h5").write_bytes(raw[: len(raw) // 2])
    (d / "random.h5").write_bytes(np.random.default_rng(0).bytes(4096))
    (d / "empty.h5").write_bytes(b"")
    (d / "existing.h5").write_bytes(b"an existing file that must survive\n")
    for png in ("existing.png", "min-0.png", "newpack.png"):
        (d / png).write_bytes(b"\x89PNG an existing picture\n")
    (d / "afile").write_text("a regular file\n")
    for sub in ("adir", "emptydir", "jobs"):
        (d / sub).mkdir()
    os.symlink("loop2", d / "loop1")
    os.symlink("loop1", d / "loop2")
    os.symlink("nowhere", d / "dangling")
    bad = d / "bad_runs"
    for name in ("foreign", "trunc", "random", "empty", "dir"):
        (bad / name).mkdir(parents=True)
    shutil.copy(d / "foreign.h5", bad / "foreign" / "store.h5")
    store = (d / "run" / "store.h5").read_bytes()
    (bad / "trunc" / "store.h5").write_bytes(store[: len(store) // 3])
    shutil.copy(d / "random.h5", bad / "random" / "store.h5")
    (bad / "empty" / "store.h5").write_bytes(b"")
    (bad / "dir" / "store.h5").mkdir()
    (d / "afile_run").mkdir()
    os.symlink("../run/store.h5", d / "afile_run" / "store.h5")
    (d / "afile_run" / "analysis").write_text("not a directory\n")
    for c in CASES:
        for rel, text in c.files:
            (d / rel).parent.mkdir(parents=True, exist_ok=True)
            (d / rel).write_text(text)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    d = tmp_path_factory.mktemp("world")
    _build_world(d)
    return d


def snapshot(d: Path) -> dict:
    out = {}
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            p = Path(root) / name
            rel = str(p.relative_to(d))
            if os.path.islink(p):
                out[rel] = "-> " + os.readlink(p)
            elif p.is_dir():
                out[rel] = "dir"
            elif name not in LOCK_FILES:
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def invoke(c: Case, capsys):
    main = rvlp_cli.main if c.tool == "rvlp" else analyze_cli.main
    try:
        code = main(list(c.argv))
    except SystemExit as exc:       # argparse
        code = exc.code
    return code, capsys.readouterr().err


def names_problem(line: str, hints) -> bool:
    return any(re.search(rf"(?<![\w-]){re.escape(h)}(?![\w])", line, re.IGNORECASE) for h in hints)


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_refused_cleanly(c, world, capsys, monkeypatch):
    monkeypatch.chdir(world)
    monkeypatch.setitem(sys.modules, "mpi4py", None)   # a job that got past validation must not start MPI here
    before = snapshot(world)
    t0 = time.perf_counter()
    code, err = invoke(c, capsys)
    seconds = time.perf_counter() - t0
    lines = err.splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert names_problem(lines[0], c.hints), f"{lines[0]!r} names none of {c.hints}"
    after = snapshot(world)
    assert after == before, {k: (before.get(k), after.get(k)) for k in set(before) | set(after)
                             if before.get(k) != after.get(k)}
    assert seconds < SECONDS


def test_catalogue_is_large_and_unique():
    ids = [c.id for c in CASES]
    assert len(set(ids)) == len(ids), [i for i in ids if ids.count(i) > 1]
    assert len(CASES) >= 300
    print(f"\n{len(CASES)} bad-input cases")


# -- the cases that need more than one in-process call ----------------------------------------------
def test_refused_png_overwrites_are_allowed_when_asked(world, tmp_path, capsys, monkeypatch):
    """The README's promise both ways: an existing PNG survives, and --force/--overwrite replace it."""
    monkeypatch.chdir(tmp_path)
    shutil.copy(world / "min.h5", "min.h5")
    for argv, force in ((["lattice", "show", "--n", "6", "--seed", "1", "--out", "a.png"], "--force"),
                        (["lattice", "plot", "--n", "4", "--out-omega", "a.png", "--out-totals", "b.png"], "--force"),
                        (["dem", "show", "min.h5", "--out", "a.png"], "--overwrite")):
        Path("a.png").write_bytes(b"old")
        assert rvlp_cli.main(argv) == 2 and Path("a.png").read_bytes() == b"old"
        assert "refusing to overwrite" in capsys.readouterr().err
        assert rvlp_cli.main(argv + [force]) == 0
        assert Path("a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        for p in ("a.png", "b.png"):
            Path(p).unlink(missing_ok=True)


def test_a_full_disk_while_writing_is_one_line(world, tmp_path, capsys, monkeypatch):
    """ENOSPC from a write the free-space estimate did not foresee (another writer filled the disk)."""
    import errno
    from rvlp_hpc.lattice import plots

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", "x.png")
    monkeypatch.setattr(plots, "show_configuration", full)
    assert rvlp_cli.main(["lattice", "show", "--n", "6", "--seed", "1", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err == "rvlp: error: no space left on the device (x.png); free space and run the command again\n"


def test_dem_settle_refuses_the_time_step_job_files_refuse(world, capsys, monkeypatch):
    """`dem settle --dt 1` and a job file with dem.dt = 1 are refused by the same check."""
    from rvlp_hpc.campaign.jobfile import parse_job
    from rvlp_hpc.errors import UserError
    monkeypatch.chdir(world)
    assert rvlp_cli.main(with_flag(SETTLE_BASE, "--dt", "1")) == 2
    cli_msg = capsys.readouterr().err
    with pytest.raises(UserError) as job_err:
        parse_job(job_text({"dem": {"dt": 1.0}}))
    assert cli_msg.strip() == "rvlp: error: " + str(job_err.value).replace("dem.dt", "--dt")


def test_report_removes_a_figure_it_could_not_draw_again(tmp_path, capsys):
    """`report --bin-width 0.1` (too few bins for any fit) must not leave fig1b of an earlier report."""
    synthetic.synthetic_campaign(str(tmp_path / "store.h5"), mus=(2.0,), seed=3)
    assert analyze_cli.main(["report", str(tmp_path), "--bootstrap", "5"]) == 0
    fig1b = tmp_path / "analysis" / "fig1b_phi_rlp.png"
    assert fig1b.exists()
    assert analyze_cli.main(["report", str(tmp_path), "--bootstrap", "5", "--bin-width", "0.1"]) == 0
    import json
    summary = json.loads((tmp_path / "analysis" / "summary.json").read_text())
    assert "fig1b" not in summary["figures"] and not fig1b.exists()
    assert set(summary["figures"].values()) <= {p.name for p in (tmp_path / "analysis").iterdir()}


@pytest.fixture
def tmpfs(tmp_path):
    """A 4 MiB tmpfs (root only; skipped where mounting is not permitted)."""
    m = tmp_path / "mnt"
    m.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(m)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root?)")
    try:
        yield m
    finally:
        subprocess.run(["umount", "-l", str(m)], check=False)


def test_report_refuses_a_read_only_run_directory(tmpfs, capsys):
    """A really read-only run directory (a read-only mount: root ignores permission bits)."""
    synthetic.synthetic_campaign(str(tmpfs / "store.h5"), mus=(2.0,), seed=3)
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    before = snapshot(tmpfs)
    t0 = time.perf_counter()
    assert analyze_cli.main(["report", str(tmpfs), "--bootstrap", "5"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "Read-only file system" in err
    assert snapshot(tmpfs) == before and time.perf_counter() - t0 < SECONDS


def test_report_refuses_too_little_disk_space(tmpfs, capsys):
    synthetic.synthetic_campaign(str(tmpfs / "store.h5"), mus=(2.0,), seed=3)
    free = os.statvfs(tmpfs).f_bavail * os.statvfs(tmpfs).f_frsize
    (tmpfs / "filler").write_bytes(b"\0" * (free - 2**20))
    before = snapshot(tmpfs)
    assert analyze_cli.main(["report", str(tmpfs), "--bootstrap", "5"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "of disk space" in err and snapshot(tmpfs) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores permission bits (the read-only mount test covers root)")
def test_report_refuses_an_unwritable_run_directory(tmp_path, capsys):  # pragma: no cover - CI runs as root
    synthetic.synthetic_campaign(str(tmp_path / "run" / "store.h5"), mus=(2.0,), seed=3)
    (tmp_path / "run").chmod(0o500)
    try:
        assert analyze_cli.main(["report", str(tmp_path / "run"), "--bootstrap", "5"]) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and "cannot write the report" in err
        assert not (tmp_path / "run" / "analysis").exists()
    finally:
        (tmp_path / "run").chmod(0o700)


def _rvlp(*argv, cwd):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "rvlp_hpc.cli", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_disk_full_is_refused_up_front_and_the_run_after_freeing_space_is_identical(tmpfs, tmp_path):
    from tests.campaign.conftest import assert_same_store
    (tmp_path / "ref").mkdir()
    (tmp_path / "ref" / "job.toml").write_text(job_text({"run": {"directory": "run"}}))
    assert _rvlp("run", "job.toml", cwd=tmp_path / "ref").returncode == 0
    (tmpfs / "job.toml").write_text(job_text({"run": {"directory": "run"}}))
    free = os.statvfs(tmpfs).f_bavail * os.statvfs(tmpfs).f_frsize
    (tmpfs / "filler").write_bytes(b"\0" * (free - 2**20))       # leave 1 MiB
    before = snapshot(tmpfs)
    r = _rvlp("run", "job.toml", cwd=tmpfs)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.splitlines()) == 1 and "disk space" in r.stderr and "MiB free" in r.stderr
    assert snapshot(tmpfs) == before
    (tmpfs / "filler").unlink()
    r = _rvlp("run", "job.toml", cwd=tmpfs)
    assert r.returncode == 0, r.stderr
    assert_same_store(tmp_path / "ref" / "run" / "store.h5", tmpfs / "run" / "store.h5")


@pytest.mark.parametrize("argv", [
    ["lattice", "sample", "--n", "20", "--count", "2000", "--out", "s.h5"],
    ["lattice", "show", "--n", "6", "--seed", "1", "--out", "s.png"],
    ["grow", "--n", "5000", "--width", "20", "--out", "p.h5", "--no-plot"],
    ["dem", "settle", "--in", "WORLD/starts.h5", "--index", "0:12", "--out", "m.h5"],
])
def test_output_larger_than_the_free_space_is_refused_up_front(tmpfs, world, capsys, monkeypatch, argv):
    """HDF5 crashed (segmentation fault) when the disk filled mid-file: outputs are sized first."""
    monkeypatch.chdir(tmpfs)
    free = os.statvfs(tmpfs).f_bavail * os.statvfs(tmpfs).f_frsize
    (tmpfs / "filler").write_bytes(b"\0" * (free - 48 * 1024))
    argv = [a.replace("WORLD", str(world)) for a in argv]
    assert rvlp_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "of disk space" in err and "free space first" in err, err
    assert sorted(p.name for p in tmpfs.iterdir()) == ["filler"]


def test_bad_job_under_mpiexec_is_one_line_from_rank_0(tmp_path):
    from tests.campaign.conftest import mpiexec_cmd, own_lines
    (tmp_path / "j.toml").write_text(job_text({"lattice": {"n": 200}}))
    r = subprocess.run(mpiexec_cmd() + ["-n", "2", sys.executable, "-m", "rvlp_hpc.cli", "run", "j.toml"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, NUMBA_NUM_THREADS="1"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert own_lines(r.stderr) == ["rvlp: error: lattice.n = 200 disks exceeds the supported maximum 100 "
                                   "(the exact count needs ~2 GiB at N = 100, growing as N^3)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["j.toml"]
