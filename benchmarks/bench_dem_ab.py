"""DEM side by side: two code trees (e.g. a commit before a change, extracted with `git archive`,
and the working tree) measured in one run, interleaved A B A B ... so that both see the same load.

    git archive c7772f0 rvlp_hpc | tar -x -C benchmarks/out/old_c7772f0
    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/bench_dem_ab.py \\
        --tree old=benchmarks/out/old_c7772f0 --tree new=. [--tree lammps=lammps] [--repeats 5] [--starts-file F --count 20] \\
        [--mu 0.05 1.0] [--traj-mu 0.0 0.5]

Each measurement is a fresh subprocess with PYTHONPATH set to the tree (Numba caches warmed by one
untimed run first); times are CPU seconds of that process (time.process_time). Two workloads:
* `trajectory`: particle-steps per CPU-second of one 20-disk pile, 10^5 steps (the throughput table);
* `settle`: sedimentations per CPU-second of `--count` lattice starts at each mu, every code tree at
  its own defaults (`--params` overrides SettleParams fields for every tree).
`--tree lammps=lammps` adds LAMMPS (PyPI lammps[mpi]) on the trajectory workload, same pile and dt
(pair gran/hooke/history, the validated peer); `--tree granular=lammps-granular` the same with LAMMPS'
`pair_style granular ... tangential linear_history` (the rotating history of rvlp's default).
Prints a markdown table: median over the repeats, and the ratio to the first tree.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def worker(spec):
    """Runs inside the subprocess: one timed workload, JSON on stdout."""
    from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory
    from rvlp_hpc.dem.starts import deposition_starts
    params = SettleParams(**spec.get("params", {}))
    model = ContactModel(mu=spec["mu"])
    if spec.get("lammps"):
        from rvlp_hpc.dem import lammps_peer
        start = deposition_starts(1, 20, seed=3)[0]
        scene = lammps_peer.LammpsScene(start, model, dt=params.dt, pair=spec["lammps"])
        scene.run(0)
        t = time.process_time()
        scene.lmp.command(f"run {spec['steps']} pre no post no")
        cpu = time.process_time() - t
        scene.close()
        return dict(cpu=cpu, particle_steps=20 * spec["steps"])
    if spec["kind"] == "trajectory":
        start = deposition_starts(1, 20, seed=3)[0]
        trajectory(start, model, 10, every=10, params=params)       # compile / load the cache
        t = time.process_time()
        trajectory(start, model, spec["steps"], every=spec["steps"], params=params)
        cpu = time.process_time() - t
        return dict(cpu=cpu, particle_steps=20 * spec["steps"])
    from rvlp_hpc.dem.io import read_starts
    starts = read_starts(spec["starts_file"])[0][:spec["count"]]
    settle(starts[0], model, params=params)
    t = time.process_time()
    res = [settle(s, model, params=params) for s in starts]
    cpu = time.process_time() - t
    return dict(cpu=cpu, sedimentations=len(res), steps=int(sum(r.steps for r in res)),
                phi=[r.phi for r in res])


LAMMPS_TREES = {"lammps": "gran/hooke/history", "lammps-granular": "granular"}   # --tree NAME=these


def measure(tree, spec):
    if tree in LAMMPS_TREES:       # LAMMPS (PyPI lammps[mpi]) on the same pile, trajectories only
        if spec["kind"] != "trajectory":
            return None
        spec, tree = dict(spec, lammps=LAMMPS_TREES[tree]), ROOT
    env = dict(os.environ, PYTHONPATH=os.path.abspath(tree), NUMBA_NUM_THREADS="1")
    out = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)], env=env,
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker")
    ap.add_argument("--tree", action="append", default=[], help="name=path (first = reference)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--starts-file", default=os.path.join(HERE, "out", "lattice_starts.h5"))
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--mu", type=float, nargs="+", default=[0.05, 1.0], help="mu of the settle workload")
    ap.add_argument("--traj-mu", type=float, nargs="+", default=[0.0, 0.5], help="mu of the trajectory workload")
    ap.add_argument("--params", default="{}", help="JSON SettleParams overrides for every tree")
    ap.add_argument("--parts", default="trajectory,settle")
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return 0
    trees = [t.split("=", 1) for t in args.tree]
    specs = []
    if "trajectory" in args.parts:
        specs += [dict(kind="trajectory", mu=mu, steps=100_000, params=json.loads(args.params)) for mu in args.traj_mu]
    if "settle" in args.parts:
        specs += [dict(kind="settle", mu=mu, starts_file=args.starts_file, count=args.count,
                       params=json.loads(args.params)) for mu in args.mu]
    load = os.getloadavg()
    print(f"load average at start: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}\n")
    for name, tree in trees:                 # warm every tree's Numba cache, untimed
        for spec in specs if tree not in LAMMPS_TREES else []:
            measure(tree, dict(spec, count=1) if spec["kind"] == "settle" else dict(spec, steps=10))
    rates = {(name, k): [] for name, _ in trees for k in range(len(specs))}
    extra = {}
    for _ in range(args.repeats):
        for k, spec in enumerate(specs):
            for name, tree in trees:
                r = measure(tree, spec)
                if r is None:
                    rates[(name, k)].append(float("nan"))
                    continue
                work = r.get("particle_steps", r.get("sedimentations"))
                rates[(name, k)].append(work / r["cpu"])
                extra[(name, k)] = r
    print("| workload | mu | " + " | ".join(f"{n}" for n, _ in trees) + " | " +
          " | ".join(f"{n} / {trees[0][0]}" for n, _ in trees[1:]) + " | spread (max/min-1) |")
    print("|---|---|" + "---|" * (2 * len(trees) - 1) + "---|")
    for k, spec in enumerate(specs):
        what = ("particle-steps / CPU-s, 20 disks, 1e5 steps" if spec["kind"] == "trajectory"
                else f"sedimentations / CPU-s, {spec['count']} lattice starts")
        med = [float(np.median(rates[(n, k)])) for n, _ in trees]
        spread = max(max(rates[(n, k)]) / min(rates[(n, k)]) - 1 for n, _ in trees
                     if not np.isnan(rates[(n, k)][0]))
        print(f"| {what} | {spec['mu']} | " + " | ".join(f"{m:.4g}" for m in med) + " | " +
              " | ".join(f"{m / med[0]:.3f}" for m in med[1:]) + f" | {spread:.0%} |")
    peers = [n for n, t in trees if t in LAMMPS_TREES]
    codes = [n for n, t in trees if t not in LAMMPS_TREES]
    if peers and "trajectory" in args.parts:     # every code tree against every LAMMPS style
        print("\n| mu | " + " | ".join(f"{c} / {p}" for p in peers for c in codes) + " |")
        print("|---|" + "---|" * (len(peers) * len(codes)))
        for k, spec in enumerate(specs):
            if spec["kind"] == "trajectory":
                med = {n: float(np.median(rates[(n, k)])) for n, _ in trees}
                print(f"| {spec['mu']} | " + " | ".join(f"{med[c] / med[p]:.3f}" for p in peers for c in codes) + " |")
    for k, spec in enumerate(specs):
        if spec["kind"] == "settle":
            codes = [n for n, _ in trees if (n, k) in extra]
            phis = {n: np.array(extra[(n, k)]["phi"]) for n in codes}
            same = all(np.array_equal(phis[n], phis[codes[0]]) for n in codes)
            print(f"\nmu = {spec['mu']}: phi_f identical across trees: {same}; mean steps " +
                  ", ".join(f"{n} {extra[(n, k)]['steps'] / extra[(n, k)]['sedimentations']:.3g}" for n in codes))
    load = os.getloadavg()
    print(f"\nload average at end: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
