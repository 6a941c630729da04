"""Campaign scaling: sedimentation throughput with n = 1, 2, 3 MPI ranks (prints a markdown table).

    .venv/bin/python benchmarks/bench_campaign.py [--starts-per-stratum 4] [--strata 10] [--ranks 1 2 3]

One preparation run counts the lattice and draws the starts (N = 20, K = 5, the demo's physics);
then, for each n, the same set of sedimentations (every start at mu = 0.2 and 1.0) runs from that
checkpoint with `mpiexec -n n rvlp run`, and the sedimentation stage's wall time is read from the
run's checkpoint/progress.json. The stores are compared as well: identical content for every n.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

JOB = """\
[run]
directory = "{directory}"
backend = "shards"
checkpoint_interval = 30.0
progress_interval = 30.0
batch_size = {batch_size}
prefix_depth = 3{run_extra}
[lattice]
n = 20
resolution = 5
[design]
seed = 4
strata = {strata}
starts_per_stratum = {starts}
[dem]
mu = [0.2, 1.0]
"""
# --max-steps: fast units (every sedimentation stops at the step limit) to measure the dispatcher


def job_text(args, directory, extra=""):
    run_extra = "" if args.dispatcher_share is None else f"\ndispatcher_share = {args.dispatcher_share!r}"
    return JOB.format(directory=directory, strata=args.strata, starts=args.starts_per_stratum,
                      batch_size=args.batch_size, run_extra=run_extra) + extra


def units_of_run(run_dir: Path):
    """Work units of the sedimentation stage, from the log's summary line (None: not logged)."""
    for ln in reversed((run_dir / "log.txt").read_text().splitlines()):
        if "[sediment]" in ln and " units of " in ln and " starts (median" in ln:
            return int(ln.split("[sediment] ")[1].split(" units of ")[0])
    return None


def fit_cost_model(ns, costs):
    """Least squares c(n) = a + b / n (ms); returns (a, b) or None with fewer than 2 points."""
    if len(ns) < 2:
        return None
    A = np.column_stack([np.ones(len(ns)), 1.0 / np.asarray(ns, float)])
    (a, b), *_ = np.linalg.lstsq(A, np.asarray(costs, float), rcond=None)
    return float(a), float(b)


