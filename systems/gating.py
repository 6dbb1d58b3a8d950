"""The estimator's defence against faulty samples: `InnovationGate`. Pure Python; no Drake.

`InnovationGate.accept` decides whether a sample is new and usable: a sample is new when valid
and its time differs from the last seen one and from the last accepted one; it is rejected when
non-finite, older than the last accepted one, when a foot jumps farther than `FOOT_JUMP_M` +
`FOOT_SPEED_MPS` h, or when the waist position fails a chi-square gate (2 dof, `CHI2_GATE`) on
its innovation against the constant-velocity prediction from the last accepted sample, with
covariance R_xy + (A h^2 / 2)^2 + (V h)^2 (A = `GATE_ACCEL`, V = `GATE_VELOCITY_ERR`, h the
time since the last accepted sample, `gate_variance`). The covariance grows with h, so a
persistent change is accepted after a bounded time (`reacquire_time`): a spike is rejected, a
real jump is followed. The heading is ambiguous by pi (an ellipse fit), so it is re-resolved by
continuity (the candidate heading + k pi nearest to the prediction); a remaining jump above
`HEADING_GATE_RAD` (+ `GATE_YAW_ACCEL` h^2 / 2) is rejected.

Track re-acquisition: a sample accepted after a run of rejected finite samples (`disagreed` > 0:
rejected on their innovation, not for being NaN or stale) whose innovation lies outside the gate
of one period (`gate_variance(R_xy, period_s)`, or the heading's `HEADING_GATE_RAD` + `GATE_YAW_ACCEL`
period^2 / 2) re-acquires the track from the measurements: the run and the accepted sample are
taken as one track that the estimate lost (an unknown delay that starts or ends, a moved
sensor, a leader that moved faster than the gate's model). Their innovations r_i (x, y, heading,
against the constant-velocity prediction from the last accepted sample, h_i after it) are
fitted by least squares with a line r = a + b h (`fit_line`; b = 0 with fewer than
`REACQUIRE_MIN_SAMPLES`); `shift` gives (a, b): the track's position at the last accepted
sample moved by a and its velocity by b, which the estimator applies to its history instead of
reading the jump over the gap as velocity. A constant shift of the measurement gives b = 0
(the velocity is kept); a leader that changed speed gives the speed the samples show. Without
this the waist's differentiator takes a 5 cm jump over an 80 ms gap as a velocity error of over
1 m/s, the next samples fail the gate against that velocity, and the track is lost and
re-acquired in cycles for most of a second. A dropout (no samples) or garbage (NaN) is no run:
the first sample after it is read as usual.

`InnovationGate.coasting_lead` gives the predictor's lead so that with no sample (dropout,
rejection) the prediction coasts: while the EKF runs its time update moves the estimate one
period each tick (model (4)), so the lead counts from the time the estimate refers to; otherwise
the pose is the last accepted sample's and the lead (constant velocity) grows.

Coasting limit: coasting extrapolates a motion nobody observes, and model (4) diverges (its
unstable mode grows as e^(t sqrt(g / z_c)), 30x a second at z_c = 0.9 m), so after
`coast_limit_s` without an accepted sample the gate *holds* (`holding`): the estimator
replaces its estimate by `hold`'s, the pose the estimate had reached, with zero velocity, and
predicts a target at rest there, so the robot brakes to rest near the last known place instead
of chasing a runaway estimate. The default `COAST_LIMIT_S` is the time after which a leader
accelerating at the gate's own bound `GATE_ACCEL` is a step length `COAST_STEP_M` away from a
constant-velocity extrapolation, sqrt(2 COAST_STEP_M / GATE_ACCEL) = 0.45 s: beyond it the
prediction may well be on another step of the dance. The first sample accepted while holding
re-acquires the track at rest (`shift`: the history moved onto the sample, velocity zero), so
the jump over the gap is not read as velocity, and takes the sensor's heading as it is (not
re-resolved by pi: the leader may have turned by more than pi/2 since the last sample).

Recovery bound (tests/test_faults.py checks it in closed loop): samples are accepted again at
the first valid sample after a dropout (no state is reset), a spike shorter than
`reacquire_time` is never accepted; the tracking error returns to its no-fault envelope within
`RECOVERY_BOUND_S` after the fault ends.

The gate's state (`GateState`, a namedview) is a few floats; `state_values` / `load` move it to
and from the Drake block's discrete state.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.containers import namedview

from systems.lipm import wrap_angle_float

# chi-square quantile, 2 degrees of freedom, p = 0.9999
CHI2_GATE = 18.42
# Leader waist acceleration and velocity-estimate error allowed for in the gate's prediction.
GATE_ACCEL = 3.0  # m/s^2 (a slow waltz peaks at ~2)
GATE_VELOCITY_ERR = 0.1  # m/s
HEADING_GATE_RAD = math.radians(30.0)
GATE_YAW_ACCEL = math.radians(600.0)  # rad/s^2
# The prediction's velocity is clipped to what a dancer can do (a garbage velocity estimate
# must not steer the gate).
GATE_MAX_VELOCITY = np.array([2.0, 2.0, math.radians(360.0)])  # m/s, m/s, rad/s
FOOT_JUMP_M = 0.25
FOOT_SPEED_MPS = 6.0
# Samples (the rejected run and the accepted one) from which a re-acquisition takes the run's
# velocity; with fewer (one rejected sample) a slope over one period would be mostly noise
# (3 mm over 10 ms: 0.3 m/s), so the velocity is kept.
REACQUIRE_MIN_SAMPLES = 3
# After a fault ends, the tracking error is back within its no-fault envelope within this.
RECOVERY_BOUND_S = 2.5
# The coasting limit's default (module docstring): a leader at GATE_ACCEL is COAST_STEP_M (a
# waltz step, the experiments' leader.step_length_m) off the constant-velocity extrapolation
# after COAST_LIMIT_S.
COAST_STEP_M = 0.30
COAST_LIMIT_S = math.sqrt(2.0 * COAST_STEP_M / GATE_ACCEL)

# last_seen_t: the last valid sample time seen (accepted or not); accepted_t: the last accepted
# sample's time (-inf: none yet); estimate_t: the time the estimate refers to (coasting);
# rejected: samples rejected so far; flips: headings re-resolved by pi so far; disagreed: finite
# samples rejected on their innovation since the last accepted one; reacquired: re-acquisitions
# (`shift`) so far; run_*: the sums of the disagreeing run's innovations for `fit_line` (h, h^2,
# r and h r per axis x, y, heading); holding: 0, or past the coasting limit (1: the hold pose
# not yet taken, 2: hold_* hold it); holds: holds so far.
RUN_FIELDS = ("run_h", "run_hh", "run_x", "run_y", "run_th", "run_hx", "run_hy", "run_hth")
HOLD_FIELDS = ("holding", "hold_x", "hold_y", "hold_th", "holds")
GateState = namedview("GateState", ("last_seen_t", "accepted_t", "estimate_t", "rejected", "flips", "disagreed",
                                    "reacquired", *RUN_FIELDS, *HOLD_FIELDS))
_HOLDING = GateState.get_fields().index("holding")
_HOLDS = GateState.get_fields().index("holds")
GATE_SIZE = len(GateState.get_fields())

_MAX_VELOCITY = tuple(float(v) for v in GATE_MAX_VELOCITY)


def fit_line(n: float, sh: float, shh: float, sr: float, shr: float):
    """(a, b): the least-squares line r = a + b h through n points given by their sums
    (h, h^2, r, h r); b = 0 (a the mean) with fewer than REACQUIRE_MIN_SAMPLES points."""
    det = n * shh - sh * sh
    if n < REACQUIRE_MIN_SAMPLES or not det > 0.0:
        return sr / n, 0.0
    b = (n * shr - sh * sr) / det
    return (sr - b * sh) / n, b


def gate_variance(R_xy: float, h: float) -> float:
    """The position gate's variance per axis h seconds after the last accepted sample [m^2]."""
    return R_xy + (0.5 * GATE_ACCEL * h * h) ** 2 + (GATE_VELOCITY_ERR * h) ** 2


