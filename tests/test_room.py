"""The room the scanners see (systems/room.py, the segment casting of systems/lrf_scan.py, the
scanner block and the scenario): against independent geometry (marching along rays, segments
built through chosen points, ellipse outlines sampled point by point), and the shipped
experiment-velocity-room against the leader's own path."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from diagrams.scenario import LrfSensorConfig, ScenarioConfig, ScenarioError, SensorConfig, dump_scenario, load_scenario
from diagrams.scenario_doc import annotated_scenario
from systems.leader import generate_leader_motion
from systems.lrf_scan import (
    CODE_LOW_INTENSITY,
    CODE_NO_RETURN,
    ScannerParams,
    cast_scan,
    compose_pose,
    ray_segment_hits,
    simulate_scans,
    unit_directions,
    valid_mask,
)
from systems.lrf_scan_sensor import (
    SEED_SIZE,
    LrfScanner,
    cast_lrf_scan,
    flatten_scans,
    generator_from_uniforms,
    lrf_room,
    lrf_setup,
)
from systems.room import (
    PasserConfig,
    RoomConfig,
    TableConfig,
    WallConfig,
    passer_bodies,
    passer_feet,
    passer_waist,
    passers_truth,
    room_from_config,
    scene_shapes,
    studio_corner,
)

P = ScannerParams()
ROOT = Path(__file__).resolve().parents[1]


def _world_angles(pose):
    return pose[2] + P.beam_angles()


def _points(pose, ranges):
    """World points of the beams that carry a distance."""
    a = _world_angles(pose)
    ok = valid_mask(ranges)
    return np.column_stack([pose[0] + ranges[ok] * np.cos(a[ok]), pose[1] + ranges[ok] * np.sin(a[ok])])


def _segment_distance(points, seg):
    """Distance of points (N, 2) to a segment: projection clamped to its ends (not Cramer's rule)."""
    a, b = np.asarray(seg[:2], float), np.asarray(seg[2:], float)
    e = b - a
    s = np.clip((points - a) @ e / (e @ e), 0.0, 1.0)
    return np.hypot(*(points - (a + s[:, None] * e)).T)


def _golden_min(f, lo, hi, iters=80):
    g = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    for _ in range(iters):
        if f(c) < f(d):
            hi = d
        else:
            lo = c
        c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    return 0.5 * (lo + hi)


def _march(origin, u, segments, circles, t_max=6.0, dt=1e-3):
    """Brute force, first hit along the ray o + t u: the first sample inside a circle (then
    bisection), or the first run of samples within dt of a segment whose minimum of the
    distance is zero (golden section); the nearer of the two. Independent of the closed forms."""
    ts = np.arange(0.0, t_max, dt)
    pts = origin + ts[:, None] * u
    best = np.inf
    if len(circles):
        inside = np.zeros(len(ts), bool)
        for cx, cy, r in circles:
            inside |= np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) <= r
        if inside.any():
            k = int(np.argmax(inside))
            lo, hi = ts[max(k - 1, 0)], ts[k]
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                p = origin + mid * u
                if any(np.hypot(p[0] - cx, p[1] - cy) <= r for cx, cy, r in circles):
                    hi = mid
                else:
                    lo = mid
            best = hi
    for seg in segments:
        d = _segment_distance(pts, seg)
        near = np.flatnonzero(d <= dt)
        if not near.size:
            continue
        runs = np.split(near, np.flatnonzero(np.diff(near) > 1) + 1)
        for run in runs:
            lo, hi = max(ts[run[0]] - dt, 0.0), ts[run[-1]] + dt
            tm = _golden_min(lambda t: _segment_distance((origin + t * u)[None, :], seg)[0], lo, hi)
            if _segment_distance((origin + tm * u)[None, :], seg)[0] < 1e-9:
                best = min(best, tm)
                break
    return best


