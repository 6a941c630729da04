"""A changed DEM default is a changed campaign: a run directory stored under the old default time
step (1e-4 tau before issue 12) refuses to resume with a job that leaves dem.dt to the default."""
from rvlp_hpc.campaign.jobfile import compare, parse_job
from rvlp_hpc.dem import SettleParams

JOB = """\
[run]
directory = "runs/x"
[lattice]
n = 6
resolution = 3
width = 3
[design]
seed = 1
[dem]
mu = [0.2, 1.0]
"""


def test_default_time_step_is_part_of_the_campaign_identity():
    job = parse_job(JOB)
    assert job.settle.dt == SettleParams().dt == 3e-4
    stored = dict(job.content(), **{"dem.dt": 1e-4})        # job.json written before the change
    bad, extends = compare(stored, job.content())
    assert bad == ["dem.dt"] and not extends
    explicit = parse_job(JOB + "dt = 1e-4\n")                # stating the old step resumes it
    assert compare(stored, explicit.content()) == ([], False)
    assert job.campaign_id() != explicit.campaign_id()
