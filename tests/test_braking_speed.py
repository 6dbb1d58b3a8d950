"""The closed forms of the braking code in systems/mpc_qp.py against the bisections they
replaced, and rollouts of the brake.

`braking_acceleration`, `_stopping_velocity`, `CommandBounds.braking_safe_interval`,
`project_first_command` and `brake_command` used to bisect (60 and 40 iterations) and loop;
those implementations are kept below, unchanged, as plain functions (the `ref_` ones, also
imported by benchmarks/bench_braking.py). The new code must return the same to 1e-9 on
random cases that include the edge cases (velocities at, just inside and beyond +-v_max,
zero velocity, accelerations at +-a_max and at multiples of the jerk step, whole intervals
safe, none safe, lo == up, both command kinds, with and without the jerk bound); the brake
must still keep every bound and stop without overshooting zero velocity, and the projection
keep a braking-safe part in every step's set.
"""

import math
import zlib

import numpy as np
import pytest

from systems.command_bounds import (EMPTY_TOLERANCE, CommandBounds, KinematicBounds, _stopping_velocity, braking_acceleration)
from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND

TABLE_IV = KinematicBounds(np.array([1.5, 1.5, math.pi]), np.array([3.0, 3.0, 2 * math.pi]),
                           np.array([105.0, 105.0, math.radians(25200.0)]), True)
KINDS = (VELOCITY_COMMAND, ACCELERATION_COMMAND)
TOL = 1e-9  # on commands; the bisections converged to ~1e-12 of their intervals
CASES = 1500  # per parameter combination


# ---------------------------------------------------------------------------------------
# Reference: the bisection implementations systems/mpc_qp.py had before the closed forms,
# as plain functions (`cb` is the `CommandBounds` whose method they were): the code copied
# unchanged, docstrings and comments left out. `ref_first_command_limits` (unchanged in
# systems/) is copied too, so that the reference stands alone.

def ref_first_command_limits(cb, v_r=None, u_prev1=None, u_prev2=None):
    # unchanged by the rewrite: the live method is its own reference
    return cb.first_command_limits(v_r, u_prev1, u_prev2)


def ref_project_first_command(cb, u_desired, v_r=None, u_prev1=None, u_prev2=None):
    desired = np.asarray(u_desired, float)
    limits = ref_first_command_limits(cb, v_r, u_prev1, u_prev2)
    lo = np.max([l for _, l, _ in limits], axis=0)
    up = np.min([u for _, _, u in limits], axis=0)
    u = np.clip(desired, lo, up)
    empty = lo > up + EMPTY_TOLERANCE * (1.0 + np.abs(up))
    if cb.bounds.use_jerk:
        s_lo, s_up = ref_braking_safe_interval(cb, lo, up, v_r, u_prev1)
        ok = s_lo <= s_up
        u = np.where(ok, np.clip(desired, s_lo, s_up), u)
    if np.any(empty):
        rate = [(l, h) for name, l, h in limits if name != "vel"]
        (v_lo, v_up), = [(l, h) for name, l, h in limits if name == "vel"]
        r_lo = np.max([l for l, _ in rate], axis=0)
        r_up = np.min([h for _, h in rate], axis=0)
        a_lo, a_up = rate[0]
        rate_ok = r_lo <= r_up + EMPTY_TOLERANCE * (1.0 + np.abs(r_up))
        near_vel = np.clip(desired, v_lo, v_up)
        target = np.where(rate_ok, np.clip(near_vel, np.minimum(r_lo, r_up), r_up),
                          np.clip(near_vel, a_lo, a_up))
        u = np.where(empty, target, u)
    return u, empty