def test_segment_hits_against_a_march_along_the_rays():
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(5):
        pose = np.r_[rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)]
        segs = np.array([np.r_[pose[:2] + rng.uniform(-4, 4, 2), pose[:2] + rng.uniform(-4, 4, 2)]
                         for _ in range(4)])
        circ = np.array([[*(pose[:2] + rng.uniform(-2, 2, 2)), rng.uniform(0.05, 0.3)]])
        if np.hypot(*(pose[:2] - circ[0, :2])) < circ[0, 2] + 0.05:
            continue  # the scanner outside the body
        ranges, hit = cast_scan(pose, circles=circ, segments=segs, return_hits=True)
        a = _world_angles(pose)
        beams = np.union1d(rng.choice(P.n_beams, 50, replace=False), np.flatnonzero(hit >= 1)[::9])
        for b in beams:
            u = np.array([np.cos(a[b]), np.sin(a[b])])
            # beams within 5 deg of a segment's direction graze it: the march's bracket is poor there
            if any(abs(u[0] * (s[3] - s[1]) - u[1] * (s[2] - s[0])) / np.hypot(s[2] - s[0], s[3] - s[1]) < 0.09
                   for s in segs):
                continue
            t = _march(pose[:2], u, segs, circ)
            if np.isfinite(t) and t <= P.dmax_m:
                assert ranges[b] == pytest.approx(t, abs=1e-6)
                checked += 1
            elif not np.isfinite(t):
                assert ranges[b] == CODE_NO_RETURN * 1e-3
    assert checked > 60  # enough hits were compared, walls and the body both


def test_a_segment_built_through_a_point_is_hit_there_at_its_incidence():
    rng = np.random.default_rng(3)
    origin = np.array([0.3, -0.2])
    dirs = unit_directions(P)
    for _ in range(200):
        b = rng.integers(P.n_beams)
        u = dirs[b]
        t0 = rng.uniform(0.1, 5.0)
        alpha = rng.uniform(np.radians(10), np.radians(170))  # segment direction against the beam
        c, s = np.cos(alpha), np.sin(alpha)
        e = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])
        hit = origin + t0 * u
        seg = np.r_[hit - rng.uniform(0.01, 1.0) * e, hit + rng.uniform(0.01, 1.0) * e]
        t, idx, cos_inc = ray_segment_hits(origin, dirs[b:b + 1], seg[None, :])
        assert t[0] == pytest.approx(t0, abs=1e-9) and idx[0] == 0
        assert cos_inc[0] == pytest.approx(abs(np.sin(alpha)), abs=1e-9)  # cos from the normal
        # the same segment behind the scanner, and one that stops short of the beam, are missed
        back = np.r_[origin - (hit - origin) - e, origin - (hit - origin) + e]
        short = np.r_[hit + 0.01 * e, hit + 1.0 * e]
        assert not np.isfinite(ray_segment_hits(origin, dirs[b:b + 1], back[None, :])[0][0])
        assert not np.isfinite(ray_segment_hits(origin, dirs[b:b + 1], short[None, :])[0][0])


def test_wall_hits_have_the_bodies_noise_and_grazing_dropouts():
    # A wall 2.5 m straight ahead: range noise of sigma = 0.5 x the datasheet's 1 % bound.
    wall = [[2.5, -3.0, 2.5, 3.0]]
    rng = np.random.default_rng(0)
    front = 384 - 44
    params = ScannerParams(p_dropout=0.0, quantum_m=0.0)
    samples = np.array([cast_scan([0, 0, 0], params=params, rng=rng, segments=wall)[front]
                        for _ in range(3000)])
    assert samples.mean() == pytest.approx(2.5, abs=3 * 0.0125 / np.sqrt(3000))
    assert samples.std() == pytest.approx(0.5 * 0.01 * 2.5, rel=0.06)
    # A wall along the beams, 0.1 m to the side: hits at incidence 90 deg - theta from the
    # normal; beyond 88 deg (theta < 2 deg, in range from theta > 1.03 deg) every one drops out.
    side = [[0.02, 0.1, 50.0, 0.1]]
    ideal = cast_scan([0, 0, 0], segments=side)
    noisy = cast_scan([0, 0, 0], rng=np.random.default_rng(1), segments=side)
    theta = P.beam_angles()
    with np.errstate(divide="ignore"):
        on = (theta > 0) & (0.1 / np.tan(theta) > 0.02 + 1e-9) & (0.1 / np.sin(theta) <= P.dmax_m - 0.1)
    assert np.allclose(ideal[on], 0.1 / np.sin(theta[on]), atol=1e-9)
    grazing = on & (theta < np.radians(1.95))
    assert grazing.sum() >= 2 and np.all(noisy[grazing] == CODE_LOW_INTENSITY * 1e-3)
    square = on & (theta > np.radians(15)) & (theta < np.radians(89))
    assert valid_mask(noisy[square]).mean() > 0.97