def reacquire_time(R_xy: float, jump_m: float) -> float:
    """Time after which the position gate accepts a persistent jump of jump_m [s] (bisection
    on the monotonic `gate_variance`, to 1e-17 s)."""
    if jump_m ** 2 <= CHI2_GATE * R_xy:
        return 0.0
    lo, hi = 0.0, 10.0
    for _ in range(60):
        h = 0.5 * (lo + hi)
        if jump_m ** 2 <= CHI2_GATE * gate_variance(R_xy, h):
            hi = h
        else:
            lo = h
    return hi


class InnovationGate:
    """The outlier gate and the coasting lead, with their state (see the module docstring).

    Args:
        r_xy: the waist position's measurement variance per axis [m^2].
        period_s: the estimator's period [s].
        controller_delay_s: from the estimator's tick to the controller's [s].
        compensate_latency: the lead includes that delay (`EstimatorConfig.compensate_latency`).
        coast_limit_s: coasting limit [s] (module docstring; inf: coast without a limit).
    """

    def __init__(self, r_xy: float, period_s: float, controller_delay_s: float, compensate_latency: bool,
                 coast_limit_s: float = COAST_LIMIT_S):
        self.r_xy = float(r_xy)
        self.period_s = float(period_s)
        self.controller_delay_s = float(controller_delay_s)
        self.compensate_latency = bool(compensate_latency)
        self.coast_limit_s = float(coast_limit_s)
        if not self.coast_limit_s > 0.0:
            raise ValueError(f"coast_limit_s must be positive, got {coast_limit_s!r}")
        self.reset()

    def reset(self) -> None:
        # GateState's fields
        self._s = [-math.inf, -math.inf, 0.0, 0.0, 0.0, 0.0, 0.0] + [0.0] * (len(RUN_FIELDS) + len(HOLD_FIELDS))
        # the last `accept`'s re-acquisition ((a_x, a_y, a_th), (b_x, b_y, b_th)), or None: read
        # within the same estimator step, so not part of the state
        self.shift = None

    # -- state ----------------------------------------------------------------------------

    @property
    def state_size(self) -> int:
        return GATE_SIZE

    def state_values(self) -> list:
        """The state as a list of floats, in the order of `GateState`'s fields."""
        return self._s[:]

    def load(self, v) -> None:
        self._s = [float(x) for x in v[:GATE_SIZE]]
        self.shift = None

    @property
    def state(self) -> GateState:
        """The state as a `GateState` over a copy."""
        return GateState(np.array(self._s))

    @property
    def accepted_t(self) -> float:
        """The last accepted sample's time [s] (-inf before the first)."""
        return self._s[1]

    @property
    def estimate_t(self) -> float:
        """The time the estimate refers to [s] (see `coasting_lead`)."""
        return self._s[2]

    @property
    def rejected(self) -> int:
        return int(self._s[3])

    @property
    def flips(self) -> int:
        return int(self._s[4])

    @property
    def reacquired(self) -> int:
        return int(self._s[6])

    @property
    def holding(self) -> bool:
        """Past the coasting limit without an accepted sample (set by `coasting_lead`)."""
        return self._s[_HOLDING] > 0.0

    @property
    def holds(self) -> int:
        """How often the coasting limit has been reached so far."""
        return int(self._s[_HOLDS])

    # -- the gate -------------------------------------------------------------------------

    def accept(self, status, waist_pose, feet, last_waist, waist_velocity, last_feet):
        """(new, waist_pose): whether the sample is new and accepted, and, if so, the waist as
        a list (x, y, heading) with its heading re-resolved by continuity (else waist_pose as
        given). An accepted sample's time becomes `accepted_t`; `shift` is its re-acquisition,
        ((a_x, a_y, a_th), (b_x, b_y, b_th)) (see the module docstring), or None.

        Args:
            status: [valid, sample time].
            waist_pose, feet: the sample (3 and 4 floats, lists).
            last_waist: the last accepted waist (x, y, heading unwrapped), or None before the
                first accepted sample (the first finite sample is accepted as it is).
            waist_velocity: the filtered waist velocity (3 floats).
            last_feet: the last accepted feet (4 floats).
        """
        g = self._s
        self.shift = None
        ts = status[1]
        if not (status[0] > 0.5 and ts != g[0] and ts != g[1]):
            return False, waist_pose
        g[0] = ts
        # plain float arithmetic: 3 + 4 numbers, numpy calls would cost more than the math
        w0, w1, w2 = waist_pose[0], waist_pose[1], waist_pose[2]
        f0, f1, f2, f3 = feet[0], feet[1], feet[2], feet[3]
        isfinite = math.isfinite
        if not (isfinite(ts) and isfinite(w0) and isfinite(w1) and isfinite(w2) and isfinite(f0)
                and isfinite(f1) and isfinite(f2) and isfinite(f3)):
            g[3] += 1.0
            return False, waist_pose
        if last_waist is None:  # the first sample
            g[1] = ts
            return True, [w0, w1, w2]
        h = ts - g[1]
        if not h > 0.0:
            g[3] += 1.0
            return False, waist_pose
        # holding (past the coasting limit): the leader is predicted at rest where last seen
        v0, v1, v2 = waist_velocity if g[_HOLDING] == 0.0 else (0.0, 0.0, 0.0)
        m0, m1, m2 = _MAX_VELOCITY
        p0 = last_waist[0] + min(max(v0, -m0), m0) * h
        p1 = last_waist[1] + min(max(v1, -m1), m1) * h
        p2 = last_waist[2] + min(max(v2, -m2), m2) * h
        # heading: the candidate + k pi nearest to the prediction; holding, the sensor's own
        # (after a long loss continuity says nothing: the leader may have turned by pi/2 or more)
        dth = wrap_angle_float(w2 - p2)
        k = round(dth / math.pi) if g[_HOLDING] == 0.0 else 0
        if k != 0:
            dth -= k * math.pi
            g[4] += 1.0
        rx, ry = w0 - p0, w1 - p1
        d2 = rx * rx + ry * ry
        limit = FOOT_JUMP_M + FOOT_SPEED_MPS * h
        if (abs(dth) > HEADING_GATE_RAD + 0.5 * GATE_YAW_ACCEL * h * h
                or d2 > CHI2_GATE * gate_variance(self.r_xy, h)
                or math.hypot(f0 - last_feet[0], f1 - last_feet[1]) > limit
                or math.hypot(f2 - last_feet[2], f3 - last_feet[3]) > limit):
            g[3] += 1.0
            self._disagree(h, rx, ry, dth)
            return False, waist_pose
        if g[_HOLDING] > 0.0:
            # the first sample after the coasting limit: the track starts again at rest there (the
            # history moved onto the sample, whose jump over the gap is no velocity)
            self.shift = ((rx, ry, 0.0), (-waist_velocity[0], -waist_velocity[1], 0.0))
            g[_HOLDING] = 0.0
            g[5] = 0.0
            g[7:7 + len(RUN_FIELDS)] = [0.0] * len(RUN_FIELDS)
            g[6] += 1.0
        elif g[5] > 0.0:
            # accepted after disagreeing samples: outside the gate of one period, a re-acquisition
            dt = self.period_s
            if (d2 > CHI2_GATE * gate_variance(self.r_xy, dt)
                    or abs(dth) > HEADING_GATE_RAD + 0.5 * GATE_YAW_ACCEL * dt * dt):
                self._disagree(h, rx, ry, dth)
                n, sh, shh = g[5], g[7], g[8]
                fits = [fit_line(n, sh, shh, g[9 + i], g[12 + i]) for i in range(3)]
                self.shift = (tuple(a for a, _ in fits), tuple(b for _, b in fits))
                g[6] += 1.0
            g[5] = 0.0
            g[7:7 + len(RUN_FIELDS)] = [0.0] * len(RUN_FIELDS)
        g[1] = ts
        return True, [w0, w1, p2 + dth]

    def hold(self, x, lead: float) -> list:
        """While `holding`: the estimate (x, xdot, y, ydot, heading, heading rate) to use, at rest
        at the hold pose. That is taken at the first holding tick from the estimate x as it
        would have been predicted, its pose moved `lead` ahead at its velocity (where the
        prediction the robot followed started), and kept until a sample is accepted."""
        g = self._s
        k = _HOLDING
        if g[k] == 1.0:
            g[k + 1], g[k + 2], g[k + 3] = x[0] + x[1] * lead, x[2] + x[3] * lead, x[4] + x[5] * lead
            g[k] = 2.0
        return [g[k + 1], 0.0, g[k + 2], 0.0, g[k + 3], 0.0]

    def _disagree(self, h: float, rx: float, ry: float, rth: float) -> None:
        """Adds a disagreeing sample's innovation (h after the last accepted sample) to the run."""
        g = self._s
        g[5] += 1.0
        g[7] += h
        g[8] += h * h
        g[9] += rx
        g[10] += ry
        g[11] += rth
        g[12] += h * rx
        g[13] += h * ry
        g[14] += h * rth

    def coasting_lead(self, t: float, new: bool, ekf_running: bool) -> float:
        """The predictor's lead at tick time t [s]: how far after the time the estimate refers
        to (`estimate_t`) the prediction starts.

        The estimate refers to the last accepted sample when there is a new one or the EKF does
        not run (the double support's pose is the sample's); with the EKF running and no new
        sample, its time update moved the estimate one period, so `estimate_t` advances by one
        period. Without latency compensation the lead is 0 unless the estimate is more than a
        period old (coasting); with it, the time from the estimate to the controller's tick.
        """
        g = self._s
        if new or not ekf_running:
            g[2] = g[1]
        else:
            g[2] += self.period_s
        if not new and t - g[1] > self.coast_limit_s and g[_HOLDING] == 0.0 and math.isfinite(g[1]):
            g[_HOLDING] = 1.0  # past the coasting limit: hold (`hold`)
            g[_HOLDING + 4] += 1.0
        since = t - g[2]
        if self.compensate_latency:
            return max(0.0, since + self.controller_delay_s)
        return since if since > self.period_s else 0.0
