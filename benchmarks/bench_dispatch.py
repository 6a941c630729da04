"""The dispatcher at rank counts this machine cannot run: the measured cost per unit, projected.

    .venv/bin/python benchmarks/bench_dispatch.py --unit-cost-ms 0.074 0.28 [--ranks 256 1024 4096]

`bench_campaign.py --max-steps 50` measures rank 0's CPU per work unit c on up to 32
oversubscribed ranks. Here that c drives `rvlp_hpc.campaign.unitsize.simulate_stage`: P processes
settling starts of t seconds (log-normal, sigma 0.5, median `--start-ms`, as uneven as campaign
starts), each holding 2 units, and a dispatcher that spends c per unit. For fixed units
(`run.batch_size` = 8, the paper job's) and for adaptive units (`run.dispatcher_share` = 0.02,
`batch_size` 4) it prints the dispatcher's share of a core over the whole stage and over its busy
middle, the number of units, and the makespan against the ideal (work / P). A share above 1 means
a saturated dispatcher: the ranks would wait for it (the simulation does not slow them down, so
its makespan is then optimistic).
"""
from __future__ import annotations

import argparse

import numpy as np

from rvlp_hpc.campaign.unitsize import UnitSizer, simulate_stage


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--unit-cost-ms", type=float, nargs="+", required=True,
                    help="the dispatcher's measured CPU per unit (ms), e.g. the fitted bounds")
    ap.add_argument("--ranks", type=int, nargs="+", default=[256, 1024, 4096])
    ap.add_argument("--sedimentations", type=int, nargs="+", default=[80_000, 800_000],
                    help="sedimentations of the stage (paper campaign: 80000; ten times: 800000)")
    ap.add_argument("--start-ms", type=float, default=20.0, help="median CPU time per sedimentation")
    ap.add_argument("--fixed-batch", type=int, default=8)
    ap.add_argument("--share", type=float, default=0.02)
    args = ap.parse_args()
    rng = np.random.default_rng(12)
    print("| c per unit (ms) | processes | sedimentations | units | unit size | dispatcher share, whole stage | "
          "share, busy middle | makespan / ideal |")
    print("|---:|---:|---:|---|---|---:|---:|---:|")
    for c_ms in args.unit_cost_ms:
        for n_sed in args.sedimentations:
            times = rng.lognormal(np.log(args.start_ms * 1e-3), 0.5, n_sed)
            for p in args.ranks:
                for label, sizer in ((f"fixed {args.fixed_batch}", UnitSizer(min_size=args.fixed_batch, share=0)),
                                     (f"adaptive (share {args.share:g})", UnitSizer(min_size=4, share=args.share))):
                    r = simulate_stage(n_sed, p, lambda s: times[s], c_ms * 1e-3, sizer)
                    sizes = sorted(r["sizes"])
                    print(f"| {c_ms:g} | {p} | {n_sed} | {r['units']} | {label}: {sizes[0]}..{sizes[-1]} | "
                          f"{r['share']:.3f} | {r['share_middle']:.3f} | {r['makespan'] / r['ideal']:.3f} |",
                          flush=True)


if __name__ == "__main__":
    main()
