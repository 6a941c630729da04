"""The adaptive work-unit size (rvlp_hpc/campaign/unitsize.py): the sizing rule's numbers, every
start handed out once, and the dispatcher's share of a core in a simulated stage."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rvlp_hpc.campaign.unitsize import FixedUnits, SedimentUnits, UnitSizer, simulate_stage
from rvlp_hpc.errors import UserError


def test_size_rule_numbers():
    s = UnitSizer(min_size=4, share=0.02, balance=2, max_unit_seconds=30.0)
    # c P / (f t) = 0.28e-3 * 1024 / (0.02 * 0.02) = 716.8 -> 717 starts per unit
    assert s.size(remaining=10**7, processes=1024, unit_cost=0.28e-3, start_seconds=0.02) == 717
    assert s.share_of_core(717, processes=1024, unit_cost=0.28e-3, start_seconds=0.02) == \
        pytest.approx(0.28e-3 * 1024 / (717 * 0.02)) and \
        s.share_of_core(717, processes=1024, unit_cost=0.28e-3, start_seconds=0.02) <= 0.02
    # the tail: R / (balance P) = 100000 / 2048 -> 48
    assert s.size(remaining=100_000, processes=1024, unit_cost=0.28e-3, start_seconds=0.02) == 48
    # a unit never exceeds max_unit_seconds: 30 s / 0.5 s = 60
    assert s.size(remaining=10**9, processes=1024, unit_cost=2e-3, start_seconds=0.5) == 60
    # never below run.batch_size, and min_size until both costs are measured
    assert s.size(remaining=10, processes=1024, unit_cost=0.28e-3, start_seconds=0.02) == 4
    assert s.size(remaining=10**7, processes=1024, unit_cost=None, start_seconds=0.02) == 4
    assert s.size(remaining=10**7, processes=1024, unit_cost=0.28e-3, start_seconds=None) == 4
    # share 0: fixed units
    assert UnitSizer(min_size=8, share=0).size(remaining=10**7, processes=1024, unit_cost=1.0,
                                               start_seconds=1e-3) == 8


@pytest.mark.parametrize("kwargs", [dict(min_size=0), dict(share=1.0), dict(share=-0.1), dict(balance=0),
                                    dict(max_unit_seconds=0.0)])
def test_bad_sizer_parameters_are_refused(kwargs):
    with pytest.raises(UserError):
        UnitSizer(**kwargs)


def test_every_start_once_and_the_mus_take_turns():
    todo = {0.2: [0, 1, 2, 5, 7, 8, 9], 1.0: [3, 4], 2.0: []}
    src = SedimentUnits(todo, [0.2, 1.0, 2.0], UnitSizer(min_size=2, share=0), processes=2)
    got = []
    while src:
        got.append(src.take())
    assert got == [(0.2, (0, 1)), (1.0, (3, 4)), (0.2, (2, 5)), (0.2, (7, 8)), (0.2, (9,))]
    assert src.sizes == [2, 2, 2, 2, 1] and src.remaining == 0
    fixed = FixedUnits([1, 2])
    assert fixed.take() == 1 and fixed and fixed.take() == 2 and not fixed


def test_sizes_follow_the_measured_costs():
    """After P reports the size is c P / (f t) from the measured cost per unit and time per start."""
    cpu = [0.0]
    src = SedimentUnits({1.0: range(100_000)}, [1.0], UnitSizer(min_size=1, share=0.01), processes=4,
                        clock=lambda: cpu[0])
    units = [src.take() for _ in range(8)]
    assert [len(u[1]) for u in units] == [1] * 8          # nothing measured yet
    for u in units[:5]:
        cpu[0] += 2e-3                                     # 2 ms of dispatcher CPU per unit
        src.report(u, 0.05)                                # 50 ms per start
    assert src.start_seconds() == pytest.approx(0.05) and src.unit_cost() == pytest.approx(2e-3)
    b = len(src.take()[1])
    assert b == math.ceil(2e-3 * 4 / (0.01 * 0.05)) == 16


def test_simulated_stage_keeps_the_dispatcher_at_its_share_and_the_ranks_together():
    """64 processes, 0.28 ms of dispatcher CPU per unit (docs/benchmarks.md: the n = 2 cost),
    starts of 20 ms: fixed units of one start would take 0.28e-3 * 64 / 0.02 = 90 % of a core."""
    rng = np.random.default_rng(3)
    times = rng.lognormal(np.log(0.02), 0.5, 60_000)      # uneven starts, as in a campaign
    fixed = simulate_stage(60_000, 64, lambda s: times[s], 0.28e-3, UnitSizer(min_size=1, share=0))
    adaptive = simulate_stage(60_000, 64, lambda s: times[s], 0.28e-3, UnitSizer(min_size=1, share=0.02))
    mean_t = float(np.mean(times))
    assert fixed["share"] == pytest.approx(0.28e-3 * 64 / mean_t, rel=0.05)
    assert 0.015 < adaptive["share_middle"] <= 0.021        # the target, while every process is busy
    assert adaptive["share"] < 0.05                          # the whole stage, tail included
    assert adaptive["makespan"] < 1.02 * adaptive["ideal"]   # the shrinking tail keeps them together
    assert adaptive["units"] < fixed["units"] / 20
    assert sum(adaptive["sizes"]) == 60_000
