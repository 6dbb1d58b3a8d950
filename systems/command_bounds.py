"""The bounds on one command of the follower, and how to keep a command inside them.

`KinematicBounds` (v_max, a_max, j_max per axis, SI units) and `CommandBounds`: the paper's
rows (16)-(18) (velocity level) or (25)-(27) (acceleration level) restricted to the next
command u_k, the projection of a command onto them, and the closed-form brake that stays
feasible at the rate bounds (`braking_acceleration`). The follower's MPC (`systems.mpc_qp`),
its reactive alternative and the base's side use them; numpy, no Drake.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND

# Intervals of u_k whose ends cross by less than this (relative) are rounding, not empty.
EMPTY_TOLERANCE = 1e-12


@dataclasses.dataclass
class KinematicBounds:
    """Per-axis bounds in SI units (x, y in m/s^k; theta in rad/s^k), all positive."""

    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    use_jerk: bool = True



class CommandBounds:
    """The bounds on one command u_k and the projections onto them, for one command kind.

    What a controller needs to keep a single command inside the paper's bounds ((16)-(18) or
    (25)-(27) restricted to u_k) without a horizon or a QP: the reactive follower projects
    its proportional command with it, the MPC its fallback commands (`MpcQp` is one).

    Args:
        command_kind: `VELOCITY_COMMAND` (Sect. IV-B) or `ACCELERATION_COMMAND` (Sect. IV-C).
        dt: control period [s].
        bounds: `KinematicBounds` in SI units.
    """

    def __init__(self, command_kind: str, dt: float, bounds: KinematicBounds):
        if command_kind not in (VELOCITY_COMMAND, ACCELERATION_COMMAND):
            raise ValueError(command_kind)
        self.command_kind = command_kind
        self.dt = float(dt)
        self.bounds = bounds

    def first_command_limits(self, v_r=None, u_prev1=None, u_prev2=None):
        """The per-axis bounds on u_k alone, one interval per constraint type.

        Returns a list of (name, lower (3,), upper (3,)) in priority order: the first two
        types are always jointly feasible when the previous commands obeyed the bounds, so a
        fallback keeps them and, if the full intersection is empty, relaxes the last one.
        Velocity level: [acc (17), vel (16), jerk (18)]; acceleration level:
        [acc (26), jerk (27), vel (25)].
        """
        dt, b = self.dt, self.bounds
        u1 = np.zeros(3) if u_prev1 is None else np.asarray(u_prev1, float)
        u2 = np.zeros(3) if u_prev2 is None else np.asarray(u_prev2, float)
        if self.command_kind == VELOCITY_COMMAND:
            limits = [("acc", u1 - b.a_max * dt, u1 + b.a_max * dt), ("vel", -b.v_max, b.v_max)]
            if b.use_jerk:
                c = 2.0 * u1 - u2
                limits.append(("jerk", c - b.j_max * dt * dt, c + b.j_max * dt * dt))
        else:
            v = np.zeros(3) if v_r is None else np.asarray(v_r, float)
            limits = [("acc", -b.a_max, b.a_max)]
            if b.use_jerk:
                limits.append(("jerk", u1 - b.j_max * dt, u1 + b.j_max * dt))
            limits.append(("vel", (-b.v_max - v) / dt, (b.v_max - v) / dt))
        return limits

    def first_command_interval(self, v_r=None, u_prev1=None, u_prev2=None):
        """(lower, upper) per axis of u_k: the intersection of `first_command_limits`."""
        limits = self.first_command_limits(v_r, u_prev1, u_prev2)
        lo = np.max([l for _, l, _ in limits], axis=0)
        up = np.min([u for _, _, u in limits], axis=0)
        return lo, up

    def project_first_command(self, u_desired, v_r=None, u_prev1=None, u_prev2=None):
        """The u_k closest (per axis) to u_desired that satisfies the bounds on u_k.

        With jerk bounds, a one-step projection alone is not recursively feasible (reaching
        v_max at full acceleration leaves no jerk-admissible next command), so u_k is first
        also kept inside `braking_safe_interval`. Where that leaves no u_k, it is dropped;
        where the bounds on u_k themselves leave none (the previous commands or the measured
        velocity allow no feasible u_k), the velocity bound is relaxed, keeping the rate bounds (acceleration and jerk), so a
        velocity outside its bound is braked back at the allowed deceleration and jerk.
        Returns (u_k, infeasible_axes_mask).
        """
        desired = np.asarray(u_desired, float)
        limits = self.first_command_limits(v_r, u_prev1, u_prev2)
        lo = functools.reduce(np.maximum, [l for _, l, _ in limits])
        up = functools.reduce(np.minimum, [u for _, _, u in limits])
        u = np.minimum(np.maximum(desired, lo), up)  # np.clip, without its overhead
        empty = lo > up + EMPTY_TOLERANCE * (1.0 + np.abs(up))
        if self.bounds.use_jerk:
            s_lo, s_up = self.braking_safe_interval(lo, up, v_r, u_prev1)
            u = np.where(s_lo <= s_up, np.minimum(np.maximum(desired, s_lo), s_up), u)
        if empty.any():
            # The velocity bound gives way first, the rate bounds (acceleration, jerk) are
            # kept: u_k is the point of their intersection closest to the velocity interval.
            # That covers a velocity outside the bounds (the start state, or bounds tightened
            # while moving): the command brakes back at the allowed deceleration and jerk.
            # Should the rate bounds alone leave no u_k (the previous commands broke one), the
            # acceleration bound alone is kept (level "acc" of both command kinds).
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

    def braking_safe_interval(self, lo, up, v_r=None, u_prev1=None):
        """The sub-interval of [lo, up] (per axis) of u_k from which the velocity can still be
        kept within v_max by jerk-limited braking.

        Let w be the velocity after u_k (w = u_k at the velocity level, v + u_k dt at the
        acceleration level) and delta its change this step (u_k - u_{k-1}, resp. u_k dt).
        Reducing delta by the jerk step J (j_max dt^2) each following step adds
        S(delta) = sum_{m>=1} max(delta - m J, 0) = n delta - J n (n+1)/2, n = floor(delta/J),
        so u_k is safe when w + S(delta) <= v_max and w - S(-delta) >= -v_max. Both sides
        are increasing, piecewise linear functions of +-delta: each end is solved in closed
        form (`_ramp_inverse`), clipped to [lo, up] and checked against the test itself
        (`_safe_end`). The whole interval safe on a side: that end is lo resp. up; nothing
        safe on a side: that end is the marker -inf (upper end) resp. +inf (lower end).
        Recursively feasible: from a safe u_k, delta - J is again safe and obeys the
        acceleration and jerk bounds.
        """
        b, dt = self.bounds, self.dt
        velocity_level = self.command_kind == VELOCITY_COMMAND
        if velocity_level:  # w = w0 + delta with w0 = u_{k-1} resp. v
            w0 = np.zeros(3) if u_prev1 is None else np.asarray(u_prev1, float)
        else:
            w0 = np.zeros(3) if v_r is None else np.asarray(v_r, float)
        shape, axes = _per_axis(lo, up, w0, b.v_max, b.a_max, b.j_max)
        s_lo, s_up = [], []
        for lo_i, up_i, w0_i, v_max, a_max, j_max in zip(*axes):
            J = j_max * dt * dt
            # A hair inside v_max so that rounding never makes the next step's set empty.
            limit = v_max - 1e-10 * (1.0 + v_max)
            # The ends are solved a rounding hair further inside (`_END_AIM`). At the
            # velocity level delta = u_k - u_{k-1} rounds at the scale of |u_k|, and S
            # multiplies that by up to n = a_max dt / J: the aim grows with it (capped at
            # 1/100 of the margin above).
            aim = _END_AIM * (1.0 + v_max)
            if velocity_level:
                aim *= min(1.0 + a_max * dt / J, 100.0)
            dt_i = None if velocity_level else dt
            s_up.append(_safe_end(lo_i, up_i, w0_i, dt_i, J, limit, aim, 1.0))
            s_lo.append(_safe_end(lo_i, up_i, w0_i, dt_i, J, limit, aim, -1.0))
        return np.array(s_lo).reshape(shape), np.array(s_up).reshape(shape)

    def brake_command(self, v_r=None, u_prev1=None, u_prev2=None):
        """A command that brings the robot to rest within every bound on u_k, without
        overshooting zero velocity.

        Per axis, the next acceleration is `braking_acceleration`: the strongest
        deceleration from which the acceleration can still be ramped back to zero at the jerk
        bound before the velocity crosses zero; then projected on the bounds of u_k
        (`project_first_command`). The velocity v is the last commanded velocity at the
        velocity level, the measured robot velocity at the acceleration level; the current
        acceleration the last commanded one.
        """
        b, dt = self.bounds, self.dt
        u1 = np.zeros(3) if u_prev1 is None else np.asarray(u_prev1, float)
        u2 = np.zeros(3) if u_prev2 is None else np.asarray(u_prev2, float)
        if self.command_kind == VELOCITY_COMMAND:
            v, a = u1, (u1 - u2) / dt
        else:
            v, a = (np.zeros(3) if v_r is None else np.asarray(v_r, float)), u1
        j_max = b.j_max if b.use_jerk else None
        a_next = braking_acceleration(v, a, dt, b.a_max, j_max)
        desired = u1 + a_next * dt if self.command_kind == VELOCITY_COMMAND else a_next
        u = self.project_first_command(desired, v_r, u_prev1, u_prev2)[0]
        bad = ~np.isfinite(u)
        if bad.any():
            # a state that is not a number (a fault in the base's measured velocity): the
            # last command, held at the velocity level, ramped toward zero within the jerk
            # bound at the acceleration level (the velocity bound needs the velocity)
            last = np.where(np.isfinite(u1), u1, 0.0)
            if self.command_kind != VELOCITY_COMMAND:
                step = b.j_max * dt if b.use_jerk else np.abs(last)
                last = last - np.sign(last) * np.minimum(np.abs(last), step)
            u = np.where(bad, last, u)
        return u


# The solved ends of `CommandBounds.braking_safe_interval` are aimed this much (times
# 1 + v_max) inside its velocity limit: above the rounding of w + S(delta), so that an end,
# re-evaluated next step as the jerk bound's end delta - J, still tests safe, and far below
# the 1e-10 margin. (Aimed exactly at the limit, rounding often made that next test fail in
# rollouts: the set lost its braking-safe part and v_max was overshot.) The bisection this
# replaced stopped anywhere up to ~1e-14 inside.
_END_AIM = 1e-14


def _per_axis(*arrays):
    """(shape, one list of floats per array): the arrays broadcast together, flattened, for
    the per-axis scalar code below (Python floats: on 3-vectors, much faster than numpy)."""
    arrays = [np.asarray(x, float) for x in arrays]
    if all(x.shape == (3,) for x in arrays):
        return (3,), [x.tolist() for x in arrays]
    shape = np.broadcast_shapes(*(x.shape for x in arrays))
    return shape, [np.broadcast_to(x, shape).ravel().tolist() for x in arrays]


def _ramp_sum(d, J):
    """S(d) = sum_{m>=1} max(d - m J, 0) = n d - J n (n+1)/2, n = floor(d/J) (0 for d <= 0)."""
    if d <= 0.0:
        return 0.0
    n = (d / J) // 1.0  # floor, as a float (NaN for NaN and inf, no exception)
    return n * d - J * n * (n + 1) / 2.0


def _ramp_inverse(R, J):
    """The delta with delta + S(delta) = R (S of `_ramp_sum`: increasing, piecewise linear).

    delta = R for R < 0. Otherwise delta is on the piece n J <= delta <= (n+1) J, where
    delta + S(delta) = (n+1) delta - J n (n+1)/2 rises from J n (n+1)/2 to
    J (n+1) (n+2)/2: n = floor((sqrt(1 + 8 R/J) - 1)/2), delta = (R + J n (n+1)/2)/(n+1).
    The pieces meet at the breakpoints, so a rounded n there changes delta by rounding only.
    """
    if R < 0.0:
        return R
    n = (0.5 * (math.sqrt(1.0 + 8.0 * R / J) - 1.0)) // 1.0
    if n < 0.0:
        n = 0.0
    return (R + 0.5 * J * n * (n + 1.0)) / (n + 1.0)


def _safe_end(lo, up, w0, dt, J, limit, aim, side):
    """One end of `CommandBounds.braking_safe_interval` on one axis: side 1.0 the largest u in
    [lo, up] with w + S(delta) <= limit, side -1.0 the smallest with w - S(-delta) >= -limit
    (w = u, delta = u - w0 at the velocity level, dt None; w = w0 + u dt, delta = u dt at
    the acceleration level); up resp. lo if all of [lo, up] passes, -inf resp. +inf if none
    of it does. The end solves the test's boundary, `aim` inside, in closed form; should
    rounding leave it failing the test, it is stepped (by steps doubling from a few ulps)
    towards the end that passes."""
    if dt is None:
        def ok(u):
            return (u + _ramp_sum(u - w0, J) <= limit if side > 0.0
                    else u - _ramp_sum(-(u - w0), J) >= -limit)
        u_of = lambda d: w0 + d
    else:
        def ok(u):
            d = u * dt
            return (w0 + d + _ramp_sum(d, J) <= limit if side > 0.0
                    else w0 + d - _ramp_sum(-d, J) >= -limit)
        u_of = lambda d: d / dt
    good, far = (lo, up) if side > 0.0 else (up, lo)
    if not ok(good):
        return -side * math.inf
    if ok(far):
        return far
    out = min(max(u_of(side * _ramp_inverse(limit - aim - side * w0, J)), min(lo, up)), max(lo, up))
    if out != out:  # NaN (infinite inputs)
        return good
    if ok(out):
        return out
    step = 4.0 * math.ulp(abs(lo) + abs(up))
    for _ in range(2100):  # at `good` at the latest, where ok holds
        if abs(good - out) <= step:
            return good
        out = out + step if good > out else out - step
        if ok(out):
            return out
        step = 2.0 * step
    return good


def _stopping_velocity_1(v, a_next, dt, j_max):
    """`_stopping_velocity` on one axis (floats)."""
    step = j_max * dt
    d = 0.0 if a_next >= 0.0 else -a_next
    m = -((-d / step) // 1.0) - 1.0  # ceil(d / step) - 1
    if m < 0.0:
        m = 0.0
    return v + a_next * dt + dt * (m * a_next + step * m * (m + 1.0) / 2.0)


def _stopping_velocity(v, a_next, dt, j_max):
    """v after a period at a_next (< 0 decelerates v >= 0) plus the velocity change while the
    acceleration is then ramped to zero in steps of j_max dt: the velocity at which the
    robot comes to rest (per axis). Below zero: braking at a_next overshoots.

    Closed form: the ramp's m = ceil(-a_next / (j_max dt)) - 1 (>= 0) periods still
    decelerating add dt sum_{i=1}^{m} (a_next + i j_max dt) = dt (m a_next + j_max dt m (m+1)/2).
    """
    shape, axes = _per_axis(v, a_next, j_max)
    return np.array([_stopping_velocity_1(v_i, a_i, dt, j_i) for v_i, a_i, j_i in zip(*axes)]).reshape(shape)


def _braking_acceleration_1(v, a, dt, a_max, j_max):
    """`braking_acceleration` with a jerk bound on one axis (floats)."""
    sign = -1.0 if v < 0.0 else 1.0  # mirrored so that v >= 0
    v, a = sign * v, sign * a
    step = j_max * dt
    lo, hi = a - step, a + step  # clipped to [-a_max, a_max] (NaN kept: NaN out)
    if lo < -a_max:
        lo = -a_max
    if hi > a_max:
        hi = a_max
    if hi < lo:
        hi = lo
    if lo != lo or _stopping_velocity_1(v, lo, dt, j_max) >= 0.0:
        return sign * lo
    # The stop velocity is v - dt (d + S(d)), d = -a', S of `_ramp_sum` at J = j_max dt.
    out = min(max(-_ramp_inverse(v / dt, step), lo), hi)
    if out != out:
        return sign * hi
    if out >= hi or _stopping_velocity_1(v, out, dt, j_max) >= 0.0:
        return sign * out
    step = 4.0 * math.ulp(abs(lo) + abs(hi))
    for _ in range(2100):  # rounding: up to the first a' that stops (hi at the latest)
        out = min(out + step, hi)
        if out >= hi or _stopping_velocity_1(v, out, dt, j_max) >= 0.0:
            break
        step = 2.0 * step
    return sign * out


def braking_acceleration(v, a, dt: float, a_max, j_max=None, iterations: int = 60) -> np.ndarray:
    """The next acceleration of a time-optimal stop without overshoot, per axis.

    Among the accelerations reachable from `a` in one period (|a'| <= a_max, and
    |a' - a| <= j_max dt with a jerk bound), the most decelerating a' from which ramping
    the acceleration back to zero at the jerk bound ends at rest with the velocity's sign
    kept (`_stopping_velocity` >= 0). That stop velocity is v - dt (d + S(d)) with d = -a'
    and S the ramp sum of `_ramp_sum` at the step j_max dt: increasing and piecewise linear
    in a', so its zero a' = -_ramp_inverse(|v| / dt) is exact; it is clipped to the
    reachable interval (and, should rounding leave it overshooting, stepped up to the first
    a' that does not). Without a jerk bound: -sign(v) min(a_max, |v| / dt). If no reachable
    a' avoids the overshoot (the deceleration is already too strong for the jerk bound),
    the least decelerating one.

    Args:
        v: (3,) velocity; a: (3,) current acceleration; dt: period [s].
        a_max, j_max: (3,) bounds (j_max None: no jerk bound).
        iterations: unused (the solution is closed form); kept for callers of the former
            bisection.
    """
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    a_max = np.asarray(a_max, dtype=float)
    if j_max is None:
        return -np.sign(v) * np.minimum(a_max, np.abs(v) / dt)
    shape, axes = _per_axis(v, a, a_max, j_max)
    dt = float(dt)
    return np.array([_braking_acceleration_1(v_i, a_i, dt, am, jm) for v_i, a_i, am, jm in zip(*axes)]).reshape(shape)



# -- the robust profile (not the paper's; docs/CONTROL.md) ----------------------------
