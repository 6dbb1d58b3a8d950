"""The recorded world's leader: a trajectory CSV replayed through the follow diagram's blocks.

The recording gives the leader's waist pose and feet; the truth phase comes from the feet
(`systems.recorded_phases`, the contact rule of the CMU data's SOURCES.md), velocities by
central differences (`systems.leader.leader_motion_from_samples`). The sensors, the
estimator, the controller and the base are the scenario's, unchanged.

The robot starts as far from the recording's first target pose as the scenario's
`robot.initial_pose` is from the synthetic leader's first target pose (the offset taken in
the target's frame), unless `robot.recorded_initial_pose` gives a pose in W.
"""

import dataclasses
import math

import numpy as np

from diagrams.trajectory_csv import RecordedTrajectory, read_trajectory_csv
from systems import lipm
from systems.leader import LeaderMotion, generate_leader_motion, leader_motion_from_samples
from systems.recorded_phases import recorded_phases
from systems.sampling import interp_columns


def recorded_leader_motion(trajectory: RecordedTrajectory, z_c: float) -> LeaderMotion:
    """The LeaderMotion the leader block replays for a recording, on its own time grid.

    Args:
        trajectory: the recording (`diagrams.trajectory_csv.read_trajectory_csv`); its time is
            shifted to start at 0, and resampled to its median period if not uniform.
        z_c: the CoM height given to the motion's `com` [m] (not seen by the sensors).
    """
    t = np.asarray(trajectory.t, dtype=float) - float(trajectory.t[0])
    waist = trajectory.waist_pose
    left, right = np.asarray(trajectory.lfoot, float), np.asarray(trajectory.rfoot, float)
    dt = float(np.median(np.diff(t)))
    if not np.allclose(np.diff(t), dt, rtol=1e-6, atol=1e-9):
        grid = np.arange(0.0, t[-1] + 1e-9, dt)

        def resample(a):
            return interp_columns(grid, t, a)

        waist, left, right, t = resample(waist), resample(left), resample(right), grid
    support, double_support = recorded_phases(t, left, right)
    return leader_motion_from_samples(t, waist, left, right, support, double_support, z_c=z_c)


def load_recorded_leader(path, z_c: float) -> LeaderMotion:
    """`recorded_leader_motion` of the trajectory CSV at `path` (TrajectoryError if bad)."""
    return recorded_leader_motion(read_trajectory_csv(path), z_c)


def first_target_offset(leader_config, leader_seed: int, d: float, initial_pose) -> np.ndarray:
    """The scenario's initial robot pose relative to its synthetic leader's first target
    pose: (forward m, left m, heading rad) in the target's frame."""
    synthetic = dataclasses.replace(leader_config, kind="synthetic", trajectory="")
    first = generate_leader_motion(synthetic, leader_seed, duration_s=0.1).tracked_frame(d)[0]
    x, y, theta_deg = initial_pose
    dx, dy = x - first[0], y - first[1]
    c, s = math.cos(first[2]), math.sin(first[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy, math.radians(theta_deg) - first[2]])


def recorded_initial_pose(motion: LeaderMotion, d: float, offset) -> list:
    """The robot's initial pose (x m, y m, theta rad) in W: `offset` (forward, left, heading
    in the target's frame) from the recording's first target pose."""
    first = lipm.tracked_frame(motion.waist_pose[:1, :2], motion.waist_pose[:1, 2], d)[0]
    c, s = math.cos(first[2]), math.sin(first[2])
    fx, fy, fth = (float(v) for v in offset)
    return [first[0] + c * fx - s * fy, first[1] + s * fx + c * fy, first[2] + fth]
