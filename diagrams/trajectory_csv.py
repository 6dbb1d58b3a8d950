"""Reading and writing recorded human motion in the trajectory CSV format of DESIGN.md.

Header: `t,pelvis_x,pelvis_y,pelvis_z,pelvis_yaw,lfoot_x,lfoot_y,lfoot_z,rfoot_x,rfoot_y,rfoot_z`,
SI units (s, m, rad), world frame, z up; `lfoot`/`rfoot` are the ankles. Optional, each as a
whole x,y,z triple: `ltoe_*`, `rtoe_*` (the toes' end, the ball of the foot's front) and
`lheel_*`, `rheel_*` (the heels): motion capture has them, and a foot on its toes (a waltz
rise, a salsa pivot) is planted although its ankle is up. Other columns are ignored. Bad files
raise `TrajectoryError` with one line that names the file and the problem.
"""

import dataclasses
import io
import os
from pathlib import Path
from typing import Optional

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
# optional points, each written and read as a whole x, y, z triple
OPTIONAL_POINTS = ("ltoe", "rtoe", "lheel", "rheel")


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
        ltoe, rtoe, lheel, rheel: (K, 3) toes and heels in W [m], or None where the file
            has no such columns.
    """

    t: np.ndarray
    pelvis: np.ndarray
    pelvis_yaw: np.ndarray
    lfoot: np.ndarray
    rfoot: np.ndarray
    source: str = ""
    ltoe: Optional[np.ndarray] = None
    rtoe: Optional[np.ndarray] = None
    lheel: Optional[np.ndarray] = None
    rheel: Optional[np.ndarray] = None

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
    extra = {}
    for point in OPTIONAL_POINTS:
        names = [f"{point}_{c}" for c in "xyz"]
        have = [n in header for n in names]
        if any(have) and not all(have):
            raise TrajectoryError(f"{path}: column {names[have.index(False)]} missing "
                                  f"(the optional {point} needs x, y and z)")
        if all(have):
            extra[point] = names
    used = list(COLUMNS) + [n for names in extra.values() for n in names]
    col = {name: data[:, header.index(name)] for name in used}
    bad = [name for name in used if not np.all(np.isfinite(col[name]))]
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
        **{point: np.column_stack([col[n] for n in names]) for point, names in extra.items()},
    )


def write_trajectory_csv(path, t, pelvis, pelvis_yaw, lfoot, rfoot, **points) -> None:
    """Writes a trajectory CSV atomically (a temporary file renamed into place).

    Args:
        path: destination.
        t: (K,) times [s].
        pelvis: (K, 3) pelvis position [m].
        pelvis_yaw: (K,) heading [rad].
        lfoot: (K, 3) left foot [m].
        rfoot: (K, 3) right foot [m].
        points: optional `ltoe`, `rtoe`, `lheel`, `rheel`: (K, 3) [m] each, or None (not written).
    """
    path = Path(path)
    unknown = sorted(set(points) - set(OPTIONAL_POINTS))
    if unknown:
        raise TypeError(f"write_trajectory_csv: unknown points {unknown}; known: {OPTIONAL_POINTS}")
    extra = [p for p in OPTIONAL_POINTS if points.get(p) is not None]
    header = ",".join(list(COLUMNS) + [f"{p}_{c}" for p in extra for c in "xyz"])
    data = np.column_stack([t, pelvis, pelvis_yaw, lfoot, rfoot] + [points[p] for p in extra])
    tmp = path.with_name(path.name + ".part")
    np.savetxt(tmp, data, delimiter=",", header=header, comments="", fmt="%.6f")
    os.replace(tmp, path)