def ref_braking_safe_interval(cb, lo, up, v_r=None, u_prev1=None):
    b, dt = cb.bounds, cb.dt
    u1 = np.zeros(3) if u_prev1 is None else np.asarray(u_prev1, float)
    J = b.j_max * dt * dt
    if cb.command_kind == VELOCITY_COMMAND:
        w_of = lambda u: u
        d_of = lambda u: u - u1
    else:
        v = np.zeros(3) if v_r is None else np.asarray(v_r, float)
        w_of = lambda u: v + u * dt
        d_of = lambda u: u * dt

    def S(delta):
        d = np.maximum(delta, 0.0)
        n = np.floor(d / J)
        return n * d - J * n * (n + 1) / 2.0

    margin = 1e-10 * (1.0 + b.v_max)
    upper_ok = lambda u: w_of(u) + S(d_of(u)) <= b.v_max - margin
    lower_ok = lambda u: w_of(u) - S(-d_of(u)) >= -b.v_max + margin
    s_up = ref_bisect(lo, up, upper_ok, keep_low=True)
    s_lo = ref_bisect(lo, up, lower_ok, keep_low=False)
    return s_lo, s_up


def ref_bisect(lo, up, ok, keep_low):
    lo = np.array(lo, float)
    up = np.array(up, float)
    if keep_low:
        good, bad = lo.copy(), up.copy()
        full = ok(up)
        none = ~ok(lo)
    else:
        good, bad = up.copy(), lo.copy()
        full = ok(lo)
        none = ~ok(up)
    for _ in range(40):
        mid = 0.5 * (good + bad)
        m = ok(mid)
        good = np.where(m, mid, good)
        bad = np.where(m, bad, mid)
    if keep_low:
        out = np.where(full, up, good)
        return np.where(none, -np.inf, out)
    out = np.where(full, lo, good)
    return np.where(none, np.inf, out)


def ref_brake_command(cb, v_r=None, u_prev1=None, u_prev2=None):
    b, dt = cb.bounds, cb.dt
    u1 = np.zeros(3) if u_prev1 is None else np.asarray(u_prev1, float)
    u2 = np.zeros(3) if u_prev2 is None else np.asarray(u_prev2, float)
    if cb.command_kind == VELOCITY_COMMAND:
        v, a = u1, (u1 - u2) / dt
    else:
        v, a = (np.zeros(3) if v_r is None else np.asarray(v_r, float)), u1
    j_max = b.j_max if b.use_jerk else None
    a_next = ref_braking_acceleration(v, a, dt, b.a_max, j_max)
    desired = u1 + a_next * dt if cb.command_kind == VELOCITY_COMMAND else a_next
    return ref_project_first_command(cb, desired, v_r, u_prev1, u_prev2)[0]


def ref_stopping_velocity(v, a_next, dt, j_max):
    total = v + a_next * dt
    steps = np.ceil(np.maximum(0.0, -a_next) / (j_max * dt) - 1e-12)
    for i in range(1, int(np.max(steps)) + 1 if steps.size else 1):
        total = total + dt * np.minimum(0.0, a_next + i * j_max * dt)
    return total


def ref_braking_acceleration(v, a, dt, a_max, j_max=None, iterations=60):
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    a_max = np.asarray(a_max, dtype=float)
    if j_max is None:
        return -np.sign(v) * np.minimum(a_max, np.abs(v) / dt)
    j_max = np.asarray(j_max, dtype=float)
    sign = np.where(v < 0.0, -1.0, 1.0)
    v, a = sign * v, sign * a
    lo = np.maximum(-a_max, a - j_max * dt)
    hi = np.maximum(lo, np.minimum(a_max, a + j_max * dt))
    left, right = lo.copy(), hi.copy()
    for _ in range(iterations):
        mid = 0.5 * (left + right)
        ok = ref_stopping_velocity(v, mid, dt, j_max) >= 0.0
        right = np.where(ok, mid, right)
        left = np.where(ok, left, mid)
    out = np.where(ref_stopping_velocity(v, lo, dt, j_max) >= 0.0, lo, right)
    return sign * out


# ---------------------------------------------------------------------------------------
# Random cases: rows of (3,) states with per-row bounds, a share of them at edge values.

def _specials(rng, x, values, share=0.35):
    """x with about `share` of its entries replaced by entries of `values` (each (n, 3) or
    broadcastable), chosen at random."""
    values = [np.broadcast_to(np.asarray(v, float), x.shape) for v in values]
    pick = rng.integers(0, len(values), x.shape)
    special = np.choose(pick, values)
    return np.where(rng.uniform(size=x.shape) < share, special, x)