def test_no_room_and_an_empty_room_cast_the_same_numbers():
    """An empty scene leaves every range and random draw as the leader alone gives them."""
    robot, waist = np.array([0.65, -0.1, 0.1]), np.array([0.2, -0.1, 0.1])
    left, right = np.array([0.2, -0.02]), np.array([0.2, -0.18])
    empty = lambda h: (np.zeros((0, 4)), np.zeros((0, 5)))  # noqa: E731
    a = simulate_scans(robot, waist, left, right, rng=np.random.default_rng(5))
    b = simulate_scans(robot, waist, left, right, rng=np.random.default_rng(5), scene=empty)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert lrf_room(LrfSensorConfig()) is None and RoomConfig().is_empty()
    mounts, body, _ = lrf_setup(LrfSensorConfig())
    c = cast_lrf_scan(robot, waist, left, right, mounts, body, np.random.default_rng(5), 1.0)
    assert all(np.array_equal(a[k], c[k]) for k in a)


def _outline_angles(origin, row, n=20000):
    """Angular extent [min, max] of an ellipse row (cx, cy, phi, ax, ay) seen from origin, from
    points sampled on its outline (it must lie off the direction -x from origin)."""
    cx, cy, phi, ax, ay = row
    s = np.linspace(0, 2 * np.pi, n)
    x, y = ax * np.cos(s), ay * np.sin(s)
    px = cx + np.cos(phi) * x - np.sin(phi) * y
    py = cy + np.sin(phi) * x + np.cos(phi) * y
    ang = np.arctan2(py - origin[1], px - origin[0])
    return ang.min(), ang.max()


def test_a_passer_by_in_front_hides_the_leader_behind_him():
    leader = np.array([2.0, 0.0, np.pi, 0.125, 0.16])  # facing the scanner, 2 m ahead
    passer = PasserConfig(start_m=[1.0, -2.0], end_m=[1.0, 2.0], start_s=0.0, speed_mps=1.0)
    t = 2.12  # he is at (1, 0.12), across the line of sight, a little to its left
    body = passer_bodies(passer, t, 0.95)
    assert body.shape == (1, 5) and np.allclose(body[0, :2], [1.0, 0.12])
    alone, hit_alone = cast_scan([0, 0, 0], ellipses=[leader], return_hits=True)
    both, hit = cast_scan([0, 0, 0], ellipses=np.vstack([leader, body]), return_hits=True)
    ang = P.beam_angles()
    lo, hi = _outline_angles([0, 0], body[0])
    step = P.step_rad
    shadow = (ang > lo + step) & (ang < hi - step)
    assert shadow.sum() > 10
    assert np.all(hit[shadow] == 1)
    hidden = shadow & (hit_alone == 0)  # beams that saw the leader and now stop at the passer-by
    assert hidden.sum() > 10 and np.all(both[hidden] < alone[hidden] - 0.5)
    outside = (ang < lo - step) | (ang > hi + step)
    assert np.array_equal(both[outside], alone[outside])  # the rest of the leader as without him
    # he hides the leader's left part: fewer beams see the leader, none inside his shadow
    assert 0 < (hit == 0).sum() < (hit_alone == 0).sum()
    assert not np.any((hit == 0) & shadow)


def test_a_wall_behind_the_leader_is_seen_only_around_him():
    leader = np.array([1.5, 0.0, np.pi, 0.125, 0.16])
    wall = np.array([[3.0, -2.0, 3.0, 2.0]])
    ranges, hit = cast_scan([0, 0, 0], ellipses=[leader], segments=wall, return_hits=True)
    alone = cast_scan([0, 0, 0], ellipses=[leader])
    ang = P.beam_angles()
    lo, hi = _outline_angles([0, 0], leader)
    step = P.step_rad
    behind = (ang > lo + step) & (ang < hi - step)
    assert np.all(hit[behind] == 0) and np.array_equal(ranges[behind], alone[behind])
    on_wall = (np.abs(3.0 * np.tan(ang)) < 2.0 - 1e-6) & (np.abs(ang) < np.pi / 2)
    around = on_wall & ((ang < lo - step) | (ang > hi + step))
    assert around.sum() > 100
    assert np.allclose(ranges[around], 3.0 / np.cos(ang[around]), atol=1e-9)
    assert np.all(hit[around] == 1)
    assert np.all(ranges[~on_wall & (hit < 0)] == CODE_NO_RETURN * 1e-3)


