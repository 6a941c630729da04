"""`rvlp run JOB.toml` and `rvlp status RUN_DIR`.

`rvlp run` validates the job file and the run directory on every rank *before* MPI is initialised
and before anything is written, so a bad job makes every rank exit 2 with one line (printed by
rank 0 only) and no MPI error handler ever fires.
"""
from __future__ import annotations

import os
import sys
import time
import traceback

from rvlp_hpc.errors import UserError

BAD_JOB_EXIT_DELAY = 3.0     # s: the other ranks' wait on a bad job file (cmd_run)

RANK_VARIABLES = ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "PMIX_RANK", "SLURM_PROCID", "MV2_COMM_WORLD_RANK")


def launcher_rank() -> int:
    """This process's rank as told by the MPI launcher's environment (0 when run serially)."""
    for var in RANK_VARIABLES:
        value = os.environ.get(var)
        if value is not None and value.strip().isdigit():
            return int(value)
    return 0


def register(subparsers, name):
    if name == "run":
        p = subparsers.add_parser("run", help="run or resume a campaign from a TOML job file",
                                  description="Run (or, if its run directory exists, resume) the campaign "
                                              "of a TOML job file. Use under mpiexec/mpirun/srun for "
                                              "parallel runs; any number of ranks, including 1.")
        p.add_argument("job", help="the job file, e.g. jobs/demo.toml")
        p.set_defaults(func=cmd_run)
    elif name == "status":
        p = subparsers.add_parser("status", help="show the progress of a campaign run directory",
                                  description="Units done/total of every stage of a campaign, read from its checkpoints and committed store rows (checked); rate and ETA of a live run. Exit status 0 consistent, 1 damage found, 2 not a run directory.")
        p.add_argument("run_dir", help="the campaign's run directory (run.directory of its job file)")
        p.set_defaults(func=cmd_status)
    else:  # pragma: no cover
        raise ValueError(name)


def cmd_status(args) -> int:
    from rvlp_hpc.campaign.status import inspect
    text, code = inspect(args.run_dir)
    print(text)
    return code


def cmd_run(args) -> int:
    rank = launcher_rank()
    try:
        from rvlp_hpc.campaign.jobfile import check_run_directory, load_job
        job = load_job(args.job)
        mode = check_run_directory(job)
    except UserError:
        if rank == 0:
            raise
        # rank 0 prints the one line; the others leave quietly, but not at once: Open MPI's mpirun
        # kills the job when the first rank exits non-zero, and under load that was before rank 0,
        # checking the same file, had printed its line (seen in CI, session 12)
        time.sleep(BAD_JOB_EXIT_DELAY)
        return 2

    from mpi4py import MPI

    from rvlp_hpc.campaign.campaign import Campaign
    comm = MPI.COMM_WORLD
    campaign = Campaign(job, comm, mode)
    try:
        return campaign.run()
    except UserError as exc:
        if comm.Get_size() == 1 or campaign.coordinated:
            raise
        print(f"rvlp: error (rank {comm.Get_rank()}): {exc}", file=sys.stderr, flush=True)
        comm.Abort(2)
    except SystemExit:
        raise
    except BaseException:               # a bug on one rank must not leave the others hanging
        if comm.Get_size() == 1:
            raise
        traceback.print_exc()
        sys.stderr.flush()
        comm.Abort(1)
    return 1