def random_bounds(rng, n, use_jerk):
    """(n, 3) bounds around Table IV's, j_max down to 1/20 (long jerk ramps)."""
    return KinematicBounds(TABLE_IV.v_max * rng.uniform(0.3, 3.0, (n, 3)),
                           TABLE_IV.a_max * rng.uniform(0.3, 3.0, (n, 3)),
                           TABLE_IV.j_max * rng.uniform(0.05, 3.0, (n, 3)), use_jerk)


def random_velocity(rng, b):
    v = rng.uniform(-1.3, 1.3, b.v_max.shape) * b.v_max
    return _specials(rng, v, [0.0, b.v_max, -b.v_max, b.v_max * (1 - 1e-10), -b.v_max * (1 - 1e-10),
                              1.05 * b.v_max, -1.05 * b.v_max, 1e-13, -1e-13])


def random_acceleration(rng, b, dt):
    a = rng.uniform(-1.2, 1.2, b.a_max.shape) * b.a_max
    k = rng.integers(1, 4, b.a_max.shape)
    return _specials(rng, a, [0.0, b.a_max, -b.a_max, k * b.j_max * dt, -k * b.j_max * dt,
                              b.a_max * (1 - 1e-12), -b.a_max * (1 - 1e-12)])


def random_state(rng, kind, b, dt):
    """(v_r, u_prev1, u_prev2), each (n, 3): at the velocity level v_r = u_prev1 (the last
    commanded velocity) and (u1 - u2)/dt the acceleration; at the acceleration level the
    measured velocity and the last two accelerations."""
    v = random_velocity(rng, b)
    a = random_acceleration(rng, b, dt)
    if kind == VELOCITY_COMMAND:
        return v, v, v - a * dt
    jerk = rng.uniform(-1.2, 1.2, a.shape) * b.j_max
    jerk = _specials(rng, jerk, [0.0, b.j_max, -b.j_max])
    return v, a, a - jerk * dt


def row_bounds(b, i):
    return KinematicBounds(b.v_max[i], b.a_max[i], b.j_max[i], b.use_jerk)


def assert_same(new, ref, tol=TOL):
    """Equal infinite markers, finite values within tol."""
    new, ref = np.asarray(new, float), np.asarray(ref, float)
    assert new.shape == ref.shape
    inf = np.isinf(ref)
    np.testing.assert_array_equal(np.isinf(new), inf)
    np.testing.assert_array_equal(new[inf], ref[inf])
    np.testing.assert_allclose(new[~inf], ref[~inf], rtol=0.0, atol=tol)


def _seed(*parts):
    """A fixed seed per test and parameters."""
    return zlib.crc32(repr(parts).encode())


DTS = (0.01, 0.004)


# ---------------------------------------------------------------------------------------
# New against reference.

@pytest.mark.parametrize("dt", DTS)
def test_the_stopping_velocity_is_the_loop_it_replaced(dt):
    rng = np.random.default_rng(_seed("stop", dt))
    b = random_bounds(rng, CASES, True)
    v = random_velocity(rng, b)
    a = random_acceleration(rng, b, dt)
    np.testing.assert_allclose(_stopping_velocity(v, a, dt, b.j_max),
                               ref_stopping_velocity(v, a, dt, b.j_max), rtol=0, atol=1e-12)


@pytest.mark.parametrize("dt", DTS)
@pytest.mark.parametrize("use_jerk", [True, False])
def test_braking_acceleration_matches_the_bisection(use_jerk, dt):
    rng = np.random.default_rng(_seed("accel", use_jerk, dt))
    b = random_bounds(rng, CASES, use_jerk)
    v = random_velocity(rng, b)
    a = random_acceleration(rng, b, dt)
    j = b.j_max if use_jerk else None
    ref = ref_braking_acceleration(v, a, dt, b.a_max, j)
    assert_same(braking_acceleration(v, a, dt, b.a_max, j), ref)  # all rows at once
    for i in range(CASES):  # row by row, the (3,) path the brake uses
        assert_same(braking_acceleration(v[i], a[i], dt, b.a_max[i], None if j is None else j[i]), ref[i])
    if use_jerk:  # the cases reach both ends of the reachable interval and its inside
        lo = np.maximum(-b.a_max, np.where(v < 0, -a, a) - b.j_max * dt)
        mirrored = np.where(v < 0, -ref, ref)
        assert np.mean(mirrored == lo) > 0.1 and np.mean(mirrored > lo + 1e-6) > 0.03


