"""systems/scan_matching.py: the scanner's motion from its scans, against motions set here."""

import math

import numpy as np

from systems.scan_matching import ScanMatchingConfig, ScanOdometry, match_scans, scan_normals
from leg_scan_synth import GEOMETRY


def _room_points(pose, rng):
    """Returns (K, 2) of a room (walls of a 6 x 8 m box, 12 poles) seen from `pose` (x, y, th)
    in W, in the scanner's frame, by marching each beam to its first hit (1 mm steps near)."""
    walls = [((-2.0, -3.0), (4.0, -3.0)), ((4.0, -3.0), (4.0, 5.0)), ((4.0, 5.0), (-2.0, 5.0)),
             ((-2.0, 5.0), (-2.0, -3.0))]
    poles = np.column_stack([rng.uniform(-1.5, 3.5, 12), rng.uniform(-2.5, 4.5, 12)])
    a = GEOMETRY.beam_angles() + pose[2]
    d = np.column_stack([np.cos(a), np.sin(a)])
    o = np.asarray(pose[:2], dtype=float)
    best = np.full(len(a), np.inf)
    for (p, q) in walls:
        p, q = np.asarray(p), np.asarray(q)
        e = q - p
        den = d[:, 0] * (-e[1]) - d[:, 1] * (-e[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((p - o)[0] * (-e[1]) - (p - o)[1] * (-e[0])) / den
            s = (d[:, 0] * (p - o)[1] - d[:, 1] * (p - o)[0]) / den
        ok = (t > 0) & (s >= 0) & (s <= 1)
        best = np.where(ok & (t < best), t, best)
    for c in poles:  # 5 cm poles
        w = c - o
        b = d @ w
        disc = b * b - (w @ w - 0.05 ** 2)
        t = b - np.sqrt(np.maximum(disc, 0.0))
        best = np.where((disc > 0) & (t > 0) & (t < best), t, best)
    r = best + rng.normal(0.0, 0.005, best.shape)
    ok = np.isfinite(r) & (r < GEOMETRY.range_max_m)
    ang = GEOMETRY.beam_angles()[ok]
    return np.column_stack([np.cos(ang), np.sin(ang)]) * r[ok, None]


def test_normals_are_perpendicular_to_the_scan_and_missing_across_a_break():
    x = np.linspace(0.0, 1.0, 11)
    wall = np.column_stack([x, np.full(11, 2.0)])  # along x, 10 cm apart
    far = np.array([[3.0, 2.0]])  # 2 m beyond the wall's end: another surface
    n = scan_normals(np.vstack([wall, far]), 0.13, extra_rows=1)
    np.testing.assert_allclose(np.abs(n[1:10]), [[0.0, 1.0]] * 9, atol=1e-12)
    assert np.isnan(n[[0, 10, 11, 12]]).all()  # the ends, the return before the break, the extra row


def test_something_that_moved_between_the_scans_does_not_move_the_match():
    """An 80 cm wide flat thing (someone carrying a board) 20 cm farther away on the second
    scan: its returns pair with its old ones along the line of sight, 20 cm off their lines;
    the trimmed match leaves them out, the untrimmed one is pulled by centimetres."""
    seed = int(np.random.default_rng(2).integers(1 << 30))
    a, b = np.zeros(3), np.array([0.08, 0.03, -0.04])

    def board(x, pose):
        pts = np.column_stack([np.full(60, x), np.linspace(-0.4, 0.4, 60)])
        c, s = math.cos(pose[2]), math.sin(pose[2])
        d = pts - pose[:2]
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])

    prev = np.vstack([_room_points(a, _Rng(seed, 0)), board(1.5, a)])
    cur = np.vstack([_room_points(b, _Rng(seed, 1)), board(1.7, b)])
    step = match_scans(prev, cur, np.zeros(3), ScanMatchingConfig())
    assert np.hypot(*(step[:2] - b[:2])) < 0.005 and abs(step[2] - b[2]) < math.radians(0.1)
    pulled = match_scans(prev, cur, np.zeros(3), ScanMatchingConfig(trim_sigmas=0.0))
    assert np.hypot(*(pulled[:2] - b[:2])) > 0.01


def test_one_match_finds_a_step_of_the_scanner():
    rng = np.random.default_rng(1)
    a, b = np.zeros(3), np.array([0.12, -0.05, 0.08])
    seed = int(rng.integers(1 << 30))
    prev = _room_points(a, _Rng(seed, 0))
    cur = _room_points(b, _Rng(seed, 1))  # the poles stay put, the noise is new
    step = match_scans(prev, cur, np.zeros(3), ScanMatchingConfig())
    assert step is not None
    assert np.hypot(*(step[:2] - b[:2])) < 0.01 and abs(step[2] - b[2]) < math.radians(0.5)


def test_the_odometry_follows_a_turning_drive_within_five_percent():
    seed = 7
    odo = ScanOdometry()
    poses = [np.array([0.05 * k, 0.02 * k, 0.03 * k]) for k in range(40)]  # 0.5 m/s, 17 deg/s at 10 Hz
    est = None
    for k, pose in enumerate(poses):
        pts = _room_points(pose, _Rng(seed, k))
        est = odo.update(pts)
    # within 5 % of the distance driven and of the angle turned (the drift of a wheel odometry)
    assert np.hypot(*(est[:2] - poses[-1][:2])) < 0.05 * np.hypot(*poses[-1][:2])
    assert abs(est[2] - poses[-1][2]) < 0.05 * abs(poses[-1][2])


class _Rng:
    """Poles from one generator, range noise from another (the room stays, the noise changes)."""

    def __init__(self, seed, k):
        self._poles = np.random.default_rng(seed)
        self._noise = np.random.default_rng([seed, k])

    def uniform(self, *a, **kw):
        return self._poles.uniform(*a, **kw)

    def normal(self, *a, **kw):
        return self._noise.normal(*a, **kw)
