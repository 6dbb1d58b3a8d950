"""Reading and writing recorded human motion in the trajectory CSV format of DESIGN.md.

Header: `t,pelvis_x,pelvis_y,pelvis_z,pelvis_yaw,lfoot_x,lfoot_y,lfoot_z,rfoot_x,rfoot_y,rfoot_z`,
SI units (s, m, rad), world frame, z up. Bad files raise `TrajectoryError` with one line that
names the file and the problem.
"""

import dataclasses
import io
import os
from pathlib import Path

import numpy as np

COLUMNS = (
    "t",
    "pelvis_x",
    "pelvis_y",
    "pelvis_z",
    "pelvis_yaw",
    "lfoot_x",
    "lfoot_y",
    "lfoot_z",
    "rfoot_x",
    "rfoot_y",
    "rfoot_z",
)
HEADER = ",".join(COLUMNS)


class TrajectoryError(ValueError):
    """A trajectory file that cannot be used; the message names the file and the problem."""


@dataclasses.dataclass
class RecordedTrajectory:
    """A recorded motion.

    Attributes:
        t: (K,) sample times [s], strictly increasing.
        pelvis: (K, 3) pelvis (waist) position in W [m].
        pelvis_yaw: (K,) heading [rad], continuous.
        lfoot: (K, 3) left foot in W [m].
        rfoot: (K, 3) right foot in W [m].
        source: where it came from.
    """

    t: np.ndarray
    pelvis: np.ndarray
    pelvis_yaw: np.ndarray
    lfoot: np.ndarray
    rfoot: np.ndarray
    source: str = ""

    @property
    def dt_s(self) -> float:
        """Median sample period [s]."""
        return float(np.median(np.diff(self.t)))

    @property
    def waist_pose(self) -> np.ndarray:
        """(K, 3) waist pose (x, y, heading) in W."""
        return np.column_stack([self.pelvis[:, 0], self.pelvis[:, 1], self.pelvis_yaw])


def read_trajectory_csv(path) -> RecordedTrajectory:
    """Reads a trajectory CSV.

    Args:
        path: the file.

    Returns:
        The RecordedTrajectory, yaw unwrapped.

    Raises:
        TrajectoryError: missing file or columns, empty file, non-numeric or non-finite values,
            non-increasing time.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TrajectoryError(f"{path}: no such trajectory file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise TrajectoryError(f"{path}: cannot read ({e})") from None
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        raise TrajectoryError(f"{path}: empty file, expected the header {HEADER}")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise TrajectoryError(f"{path}: missing columns {', '.join(missing)}")
    if len(lines) < 2:
        raise TrajectoryError(f"{path}: needs at least two samples, got 0")
    try:
        data = np.loadtxt(io.StringIO("\n".join(lines[1:])), delimiter=",", ndmin=2)
    except ValueError as e:
        raise TrajectoryError(f"{path}: not numeric ({' '.join(str(e).split())})") from None
    if len(lines) < 3:
        raise TrajectoryError(f"{path}: needs at least two samples, got {len(lines) - 1}")
    if data.shape[1] != len(header):
        raise TrajectoryError(f"{path}: rows have {data.shape[1]} values, header has {len(header)}")
    col = {name: data[:, header.index(name)] for name in COLUMNS}
    bad = [name for name in COLUMNS if not np.all(np.isfinite(col[name]))]
    if bad:
        row = int(np.argmax(~np.isfinite(col[bad[0]]))) + 2
        raise TrajectoryError(f"{path}: non-finite value in column {bad[0]} (line {row})")
    t = col["t"]
    steps = np.diff(t)
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 3
        raise TrajectoryError(f"{path}: time is not strictly increasing (line {row})")
    return RecordedTrajectory(
        t=t,
        pelvis=np.column_stack([col["pelvis_x"], col["pelvis_y"], col["pelvis_z"]]),
        pelvis_yaw=np.unwrap(col["pelvis_yaw"]),
        lfoot=np.column_stack([col["lfoot_x"], col["lfoot_y"], col["lfoot_z"]]),
        rfoot=np.column_stack([col["rfoot_x"], col["rfoot_y"], col["rfoot_z"]]),
        source=str(path),
    )


def write_trajectory_csv(path, t, pelvis, pelvis_yaw, lfoot, rfoot) -> None:
    """Writes a trajectory CSV atomically (a temporary file renamed into place).

    Args:
        path: destination.
        t: (K,) times [s].
        pelvis: (K, 3) pelvis position [m].
        pelvis_yaw: (K,) heading [rad].
        lfoot: (K, 3) left foot [m].
        rfoot: (K, 3) right foot [m].
    """
    path = Path(path)
    data = np.column_stack([t, pelvis, pelvis_yaw, lfoot, rfoot])
    tmp = path.with_name(path.name + ".part")
    np.savetxt(tmp, data, delimiter=",", header=HEADER, comments="", fmt="%.6f")
    os.replace(tmp, path)