def _intervals(rng, cb, lo, up):
    """[lo, up] of the first command, random sub-intervals around it, single points, wide
    intervals (never wholly safe) and ones reversed by less than EMPTY_TOLERANCE."""
    n = lo.shape[0]
    scale = cb.bounds.v_max if cb.command_kind == VELOCITY_COMMAND else cb.bounds.a_max
    mid = np.where(np.isfinite(0.5 * (lo + up)), 0.5 * (lo + up), 0.0)
    ends = np.sort(mid + rng.uniform(-1.5, 1.5, (2, n, 3)) * scale, axis=0)
    point = mid + rng.uniform(-1.0, 1.0, (n, 3)) * scale
    wide = 10.0 * scale
    tiny = 0.5 * EMPTY_TOLERANCE * (1.0 + np.abs(up))
    return [(lo, up), (ends[0], ends[1]), (point, point), (-wide, wide), (up + tiny, up)]


@pytest.mark.parametrize("dt", DTS)
@pytest.mark.parametrize("kind", KINDS)
def test_braking_safe_interval_matches_the_bisection(kind, dt):
    rng = np.random.default_rng(_seed("safe", kind, dt))
    b = random_bounds(rng, CASES, True)
    v, u1, u2 = random_state(rng, kind, b, dt)
    cb = CommandBounds(kind, dt, b)
    limits = ref_first_command_limits(cb, v, u1, u2)
    lo0 = np.max([l for _, l, _ in limits], axis=0)
    up0 = np.min([u for _, _, u in limits], axis=0)
    seen = {"marker": 0, "whole": 0, "inside": 0}
    for lo, up in _intervals(rng, cb, lo0, up0):
        ref_lo, ref_up = ref_braking_safe_interval(cb, lo, up, v, u1)
        new_lo, new_up = cb.braking_safe_interval(lo, up, v, u1)  # all rows at once
        assert_same(new_lo, ref_lo)
        assert_same(new_up, ref_up)
        for i in range(0, CASES, 3):  # row by row
            row = CommandBounds(kind, dt, row_bounds(b, i))
            r_lo, r_up = row.braking_safe_interval(lo[i], up[i], v[i], u1[i])
            assert_same(r_lo, ref_lo[i])
            assert_same(r_up, ref_up[i])
        for end, whole in ((ref_up, up), (ref_lo, lo)):
            marker, full = np.isinf(end), end == whole
            seen["marker"] += marker.sum()
            seen["whole"] += (full & ~marker).sum()
            seen["inside"] += (~full & ~marker).sum()
    assert min(seen.values()) > 0.05 * sum(seen.values()), seen


@pytest.mark.parametrize("dt", DTS)
@pytest.mark.parametrize("use_jerk", [True, False])
@pytest.mark.parametrize("kind", KINDS)
def test_project_first_command_matches_the_bisection(kind, use_jerk, dt):
    rng = np.random.default_rng(_seed("project", kind, use_jerk, dt))
    b = random_bounds(rng, CASES, use_jerk)
    v, u1, u2 = random_state(rng, kind, b, dt)
    scale = b.v_max if kind == VELOCITY_COMMAND else b.a_max
    desired = _specials(rng, rng.uniform(-3.0, 3.0, u1.shape) * scale,
                        [0.0, scale, -scale, u1, 3.0 * scale, -3.0 * scale])
    cb = CommandBounds(kind, dt, b)
    ref_u, ref_empty = ref_project_first_command(cb, desired, v, u1, u2)
    new_u, new_empty = cb.project_first_command(desired, v, u1, u2)
    np.testing.assert_array_equal(new_empty, ref_empty)
    assert_same(new_u, ref_u)
    for i in range(CASES):
        row = CommandBounds(kind, dt, row_bounds(b, i))
        u, empty = row.project_first_command(desired[i], v[i], u1[i], u2[i])
        np.testing.assert_array_equal(empty, ref_empty[i])
        assert_same(u, ref_u[i])
    assert ref_empty.any() and not ref_empty.all()