def _rotated(center, yaw_deg, x, y):
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    return np.array([center[0] + c * x - s * y, center[1] + s * x + c * y])


def test_table_legs_cut_by_the_leg_plane_and_nothing_by_the_waist_plane():
    table = TableConfig(center_m=[-1.0, 1.0], yaw_deg=30.0, length_m=1.0, width_m=0.6)
    room = room_from_config(RoomConfig(tables=[table]))
    segs, legs = scene_shapes(room, 0.0, 0.15)
    assert segs.shape == (0, 4) and legs.shape == (4, 5)
    expected = [_rotated(table.center_m, 30.0, sx * 0.45, sy * 0.25) for sx in (1, -1) for sy in (1, -1)]
    for e in expected:  # each leg centre 5 cm in from both edges, rotated by the yaw
        assert np.min(np.hypot(*(legs[:, :2] - e).T)) < 1e-12
    assert np.allclose(legs[:, 3:], 0.0125)
    for h in (0.95, 1.5):  # above the top: nothing of the table
        s, b = scene_shapes(room, 0.0, h)
        assert s.shape == (0, 4) and b.shape == (0, 5)
    s, b = scene_shapes(room, 0.0, 0.735)  # within the 3 cm top: its four edges, no legs
    assert b.shape == (0, 5) and s.shape == (4, 4)
    assert np.sum(np.hypot(s[:, 2] - s[:, 0], s[:, 3] - s[:, 1])) == pytest.approx(2 * (1.0 + 0.6))
    corners = [_rotated(table.center_m, 30.0, sx * 0.5, sy * 0.3) for sx in (1, -1) for sy in (1, -1)]
    for c in corners:
        assert np.min(np.hypot(*(s[:, :2] - c).T)) < 1e-12
    # the scanners on the robot: the leg scanners see each leg's outline, the waist scanners none
    mounts, body, _ = lrf_setup(LrfSensorConfig())
    robot, waist = np.array([0.65, -0.1, 0.0]), np.array([0.2, -0.1, 0.0])
    scans = cast_lrf_scan(robot, waist, [0.2, -0.02], [0.2, -0.18], mounts, body, None, 0.0, room=room)
    poses = {name: m for name, (_, m) in mounts.named_mounts().items()}
    leg_points = np.vstack([_points(compose_pose(robot, poses[n]), scans[n]) for n in ("legs_0", "legs_1")])
    for cx, cy, _, r, _ in legs:
        d = np.abs(np.hypot(leg_points[:, 0] - cx, leg_points[:, 1] - cy) - r)
        assert d.min() < 1e-9
    waist_points = np.vstack([_points(compose_pose(robot, poses[n]), scans[n]) for n in ("waist_0", "waist_1")])
    near_table = np.hypot(waist_points[:, 0] - table.center_m[0], waist_points[:, 1] - table.center_m[1]) < 0.7
    assert waist_points.shape[0] > 20 and not near_table.any()
    # a top raised into the waist plane is seen by the waist scanners
    high = room_from_config(RoomConfig(tables=[TableConfig(center_m=[-1.0, 1.0], yaw_deg=30.0, length_m=1.0,
                                                           width_m=0.6, top_height_m=0.96)]))
    scans = cast_lrf_scan(robot, waist, [0.2, -0.02], [0.2, -0.18], mounts, body, None, 0.0, room=high)
    pts = np.vstack([_points(compose_pose(robot, poses[n]), scans[n]) for n in ("waist_0", "waist_1")])
    s, _ = scene_shapes(high, 0.0, 0.95)
    on_top = np.min([_segment_distance(pts, seg) for seg in s], axis=0) < 1e-9
    assert on_top.sum() > 10


def test_a_wall_is_seen_by_the_planes_below_its_height():
    low = room_from_config(RoomConfig(walls=[WallConfig(start_m=[-1.0, -2.0], end_m=[-1.0, 2.0], height_m=0.5)]))
    assert scene_shapes(low, 0.0, 0.15)[0].shape == (1, 4)
    assert scene_shapes(low, 0.0, 0.95)[0].shape == (0, 4)
    mounts, body, _ = lrf_setup(LrfSensorConfig())
    robot, waist = np.array([0.65, -0.1, 0.0]), np.array([0.2, -0.1, 0.0])
    scans = cast_lrf_scan(robot, waist, [0.2, -0.02], [0.2, -0.18], mounts, body, None, 0.0, room=low)
    alone = cast_lrf_scan(robot, waist, [0.2, -0.02], [0.2, -0.18], mounts, body, None, 0.0)
    assert np.array_equal(scans["waist_0"], alone["waist_0"])
    assert not np.array_equal(scans["legs_0"], alone["legs_0"])


