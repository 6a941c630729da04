"""DEM benchmarks: throughput vs LAMMPS, steps per sedimentation, speed against error, phi_f vs LAMMPS.

    .venv/bin/python benchmarks/bench_dem.py [--starts 50] [--lammps-starts 100] [--parts all]
    .venv/bin/rvlp lattice sample --count 200 --seed 5 --out lattice_starts.h5
    .venv/bin/python benchmarks/bench_dem.py --parts steps --starts 200 --starts-file lattice_starts.h5

Prints markdown tables (paste into docs/benchmarks.md) and writes docs/figures/dem_speed_error.png
and docs/figures/dem_steps.png.  Times are CPU seconds of this process (time.process_time), which
is robust to other load on a shared machine; LAMMPS runs in the same process, one core.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory  # noqa: E402
from rvlp_hpc.dem import lammps_peer  # noqa: E402
from rvlp_hpc.dem.sediment import periodic_displacement  # noqa: E402
from rvlp_hpc.dem.starts import deposition_starts  # noqa: E402

FIG = os.path.join(os.path.dirname(__file__), "..", "docs", "figures")


def big_pile(n, width):
    """Loose triangular pile of n disks (no overlaps) in a box of the given width."""
    rng = np.random.default_rng(1)
    per_row = int(width / 1.05)
    pos = []
    row = 0
    while len(pos) < n:
        for i in range(per_row):
            if len(pos) == n:
                break
            x = (i + 0.5 * (row % 2)) * (width / per_row) + rng.uniform(-0.01, 0.01)
            pos.append((x % width, 0.5 + 0.95 * row + rng.uniform(0, 0.01)))
        row += 1
    return np.array(pos)


def dense_pack(n, width):
    """Triangular crystal of n touching disks (integer width): every disk in contact from step 1."""
    per_row = int(round(width))
    a = width / per_row
    pos = [((i + 0.5 * (k % 2)) * a % width, 0.5 + k * a * np.sqrt(3) / 2)
           for k in range(n // per_row + 1) for i in range(per_row)]
    return np.array(pos[:n])


def _starts(count, starts_file, seed):
    """(starts, count, description): the first `count` lattice starts of `starts_file`, else
    `count` deposition starts of 20 disks."""
    if starts_file:
        from rvlp_hpc.dem.io import read_starts
        starts = read_starts(starts_file)[0][:count]
        return starts, len(starts), f"lattice starts from {os.path.basename(starts_file)}"
    return deposition_starts(count, 20, seed=seed), count, "deposition starts"


def cpu(f, *a, **k):
    t = time.process_time()
    out = f(*a, **k)
    return time.process_time() - t, out


def throughput():
    print("\n### Throughput, particle-steps per CPU-second (one core, same process)\n")
    print("| scene | N | mu | steps | rvlp-hpc | LAMMPS | ratio |")
    print("|---|---|---|---|---|---|---|")
    cases = [("all-pairs", deposition_starts(1, 20, seed=3)[0], 4.0, 100_000),
             ("cell list, loose pile", big_pile(10_000, 100.0), 100.0, 300),
             ("cell list, dense pack", dense_pack(10_000, 100.0), 100.0, 300)]
    for name, start, width, steps in cases:
        n = start.shape[0]
        for mu in (0.0, 0.5):
            m = ContactModel(mu=mu)
            trajectory(start, m, 10, every=10, width=width)                    # compile
            t_r = min(cpu(trajectory, start, m, steps, every=steps, width=width)[0] for _ in range(3))
            t_l = np.inf
            if lammps_peer.available():
                for _ in range(3):
                    sc = lammps_peer.LammpsScene(start, m, width=width)
                    sc.run(0)
                    t, _ = cpu(sc.lmp.command, f"run {steps} pre no post no")
                    t_l = min(t_l, t)
                    sc.close()
            r, l = n * steps / t_r, n * steps / t_l
            print(f"| {name} | {n} | {mu} | {steps} | {r:.3g} | {l:.3g} | {r / l:.2f} |")


def steps_distribution(count, starts_file=None):
    starts, count, kind = _starts(count, starts_file, seed=2024)
    print(f"\n### Steps per sedimentation at the defaults ({count} {kind}, N = 20)\n")
    print("| mu | settled | step_limit | unstable | mean steps | median | p90 | max | CPU s / sedimentation | phi_f mean |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    settle(starts[0], ContactModel(mu=0.5))
    all_steps = {}
    total_cpu = 0.0
    for mu in (0.05, 0.2, 1.0, 2.0):
        m = ContactModel(mu=mu)
        steps, status, phis = [], [], []
        t0 = time.process_time()
        for s in starts:
            r = settle(s, m)
            steps.append(r.steps)
            status.append(r.status)
            phis.append(r.phi)
        t = (time.process_time() - t0) / count
        total_cpu += t
        st = np.array(steps)
        all_steps[mu] = st
        print(f"| {mu} | {status.count('settled')} | {status.count('step_limit')} | {status.count('unstable')} | "
              f"{st.mean():.3g} | {np.median(st):.3g} | {np.percentile(st, 90):.3g} | {st.max()} | {t:.3f} | "
              f"{np.mean(phis):.4f} |")
    per = total_cpu / 4
    print(f"\nMean over the four mu: {per:.3f} CPU s per sedimentation -> paper campaign of 8e4 "
          f"sedimentations: {8e4 * per / 3600:.2f} CPU hours = {8e4 * per / 3600 / 2:.2f} h on 2 cores.")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4))
        bins = np.logspace(4, np.log10(2e6), 40)
        for mu, st in all_steps.items():
            ax.hist(st, bins=bins, histtype="step", label=f"mu = {mu}")
        ax.set_xscale("log")
        ax.set_xlabel("steps per sedimentation (dt = 1e-4 tau)")
        ax.set_ylabel("count")
        ax.set_title(f"N = 20, {count} {kind}, default rest criterion", fontsize=9)
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(FIG, "dem_steps_lattice.png" if starts_file else "dem_steps.png"), dpi=120)
    except ImportError:
        pass


REST = {"strict": dict(rest_ke=1e-6, rest_force=2e-3, rest_disp=5e-4, rest_window=2.0),
        "default": {},
        "loose": dict(rest_ke=1e-4, rest_force=3e-2, rest_disp=1e-2, rest_window=0.25)}


def speed_error(count, mu=1.0):
    print(f"\n### Speed against error (mu = {mu}, {count} deposition starts, N = 20)\n")
    print("Reference: dt = 0.5e-4 tau, kn = 2e5, strict rest criterion. Same state: every disk within "
          "D/5 of the reference final state (minimum image). Bias: mean phi_f minus the reference mean "
          "(paired, +- its standard error). The first row is the chaos floor: the reference settings "
          "with every start shifted by 1e-9 D in y.\n")
    print("| dt (tau) | kn (mg/D) | rest | CPU s / sedimentation | mean steps | mean abs dphi_f | bias of mean phi_f | same state | not settled |")
    print("|---|---|---|---|---|---|---|---|---|")
    starts = deposition_starts(count, 20, seed=77)
    m0 = ContactModel(mu=mu)
    settle(starts[0], m0)
    ref = [settle(s, m0, params=SettleParams(dt=0.5e-4, **REST["strict"])) for s in starts]
    rows = []
    settings = [("floor", 0.5e-4, 2e5, "strict")] + [
        (None, dt, kn, rest) for kn in (2e5, 2e4) for dt in (0.5e-4, 1e-4, 2e-4, 4e-4)
        for rest in ("strict", "default", "loose")]
    for tag, dt, kn, rest in settings:
        m = ContactModel(mu=mu, kn=kn)
        p = SettleParams(dt=dt, **REST[rest])
        use = starts + np.array([0.0, 1e-9]) if tag == "floor" else starts
        t0 = time.process_time()
        res = [settle(s, m, params=p) for s in use]
        t = (time.process_time() - t0) / count
        ok = [a.status == "settled" and b.status == "settled" for a, b in zip(res, ref)]
        d = np.array([a.phi - b.phi for a, b, k in zip(res, ref, ok) if k])
        dphi = np.mean(np.abs(d))
        bias, err = d.mean(), d.std(ddof=1) / np.sqrt(len(d))
        same = np.mean([np.max(periodic_displacement(a.positions, b.positions, 4.0)) < 0.2
                        for a, b, k in zip(res, ref, ok) if k])
        bad = sum(a.status != "settled" for a in res)
        steps = np.mean([a.steps for a in res])
        label = "strict, starts +1e-9 D" if tag == "floor" else rest
        if tag is None:
            rows.append((dt, kn, rest, t, dphi, same, bias, err))
        else:
            floor = (dphi, same)
        print(f"| {dt:g} | {kn:g} | {label} | {t:.3f} | {steps:.3g} | {dphi:.2e} | {bias:+.4f} +- {err:.4f} | "
              f"{same:.2f} | {bad} |")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
        marks = {"strict": "o", "default": "s", "loose": "^"}
        for kn, color in ((2e5, "C0"), (2e4, "C1")):
            for rest, mk in marks.items():
                sel = [r for r in rows if r[1] == kn and r[2] == rest]
                t = [r[3] for r in sel]
                lab = f"kn={kn:g}, rest {rest}"
                axes[0].plot(t, [max(r[4], 1e-7) for r in sel], mk, color=color, mfc="none", label=lab)
                axes[1].plot(t, [r[5] for r in sel], mk, color=color, mfc="none")
                axes[2].errorbar(t, [r[6] for r in sel], yerr=[r[7] for r in sel], fmt=mk, color=color,
                                 mfc="none", capsize=2)
                for r in sel:
                    axes[0].annotate(f"{r[0] * 1e4:g}", (r[3], max(r[4], 1e-7)), fontsize=7,
                                     xytext=(3, 3), textcoords="offset points")
        axes[0].axhline(floor[0], color="k", linestyle="--", linewidth=0.8,
                        label="chaos floor (starts +1e-9 D)")
        axes[1].axhline(floor[1], color="k", linestyle="--", linewidth=0.8)
        axes[2].axhline(0.0, color="k", linewidth=0.6)
        from matplotlib.ticker import NullFormatter
        for ax in axes:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("CPU s per sedimentation")
        axes[0].set_yscale("log")
        axes[0].set_ylabel("mean |phi_f - phi_f(ref)| per start")
        axes[0].set_title("per-start error (labels: dt / 1e-4 tau)", fontsize=9)
        axes[0].legend(fontsize=7)
        axes[1].set_ylabel("fraction in the same state (D/5)")
        axes[1].set_ylim(0, 1.05)
        axes[1].set_title("same final state as the reference", fontsize=9)
        axes[2].set_ylabel("mean phi_f - reference mean (+- s.e.)")
        axes[2].set_title("bias of the phi_f distribution", fontsize=9)
        fig.suptitle(f"DEM speed against error, mu = {mu}, N = 20, {count} starts")
        fig.tight_layout()
        fig.savefig(os.path.join(FIG, "dem_speed_error.png"), dpi=120)
    except ImportError:
        pass


def lammps_phi(count, mu=0.5, starts_file=None):
    if not lammps_peer.available():
        print("\n(LAMMPS not installed: phi_f comparison skipped)")
        return
    from scipy.stats import ks_2samp, mannwhitneyu
    starts, count, kind = _starts(count, starts_file, seed=99)
    m = ContactModel(mu=mu)
    p = SettleParams()
    ours = np.array([settle(s, m, params=p).phi for s in starts])
    t0 = time.process_time()
    theirs = np.array([lammps_peer.lammps_settle(s, m, params=p)[1] for s in starts])
    t = time.process_time() - t0
    ks = ks_2samp(ours, theirs)
    mw = mannwhitneyu(ours, theirs)
    print(f"\n### phi_f distribution against LAMMPS (mu = {mu}, {count} {kind}, N = 20)\n")
    print("| code | mean phi_f | std | median |")
    print("|---|---|---|---|")
    for name, a in (("rvlp-hpc", ours), ("LAMMPS", theirs)):
        print(f"| {name} | {a.mean():.4f} | {a.std(ddof=1):.4f} | {np.median(a):.4f} |")
    print(f"\nTwo-sample Kolmogorov-Smirnov: D = {ks.statistic:.3f}, p = {ks.pvalue:.3f}; "
          f"Mann-Whitney U p = {mw.pvalue:.3f}. Same start, same final phi_f (|dphi_f| < 1e-3) in "
          f"{np.mean(np.abs(ours - theirs) < 1e-3):.2f} of the starts by |dphi| < 1e-3 "
          f"(trajectories are chaotic, so individual outcomes may differ). LAMMPS CPU {t / count:.2f} s each.")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=50)
    ap.add_argument("--lammps-starts", type=int, default=100)
    ap.add_argument("--parts", default="all", help="comma list of throughput,steps,error,lammps")
    ap.add_argument("--starts-file", default=None,
                    help="for 'steps' and 'lammps': take the starts from this file's /starts "
                         "(e.g. written by rvlp lattice sample)")
    a = ap.parse_args(argv)
    parts = {"throughput", "steps", "error", "lammps"} if a.parts == "all" else set(a.parts.split(","))
    os.makedirs(FIG, exist_ok=True)
    print(f"Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.platform()}, Python "
          f"{platform.python_version()}; load average {os.getloadavg()[0]:.1f} at start")
    print(f"Command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    if "throughput" in parts:
        throughput()
    if "steps" in parts:
        steps_distribution(a.starts, a.starts_file)
    if "error" in parts:
        speed_error(max(10, a.starts // 2))
    if "lammps" in parts:
        lammps_phi(a.lammps_starts, starts_file=a.starts_file)
    return 0


if __name__ == "__main__":
    sys.exit(main())
