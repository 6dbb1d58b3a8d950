"""Golden runs: short closed loops of sim-velocity, with the paper's profile and with the
scenario's default (robust), compared with stored references.

Regenerate the reference after an intended change of behaviour with
    PBDR_UPDATE_GOLDEN=1 pytest tests/test_golden_run.py
and say in the commit why the behaviour changed.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from diagrams.scenario import load_scenario
from analysis.runs import simulate

REFERENCES = {"paper": Path(__file__).parent / "data" / "golden_sim_velocity_seed3.npz",
              "robust": Path(__file__).parent / "data" / "golden_sim_velocity_robust_seed3.npz"}
SIGNALS = ("robot_pose", "command", "current_target", "measured_waist_pose", "leader_tracked_frame")
# Absolute tolerances per signal (m, m/s, rad): far below the loop's own errors (mm), far
# above floating-point differences between machines.
TOLERANCE = {"robot_pose": 1e-5, "command": 1e-4, "current_target": 1e-5, "measured_waist_pose": 1e-9,
             "leader_tracked_frame": 1e-9}


def _run(profile):
    config = load_scenario("sim-velocity", ["sim.seed=3", "sim.duration_s=4.0", "sim.control_start_s=1.0",
                                            f"controller.profile={profile}"])
    log, _, _ = simulate(scenario=config)
    return log


@pytest.mark.parametrize("profile", sorted(REFERENCES))
def test_short_closed_loop_matches_the_stored_golden_run(profile):
    REFERENCE = REFERENCES[profile]
    log = _run(profile)
    if os.environ.get("PBDR_UPDATE_GOLDEN"):
        REFERENCE.parent.mkdir(exist_ok=True)
        np.savez_compressed(REFERENCE, t=log["t"], **{k: log[k] for k in SIGNALS})
        pytest.skip("golden reference rewritten")
    ref = np.load(REFERENCE)
    np.testing.assert_allclose(log["t"], ref["t"], atol=1e-12)
    for name in SIGNALS:
        np.testing.assert_allclose(log[name], ref[name], rtol=0, atol=TOLERANCE[name], err_msg=name)
    # The reference itself is a good run: the robot moved and tracks within a centimetre.
    err = np.hypot(*(ref["leader_tracked_frame"][:, :2] - ref["robot_pose"][:, :2]).T)
    assert err[ref["t"] >= 2.0].max() < 0.01 and np.ptp(ref["robot_pose"][:, 0]) > 0.0