def test_the_passer_by_walks_with_alternating_legs():
    passer = PasserConfig(start_m=[0.0, 0.0], end_m=[6.0, 8.0], start_s=2.0, speed_mps=1.08,
                          cadence_steps_per_s=1.8, step_width_m=0.12)
    step_m = 0.6  # 1.08 m/s at 1.8 steps/s
    duration = 10.0 / 1.08
    dt = 1e-3
    t = np.arange(2.0, 2.0 + duration, dt)
    left, right = passer_feet(passer, t)
    waist = passer_waist(passer, t)
    u = np.array([0.6, 0.8])
    n = np.array([-0.8, 0.6])
    assert np.allclose(waist[:, :2], np.outer(1.08 * (t - 2.0), u), atol=1e-9)  # straight, constant speed
    assert np.allclose(waist[:, 2], np.arctan2(0.8, 0.6))
    assert np.allclose(left @ n, 0.06) and np.allclose(right @ n, -0.06)  # left foot on the left
    moving = []
    for foot in (left, right):
        v = np.hypot(*np.diff(foot, axis=0).T) / dt
        moving.append(v > 1e-6)
        # each swing carries the foot two steps; between swings it stands still
        starts = np.flatnonzero(np.diff(moving[-1].astype(int)) == 1) + 1
        ends = np.flatnonzero(np.diff(moving[-1].astype(int)) == -1) + 1
        for a in starts:
            b = ends[ends > a]
            if b.size:
                assert np.hypot(*(foot[b[0]] - foot[a - 1])) == pytest.approx(2 * step_m, abs=1e-6)
    both = moving[0] & moving[1]
    assert not both.any()  # never both feet in the air
    # swings alternate left, right, left, ... at the cadence
    events = sorted([(i, "L") for i in np.flatnonzero(np.diff(moving[0].astype(int)) == 1)]
                    + [(i, "R") for i in np.flatnonzero(np.diff(moving[1].astype(int)) == 1)])
    feet = [f for _, f in events]
    assert all(a != b for a, b in zip(feet, feet[1:]))
    assert len(feet) == pytest.approx(1.8 * duration, abs=2)
    # the waist stays over its feet: within a step of their mean along the line
    assert np.all(np.abs(waist[:, :2] @ u - 0.5 * (left + right) @ u) <= step_m)


def test_the_passer_by_is_in_the_room_only_during_his_walk_and_cut_by_height():
    passer = PasserConfig(start_m=[1.0, 2.0], end_m=[4.0, 6.0], start_s=3.0, speed_mps=1.25)  # 5 m in 4 s
    assert np.all(np.isnan(passer_waist(passer, [2.99, 7.01])))
    assert np.allclose(passer_waist(passer, 3.0)[:2], [1.0, 2.0])
    assert np.allclose(passer_waist(passer, 7.0)[:2], [4.0, 6.0])
    assert np.allclose(passer_waist(passer, 5.0)[:2], [2.5, 4.0])
    assert passer_bodies(passer, 2.9, 0.95).shape == (0, 5)
    legs = passer_bodies(passer, 5.0, 0.15)
    assert legs.shape == (2, 5) and np.allclose(legs[:, 3:], 0.04)
    waist = passer_bodies(passer, 5.0, 0.95)
    assert waist.shape == (1, 5) and np.allclose(waist[0, 3:], [0.125, 0.16])
    assert waist[0, 2] == pytest.approx(np.arctan2(4.0, 3.0))
    assert passer_bodies(passer, 5.0, 1.6).shape == (0, 5)  # above his shoulders
    truth = passers_truth(RoomConfig(passers=[passer, passer]), [3.0, 5.0])
    assert truth.shape == (2, 2, 3) and np.allclose(truth[1, 1, :2], [2.5, 4.0])


