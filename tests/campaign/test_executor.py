"""The work-queue executor under mpiexec with 1, 2 and 3 ranks."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import env_for, mpiexec_cmd

SCRIPT = Path(__file__).with_name("executor_script.py")


@pytest.mark.mpi
@pytest.mark.parametrize("ranks", [1, 2, 3])
def test_every_unit_exactly_once_and_all_ranks_work(ranks):
    n = 60
    r = subprocess.run(mpiexec_cmd() + ["-n", str(ranks), sys.executable, str(SCRIPT), str(n)],
                       env=env_for(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout.strip().splitlines()[-1])
    assert sorted(u for u, _, _, _ in rows) == list(range(n))          # each unit once
    assert all(u == echoed and res == u * u + 1 for u, echoed, res, _ in rows)  # its own result
    workers = {w for _, _, _, w in rows}
    assert workers == set(range(ranks))                                 # rank 0 computes too


@pytest.mark.mpi
def test_no_units():
    r = subprocess.run(mpiexec_cmd() + ["-n", "3", sys.executable, str(SCRIPT), "0"],
                       env=env_for(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []
