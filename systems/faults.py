"""Sensor faults (issue 8) and the estimator's defences against them. Pure numpy; no Drake.

Faults are scenario settings, `sensor.faults` (a list of `diagrams.scenario.FaultConfig`:
kind, start_s, duration_s, size, leg), each active over [start_s, start_s + duration_s).
Both sensor modes apply them with the functions here:

- `DelayLine` + `delayed_truth`: kind "delay", the sensor measures the truth of `size`
  seconds ago (stamped with the current sample time: the sensor does not know it is late).
  The line records the truth at every sample, fault or not, and interpolates linearly.
- `occluded_feet`: kind "occlusion", lrf_scan: the leg's circle leaves the ray casting (it
  is moved out of range); mocap: the foot's marker is held at its last measured value.
- `corrupt_scans`: kind "spurious" (lrf_scan only): a share `size` of every scanner's beams
  is replaced by uniform random ranges in [DMIN, DMAX] (quantised as real ranges).
- `apply_measurement_faults`: kinds "dropout" (valid = 0), "heading_flip" (heading + size
  deg, 180 by default), "outlier" (waist x + size m), "garbage" (NaN with valid = 1).

The estimator's defences (`systems.estimator.EstimatorCore` calls these two; their state is
the core's `gate` slice, so it lives in the Drake block's discrete state):

- `gate_sample` decides whether a sample is new and usable: a sample is new when valid and
  its time differs from the last seen one; it is rejected when non-finite, older than the
  last accepted one, when a foot jumps farther than `FOOT_JUMP_M` + `FOOT_SPEED_MPS` h, or
  when the waist position fails a chi-square gate (2 dof, `CHI2_GATE`) on its innovation
  against the constant-velocity prediction from the last accepted sample, with covariance
  R_xy + (A h^2 / 2)^2 + (V h)^2 (A = `GATE_ACCEL`, V = `GATE_VELOCITY_ERR`, h the time
  since the last accepted sample). The covariance grows with h, so a persistent change is
  accepted after a bounded time (`reacquire_time`): a spike is rejected, a real jump is
  followed. The heading is ambiguous by pi (an ellipse fit), so it is re-resolved by
  continuity (the candidate heading + k pi nearest to the prediction); a remaining jump above
  `HEADING_GATE_RAD` (+ `GATE_YAW_ACCEL` h^2 / 2) is rejected.
- `coasting_lead` sets the predictor's lead so that with no sample (dropout, rejection) the
  prediction coasts: in single support the EKF time update already moves the estimate one
  period each tick (model (4)), so the lead counts from the time the estimate refers to; in
  double support the pose is the last sample's and the lead (constant velocity) grows.

Recovery bound (tests/test_faults.py checks it in closed loop): samples are accepted again
at the first valid sample after a dropout (no state is reset), a spike shorter than
`reacquire_time` is never accepted; the tracking error returns to its no-fault envelope
within `RECOVERY_BOUND_S` after the fault ends.
"""


import dataclasses
import math
from typing import Iterable, List, Optional

import numpy as np

# chi-square quantile, 2 degrees of freedom, p = 0.9999
CHI2_GATE = 18.42
# Leader waist acceleration and velocity-estimate error allowed for in the gate's prediction.
GATE_ACCEL = 3.0  # m/s^2 (a slow waltz peaks at ~2)
GATE_VELOCITY_ERR = 0.1  # m/s
HEADING_GATE_RAD = math.radians(30.0)
GATE_YAW_ACCEL = math.radians(600.0)  # rad/s^2
GATE_MAX_VELOCITY = np.array([2.0, 2.0, math.radians(360.0)])  # m/s, m/s, rad/s
FOOT_JUMP_M = 0.25
FOOT_SPEED_MPS = 6.0
# After a fault ends, the tracking error is back within its no-fault envelope within this.
RECOVERY_BOUND_S = 2.5
# Layout of the estimator's gate slice.
GATE_SIZE = 4  # [last seen sample time, time the estimate refers to, rejected, flips resolved]
_FAR = 1.0e3  # an occluded leg's circle is moved this far away (beyond every scanner's DMAX)


@dataclasses.dataclass
class FaultConfig:
    """One injected sensor fault (issue 8; systems/faults.py applies it), active over
    [start_s, start_s + duration_s) of simulated time.

    kind and the meaning of `size`:
      - dropout: the sensor reports valid = 0 (bursts up to 0.3 s); size unused.
      - spurious: a share `size` (0..1] of every beam replaced by a random range in
        [DMIN, DMAX] (sensor.kind lrf_scan only).
      - occlusion: the leg `leg` ("left" / "right") is removed from the ray casting
        (lrf_scan; in mocap its measured foot is held at its last value and valid = 0).
      - delay: the measurement is the truth of `size` seconds ago (stamped now).
      - heading_flip: the measured heading is offset by `size` degrees (default 180).
      - outlier: the measured waist position is offset by `size` metres along x.
      - garbage: NaN in every measured value with valid = 1.
    Applied at the controller (systems/mpc.py), not the sensor:
      - solver_fail: every QP answer discarded (as when OSQP hits its iteration cap and the
        Clarabel retry fails too): the MPC brakes (MpcQp.brake_command) and counts it.
      - nan_target: NaN in the MPC's predicted target.
    """

    kind: str = "dropout"
    start_s: float = 0.0
    duration_s: float = 0.1
    size: float = 0.0
    leg: str = "left"  # occlusion only


def active(faults: Iterable, t: float, kind: Optional[str] = None) -> List:
    """The faults (of `kind`, if given) active at time t."""
    return [f for f in faults
            if (kind is None or f.kind == kind) and f.start_s - 1e-9 <= t < f.start_s + f.duration_s - 1e-9]


def reacquire_time(R_xy: float, jump_m: float) -> float:
    """Time after which the position gate accepts a persistent jump of jump_m [s]."""
    if jump_m ** 2 <= CHI2_GATE * R_xy:
        return 0.0
    lo, hi = 0.0, 10.0
    for _ in range(60):
        h = 0.5 * (lo + hi)
        if jump_m ** 2 <= CHI2_GATE * _gate_var(R_xy, h):
            hi = h
        else:
            lo = h
    return hi


def _gate_var(R_xy: float, h: float) -> float:
    return R_xy + (0.5 * GATE_ACCEL * h * h) ** 2 + (GATE_VELOCITY_ERR * h) ** 2


# ---------------------------------------------------------------------------------------
# Sensor side.


class DelayLine:
    """The truth at the last sample times (waist 3, left foot 3, right foot 3), for "delay".

    Args:
        horizon_s: the longest delay to serve [s].
        period_s: the sensor period [s].
    """

    def __init__(self, horizon_s: float, period_s: float):
        self.n = max(2, int(math.ceil(horizon_s / period_s)) + 3)
        self.t = np.full(self.n, np.nan)
        self.x = np.zeros((self.n, 9))
        self.k = 0

    def push(self, t: float, waist, left, right) -> None:
        i = self.k % self.n
        self.t[i] = t
        self.x[i, 0:3] = np.asarray(waist, float)[:3]
        self.x[i, 3:6] = np.asarray(left, float)[:3]
        self.x[i, 6:9] = np.asarray(right, float)[:3]
        self.k += 1

    def at(self, t: float) -> np.ndarray:
        """(9,) truth at time t, linearly interpolated (clamped to the oldest kept sample)."""
        ok = np.isfinite(self.t)
        ts, xs = self.t[ok], self.x[ok]
        order = np.argsort(ts)
        ts, xs = ts[order], xs[order]
        return np.array([np.interp(t, ts, xs[:, j]) for j in range(9)])


def max_delay(faults) -> float:
    return max([f.size for f in faults if f.kind == "delay"], default=0.0)


def delayed_truth(t: float, waist, left, right, faults, line: Optional[DelayLine]):
    """(waist, left, right): the truth, or with an active "delay" the truth of size s ago.
    Records the current truth in `line` first (every sample)."""
    if line is None:
        return waist, left, right
    line.push(t, waist, left, right)
    d = active(faults, t, "delay")
    if not d:
        return waist, left, right
    x = line.at(t - d[0].size)
    return x[0:3], x[3:6], x[6:9]


def occluded_feet(t: float, left, right, faults):
    """(left, right, occluded (2,) bool): an occluded leg's circle moved out of range."""
    left = np.array(left, float)
    right = np.array(right, float)
    occ = np.zeros(2, bool)
    for f in active(faults, t, "occlusion"):
        k = 0 if f.leg == "left" else 1
        occ[k] = True
        foot = left if k == 0 else right
        foot[0] += _FAR
        foot[1] += _FAR
    return left, right, occ


def corrupt_scans(scans: dict, t: float, faults, rng: np.random.Generator, params) -> dict:
    """Kind "spurious": a share `size` of each scan's beams replaced by random ranges."""
    spur = active(faults, t, "spurious")
    if not spur:
        return scans
    share = min(1.0, max(f.size for f in spur))
    out = {}
    for name in sorted(scans):
        r = np.array(scans[name], float)
        mask = rng.random(r.shape) < share
        fake = rng.uniform(params.dmin_m, params.dmax_m, r.shape)
        if params.quantum_m > 0:
            fake = np.round(fake / params.quantum_m) * params.quantum_m
        r[mask] = fake[mask]
        out[name] = r
    return out