def run(job: Path, ranks: int, cwd: Path):
    """Wall time and CPU time (user + sys of all ranks) of `mpiexec -n ranks rvlp run job`."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    cmd = [str(BIN / "mpiexec"), "-n", str(ranks), str(BIN / "rvlp"), "run", str(job)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.time()
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.time() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode:
        sys.exit(f"bench: {' '.join(cmd)} failed:\n{r.stderr}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def busy_seconds(run_dir: Path):
    """Per rank: the summed DEM wall time of the rows its shard holds."""
    out = []
    for shard in sorted((run_dir / "shards").glob("rank-*.h5")):
        with h5py.File(shard, "r") as f:
            out.append(sum(float(np.sum(g["wall_time"][:int(g.attrs["rows"])])) for g in f["results"].values()))
    return out


def load_average():
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def results(store: Path):
    with h5py.File(store, "r") as f:
        out = {}
        for g in f["results"]:
            ids = f[f"results/{g}/start_id"][()]
            o = np.argsort(ids)
            out[g] = (ids[o], f[f"results/{g}/positions"][()][o], f[f"results/{g}/steps"][()][o])
        return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strata", type=int, default=20)
    ap.add_argument("--starts-per-stratum", type=int, default=8)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--workdir", default=str(ROOT / "benchmarks" / "out" / "campaign"))
    ap.add_argument("--batch-size", type=int, default=1, help="run.batch_size (the smallest unit if adaptive)")
    ap.add_argument("--dispatcher-share", type=float, default=None,
                    help="run.dispatcher_share (0: fixed units of --batch-size; default: the job file default)")
    ap.add_argument("--max-steps", type=int, default=None,
                    help="dem.max_steps of the measured runs (tiny: fast units, the dispatcher's cost per unit)")
    args = ap.parse_args()
    extra = "" if args.max_steps is None else f"max_steps = {args.max_steps}\n"
    work = Path(args.workdir).resolve()
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    prep = work / "prep.toml"
    # the same campaign as the measured runs (max_steps is in its id), with one mu
    prep.write_text(job_text(args, "prep", extra).replace("mu = [0.2, 1.0]", "mu = [0.2]"))
    # preparation: lattice + starts (+ a throw-away sedimentation pass that also warms the JIT cache)
    t_prep = run(prep, 2, work)[0]
    rows, ref = [], None
    for n in args.ranks:
        d = work / f"n{n}"
        (d / "checkpoint").mkdir(parents=True)
        for name in ("lattice.json", "static.h5", "starts"):
            src = work / "prep" / "checkpoint" / name
            (shutil.copytree if src.is_dir() else shutil.copy)(src, d / "checkpoint" / name)
        job = work / f"n{n}.toml"
        job.write_text(job_text(args, f"n{n}", extra))
        # resume-from-checkpoint: job.json of the same campaign, no sedimentation results yet
        from rvlp_hpc.campaign.jobfile import load_job
        j = load_job(job)
        (d / "checkpoint" / "job.json").write_text(json.dumps(
            {"content": j.content(), "campaign_id": j.campaign_id(), "backend": "shards", "sessions": 1}))
        load = load_average()
        wall, cpu = run(job, n, work)
        busy = busy_seconds(d)
        disp = [ln.split("dispatcher: ")[1].split(" CPU-s")[0] for ln in (d / "log.txt").read_text().splitlines()
                if "rank 0 dispatcher" in ln]
        st = json.loads((d / "checkpoint" / "progress.json").read_text())["stages"]["sediment"]
        res = results(d / "store.h5")
        if ref is None:
            ref = res
        same = all(np.array_equal(ref[g][0], res[g][0]) and np.array_equal(ref[g][1], res[g][1])
                   and np.array_equal(ref[g][2], res[g][2]) for g in ref)
        rows.append((n, st["done_this_session"], st["elapsed_s"], wall, cpu, busy, load, same,
                     float(disp[-1]) if disp else None, units_of_run(d) or st["done_this_session"] // args.batch_size))
    base = rows[0][1] / rows[0][2]
    print(f"Machine: {platform.node()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"preparation run (lattice count + starts + warm-up) {t_prep:.0f} s\n")
    print("| ranks | sedimentations | stage wall time (s) | throughput (sed/s) | speed-up vs 1 rank | "
          "DEM busy per rank (% of stage) | CPU s (all ranks, whole run) | whole run (s) | "
          "work units | rank-0 dispatcher CPU (% of stage) | dispatcher CPU per unit (ms) | load avg before | "
          "store identical to first |")
    print("|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|:---:|")
    fit_n, fit_c = [], []
    for n, done, el, wall, cpu, busy, load, same, disp, units in rows:
        thr = done / el
        util = ", ".join(f"{100 * b / el:.0f}" for b in busy)
        dsp = f"{100 * disp / el:.1f}" if disp is not None else "- (computes inline)"
        per = f"{1e3 * disp / units:.3f}" if disp is not None else "-"
        if disp is not None:
            fit_n.append(n)
            fit_c.append(1e3 * disp / units)
        print(f"| {n} | {done} | {el:.1f} | {thr:.3f} | {thr / base:.2f}x | {util} | {cpu:.0f} | {wall:.1f} | "
              f"{units} | {dsp} | {per} | {load:.1f} | {'yes' if same else 'NO'} |")
    fit = fit_cost_model(fit_n, fit_c)
    if fit:
        a, b = fit
        pred = ", ".join(f"{a + b / n:.3f}" for n in fit_n)
        print(f"\ncost model (least squares over n = {', '.join(map(str, fit_n))}): c(n) = {a:.4f} ms + "
              f"{b:.3f} ms / n; fitted {pred} ms")


if __name__ == "__main__":
    main()
