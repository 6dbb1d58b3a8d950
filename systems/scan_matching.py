"""The scanner's own motion from its scans, for recordings without odometry.

Pure numpy. A robot that moves through a room sees the room move: without its
pose, the scenery grid (`systems/scan_background.py`) and every "has this person moved"
test would take the room's apparent motion for people's. Where no odometry comes with the
scans (`pbdr perceive` on a bag of a moving robot), each scan is registered to the previous
one by point-to-line ICP (Y. Chen, G. Medioni, "Object modelling by registration of multiple
range images", Image and Vision Computing 1992; in 2D, A. Censi, "An ICP variant using a
point-to-line metric", ICRA 2008): the returns sample surfaces, so a return is matched to the
line through its nearest return of the previous scan and that return's two neighbours along
the scan, and its error is the distance to that line, not to the return (a point sliding along
a wall is no error; point-to-point ICP, Besl and McKay 1992, converges slowly on such
sliding, linearly, where point-to-line does in a few steps). A return's neighbour is the
nearest of the previous returns within `window` of its bearing in the previous scan's order
(the scan is a polar grid: the returns near a point lie at nearby bearings; a projective
association, as polar scan matching does, A. Diosi, L. Kleeman, IROS 2005, instead of a k-d
tree); pairs farther than `max_pair_m` are dropped, and after the first step so are pairs
farther from their line than `trim_sigmas` robust standard deviations of the pairs' distances
(people who walked, surfaces seen from one scan only: a trimmed ICP, D. Chetverikov et al.,
"The Trimmed Iterative Closest Point algorithm", ICPR 2002); each step is the Gauss-Newton
step of the linearised rotation and translation (3 x 3 normal equations), started from the
last motion (a constant-velocity guess). The composed motions
are the scanner's pose in the frame of its first scan: an odometry that drifts slowly, which
is all the scenery grid needs (it forgets in seconds).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np


@dataclasses.dataclass(frozen=True)
class ScanMatchingConfig:
    """ICP settings.

    Attributes:
        max_points: the current scan is thinned to at most this many returns (every k-th, k
            the smallest that does) for the match; the previous scan, matched against, keeps
            all its returns. 200 (every third return of a 768-beam scan of a room) fix the
            motion's three degrees of freedom as well as 300 do (negative_2's registered scans
            overlap as much, a synthetic drive drifts 4 mm either way) at two thirds the cost.
        max_pair_m: nearest neighbours farther apart than this are no pair.
        window: a return is paired with the nearest of the previous returns this many either
            side of its bearing (in the previous scan's order of bearings): 5, +-1.8 deg at
            0.35 deg a beam, more than the constant-velocity guess is off between two scans of
            a robot turning and braking (~1 deg at 7.5 Hz); a return a few beams off on the
            same surface gives the same distance to its line. On negative_2 the registered
            scans overlap as much as with the nearest return from a k-d tree.
        normal_link_m: a return's line is through its two neighbours along the scan when both
            lie within this (the segment break of `systems/leg_detection.py`: farther, they are
            other surfaces); a return without one is matched to no line.
        iterations: at most this many ICP steps a scan: a match settles in 2-5 steps, or
            not at all (its correspondences flip; on negative_2 its pose after 12 steps is
            that after 6 to 2 mm).
        tolerance_m: stop when a step moves the points less than this (1 mm: a hundredth of
            the scenery test's hit margin and of the leg gate).
        trim_sigmas, trim_floor_m: after the first step, a pair farther from its line than
            trim_sigmas robust standard deviations (1.4826 times the median distance) of the
            pairs, and than trim_floor_m (the range noise of a Hokuyo-class scanner, ~1-3 cm:
            within it a pair is never an outlier), is dropped; 0 sigmas = no trimming. On
            negative_2 the trimmed match overlaps the scans 2 s apart more (0.54 vs 0.39 of the
            returns within 5 cm on /left_scan, 0.39 vs 0.16 on /rear_scan).
        min_pairs: fewer pairs and the scan keeps the guessed motion.
        max_step_m, max_step_rad: a match moving the scanner more than this between two scans
            is not believed (the guess is kept).
        damping: the normal equations' diagonal gets this times the number of pairs (a
            corridor, where the lines leave a direction free, keeps its guess along it).
    """

    max_points: int = 200
    max_pair_m: float = 0.3
    window: int = 5
    normal_link_m: float = 0.13
    iterations: int = 6
    tolerance_m: float = 1e-3
    trim_sigmas: float = 3.0
    trim_floor_m: float = 0.02
    min_pairs: int = 20
    max_step_m: float = 0.5
    max_step_rad: float = 0.5
    damping: float = 1e-6


def scan_normals(points: np.ndarray, link_m: float, extra_rows: int = 0) -> np.ndarray:
    """(K + extra_rows, 2) unit normals of returns (K, 2) in beam order: perpendicular to the
    line through each return's two neighbours, NaN where either is farther than link_m (or
    missing), and in the extra rows."""
    k = points.shape[0]
    n = np.full((k + extra_rows, 2), np.nan)
    if k < 3:
        return n
    step = np.diff(points, axis=0)
    near = np.hypot(step[:, 0], step[:, 1]) <= link_m
    t = points[2:] - points[:-2]
    length = np.hypot(t[:, 0], t[:, 1])
    good = near[1:] & near[:-1] & (length > 0.0)
    inv = 1.0 / np.where(good, length, np.nan)
    n[1:k - 1, 0] = -t[:, 1] * inv
    n[1:k - 1, 1] = t[:, 0] * inv
    return n


def _solve_sym3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b for a symmetric positive definite 3 x 3 A (Cholesky, in floats: a numpy
    solve costs more than the arithmetic)."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = A.tolist()
    b0, b1, b2 = b.tolist()
    l00 = math.sqrt(a00)
    l10, l20 = a01 / l00, a02 / l00
    l11 = math.sqrt(a11 - l10 * l10)
    l21 = (a12 - l20 * l10) / l11
    l22 = math.sqrt(a22 - l20 * l20 - l21 * l21)
    y0 = b0 / l00
    y1 = (b1 - l10 * y0) / l11
    y2 = (b2 - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return np.array([x0, x1, x2])


def _pose_matrix(pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([[c, -s, pose[0]], [s, c, pose[1]], [0.0, 0.0, 1.0]])


def _matrix_pose(T: np.ndarray) -> np.ndarray:
    return np.array([T[0, 2], T[1, 2], math.atan2(T[1, 0], T[0, 0])])


def _nearest_in_window(points: np.ndarray, targets: np.ndarray, by_bearing: np.ndarray,
                       order: np.ndarray, window: np.ndarray, max_pair_m: float) -> np.ndarray:
    """(N,) for each point (N, 2) the row of `targets` (K + 1, >= 2; the last row far away) of
    the nearest of the targets whose bearings are within `window` (offsets) of its own in their
    sorted order (`by_bearing` (K,); `order` (K + 2,): K, the rows in that order, K), or K where
    none is within max_pair_m. (Across the +-180 deg seam of a full-turn scanner a point's
    window holds the targets of one side only.)"""
    k = by_bearing.size
    at = np.searchsorted(by_bearing, np.arctan2(points[:, 1], points[:, 0]))[:, None] + window
    rows = order[np.clip(at + 1, 0, k + 1)]  # (N, 2 window); outside the scan: the far row
    dx = targets[rows, 0] - points[:, 0:1]
    dy = targets[rows, 1] - points[:, 1:2]
    d2 = dx * dx + dy * dy
    best = d2.argmin(axis=1)[:, None]
    return np.where(np.take_along_axis(d2, best, 1)[:, 0] <= max_pair_m * max_pair_m,
                    np.take_along_axis(rows, best, 1)[:, 0], k)


# where a bearing's window leaves the scan: a target no point is near
_FAR_M = 1e6


def match_scans(previous: np.ndarray, current: np.ndarray, guess: np.ndarray,
                config: ScanMatchingConfig) -> Optional[np.ndarray]:
    """The current scanner pose (x, y, theta) in the previous scan's frame, or None.

    Args:
        previous, current: (K, 2) returns in each scan's own frame, in beam order.
        guess: (3,) initial pose.
    """
    c = config
    if previous.shape[0] < c.min_pairs or current.shape[0] < c.min_pairs:
        return None
    src = current[:: -(-current.shape[0] // c.max_points)]
    k = previous.shape[0]
    # rows [x, y, normal x, normal y] of the previous returns; the index "none" (k) reads the
    # last row: far away, no normal
    targets = np.empty((k + 1, 4))
    targets[:-1, :2] = previous
    targets[-1, :2] = _FAR_M
    targets[:, 2:] = scan_normals(previous, c.normal_link_m, extra_rows=1)
    # the previous returns in the order of their bearings, for the window around a bearing
    bearing = np.arctan2(previous[:, 1], previous[:, 0])
    order = np.argsort(bearing, kind="stable")
    by_bearing = bearing[order]
    order = np.concatenate([[k], order, [k]])
    window = np.arange(-c.window, c.window)
    # the pose as floats: cos, sin, x, y
    ca, sa, tx, ty = math.cos(guess[2]), math.sin(guess[2]), float(guess[0]), float(guess[1])
    # the farthest return from the scanner: a rotation by a moves no point farther than a times it
    reach_m = math.sqrt(float(np.einsum("ij,ij->i", src, src).max())) + math.hypot(tx, ty)
    moved = np.empty_like(src)
    for it in range(c.iterations):
        np.multiply(src[:, 0], ca, out=moved[:, 0])
        moved[:, 0] -= sa * src[:, 1]
        moved[:, 0] += tx
        np.multiply(src[:, 0], sa, out=moved[:, 1])
        moved[:, 1] += ca * src[:, 1]
        moved[:, 1] += ty
        j = _nearest_in_window(moved, targets, by_bearing, order, window, c.max_pair_m)
        g = targets[j]
        ok = g[:, 2] == g[:, 2]  # a pair, on a line (a pair farther than max_pair_m has j = none)
        n_ok = int(np.count_nonzero(ok))
        if n_ok < c.min_pairs:
            return None
        m, g = moved[ok], g[ok]
        # rows [d e / d (rotation about the origin, x, y), e]: e the distance to the line
        J = np.empty((n_ok, 4))
        np.multiply(m[:, 0], g[:, 3], out=J[:, 0])
        J[:, 0] -= m[:, 1] * g[:, 2]
        J[:, 1:3] = g[:, 2:]
        g[:, :2] -= m
        np.einsum("ij,ij->i", g[:, 2:], g[:, :2], out=J[:, 3])
        J[:, 3] *= -1.0
        if it > 0 and c.trim_sigmas > 0:
            e = np.abs(J[:, 3])
            median = float(np.partition(e, n_ok // 2)[n_ok // 2])
            inlier = e <= max(c.trim_sigmas * 1.4826 * median, c.trim_floor_m)
            n_in = int(np.count_nonzero(inlier))
            if c.min_pairs <= n_in < n_ok:
                J = J[inlier]
        A = J.T @ J  # the normal equations (top left 3 x 3) and their right-hand side
        x = _solve_sym3(A[:3, :3] + c.damping * J.shape[0] * np.eye(3), -A[:3, 3])
        # the step (rotation x0 about the origin, then translation x1, x2) after the pose
        cs, sn = math.cos(x[0]), math.sin(x[0])
        ca, sa = cs * ca - sn * sa, sn * ca + cs * sa
        tx, ty = cs * tx - sn * ty + x[1], sn * tx + cs * ty + x[2]
        # at most how far any point moved in this step
        if abs(x[0]) * reach_m + math.hypot(x[1], x[2]) < c.tolerance_m:
            break
    pose = np.array([tx, ty, math.atan2(sa, ca)])
    if np.hypot(pose[0], pose[1]) > c.max_step_m or abs(pose[2]) > c.max_step_rad:
        return None
    return pose


class ScanOdometry:
    """The scanner's pose in the frame of its first scan, from scan-to-scan matches."""

    def __init__(self, config: Optional[ScanMatchingConfig] = None):
        self.config = config or ScanMatchingConfig()
        self.reset()

    def reset(self) -> None:
        self._previous: Optional[np.ndarray] = None
        self._pose = _pose_matrix(np.zeros(3))
        self._step = np.zeros(3)

    def update(self, points: np.ndarray) -> np.ndarray:
        """The pose (3,) of the scan whose returns are `points` (K, 2) in the scanner frame,
        in beam order."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if self._previous is not None:
            step = match_scans(self._previous, pts, self._step, self.config)
            if step is None:
                step = self._step  # no match: the last motion goes on
            self._step = step
            self._pose = self._pose @ _pose_matrix(step)
        self._previous = pts
        return _matrix_pose(self._pose)
