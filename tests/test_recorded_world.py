"""The recorded world: a leader replayed from a trajectory CSV through the follow diagram's
own sensor, estimator, controller and base (diagrams/recorded.py, leader.kind recorded).

tests/data/leader_sim_velocity_seed0_7s.csv is `pbdr leader --scenario sim-velocity
--duration 7` (seed 0) at 100 Hz: the synthetic leader exported, so the recorded world can be
checked against the simulated one without ../shared.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from analysis.runs import simulate
from diagrams import params
from diagrams.recorded import load_recorded_leader
from diagrams.scenario import ScenarioError, load_scenario
from diagrams.trajectory_csv import read_trajectory_csv
from systems.leader import generate_leader_motion

DATA = Path(__file__).resolve().parent / "data"
EXPORTED = DATA / "leader_sim_velocity_seed0_7s.csv"


def _recorded(*overrides):
    return load_scenario("sim-velocity", ["leader.kind=recorded", f"leader.trajectory='{EXPORTED}'", *overrides])


def test_the_recording_caps_the_duration():
    config = _recorded("sim.duration_s=60")
    assert config.sim.duration_s == pytest.approx(7.0)
    assert _recorded("sim.duration_s=3").sim.duration_s == 3.0


def test_a_missing_or_absent_trajectory_is_a_scenario_error_naming_the_key():
    with pytest.raises(ScenarioError, match="leader.trajectory"):
        load_scenario("sim-velocity", ["leader.kind=recorded"])
    with pytest.raises(ScenarioError, match="no-such.csv"):
        load_scenario("sim-velocity", ["leader.kind=recorded", "leader.trajectory=/tmp/no-such.csv"])


def test_the_replayed_leader_is_the_exported_one():
    """The replayed table against the synthetic leader it was exported from, at times off
    the CSV's grid: the linear interpolation of a 100 Hz export of a smooth motion."""
    config = load_scenario("sim-velocity")
    truth = generate_leader_motion(config.leader, config.leader_seed, duration_s=7.0)
    replay = load_recorded_leader(EXPORTED, config.dancer.z_c)
    t = np.arange(0.0, 6.9, 0.0037)
    a, b = truth.sample(t), replay.sample(t)
    assert np.abs(a["waist_pose"] - b["waist_pose"]).max() < 1e-4  # a (10 ms)^2 / 8 at ~2 m/s^2
    assert np.abs(a["left_foot"][:, :2] - b["left_foot"][:, :2]).max() < 2e-3  # swing foot peaks
    # the feet give the phase: single support on the same foot where the truth has it. The
    # contact rule (speed below 0.35 m/s, ankle within 3 cm of the floor) calls a foot planted
    # in the last slow part of its swing: double support starts early, most of the 14% here.
    ss = ~a["double_support"] & ~b["double_support"]
    assert np.mean(a["double_support"] == b["double_support"]) > 0.8
    assert np.all(a["support"][ss] == b["support"][ss])


def test_the_robot_starts_as_far_from_the_first_target_as_in_the_simulated_world():
    config = _recorded()
    motion = load_recorded_leader(EXPORTED, config.dancer.z_c)
    pose = params.base_params(config, motion)["initial_pose"]
    # independently: the exported leader's first target pose is the synthetic one's, so the
    # robot starts at the scenario's own initial pose (to the CSV's 1 um rounding)
    x, y, theta_deg = config.robot.initial_pose
    assert np.allclose(pose, [x, y, math.radians(theta_deg)], atol=2e-6)
    # a recording that starts elsewhere, turned by 90 degrees: the offset turns with it
    traj = read_trajectory_csv(EXPORTED)
    turned = motion.waist_pose.copy()
    turned[:, :2] = turned[:, :2] @ np.array([[0.0, 1.0], [-1.0, 0.0]]) + [5.0, -2.0]
    turned[:, 2] += math.pi / 2
    motion.waist_pose[:] = turned
    pose2 = params.base_params(config, motion)["initial_pose"]
    first = [turned[0, 0] - config.controller.d * 0.0, turned[0, 1] + config.controller.d, turned[0, 2]]
    assert traj.t[0] == 0.0
    off = np.array([pose2[0] - first[0], pose2[1] - first[1]])
    # in the simulated world the robot is 2 cm ahead and 3 cm right of the target; turned by
    # 90 degrees, ahead is +y and right is +x
    sim_first = generate_leader_motion(config.leader, config.leader_seed, duration_s=0.1).tracked_frame(0.3)[0]
    ahead, left = x - sim_first[0], y - sim_first[1]
    assert np.allclose(off, [-left, ahead], atol=1e-9)
    assert pose2[2] == pytest.approx(turned[0, 2] + math.radians(theta_deg))


def test_an_explicit_recorded_initial_pose_is_taken_as_given():
    config = _recorded("robot.recorded_initial_pose=[1.0, 2.0, 90.0]")
    assert params.base_params(config)["initial_pose"] == pytest.approx([1.0, 2.0, math.pi / 2])


def test_the_recorded_world_follows_the_robot_path_of_the_simulated_one():
    """Same scenario and seed, the leader simulated or replayed from its export: what the
    sensor sees agrees to the export's rounding, so the robot path agrees (6 s)."""
    sim_log, sim_metrics, _ = simulate(scenario=load_scenario("sim-velocity", ["sim.duration_s=6"]))
    rec_log, rec_metrics, _ = simulate(scenario=_recorded("sim.duration_s=6"))
    n = min(len(sim_log["t"]), len(rec_log["t"]))
    seen = np.abs(sim_log["measured_waist_pose"][:n] - rec_log["measured_waist_pose"][:n]).max()
    assert seen < 1e-4
    path = np.hypot(*(sim_log["robot_pose"][:n, :2] - rec_log["robot_pose"][:n, :2]).T)
    assert path.max() < 0.005
    assert rec_metrics["bound_violations"] == 0
    assert set(rec_metrics["target_beyond_bounds_share"]) == {"velocity", "acceleration", "yaw_rate"}


@pytest.mark.slow
def test_a_leader_exported_by_pbdr_leader_replays_to_the_same_robot_path_over_12_s(tmp_path):
    """The recorded world's acceptance: `pbdr leader` exported (100 Hz CSV) and replayed with
    `pbdr simulate --trajectory` gives the simulated run's robot path to 5 mm over 12 s,
    same scenario and seed. (The paper's almost greedy MPC amplifies the export's 1 um
    rounding: 4.0 mm at 9.7 s measured, where the simulated run has its one excursion.)"""
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    run = [sys.executable, "-m", "pbdr"]
    subprocess.run(run + ["leader", "--scenario", "sim-velocity", "--duration", "14", "--out", str(tmp_path / "l")],
                   cwd=root, check=True, capture_output=True)
    for name, extra in (("sim", ["--scenario", "sim-velocity"]),
                        ("rec", ["--trajectory", str(tmp_path / "l" / "leader.csv")])):
        subprocess.run(run + ["simulate", *extra, "--duration", "12", "--quiet", "--no-figures",
                              "--out", str(tmp_path / name)], cwd=root, check=True, capture_output=True)
    a, b = np.load(tmp_path / "sim" / "log.npz"), np.load(tmp_path / "rec" / "log.npz")
    n = min(len(a["t"]), len(b["t"]))
    assert a["t"][n - 1] >= 11.99
    path = np.hypot(*(a["robot_pose"][:n, :2] - b["robot_pose"][:n, :2]).T)
    assert path.max() <= 0.005