@pytest.mark.parametrize("dt", DTS)
@pytest.mark.parametrize("use_jerk", [True, False])
@pytest.mark.parametrize("kind", KINDS)
def test_brake_command_matches_the_bisection(kind, use_jerk, dt):
    rng = np.random.default_rng(_seed("brake", kind, use_jerk, dt))
    b = random_bounds(rng, CASES, use_jerk)
    v, u1, u2 = random_state(rng, kind, b, dt)
    cb = CommandBounds(kind, dt, b)
    ref = ref_brake_command(cb, v, u1, u2)
    assert_same(cb.brake_command(v, u1, u2), ref)
    for i in range(CASES):
        row = CommandBounds(kind, dt, row_bounds(b, i))
        assert_same(row.brake_command(v[i], u1[i], u2[i]), ref[i])


@pytest.mark.parametrize("kind", KINDS)
def test_the_defaults_for_missing_inputs_are_unchanged(kind):
    cb = CommandBounds(kind, 0.01, TABLE_IV)
    u1 = np.array([1.4, -0.7, 3.0]) if kind == VELOCITY_COMMAND else np.array([2.9, -1.0, 6.0])
    for args in [(None, None, None), (None, u1, None), (u1, None, None), (None, u1, 0.9 * u1)]:
        assert_same(cb.brake_command(*args), ref_brake_command(cb, *args))
        u, empty = cb.project_first_command(-3.0 * u1, *args)
        ref_u, ref_empty = ref_project_first_command(cb, -3.0 * u1, *args)
        assert_same(u, ref_u)
        np.testing.assert_array_equal(empty, ref_empty)
        lo, up = cb.first_command_interval(*args)
        for new, ref in zip(cb.braking_safe_interval(lo, up, args[0], args[1]),
                            ref_braking_safe_interval(cb, lo, up, args[0], args[1])):
            assert_same(new, ref)


# ---------------------------------------------------------------------------------------
# Rollouts of the brake: recursively feasible, and at rest without overshoot.

def _step(kind, dt, v, u1, u):
    """(velocity, acceleration) after command u (velocity level: v = u)."""
    if kind == VELOCITY_COMMAND:
        return u, (u - u1) / dt
    return v + u * dt, u


def _avoidable(v, a, dt, b):
    """Per axis: can the stop from (v, a) avoid crossing zero velocity? (The least
    decelerating reachable acceleration stops with the velocity's sign kept.)"""
    sign = np.where(v < 0.0, -1.0, 1.0)
    least = np.minimum(b.a_max, sign * a + b.j_max * dt)
    return ref_stopping_velocity(sign * v, least, dt, b.j_max) >= 0.0


