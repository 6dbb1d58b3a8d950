"""The recorded world's leader: a trajectory CSV replayed through the follow diagram's blocks.

The recording gives the leader's waist pose and feet; the truth phase comes from the feet
(`systems.recorded_phases`: a foot is planted when its ankle, or its toe or heel where the
recording has them, is on the floor and slow), velocities by central differences
(`systems.leader.leader_motion_from_samples`). The sensors, the estimator, the controller and
the base are the scenario's, unchanged.

Toes and heels are the trajectory CSV's optional columns; a file without them takes those of
its `_ext` file when one lies beside it (`ext_path_for`, `with_ext_points`: the CMU salsa
folder's `NAME_100hz.csv` and `NAME_ext.csv`, the same take at 100 and 120 Hz, the `_ext` with
the toes). `pbdr predict --trajectory` finds them the same way.

The robot starts as far from the recording's first target pose as the scenario's
`robot.initial_pose` is from the synthetic leader's first target pose (the offset taken in
the target's frame), unless `robot.recorded_initial_pose` gives a pose in W.
"""

import dataclasses
import math
from pathlib import Path
from typing import Optional

import numpy as np

from diagrams.trajectory_csv import OPTIONAL_POINTS, RecordedTrajectory, TrajectoryError, read_trajectory_csv
from systems import lipm
from systems.leader import LeaderMotion, generate_leader_motion, leader_motion_from_samples
from systems.recorded_phases import recorded_phases
from systems.sampling import interp_columns


def ext_path_for(csv_path) -> Optional[Path]:
    """The `_ext` file of a trajectory CSV (`NAME_ext.csv` beside `NAME_100hz.csv` or
    `NAME.csv`), None if there is none (or the file is an `_ext` file itself)."""
    p = Path(csv_path)
    stem = p.stem[:-len("_100hz")] if p.stem.endswith("_100hz") else p.stem
    if stem.endswith("_ext"):
        return None
    q = p.with_name(stem + "_ext.csv")
    return q if q.is_file() else None


def with_ext_points(trajectory: RecordedTrajectory) -> RecordedTrajectory:
    """The trajectory with the toes and heels it lacks taken from its `_ext` file
    (`ext_path_for` of its source), linearly interpolated at its times; itself if it has them
    all or has no `_ext` file. TrajectoryError if that file is bad or does not cover its times."""
    missing = [p for p in OPTIONAL_POINTS if getattr(trajectory, p) is None]
    ext = ext_path_for(trajectory.source) if missing and trajectory.source else None
    if ext is None:
        return trajectory
    extra = read_trajectory_csv(ext)
    t = np.asarray(trajectory.t, dtype=float)
    tolerance = float(np.median(np.diff(extra.t)))
    if t[0] < extra.t[0] - tolerance or t[-1] > extra.t[-1] + tolerance:
        raise TrajectoryError(f"{ext}: covers {extra.t[0]:.3f}-{extra.t[-1]:.3f} s, not the "
                              f"{t[0]:.3f}-{t[-1]:.3f} s of {trajectory.source}")
    found = {p: interp_columns(t, extra.t, getattr(extra, p)) for p in missing if getattr(extra, p) is not None}
    return dataclasses.replace(trajectory, **found) if found else trajectory


def foot_points(trajectory: RecordedTrajectory) -> dict:
    """The trajectory's toes and heels that it has: {name: (K, 3)} for `recorded_phases`."""
    return {p: np.asarray(getattr(trajectory, p), dtype=float) for p in OPTIONAL_POINTS
            if getattr(trajectory, p) is not None}


def recorded_leader_motion(trajectory: RecordedTrajectory, z_c: float) -> LeaderMotion:
    """The LeaderMotion the leader block replays for a recording, on its own time grid.

    Args:
        trajectory: the recording (`diagrams.trajectory_csv.read_trajectory_csv`); its time is
            shifted to start at 0, and resampled to its median period if not uniform. Its
            toes and heels, where it has them, label the phases with the ankles.
        z_c: the CoM height given to the motion's `com` [m] (not seen by the sensors).
    """
    t = np.asarray(trajectory.t, dtype=float) - float(trajectory.t[0])
    waist = trajectory.waist_pose
    left, right = np.asarray(trajectory.lfoot, float), np.asarray(trajectory.rfoot, float)
    points = foot_points(trajectory)
    dt = float(np.median(np.diff(t)))
    if not np.allclose(np.diff(t), dt, rtol=1e-6, atol=1e-9):
        grid = np.arange(0.0, t[-1] + 1e-9, dt)

        def resample(a):
            return interp_columns(grid, t, a)

        waist, left, right = resample(waist), resample(left), resample(right)
        points = {p: resample(a) for p, a in points.items()}
        t = grid
    support, double_support = recorded_phases(t, left, right, **points)
    return leader_motion_from_samples(t, waist, left, right, support, double_support, z_c=z_c)


def load_recorded_leader(path, z_c: float) -> LeaderMotion:
    """`recorded_leader_motion` of the trajectory CSV at `path`, with its `_ext` file's toes
    where it has none of its own (`with_ext_points`; TrajectoryError if bad)."""
    return recorded_leader_motion(with_ext_points(read_trajectory_csv(path)), z_c)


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