def test_the_scanner_block_casts_the_room_at_the_scan_time():
    """The LrfScanner's scans are cast_lrf_scan's with the room, at its scan times; the passer-by
    is where passer_waist says at those times."""
    period = 0.028
    passer = PasserConfig(start_m=[-0.6, -1.0], end_m=[-0.6, 2.0], start_s=0.0, speed_mps=1.5)
    room = RoomConfig(walls=[WallConfig(start_m=[-1.5, -3.0], end_m=[-1.5, 3.0])], passers=[passer])
    config = ScenarioConfig()
    config.sensor = SensorConfig(kind="lrf_scan", period_s=period, lrf=LrfSensorConfig(
        room=room, range_noise_scale=0.0, dropout_probability=0.0))
    robot, waist = np.array([0.65, -0.1, 0.0]), np.array([0.2, -0.1, 0.0])
    left, right = np.array([0.2, -0.02, 0.0]), np.array([0.2, -0.18, 0.0])
    uniforms = np.array([0.25, 0.75])
    builder = DiagramBuilder()
    sensor = builder.AddSystem(LrfScanner(config.sensor))
    for name, value in (("waist_pose", waist), ("left_foot", left), ("right_foot", right),
                        ("robot_pose", robot), ("noise_seed", uniforms)):
        src = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(src.get_output_port(0), sensor.GetInputPort(name))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.AdvanceTo(36 * period + 1e-4)  # the passer-by beside the leader, at (-0.6, 0.51) m
    sc = sensor.GetMyContextFromRoot(context)
    t_scan = sensor.GetOutputPort("scan_time").Eval(sc)[0]
    assert t_scan == pytest.approx(36 * period)
    mounts, body, _ = lrf_setup(config.sensor.lrf)
    assert sensor.room is not None and SEED_SIZE == 2
    expected = cast_lrf_scan(robot, waist, left, right, mounts, body, generator_from_uniforms(uniforms),
                             t_scan, (), lrf_room(config.sensor.lrf))
    got = sensor.GetOutputPort("scan").Eval(sc)
    assert np.array_equal(got, flatten_scans(expected, mounts))
    alone = cast_lrf_scan(robot, waist, left, right, mounts, body, generator_from_uniforms(uniforms), t_scan)
    assert not np.array_equal(got, flatten_scans(alone, mounts))
    # the waist scanners' returns off the leader and the wall lie on the passer-by's outline
    # centred where passer_waist puts him at the scan's time (ranges quantized to 1 mm)
    px, py, ph = passer_waist(passer, t_scan)
    pts = np.vstack([_points(compose_pose(robot, m), expected[n])
                     for n, (kind, m) in mounts.named_mounts().items() if kind == "waist"])
    off = (pts[:, 0] > -1.49) & (np.hypot(pts[:, 0] - waist[0], pts[:, 1] - waist[1]) > 0.2)
    c, s = np.cos(ph), np.sin(ph)
    qx = (c * (pts[off, 0] - px) + s * (pts[off, 1] - py)) / 0.125
    qy = (-s * (pts[off, 0] - px) + c * (pts[off, 1] - py)) / 0.16
    assert off.sum() > 10 and np.all(np.abs(np.hypot(qx, qy) - 1.0) < 0.01)


# ---------------------------------------------------------------------------------------
# The shipped scenario.

def _path(seed, duration=30.0):
    config = load_scenario("experiment-velocity-room")
    motion = generate_leader_motion(config.leader, seed, dt_s=0.01, duration_s=duration).arrays()
    w = motion["waist_pose"]
    d = config.controller.d
    ph = w[:, :2] + d * np.column_stack([np.cos(w[:, 2]), np.sin(w[:, 2])])
    return motion["t"], w, ph, np.vstack([w[:, :2], ph, motion["left_foot"][:, :2], motion["right_foot"][:, :2]])


def test_room_scenario_is_experiment_velocity_in_a_room():
    """experiment-velocity in a room, with the one-model waist filter (`ROOM_FOLLOWER`)."""
    from analysis.room_table import ROOM_FOLLOWER

    room = load_scenario("experiment-velocity-room")
    plain = load_scenario("experiment-velocity", [ROOM_FOLLOWER])
    assert not room.sensor.lrf.room.is_empty() and plain.sensor.lrf.room.is_empty()
    room.sensor.lrf.room = RoomConfig()
    room.name = plain.name
    assert dump_scenario(room) == dump_scenario(plain)