def apply_measurement_faults(t: float, waist, feet, valid: float, faults, previous_feet=None):
    """(waist (3,), feet (4,), valid) after the measurement-level faults active at t.

    previous_feet: the last output feet (mocap occlusion holds the occluded foot there).
    """
    waist = np.array(waist, float)
    feet = np.array(feet, float)
    for f in active(faults, t):
        if f.kind == "dropout":
            valid = 0.0
        elif f.kind == "heading_flip":
            waist[2] += math.radians(f.size if f.size != 0.0 else 180.0)
        elif f.kind == "outlier":
            waist[0] += f.size
        elif f.kind == "garbage":
            waist[:] = np.nan
            feet[:] = np.nan
            valid = 1.0
        elif f.kind == "occlusion" and previous_feet is not None:
            k = 0 if f.leg == "left" else 1
            feet[2 * k:2 * k + 2] = np.asarray(previous_feet, float)[2 * k:2 * k + 2]
    return waist, feet, valid


# ---------------------------------------------------------------------------------------
# Estimator side.


def _wrap(a: float) -> float:
    return math.pi - (math.pi - a) % (2.0 * math.pi)


_GATE_MAX_VELOCITY = tuple(float(v) for v in GATE_MAX_VELOCITY)


def gate_sample(core, status, waist_pose, feet):
    """(new, waist_pose): whether the sample is new and accepted, and, if so, the waist as a
    list (x, y, heading) with its heading re-resolved by continuity (else waist_pose as given).
    status, waist_pose, feet: lists of floats (EstimatorCore.step converts the ports' arrays).
    Updates the core's gate (`core._gate`, a list); see the module docstring."""
    g = core._gate
    flags = core._flags
    ts = status[1]
    if not (status[0] > 0.5 and ts != g[0] and ts != flags[3]):
        return False, waist_pose
    g[0] = ts
    # plain float arithmetic: 3 + 4 numbers, numpy calls would cost more than the math
    w0, w1, w2 = waist_pose[0], waist_pose[1], waist_pose[2]
    f0, f1, f2, f3 = feet[0], feet[1], feet[2], feet[3]
    isfinite = math.isfinite
    if not (isfinite(ts) and isfinite(w0) and isfinite(w1) and isfinite(w2) and isfinite(f0)
            and isfinite(f1) and isfinite(f2) and isfinite(f3)):
        g[2] += 1.0
        return False, waist_pose
    if not flags[0] > 0.5:  # not initialised: the first sample
        return True, [w0, w1, w2]
    h = ts - flags[3]
    if not h > 0.0:
        g[2] += 1.0
        return False, waist_pose
    # the prediction's velocity clipped to what a dancer can do (a garbage velocity estimate
    # must not steer the gate)
    cw = core._waist
    v0, v1, v2 = core.waist_diff.value_list
    m0, m1, m2 = _GATE_MAX_VELOCITY
    p0 = cw[0] + min(max(v0, -m0), m0) * h
    p1 = cw[1] + min(max(v1, -m1), m1) * h
    p2 = cw[2] + min(max(v2, -m2), m2) * h
    # heading: the candidate + k pi nearest to the prediction
    dth = _wrap(w2 - p2)
    k = round(dth / math.pi)
    if k != 0:
        dth -= k * math.pi
        g[3] += 1.0
    if abs(dth) > HEADING_GATE_RAD + 0.5 * GATE_YAW_ACCEL * h * h:
        g[2] += 1.0
        return False, waist_pose
    w2 = p2 + dth
    d2 = (w0 - p0) ** 2 + (w1 - p1) ** 2
    if d2 > CHI2_GATE * _gate_var(core._r_xy, h):
        g[2] += 1.0
        return False, waist_pose
    cf = core._feet
    limit = FOOT_JUMP_M + FOOT_SPEED_MPS * h
    if math.hypot(f0 - cf[0], f1 - cf[1]) > limit or math.hypot(f2 - cf[2], f3 - cf[3]) > limit:
        g[2] += 1.0
        return False, waist_pose
    return True, [w0, w1, w2]


def coasting_lead(core, t: float, new: bool) -> None:
    """Sets `core.lead_s` (and the time the estimate refers to, `core._gate[1]`)."""
    g = core._gate
    if new or core.phase.double_support or not core._flags[1] > 0.5:
        g[1] = core._flags[3]
    else:
        g[1] += core.dt  # single support, no sample: the EKF time update moved x one period
    since = t - g[1]
    if core.compensate_latency:
        core.lead_s = max(0.0, since + core._controller_delay)
    else:
        core.lead_s = since if since > core.dt else 0.0