@pytest.mark.parametrize("use_jerk", [True, False])
@pytest.mark.parametrize("kind", KINDS)
def test_the_brake_keeps_every_bound_and_stops_without_overshoot(kind, use_jerk):
    dt = 0.01
    rng = np.random.default_rng(_seed("rollout", kind, use_jerk))
    crossings = near_v_max = 0
    for start in range(40):
        b = KinematicBounds(TABLE_IV.v_max * rng.uniform(0.5, 1.5, 3), TABLE_IV.a_max * rng.uniform(0.7, 1.5, 3),
                            TABLE_IV.j_max * rng.uniform(0.5, 2.0, 3), use_jerk)
        cb = CommandBounds(kind, dt, b)
        scale = b.v_max if kind == VELOCITY_COMMAND else b.a_max
        # a reachable start: the projection (itself recursively feasible) fed wild commands
        u1 = u2 = v = np.zeros(3)
        desired = np.zeros(3)
        steps = rng.integers(1, 200)
        for k in range(steps + (80 if start % 2 else 0)):
            if k < steps and rng.uniform() < 0.05:  # held ~20 steps: long enough to reach v_max
                desired = rng.choice([-3, -1, 0, 1, 3]) * scale * rng.uniform(0.5, 1.0, 3)
            if k == steps:  # every other start: then at full speed
                desired = 3.0 * scale * rng.choice([-1.0, 1.0], 3)
            u, empty = cb.project_first_command(desired, v, u1, u2)
            assert not empty.any()
            v, _ = _step(kind, dt, v, u1, u)
            u2, u1 = u1, u
        a = (u1 - u2) / dt if kind == VELOCITY_COMMAND else u1
        v0, avoidable = v.copy(), _avoidable(v, a, dt, b)
        near_v_max += np.sum(np.abs(v0) > 0.99 * b.v_max)
        sign = np.sign(v0)
        crossed = np.zeros(3, bool)
        for _ in range(200):
            u = cb.brake_command(v, u1, u2)
            v_next, a_next = _step(kind, dt, v, u1, u)
            jerk = (a_next - a) / dt
            assert np.all(np.abs(v_next) <= b.v_max + 1e-9)
            assert np.all(np.abs(a_next) <= b.a_max * (1 + 1e-6))
            if use_jerk:
                assert np.all(np.abs(jerk) <= b.j_max * (1 + 1e-6))
            # the velocity keeps its sign, or where the stop could not avoid it crosses
            # zero once and keeps the other sign
            past = sign * v_next < -1e-12
            assert not np.any(past & avoidable), (start, v0, v_next)
            crossed |= past
            assert not np.any(crossed & (sign * v_next > 1e-12))
            v, a, u2, u1 = v_next, a_next, u1, u
        crossings += crossed.sum()
        assert np.all(np.abs(v) < 1e-9) and np.all(np.abs(a) < 1e-6), (start, v, a)
    assert crossings <= 0.1 * 40 * 3  # overshoot the exception
    assert near_v_max >= 40  # among them starts at full speed


@pytest.mark.parametrize("kind", KINDS)
def test_the_projection_never_loses_the_braking_safe_part_of_the_set(kind):
    """Along projections of wild commands, each step's set keeps a braking-safe part: the
    solved ends sit a rounding hair inside the limit, so the next step's jerk-bound end still
    tests safe (exactly at the limit it often did not, and v_max was overshot)."""
    dt = 0.01
    rng = np.random.default_rng(_seed("keeps", kind))
    for start in range(30):
        b = KinematicBounds(TABLE_IV.v_max * rng.uniform(0.3, 3.0, 3), TABLE_IV.a_max * rng.uniform(0.3, 3.0, 3),
                            TABLE_IV.j_max * rng.uniform(0.05, 3.0, 3), True)
        cb = CommandBounds(kind, dt, b)
        scale = b.v_max if kind == VELOCITY_COMMAND else b.a_max
        u1 = u2 = v = np.zeros(3)
        desired = np.zeros(3)
        for k in range(300):
            if rng.uniform() < 0.05:
                desired = rng.choice([-3, -1, 0, 1, 3]) * scale * rng.uniform(0.5, 1.0, 3)
            lo, up = cb.first_command_interval(v, u1, u2)
            s_lo, s_up = cb.braking_safe_interval(lo, up, v, u1)
            assert np.all(s_lo <= s_up), (start, k)
            u, empty = cb.project_first_command(desired, v, u1, u2)
            assert not empty.any()
            v, _ = _step(kind, dt, v, u1, u)
            u2, u1 = u1, u
            assert np.all(np.abs(v) <= b.v_max)


def test_a_velocity_that_is_not_a_number_still_gives_a_bounded_finite_brake():
    """A fault in the base's measured velocity (NaN, inf) must not become the command."""
    b, dt = TABLE_IV, 0.01
    for kind in (VELOCITY_COMMAND, ACCELERATION_COMMAND):
        cb = CommandBounds(kind, dt, b)
        u1 = np.array([0.3 * b.a_max[0] if kind == ACCELERATION_COMMAND else 0.5 * b.v_max[0], 0.0, 0.0])
        for bad in (np.nan, np.inf):
            u = cb.brake_command(np.array([bad, 0.0, 0.0]), u1, u1)
            assert np.all(np.isfinite(u))
            if kind == ACCELERATION_COMMAND:
                assert abs(u[0]) <= abs(u1[0]) and abs(u[0] - u1[0]) <= b.j_max[0] * dt * (1 + 1e-9)