@pytest.mark.parametrize("seed", [0, 5])
def test_room_scenario_geometry_against_the_leaders_path(seed):
    config = load_scenario("experiment-velocity-room")
    rc = config.sensor.lrf.room
    t, waist, ph, path = _path(seed)
    # two walls meeting square at a corner (the south one in two pieces around a doorway)
    west, south_a, south_b = (np.array(w.start_m + w.end_m) for w in rc.walls)
    assert np.allclose(west[:2], south_a[:2])
    assert abs(np.dot(west[2:] - west[:2], south_b[2:] - south_b[:2])) < 1e-12
    assert south_a[3] == south_b[1] == south_b[3]  # one line
    for seg in (west, np.r_[south_a[:2], south_b[2:]]):
        assert 1.5 <= _segment_distance(path, seg).min() <= 3.0
    # a table whose four legs stand 1-2 m from the path
    room = room_from_config(rc)
    legs = scene_shapes(room, 0.0, 0.15)[1]
    assert legs.shape[0] == 4 + 0  # no passer-by at t = 0
    for cx, cy, *_ in legs:
        assert 1.0 <= np.hypot(path[:, 0] - cx, path[:, 1] - cy).min() <= 2.0
    assert scene_shapes(room, 0.0, 0.95)[1].shape == (0, 5)  # the waist scanners see no table
    # the passer-by crosses the segment leader-robot once, around t = 10 s, at 1.2 m/s
    (p,) = rc.passers
    assert p.speed_mps == 1.2
    pw = passer_waist(p, t)[:, :2]
    rel, axis = pw - waist[:, :2], ph - waist[:, :2]
    side = np.sign(axis[:, 0] * rel[:, 1] - axis[:, 1] * rel[:, 0])
    along = np.sum(rel * axis, axis=1) / np.sum(axis * axis, axis=1)
    k = np.flatnonzero((side[:-1] * side[1:] < 0) & (along[:-1] >= 0) & (along[:-1] <= 1))
    assert len(k) == 1 and 8.0 <= t[k[0]] <= 12.0
    # he comes in from behind the south wall (through its doorway) and leaves beyond range
    assert p.start_m[1] < south_a[1]
    door = (south_a[2], south_b[0])
    x_at_wall = np.interp(south_a[1], [p.start_m[1], p.end_m[1]], [p.start_m[0], p.end_m[0]])
    assert door[0] + 0.2 < x_at_wall < door[1] - 0.2
    end_time = p.start_s + np.hypot(p.end_m[0] - p.start_m[0], p.end_m[1] - p.start_m[1]) / p.speed_mps
    i = np.searchsorted(t, end_time)
    assert np.hypot(*(np.array(p.end_m) - ph[min(i, len(t) - 1)])) > 5.6


def test_room_scenario_round_trips_and_show_documents_the_room(tmp_path):
    config = load_scenario("experiment-velocity-room")
    path = tmp_path / "resolved.yaml"
    path.write_text(dump_scenario(config))
    again = load_scenario(str(path))
    assert again.sensor.lrf.room == config.sensor.lrf.room
    text = annotated_scenario(config)
    assert "room:" in text and "what else the scanners see" in text
    assert "each {start_m: [x, y], end_m: [x, y], height_m}" in text
    plain = annotated_scenario(load_scenario("experiment-velocity"))
    assert "walls: []" in plain  # empty by default, and shown


@pytest.mark.parametrize("override, needle", [
    ("sensor.lrf.room.walls=[{start_m: [0, 0], end_m: [0, 0]}]", "sensor.lrf.room.walls[0]: start_m and end_m must differ"),
    ("sensor.lrf.room.walls=[{start_m: [0, 0, 1]}]", "sensor.lrf.room.walls[0].start_m must be 2 finite numbers"),
    ("sensor.lrf.room.walls=[{strat_m: [0, 0]}]", "sensor.lrf.room.walls[0].strat_m"),
    ("sensor.lrf.room.walls=[{height_m: -1}]", "sensor.lrf.room.walls[0].height_m must be"),
    ("sensor.lrf.room.walls=[{height_m: tall}]", "sensor.lrf.room.walls[0].height_m"),
    ("sensor.lrf.room.walls=3", "sensor.lrf.room.walls must be a list of walls"),
    ("sensor.lrf.room.walls=[3]", "sensor.lrf.room.walls[0] must be a mapping"),
    ("sensor.lrf.room.doors=[]", "sensor.lrf.room.doors"),
    ("sensor.lrf.room.tables=[{leg_inset_m: 0.5}]", "sensor.lrf.room.tables[0].leg_inset_m must be below"),
    ("sensor.lrf.room.tables=[{top_thickness_m: 0.9}]", "sensor.lrf.room.tables[0].top_thickness_m"),
    ("sensor.lrf.room.tables=[{yaw_deg: .nan}]", "sensor.lrf.room.tables[0].yaw_deg"),
    ("sensor.lrf.room.passers=[{speed_mps: 0}]", "sensor.lrf.room.passers[0].speed_mps"),
    ("sensor.lrf.room.passers=[{}, {shoulder_height_m: 0.5}]", "sensor.lrf.room.passers[1].shoulder_height_m"),
    ("sensor.lrf.room.passers=[{start_m: [1, 2], end_m: [1, 2]}]", "sensor.lrf.room.passers[0]: start_m and end_m"),
])
def test_a_bad_room_entry_is_one_line_naming_the_key(override, needle):
    with pytest.raises(ScenarioError) as info:
        load_scenario("experiment-velocity", [override])
    message = str(info.value)
    assert needle in message and "\n" not in message, message


