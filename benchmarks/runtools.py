"""Shared by the analysis benchmarks: parse the command line, open the run's store, say where it ran."""
from __future__ import annotations

import os
import platform
import warnings

from rvlp_analysis.store import open_store


def machine_line():
    return f"Machine: {platform.node()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}"


def parse_and_open(ap, argv):
    """(args, store of args.run_dir); estimator warnings are silenced (benchmarks print tables)."""
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    return a, open_store(a.run_dir)
