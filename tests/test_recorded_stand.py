"""The default followers settle on a recorded dancer who comes to a stand.

tests/data/recorded/salsa_leader_cmu60_04_stand.csv (made by make_stand_take.py beside it: a
real CMU salsa excerpt, take 04, 120 Hz, between a stand and a last step into a stand) goes
through the recorded world of `sim-velocity` (motion capture) and `experiment-velocity`
(laser scanners and their perception) as shipped: within 1 s of the dancer's last step the
robot is, and stays, within 1 cm of the truth target. The paper's profile, on the same take,
is not (it swings by tens of centimetres for seconds: docs/CONTROL.md, real motion): the
test can tell the two apart.
"""

from pathlib import Path

import numpy as np
import pytest

from analysis.real_motion import last_step_end, stand_run
from diagrams.trajectory_csv import read_trajectory_csv

TAKE = Path(__file__).parent / "data" / "recorded" / "salsa_leader_cmu60_04_stand.csv"
SETTLE_S = 1.0
TOLERANCE_M = 0.01
STAND_AFTER_S = 2.0  # checked this long after the settling time


def test_the_take_ends_in_a_stand():
    traj = read_trajectory_csv(TAKE)
    stop = last_step_end(traj)
    assert 3.5 < stop < traj.t[-1] - 3.0  # a dance before, and 3 s of standing after
    moving = traj.t < stop - 0.5
    assert np.ptp(traj.pelvis[moving, 0]) + np.ptp(traj.pelvis[moving, 1]) > 0.3  # he danced
    assert traj.ltoe is not None and traj.rtoe is not None


@pytest.mark.parametrize("scenario", ["sim-velocity", "experiment-velocity"])
def test_the_default_follower_settles_within_a_second_of_the_last_step(scenario):
    r = stand_run(TAKE, scenario, settle_s=SETTLE_S, after_s=STAND_AFTER_S)
    assert r["late_max_m"] < TOLERANCE_M, (scenario, r)
    assert r["bound_violations"] == 0 and r["mpc_failures"] == 0


@pytest.mark.parametrize("scenario", ["sim-acceleration", "sim-hold", "sim-hold-acceleration",
                                      "experiment-acceleration"])
def test_every_other_shipped_scenario_settles_too(scenario):
    """The rest of the shipped scenarios, as shipped: within 1 cm for good within 1.5 s of the
    last step (experiment-acceleration's servo lag and 28 ms period take it to ~1.1 s).
    experiment-velocity-room keeps the one-model waist filter and is still 1-5 cm off 3 s
    after the last step (docs/CONTROL.md section 7)."""
    r = stand_run(TAKE, scenario, settle_s=1.5, after_s=STAND_AFTER_S)
    assert r["late_max_m"] < TOLERANCE_M, (scenario, r)
    assert r["bound_violations"] == 0 and r["mpc_failures"] == 0


def test_the_papers_profile_still_swings_there():
    r = stand_run(TAKE, "sim-velocity", "paper", settle_s=SETTLE_S, after_s=STAND_AFTER_S)
    assert r["late_max_m"] > 5 * TOLERANCE_M