def test_a_bad_room_in_a_file_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad_room.yaml"
    bad.write_text("sensor:\n  kind: lrf_scan\n  lrf:\n    room:\n      tables: [{center_m: [1.0]}]\n")
    run = subprocess.run([sys.executable, "-m", "pbdr", "show", str(bad)], cwd=ROOT, capture_output=True, text=True)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1
    assert "bad_room.yaml" in lines[0] and "sensor.lrf.room.tables[0].center_m must be 2 finite numbers" in lines[0]


def test_the_studio_corner_is_checked_and_cast():
    room = room_from_config(studio_corner())
    segs, bodies = scene_shapes(room, 10.0, 0.15)
    assert segs.shape == (3, 4) and bodies.shape == (4 + 2, 5)  # walls; table legs and his legs


def test_a_run_logs_the_passer_by_where_the_truth_function_puts_him():
    """End to end through the follow diagram: the waist scanners' logged returns lie on the
    passer-by's outline at `passers_truth(room, measurement_status[:, 1])` (the documented
    recipe), and not where he was two scans before or after."""
    from analysis.runs import simulate

    walk = "sensor.lrf.room.passers=[{start_m: [-0.6, -1.0], end_m: [-0.6, 3.0], start_s: 0.5, speed_mps: 1.2}]"
    config = load_scenario("experiment-velocity-room", ["sim.duration_s=2.5", walk])
    log, _, _ = simulate(scenario=config)
    mounts, _, _ = lrf_setup(config.sensor.lrf)
    names = [n for n, (kind, _) in mounts.named_mounts().items() if kind == "waist"]
    scan_t = log["measurement_status"][:, 1]
    (passer,) = config.sensor.lrf.room.passers
    ax, ay = 0.125, 0.16

    def near(points, t):
        x, y, h = passer_waist(passer, t)
        if np.isnan(x):
            return 0
        c, s = np.cos(h), np.sin(h)
        qx = (c * (points[:, 0] - x) + s * (points[:, 1] - y)) / ax
        qy = (-s * (points[:, 0] - x) + c * (points[:, 1] - y)) / ay
        return int(np.sum(np.abs(np.hypot(qx, qy) - 1.0) * ax < 0.015))

    counts = {0: [], -2: [], 2: []}
    absent = []
    for i in range(1, len(log["t"])):
        rows = np.flatnonzero(np.isclose(log["t"], scan_t[i]))
        if not rows.size or scan_t[i] <= 0:
            continue
        robot = log["robot_pose"][rows[0]]  # the base when the scan was taken
        scans = {n: log["lrf_scan"][i, k * P.n_beams:(k + 1) * P.n_beams] for k, n in enumerate(names)}
        points = np.vstack([_points(compose_pose(robot, mounts.named_mounts()[n][1]), scans[n]) for n in names])
        if scan_t[i] < passer.start_s:
            absent.append(near(points, passer.start_s))
            continue
        for shift in counts:
            counts[shift].append(near(points, scan_t[i] + shift * config.sensor.period_s))
    seen = np.array(counts[0])
    assert len(absent) > 10 and max(absent) == 0  # nothing at his start before he sets off
    assert (seen >= 5).sum() > 20  # seen at his true place in many scans ...
    assert seen.sum() > 3 * max(sum(counts[-2]), sum(counts[2]))  # ... and not 2 scans off
