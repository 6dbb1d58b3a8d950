"""Estimation and prediction of the leader's motion (paper Sect. III): the `DancerEstimator`.

Pure-numpy core first, the Drake block last (a thin wrapper that calls the same core).

Single support (SSP):
    an EKF on the discretised 3D-LIPM with swing foot, model (4), in the current support
    foot's CoP frame. The CoP is the stance foot's measured position (low-passed). G_k =
    A_d(p_s,k) with p_s the measured swing foot in the CoP frame, H = I: the pseudo-measured
    state is (waist x, filtered xdot, waist y, filtered ydot, heading, filtered heading rate),
    velocities from filtered differentiation of the measured positions (see below). Process noise from
    `estimator.process_std` (paper Table I, degrees converted to radians), measurement noise
    from `estimator.measurement_std`. The estimate is kept in W and expressed in the CoP frame
    of the moment, so a change of support foot (a new CoP frame) re-initialises the filter
    without any jump of the world-frame estimate; entering SSP from DSP initialises it from
    the DSP estimate (again no jump) with the measurement covariance.
Double support (DSP):
    a low-pass of the measured pose that does not lag a pose moving at constant velocity:
    with `velocity_method` "kalman" (default) the position of the constant-acceleration
    Kalman filter below, otherwise a first-order low-pass (cut-off
    `estimator.lowpass_cutoff_hz`) with the filtered velocity as feed-forward; velocities
    from the filtered differentiation.
Predictor (N steps of dt):
    SSP: N applications of (4), the swing foot moving at its constant measured velocity, the
    support foot (CoP) fixed (paper Sect. III-B). DSP: constant linear and angular velocity
    of the measured pose. The output is the tracked frame p_h (d ahead of the waist with the
    leader's heading), headings continuous. Option `predictor="phase_aware"` (not in the
    paper): (4) only until the single support's expected end (learned rhythm), constant
    velocity after, which removes the main error of (4) at T = 0.2-0.3 s (horizons that run
    into the weight transfer, where (4) keeps diverging from the old stance foot).

Filtered differentiation of the waist (`estimator.velocity_method`):
    "kalman" (default): a constant-acceleration Kalman filter per axis (white jerk
    `pose_filter_jerk_std`, measurement noise `pose_filter_noise_std`): no lag at constant
    acceleration. "filtered" (the former default): `WAIST_DIFF_ORDER` cascaded first-order
    stages at `velocity_cutoff_hz`, ~36 ms of lag at 8 Hz, i.e. a velocity error of 0.07 m/s
    at the leader's 2 m/s^2. "polyfit": a causal least-squares parabola (Savitzky-Golay)
    through the last `velocity_window` samples. Measured (sim-velocity, seeds 1-5, closed
    loop): "kalman" halves the settled RMS error of "filtered" and removes most of its
    excursions above 1 cm; "polyfit" is unbiased too but its noise makes the almost greedy
    MPC chatter (mean error 1.6 cm against 0.5 cm with the 0.5 mm noise of the tests then).
    The swing foot's velocity (in (4)) comes from a second-order differentiation at
    `velocity_cutoff_hz`; the phase detector has its own at `phase_cutoff_hz`.
Latency (`estimator.compensate_latency`, default off, see its comment): the controller acts
    controller.offset_s - sensor.offset_s (2 ms) after the sample; the predictions are made
    for sample + that delay + j dt, the times the MPC's steps end (docs/INTERFACES.md states
    t_k + j dt: the same with the compensation off). `run_core` keeps it off by default, so
    that Table II measures the predictor at T = j dt after the sample.

The CoM of the model is identified with the measured waist on the floor plane (what the
robot's sensor sees; the paper's LRF measures the waist).

All numeric state of the core is packed into one flat float vector (`EstimatorCore.state_vector`)
so that the Drake block keeps it in discrete state (copies of a vector, no Python objects
in the context). Between packings the core and its components step the state as Python
floats (a few numbers each: plain float arithmetic costs a fraction of numpy calls on 2-6
element arrays); only the EKF's 6x6 covariance is numpy, updated in place in the vector.
tests/test_estimator_equivalence.py checks this code against matrix-form references.
"""


import dataclasses
import functools
import math
import struct

from typing import List

import numpy as np
from pydrake.systems.framework import LeafSystem


from systems import faults, lipm
from systems.lipm import TH, THD, XD, YD, DancerParams, X, Y
from systems.phase import (LEFT, FilteredDifferentiator, KalmanDifferentiator, PhaseDetector, PolynomialDifferentiator,
                           as_floats)

# Stages of the waist's filtered differentiation (systems.phase.FilteredDifferentiator).
WAIST_DIFF_ORDER = 2
PREDICTORS = ("paper", "phase_aware")
# Model-based compensation of the differentiator's lag in the velocity pseudo-measurements.
LAG_COMPENSATION = False


@dataclasses.dataclass
class EstimatorConfig:
    """EKF, double-support filter, phase detection and predictor (Sect. III)."""

    # Process noise standard deviations, paper Table I.
    process_std: List[float] = dataclasses.field(
        default_factory=lambda: [0.0040, 0.0216, 0.0016, 0.0198, 4.1196, 10.3591]
    )  # x m, xdot m/s, y m, ydot m/s, theta deg, thetadot deg/s (Table I)
    # Measurement noise standard deviations of the pseudo-measured state.
    measurement_std: List[float] = dataclasses.field(
        default_factory=lambda: [0.003, 0.03, 0.003, 0.03, 1.0, 10.0]
    )  # same units as process_std
    # Filtered differentiation of measured positions (two cascaded first-order low-passes):
    # the swing foot's velocity in the predictor, and the waist's if velocity_method is "filtered".
    velocity_cutoff_hz: float = 8.0
    # The same for the phase detector's foot speeds. With 0.2 mm foot noise a still foot's
    # speed stays below 0.022 m/s (99.9 %) at 12 Hz, with ~23 ms of lag (8 Hz: 0.012 m/s, 40 ms;
    # 20 Hz: 0.04 m/s, 16 ms). Chosen on seeds 1-5: 20 Hz agrees best with the truth (0.947)
    # but the loop is worse (max error 0.8-1.05 cm against 0.4-0.56 cm at 8-12 Hz): landing
    # seen late keeps (4) on into the first part of the weight transfer, which predicts it
    # better than the double support's constant velocity.
    phase_cutoff_hz: float = 12.0
    # Velocity pseudo-measurements of the waist: "filtered" (above), "polyfit" (causal
    # least-squares parabola through the last velocity_window samples, no lag at constant
    # acceleration) or "kalman" (below; no lag at constant acceleration, least noise).
    velocity_method: str = "kalman"
    velocity_window: int = 15  # samples of the polyfit window
    # "kalman": a constant-acceleration Kalman filter per axis of the measured waist pose, its
    # position the (low-passed) pose and its velocity the velocity pseudo-measurement.
    # Its white jerk (the bandwidth; chosen on seeds 1-5: 2.5-10 m/s^3 give the same loop) and
    # the measurement noise it assumes (the sensor's defaults).
    pose_filter_jerk_std: List[float] = dataclasses.field(default_factory=lambda: [5.0, 5.0, 115.0])  # m/s^3, m/s^3, deg/s^3
    pose_filter_noise_std: List[float] = dataclasses.field(default_factory=lambda: [0.0001, 0.0001, 0.03])  # m, m, deg
    # Predict to the controller's times (sample + controller.offset_s - sensor.offset_s + j dt)
    # instead of sample + j dt: the 2 ms sensor-to-command latency compensated. Off: measured
    # on seeds 1-10 (sim-velocity, 20 s), on lowers the settled RMS error a little (1.1 against
    # 1.3 mm) but the rare excursions of the almost greedy MPC grow (worst error after 2 s
    # 1.01 against 0.66 cm, mean of the per-seed maxima 0.57 against 0.44 cm).
    compensate_latency: bool = False
    lowpass_cutoff_hz: float = 6.0  # double-support low-pass of the measured pose
    # Phase-detection thresholds, above the still-foot speed noise (see phase_cutoff_hz):
    # chosen on seeds 1-5 (agreement with the truth 0.925 at 12 Hz; with 0.25 / 0.12 m/s, the
    # values for 3 mm foot noise, lift-off is seen ~70 ms late: 0.87).
    swing_speed_on_mps: float = 0.05  # a foot faster than this starts swinging
    swing_speed_off_mps: float = 0.035  # a swinging foot slower than this has landed
    # Lift-off from the rhythm (systems/phase.py): the double support's length, last landing
    # seen to the swing's start dated from the foot's displacement, is learned; when a double
    # support has lasted as long, the foot that did not take the weight is reported lifting
    # off (withdrawn if it does not reach swing_speed_on_mps within 0.1 s). Agreement with the
    # truth on seeds 1-5 (sim-velocity, sensor noise): 0.962-0.968 against 0.925-0.930 with
    # speed alone, whose lift-off is ~4 samples late (the swing starts from rest, minimum
    # jerk); landings unchanged. Model (4) still starts when the swing reaches swing speed
    # (`PhaseDetector.swing_confirmed`), so the loop and Table II are bit for bit those of
    # speed alone. Started at the reported lift-off, (4) made them worse (measured on the
    # Done-when runs: sim-acceleration seed 0 RMS from 2 s 2.15 against 1.63 mm with a 15 mm
    # excursion at 9.7 s; Table II heading at 0.1 s 0.252 against 0.243 deg, seed 0); likely
    # its CoP at the stance foot's centre, wrong while the leader's CoP is still at the heel.
    lift_off_from_rhythm: bool = True
    # Lift-off also when a foot at rest is farther than this from its settled (averaged)
    # position; 0 = off. 0.8 mm (4 x the foot noise) on seeds 1-5: 0.941 alone (lift-off ~3
    # samples late; the foot moves < 0.3 mm in the first 10 ms), no gain with the rhythm.
    lift_off_displacement_m: float = 0.0
    offset_s: float = 0.001  # event offset after the sensor's sample
    # "paper": N steps of (4) in single support, the dancer assumed to stay in it (Sect. III-B);
    # "phase_aware": (4) until the single support's expected end, then constant velocity
    # (an extension of this implementation, not the paper's).
    predictor: str = "paper"

try:  # the LAPACK gufunc behind np.linalg.solve, without its per-call wrapper (same result)
    from numpy.linalg import _umath_linalg

    def _solve(a, b, out):
        return _umath_linalg.solve(a, b, signature="dd->d", out=out)

    _solve(np.eye(2), np.eye(2), np.empty((2, 2)))
except Exception:  # pragma: no cover - another numpy layout

    def _solve(a, b, out):
        out[...] = np.linalg.solve(a, b)
        return out


def _unwrap_near(angle: float, reference: float) -> float:
    """lipm.unwrap_near for two floats, without numpy (the same arithmetic: Python's float %
    is numpy's np.mod)."""
    return reference + (math.pi - (math.pi - (angle - reference)) % (2.0 * math.pi))


def dancer_params(config: "ScenarioConfig") -> DancerParams:
    """The estimator's nominal model (config.dancer, Table III)."""
    d = config.dancer
    return DancerParams(m=d.m, m_s=d.m_s, I=d.I, z_c=d.z_c, g=d.g)


def std_to_si(std6) -> np.ndarray:
    """(x m, xdot m/s, y m, ydot m/s, theta deg, thetadot deg/s) -> SI (rad)."""
    s = np.asarray(std6, dtype=float).copy()
    s[TH] = math.radians(s[TH])
    s[THD] = math.radians(s[THD])
    return s


class _FloatWriter:
    """`write(*values)` writes floats into a slice of a C-contiguous float64 array with
    struct.pack_into on the array's buffer: a few times faster than numpy's conversion of a
    Python list (`array[slice] = values`), with the same result. The count must match."""

    def __init__(self, array: np.ndarray, sl: slice):
        if not (array.dtype == np.float64 and array.flags.c_contiguous):
            raise ValueError("need a C-contiguous float64 array")
        self._array, self._start, self._count = array, sl.start, sl.stop - sl.start
        self._bind()

    def _bind(self) -> None:
        self.write = functools.partial(struct.Struct(f"{self._count}d").pack_into,
                                       memoryview(self._array).cast("B"), 8 * self._start)

    def __getstate__(self):  # a memoryview cannot be pickled: bound again on loading
        return {k: v for k, v in self.__dict__.items() if k != "write"}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind()


def _contiguous(P: np.ndarray) -> np.ndarray:
    """P itself if it is a C-contiguous float64 array (what ndarray.dot(out=) needs), else a copy."""
    return P if P.dtype == np.float64 and P.flags.c_contiguous else np.ascontiguousarray(P, dtype=float)


# ---------------------------------------------------------------------------------------
# Pure functions.


class LipmEkf:
    """EKF time and measurement updates on model (4), H = I. Buffers preallocated; x and P
    are updated in place. `predict_floats` / `update_floats` are the same updates for a
    state given as a list of floats (what `EstimatorCore` keeps) and P a C-contiguous float64
    (6, 6) array, updated in place. Q and R are fixed at construction.

    Args:
        params: dancer model.
        dt: period [s].
        Q: (6, 6) process noise covariance (per step).
        R: (6, 6) measurement noise covariance.
    """

    def __init__(self, params: DancerParams, dt: float, Q, R):
        self.params = params
        self.dt = float(dt)
        self.Q = np.array(Q, dtype=float)
        self.R = np.array(R, dtype=float)
        self.A = np.empty((6, 6))
        self.B = np.empty((6, 2))
        self._I = np.eye(6)
        self._tmp = np.empty((6, 6))
        self.innovation = np.zeros(6)
        self._write_innovation = _FloatWriter(self.innovation, slice(0, 6))
        self.S = np.zeros((6, 6))
        # Joseph form as one product: P <- W D W^T with W = [I - K, K] (stored transposed,
        # Wt = [(I - K)^T; K^T], K^T = S^-1 P) and D = diag(P, R)
        self._Wt = np.zeros((12, 6))
        self._D = np.zeros((12, 12))
        self._D[6:, 6:] = self.R
        self._WD = np.empty((6, 12))
        self._step = None  # lipm.AffineStep for self.dt, made on first use
        self._write_A = None  # writes the heading rows of A (the others are A_d(0)'s)

    def _affine_step(self) -> lipm.AffineStep:
        step = self._step
        if step is None or step.dt != self.dt:
            step = self._step = lipm.affine_step(self.dt, self.params)
            self.A[:] = step.A0
            self._write_A = _FloatWriter(self.A, slice(6 * TH, 6 * THD + 6))
        return step

    def predict(self, x, P, p_s) -> None:
        """x <- A_d(p_s) x + B_d(p_s) p_s; P <- A_d P A_d^T + Q (x in the CoP frame)."""
        work = _contiguous(P)
        x[:] = self.predict_floats(np.asarray(x, dtype=float).tolist(), work, float(p_s[0]), float(p_s[1]))
        if work is not P:
            P[:] = work

    def predict_floats(self, x, P, x_s: float, y_s: float) -> tuple:
        """`predict` for x a 6-sequence of floats and p_s = (x_s, y_s); returns the new x."""
        step = self._affine_step()
        # A_d(p_s): the entries of lipm.AffineStep.matrix_into, only the heading rows depend on p_s
        a2, a3, a4 = step.a2, step.a3, step.a4
        self._write_A.write(a2 * y_s, a3 * y_s, -a2 * x_s, -a3 * x_s, 1.0, step.dt,
                            a4 * y_s, a2 * y_s, -a4 * x_s, -a2 * x_s, 0.0, 1.0)
        A = self.A
        A.dot(P, out=self._tmp)  # ndarray.dot: the same BLAS product as matmul, less overhead
        self._tmp.dot(A.T, out=P)
        P += self.Q
        return step.advance(x, x_s, y_s)

    def update(self, x, P, z) -> None:
        """Measurement update with z = x + v, v ~ N(0, R) (Joseph form)."""
        work = _contiguous(P)
        x[:] = self.update_floats(np.asarray(x, dtype=float).tolist(), work, [float(v) for v in z])
        if work is not P:
            P[:] = work

    def update_floats(self, x, P, z) -> list:
        """`update` for x and z 6-sequences of floats; returns the new x."""
        self._write_innovation.write(*[zi - xi for zi, xi in zip(z, x)])
        np.add(P, self.R, out=self.S)
        Wt = self._Wt
        Kt = _solve(self.S, P, Wt[6:])  # K^T = S^-1 P (P and S symmetric)
        np.subtract(self._I, Kt, out=Wt[:6])
        dx = self.innovation.dot(Kt).tolist()  # K innovation
        self._D[:6, :6] = P
        Wt.T.dot(self._D, out=self._WD)
        self._WD.dot(Wt, out=P)  # (I - K) P (I - K)^T + K R K^T
        return [xi + di for xi, di in zip(x, dx)]


def predict_single_support(x_cop, cop_xy, swing_cop, swing_velocity, dt, n, params, out_world,
                           A=None, B=None):
    """SSP predictor: n steps of (4), swing foot at constant velocity (Sect. III-B).

    Step j (0-based) holds the swing foot at p_s + v_s j dt over [t + j dt, t + (j+1) dt].

    Args:
        x_cop: (6,) current state in the CoP frame.
        cop_xy: (2,) CoP in W.
        swing_cop: (2,) swing foot now, CoP frame.
        swing_velocity: (2,) swing-foot velocity.
        dt, n: step and number of steps.
        params: model.
        out_world: (>=n, 6) written with the predicted states in W.
        A, B: optional preallocated (6,6), (6,2) buffers.
    """
    # (4) as its affine pieces in p_s (lipm.AffineStep), stepped in float arithmetic; A, B
    # are kept in the signature for callers that pass buffers.
    rows = []
    single_support_rows(lipm.affine_step(dt, params), [float(v) for v in x_cop], float(swing_cop[0]),
                        float(swing_cop[1]), float(swing_velocity[0]), float(swing_velocity[1]), n,
                        float(cop_xy[0]), float(cop_xy[1]), rows, [], 0.0)
    if n:
        out_world[:n] = np.reshape(rows, (n, 6))
    return out_world


def predict_constant_velocity(pose, velocity, dt, n, out_world):
    """DSP predictor (and the constant-velocity baseline): pose + velocity * j dt, j = 1..n,
    written as model states (x, xdot, y, ydot, theta, thetadot) in W into out_world (n, 6)."""
    rows = []
    constant_velocity_rows([float(v) for v in pose[:3]], [float(v) for v in velocity[:3]], dt, n, rows, [], 0.0)
    if n:
        out_world[:n] = np.reshape(rows, (n, 6))
    return out_world


def states_to_targets(states_world, d, out):
    """Tracked frames p_h (n, 3) of model states in W (CoM taken as the waist)."""
    th = states_world[:, TH]
    out[:, 0] = states_world[:, X] + d * np.cos(th)
    out[:, 1] = states_world[:, Y] + d * np.sin(th)
    out[:, 2] = th
    return out


# Float-arithmetic forms of the predictors (a state is 6 floats; n states are a flat list of
# 6 n, their tracked frames one of 3 n): a rollout of 6 numbers per step costs less in Python
# floats than in numpy calls.


def single_support_rows(step, x_cop, x_s, y_s, v_x, v_y, n, cop_x, cop_y, rows, targets, d) -> None:
    """`predict_single_support` on floats: appends the n predicted states in W to `rows` and
    their tracked frames (`states_to_targets`) to `targets`.

    Args:
        step: `lipm.affine_step(dt, params)`, model (4) for the step dt.
        x_cop: the current state (6 floats), CoP frame.
        x_s, y_s, v_x, v_y: the swing foot now (CoP frame) and its velocity.
        n: steps.
        cop_x, cop_y: the CoP in W.
        rows, targets: lists extended with 6 n and 3 n floats.
        d: the tracked frame's distance ahead of the waist.
    """
    # lipm.AffineStep.advance written out (the same arithmetic, without a call per step)
    c, cs, sc, a2, a3, a4, b1, b2, dt = step.c, step.cs, step.sc, step.a2, step.a3, step.a4, step.b1, step.b2, step.dt
    cos, sin = math.cos, math.sin
    x0, x1, x2, x3, x4, x5 = x_cop
    for j in range(n):
        xs = x_s + v_x * j * dt
        ys = y_s + v_y * j * dt
        x0, x1, x2, x3, x4, x5 = (c * x0 + cs * x1 + b1 * xs,
                                  sc * x0 + c * x1 + b2 * xs,
                                  c * x2 + cs * x3 + b1 * ys,
                                  sc * x2 + c * x3 + b2 * ys,
                                  ys * (a2 * x0 + a3 * x1) - xs * (a2 * x2 + a3 * x3) + x4 + dt * x5,
                                  ys * (a4 * x0 + a2 * x1) - xs * (a4 * x2 + a2 * x3) + x5)
        wx, wy = x0 + cop_x, x2 + cop_y
        rows += (wx, x1, wy, x3, x4, x5)
        targets += (wx + d * cos(x4), wy + d * sin(x4), x4)


def constant_velocity_rows(pose, velocity, dt, n, rows, targets, d) -> None:
    """`predict_constant_velocity` on floats: appends the n states (pose + velocity j dt,
    j = 1..n, 6 floats each) to `rows` and their tracked frames to `targets`."""
    p0, p1, p2 = pose
    v0, v1, v2 = velocity
    cos, sin = math.cos, math.sin
    for j in range(1, n + 1):
        h = j * dt
        x, y, th = p0 + v0 * h, p1 + v1 * h, p2 + v2 * h
        rows += (x, v0, y, v1, th, v2)
        targets += (x + d * cos(th), y + d * sin(th), th)


# ---------------------------------------------------------------------------------------
# The stateful core.


class _Layout:
    """Named slices of one flat state vector."""

    def __init__(self, fields):
        self.slices = {}
        i = 0
        for name, size in fields:
            self.slices[name] = slice(i, i + size)
            i += size
        self.size = i

    def span(self, first: str, last: str) -> slice:
        """The slice from field `first` to field `last` (both included; contiguous)."""
        return slice(self.slices[first].start, self.slices[last].stop)


class EstimatorCore:
    """The estimator and predictor of Sect. III, stepped once per estimator period.

    Args:
        config: the scenario (dancer, estimator, controller.N/dt/d are used).
        N: predictor steps (default config.controller.N).
        keep_baseline: also compute, in every phase, the constant-velocity prediction
            (`baseline_states`), for analysis.
        predictor: "paper" (default; Sect. III-B: N steps of (4), the dancer assumed to stay
            in single support) or "phase_aware" ((4) until the end of the single support
            expected from the learned rhythm, `PhaseDetector.ss_remaining`, then constant
            velocity through the weight transfer). Default: `config.estimator.predictor` if
            the config has that key, else "paper".
        lag_compensation: add the model's acceleration times the differentiator's lag to the
            velocity pseudo-measurements (default `LAG_COMPENSATION`, off).

    After `step`, read `predicted_target` (N, 3), `current_target` (3,), `estimated_state`
    (6,) in W, `estimated_phase` (2,), `predicted_states` (N, 6) in W, `initialised`.
    Predictions are made from the latest sample (estimator.offset_s before the tick).

    The numeric state is kept in lists of Python floats (`_flags`, `_x`, `_cop`, ...,
    `_outputs`; systems/faults.py reads and writes `_gate` too), the components keep theirs
    likewise: arithmetic on a few numbers costs less than numpy calls. `state_vector` packs
    them into the flat vector (P, 6x6, is updated in place in it); `flags`, `x`, `cop`, the
    outputs above, ... are array copies of them.
    """

    def __init__(self, config: "ScenarioConfig", N: int | None = None, keep_baseline: bool = False,
                 predictor: str | None = None, lag_compensation: bool | None = None,
                 compensate_latency: bool | None = None):
        est = config.estimator
        self.predictor = predictor or getattr(est, "predictor", "paper")
        if self.predictor not in PREDICTORS:
            raise ValueError(f"predictor must be one of {PREDICTORS}, got {self.predictor!r}")
        self.params = dancer_params(config)
        self.dt = float(config.controller.dt)
        self.N = int(config.controller.N if N is None else N)
        self.d = float(config.controller.d)
        self.lowpass_cutoff_hz = float(est.lowpass_cutoff_hz)
        # the CoP's low-pass gain per period
        self._cop_gain = 1.0 - math.exp(-2.0 * math.pi * self.lowpass_cutoff_hz * self.dt)
        Q = np.diag(std_to_si(est.process_std) ** 2)
        self.R = np.diag(std_to_si(est.measurement_std) ** 2)
        self._r_xy = float(self.R[0, 0])  # the position gate's measurement variance (systems/faults.py)
        self.ekf = LipmEkf(self.params, self.dt, Q, self.R)
        self._step_model = lipm.affine_step(self.dt, self.params)
        self.phase = PhaseDetector.from_config(est, LEFT)
        # The swing foot's velocity for the predictor: a smoother differentiation than the
        # detector's (which is fast, for early phase changes; its noise would enter (4)).
        self.feet_diff = FilteredDifferentiator(4, est.velocity_cutoff_hz, WAIST_DIFF_ORDER)
        self.velocity_method = getattr(est, "velocity_method", "filtered")
        if self.velocity_method == "polyfit":
            self.waist_diff = PolynomialDifferentiator(3, int(est.velocity_window), 2)
        elif self.velocity_method == "kalman":
            jerk = np.array(est.pose_filter_jerk_std, dtype=float)
            noise = np.array(est.pose_filter_noise_std, dtype=float)
            jerk[2], noise[2] = math.radians(jerk[2]), math.radians(noise[2])
            self.waist_diff = KalmanDifferentiator(3, jerk, noise)
        else:
            self.waist_diff = FilteredDifferentiator(3, est.velocity_cutoff_hz, WAIST_DIFF_ORDER)
        # Latency compensation: the controller acts (controller.offset_s - estimator.offset_s)
        # after this block's tick, and its step j ends j dt after that; predict to those times.
        if compensate_latency is None:
            compensate_latency = getattr(est, "compensate_latency", False)
        self.compensate_latency = bool(compensate_latency)
        self._controller_delay = float(config.controller.offset_s - est.offset_s)
        self.lead_s = 0.0
        self.keep_baseline = keep_baseline
        self.lag_compensation = LAG_COMPENSATION if lag_compensation is None else bool(lag_compensation)
        h = config.sensor.period_s
        a_lp = math.exp(-2.0 * math.pi * est.velocity_cutoff_hz * h)
        if self.velocity_method in ("polyfit", "kalman"):
            self.velocity_lag_s = 0.0  # exact for constant acceleration
        else:
            self.velocity_lag_s = WAIST_DIFF_ORDER * a_lp / (1.0 - a_lp) * h + 0.5 * h  # discrete lag
        n = self.N
        self._phase_size = self.phase.state_size
        self._wdiff_size = self.waist_diff.state_size
        self.layout = _Layout([
            ("flags", 6),  # initialised, ekf_active, ekf_support, last_sample_t, spare, spare
            ("x", 6), ("P", 36), ("cop", 2), ("cop_prev", 2), ("swing_prev", 2),
            ("ds_pose", 3), ("waist", 3), ("feet", 4),
            ("phase_det", self._phase_size), ("waist_diff", self._wdiff_size),
            ("feet_diff", self.feet_diff.state_size),
            ("predicted_target", 3 * n), ("current_target", 3), ("estimated_state", 6),
            ("estimated_phase", 2), ("gate", faults.GATE_SIZE),  # gate: systems/faults.py
        ])
        self._s = np.zeros(self.layout.size)
        L = self.layout.slices
        self.P = self._s[L["P"]].reshape(6, 6)
        # what one write each fills (see _saved_state and step)
        self._feet_span = self.layout.span("cop", "feet")
        self._write_head = _FloatWriter(self._s, self.layout.span("flags", "x"))
        self._write_feet = _FloatWriter(self._s, self._feet_span)
        self._outputs_span = self.layout.span("predicted_target", "estimated_phase")
        self._write_rest = _FloatWriter(self._s, self.layout.span("phase_det", "gate"))  # components to gate
        self._predicted_rows = [0.0] * (6 * n)  # predicted_states, made an array when read
        self.baseline_states = np.zeros((n, 6))
        self.baseline_targets = np.zeros((n, 3))
        self._write_baseline = _FloatWriter(self.baseline_states, slice(0, 6 * n))
        self._write_baseline_targets = _FloatWriter(self.baseline_targets, slice(0, 3 * n))
        self._A = np.empty((6, 6))
        self._B = np.empty((6, 2))
        self._version = 0  # bumped by step, reset and load_state_vector (DancerEstimator's sync)
        self.reset()

    # -- state vector ---------------------------------------------------------------------

    @property
    def state_size(self) -> int:
        return self.layout.size

    def state_vector(self) -> np.ndarray:
        """A copy of the full numeric state (components saved into it first)."""
        return self._saved_state().copy()

    def _saved_state(self) -> np.ndarray:
        """The state vector itself (not a copy), the float state packed into it first."""
        self._write_head.write(*self._flags, *self._x)
        self._write_feet.write(*self._cop, *self._cop_prev, *self._swing_prev, *self._ds_pose, *self._waist,
                               *self._feet)
        self._write_rest.write(*self.phase.state_values(), *self.waist_diff.state_values(),
                               *self.feet_diff.state_values(), *self._outputs, *self._gate)
        return self._s

    def load_state_vector(self, v) -> None:
        self._version += 1
        self._s[:] = v
        L = self.layout.slices
        head = self._s[:L["P"].start].tolist()
        self._flags, self._x = head[:6], head[6:12]
        rest = self._s[self._feet_span].tolist()
        self._cop, self._cop_prev, self._swing_prev = rest[0:2], rest[2:4], rest[4:6]
        self._ds_pose, self._waist, self._feet = rest[6:9], rest[9:12], rest[12:16]
        self._gate = self._s[L["gate"]].tolist()
        self._outputs = self._s[self._outputs_span].tolist()
        self.phase.load(self._s[L["phase_det"]])
        self.feet_diff.load(self._s[L["feet_diff"]])
        self.waist_diff.load(self._s[L["waist_diff"]])

    def reset(self) -> None:
        self._version += 1
        self._s.fill(0.0)
        self._flags = [0.0, 0.0, 0.0, -math.inf, 0.0, 0.0]
        self._x = [0.0] * 6  # estimate in W
        self._cop = [0.0, 0.0]
        self._cop_prev = [0.0, 0.0]
        self._swing_prev = [0.0, 0.0]  # swing foot in W at the previous tick
        self._ds_pose = [0.0] * 3
        self._waist = [0.0] * 3  # last measured waist (heading unwrapped)
        self._feet = [0.0] * 4
        self._gate = [-math.inf, 0.0, 0.0, 0.0]  # outlier gate and coasting (systems/faults.py)
        self.phase.reset()
        self.waist_diff.reset()
        self.feet_diff.reset()
        self._predicted_rows = [0.0] * (6 * self.N)
        self._outputs = [0.0] * (3 * self.N + 9) + [1.0, float(LEFT)]  # see step
        self._saved_state()

    # -- the float state as arrays (copies) -------------------------------------------------

    @property
    def predicted_states(self) -> np.ndarray:
        """(N, 6) the predicted model states in W (a copy)."""
        return np.reshape(self._predicted_rows, (self.N, 6))

    @property
    def predicted_target(self) -> np.ndarray:
        """(N, 3) the predicted tracked frames p_h in W (a copy)."""
        return np.reshape(self._outputs[:3 * self.N], (self.N, 3))

    @property
    def current_target(self) -> np.ndarray:
        """(3,) the tracked frame p_h of the estimate (a copy)."""
        return np.array(self._outputs[3 * self.N:3 * self.N + 3])

    @property
    def estimated_state(self) -> np.ndarray:
        """(6,) the estimate in W (a copy)."""
        return np.array(self._outputs[3 * self.N + 3:3 * self.N + 9])

    @property
    def estimated_phase(self) -> np.ndarray:
        """(2,) [double support 0/1, support foot] (a copy)."""
        return np.array(self._outputs[3 * self.N + 9:])

    @property
    def flags(self) -> np.ndarray:
        return np.array(self._flags)

    @property
    def x(self) -> np.ndarray:
        """(6,) the estimate in W."""
        return np.array(self._x)

    @property
    def cop(self) -> np.ndarray:
        return np.array(self._cop)

    @property
    def cop_prev(self) -> np.ndarray:
        return np.array(self._cop_prev)

    @property
    def swing_prev(self) -> np.ndarray:
        return np.array(self._swing_prev)

    @property
    def ds_pose(self) -> np.ndarray:
        return np.array(self._ds_pose)

    @property
    def waist(self) -> np.ndarray:
        return np.array(self._waist)

    @property
    def feet(self) -> np.ndarray:
        return np.array(self._feet)

    @property
    def gate(self) -> np.ndarray:
        return np.array(self._gate)

    # -- flags ----------------------------------------------------------------------------

    @property
    def initialised(self) -> bool:
        return self._flags[0] > 0.5

    @property
    def ekf_active(self) -> bool:
        return self._flags[1] > 0.5

    @property
    def ekf_support(self) -> int:
        return int(round(self._flags[2]))

    @property
    def foot_velocity(self) -> np.ndarray:
        """(4,) the feet's velocities the predictor uses (vlx, vly, vrx, vry)."""
        return self.feet_diff.value

    @property
    def double_support(self) -> bool:
        return self.phase.double_support

    @property
    def support(self) -> int:
        return self.phase.support

    # -- stepping -------------------------------------------------------------------------

    def step(self, t: float, waist_pose, feet, status) -> None:
        """One estimator period at time t with the sensor's current outputs.

        Args:
            t: time of the tick [s].
            waist_pose: (3,) measured waist (x, y, heading) W.
            feet: (4,) measured feet (lx, ly, rx, ry) W.
            status: (2,) [valid, sample time]; a sample is new when valid and its time changed.
        """
        self._version += 1
        flags = self._flags
        # new, valid and accepted by the outlier gate (heading re-resolved by continuity)
        status, feet = as_floats(status), as_floats(feet)
        new, waist_pose = faults.gate_sample(self, status, as_floats(waist_pose), feet)
        if new:
            ts = flags[3] = float(status[1])
            self._ingest(ts, waist_pose, feet)
        if not flags[0] > 0.5:
            return
        det = self.phase
        single_support = not det.double_support and det.swing_confirmed  # (4) once the swing is confirmed
        if single_support:
            x = self._single_support_update(new)
        else:
            flags[1] = 0.0
            ds, v = self._ds_pose, self.waist_diff.value_list
            x = [ds[0], v[0], ds[1], v[1], ds[2], v[2]]
        self._x = x
        faults.coasting_lead(self, t, new)  # coast on the prediction without a sample
        out = self._predict(single_support)  # the outputs, in the layout's order: predicted_target,
        th = x[TH]
        out += (x[X] + self.d * math.cos(th), x[Y] + self.d * math.sin(th), th)  # current_target,
        out += x  # estimated_state,
        out += (float(det.double_support), float(det.support))  # estimated_phase
        self._outputs = out
        if self.keep_baseline:
            self._baseline()

    def _single_support_update(self, new: bool) -> list:
        """The EKF in single support (entered, or time and measurement updates); returns the
        estimate in W."""
        flags = self._flags
        det = self.phase
        s = det.support
        f = self._feet
        stance = f[2 * s: 2 * s + 2]
        swing = f[2 * det.swing: 2 * det.swing + 2]
        if not flags[1] > 0.5:
            # Entering SSP: initialise from the DSP estimate (continuous in W).
            ds, v = self._ds_pose, self.waist_diff.value_list
            x = [ds[0], v[0], ds[1], v[1], ds[2], v[2]]
            self._cop = stance
            self.P[:] = self.R
            flags[1] = 1.0
            flags[2] = float(s)
        else:
            cop = self._cop
            if s != int(round(flags[2])):
                # Support changed foot without a detected DSP: new CoP frame, same W estimate.
                flags[2] = float(s)
                cop = stance
            elif new:
                a = self._cop_gain
                cop = [cop[0] + a * (stance[0] - cop[0]), cop[1] + a * (stance[1] - cop[1])]
            self._cop = cop
            # Time update over the last period with the previous CoP and swing foot.
            cx, cy = self._cop_prev
            x0, x1, x2, x3, x4, x5 = self._x
            x0, x1, x2, x3, x4, x5 = self.ekf.predict_floats(
                (x0 - cx, x1, x2 - cy, x3, x4, x5), self.P, self._swing_prev[0] - cx, self._swing_prev[1] - cy)
            x0 += cx
            x2 += cy
            if new:
                # measurement update in the CoP frame of now
                w, v = self._waist, self.waist_diff.value_list
                cx, cy = cop
                z = [w[0] - cx, v[0], w[1] - cy, v[1], _unwrap_near(w[2], x4), v[2]]
                xc = [x0 - cx, x1, x2 - cy, x3, x4, x5]
                if self.lag_compensation:
                    # the filtered derivative lags a signal of acceleration a by
                    # lag = order a_lp / (1 - a_lp) h + h / 2: add lag * a, a from model (2).
                    # Off by default: with the CoP at the foot's centre the model's
                    # acceleration is biased (the leader's CoP rolls) and this hurt.
                    xdot = lipm.continuous_dynamics(np.array(xc), np.array([swing[0] - cx, swing[1] - cy]),
                                                    self.params)
                    z[XD] += self.velocity_lag_s * xdot[XD]
                    z[YD] += self.velocity_lag_s * xdot[YD]
                    z[THD] += self.velocity_lag_s * xdot[THD]
                x0, x1, x2, x3, x4, x5 = self.ekf.update_floats(xc, self.P, z)
                x0 += cx
                x2 += cy
            x = [x0, x1, x2, x3, x4, x5]
        self._cop_prev = self._cop[:]
        self._swing_prev = swing
        return x

    def _ingest(self, ts, waist_pose, feet):
        if self._flags[0] > 0.5:
            heading = _unwrap_near(waist_pose[2], self._waist[2])
        else:
            heading = waist_pose[2]
        self._waist = waist = [waist_pose[0], waist_pose[1], heading]
        self._feet = feet = feet[:4]
        self.phase.update(ts, feet)
        self.feet_diff.push(ts, feet)
        prev_t = self.waist_diff._t
        v = self.waist_diff.push(ts, waist)
        if not self._flags[0] > 0.5:
            self._ds_pose = waist[:]
            self._x = [waist[0], 0.0, waist[1], 0.0, waist[2], 0.0]
            self._flags[0] = 1.0
            return
        if self.velocity_method == "kalman":
            # the constant-acceleration filter's position is the low-passed pose
            self._ds_pose = self.waist_diff.smoothed_list[:]
            return
        h = ts - prev_t if prev_t is not None else self.dt
        # DSP low-pass with velocity feed-forward.
        a = 1.0 - math.exp(-2.0 * math.pi * self.lowpass_cutoff_hz * h)
        ds = self._ds_pose
        for k in range(3):
            pred = ds[k] + v[k] * h
            ds[k] = pred + a * (waist[k] - pred)

    def _predict(self, single_support: bool) -> list:
        """Sets `predicted_states`; returns the predicted targets (a flat list of 3 N)."""
        det = self.phase
        n = self.N
        lead = self.lead_s
        rows, targets = [], []
        if not single_support:
            vel = self.waist_diff.value_list
            pose = [p + v * lead for p, v in zip(self._ds_pose, vel)]
            constant_velocity_rows(pose, vel, self.dt, n, rows, targets, self.d)
        else:
            cx, cy = self._cop
            x = self._x
            xc = [x[0] - cx, x[1], x[2] - cy, x[3], x[4], x[5]]
            i = 2 * det.swing
            vx, vy = self.feet_diff.value_list[i:i + 2]
            sx, sy = self._swing_prev[0] - cx, self._swing_prev[1] - cy
            if lead > 0.0:
                # (4) over the latency first, the swing foot held where it is measured
                swing_now = np.array([sx, sy])
                lipm.discretize_into(lead, swing_now, self.params, self._A, self._B)
                xc = (self._A @ np.array(xc) + self._B @ swing_now).tolist()
                sx, sy = sx + vx * lead, sy + vy * lead
            n_ss = n
            if self.predictor == "phase_aware":
                remaining = det.ss_remaining()
                if not math.isnan(remaining):
                    n_ss = min(n, int(round(max(0.0, remaining - lead) / self.dt)))
            single_support_rows(self._step_model, xc, sx, sy, vx, vy, n_ss, cx, cy, rows, targets, self.d)
            if n_ss < n:
                # phase-aware: the foot lands at the expected end of the single support; from
                # there on the weight transfer is predicted at constant velocity
                last = rows[-6:] if n_ss > 0 else x
                constant_velocity_rows((last[X], last[Y], last[TH]), (last[XD], last[YD], last[THD]), self.dt,
                                       n - n_ss, rows, targets, self.d)
        self._predicted_rows = rows
        return targets

    def _baseline(self):
        """Constant-velocity baseline in every phase: the DSP predictor (low-passed measured
        pose, filtered velocity), whatever the phase."""
        rows, targets = [], []
        constant_velocity_rows(self._ds_pose, self.waist_diff.value_list, self.dt, self.N, rows, targets, self.d)
        self._write_baseline.write(*rows)
        self._write_baseline_targets.write(*targets)


def run_core(config: "ScenarioConfig", t, waist, feet, valid=None, N=None, keep_baseline=True, predictor=None,
             compensate_latency=False):
    """Runs an EstimatorCore over a sampled measurement stream, one tick per sample.

    The estimator ticks at controller.dt; this helper assumes the sensor period equals it
    (the sim scenarios) and ticks once per sample, which is what the diagram does with the
    estimator's offset after the sensor's (the ticks are at t + estimator.offset_s -
    sensor.offset_s).

    compensate_latency: False (default) predicts to t + j dt, the predictor's own accuracy
    (Table II); None takes `estimator.compensate_latency` (what the diagram does: t + the
    sample-to-command delay + j dt).

    Returns:
        dict of arrays over the M samples: `predicted_states` (M, N, 6), `predicted_target`
        (M, N, 3), `baseline_states` (M, N, 6), `estimated_state` (M, 6), `double_support`
        (M,), `support` (M,), `current_target` (M, 3).
    """
    core = EstimatorCore(config, N=N, keep_baseline=keep_baseline, predictor=predictor,
                         compensate_latency=compensate_latency)
    tick_offset = (config.estimator.offset_s - config.sensor.offset_s) % config.controller.dt
    M = len(t)
    n = core.N
    out = dict(
        predicted_states=np.zeros((M, n, 6)),
        predicted_target=np.zeros((M, n, 3)),
        baseline_states=np.zeros((M, n, 6)),
        estimated_state=np.zeros((M, 6)),
        current_target=np.zeros((M, 3)),
        double_support=np.zeros(M, dtype=bool),
        support=np.zeros(M, dtype=int),
    )
    status = np.zeros(2)
    for k in range(M):
        status[0] = 1.0 if valid is None else float(valid[k])
        status[1] = t[k]
        core.step(t[k] + tick_offset, waist[k], feet[k], status)
        out["predicted_states"][k] = core.predicted_states
        out["predicted_target"][k] = core.predicted_target
        out["baseline_states"][k] = core.baseline_states
        out["estimated_state"][k] = core.estimated_state
        out["current_target"][k] = core.current_target
        out["double_support"][k] = core.double_support
        out["support"][k] = core.support
    return out


# ---------------------------------------------------------------------------------------
# The Drake block.


class DancerEstimator(LeafSystem):
    """Drake wrapper of `EstimatorCore` (ports of docs/INTERFACES.md).

    Inputs: `measured_waist_pose` 3, `measured_feet` 4, `measurement_status` 2.
    Outputs: `predicted_target` 3N, `current_target` 3, `estimated_state` 6,
    `estimated_phase` 2. Periodic discrete update at controller.dt, offset estimator.offset_s;
    the core's whole numeric state is the block's discrete state, in groups: one per output
    (each output is a state output port) and the rest (`state_vector(context)` joins them).
    """

    def __init__(self, config: "ScenarioConfig"):
        super().__init__()
        self.set_name("DancerEstimator")
        self._core = EstimatorCore(config)
        self._N = self._core.N
        self._waist_in = self.DeclareVectorInputPort("measured_waist_pose", 3)
        self._feet_in = self.DeclareVectorInputPort("measured_feet", 4)
        self._status_in = self.DeclareVectorInputPort("measurement_status", 2)
        self._core.reset()
        self._synced_version = -1  # see _update
        self._synced = []
        # The core's flat state vector cut into discrete state groups: one per output (read
        # out by a state output port: no Python callback per evaluation) and the rest before
        # and after them (the output fields are contiguous in the core's layout).
        L = self._core.layout.slices
        names = ("predicted_target", "current_target", "estimated_state", "estimated_phase")
        size = self._core.layout.size
        cuts = [0] + [L[name].start for name in names] + [L[names[-1]].stop, size]
        self._cuts = [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
        vector = self._core.state_vector()
        self._groups = [self.DeclareDiscreteState(vector[cut]) for cut in self._cuts]
        self.DeclarePeriodicDiscreteUpdateEvent(config.controller.dt, config.estimator.offset_s, self._update)
        for name in names:
            group = self._groups[[cut.start for cut in self._cuts].index(L[name].start)]
            self.DeclareStateOutputPort(name, group)
        self._vector = np.zeros(size)

    @property
    def core(self) -> EstimatorCore:
        return self._core

    def state_vector(self, context) -> np.ndarray:
        """The core's flat state vector held in `context` (its groups concatenated)."""
        return np.concatenate([context.get_discrete_state(g).value() for g in self._groups])

    def _update(self, context, discrete_state):
        core = self._core
        values = [context.get_discrete_state(g).value() for g in self._groups]
        # The core still holds what this block wrote last (same bytes in the context, no
        # other use of the core since): loading it back would be a no-op, skip it.
        if core._version != self._synced_version or any(
                v.tobytes() != b for v, b in zip(values, self._synced)):
            for v, cut in zip(values, self._cuts):
                self._vector[cut] = v
            core.load_state_vector(self._vector)
        core.step(context.get_time(), self._waist_in.Eval(context), self._feet_in.Eval(context),
                  self._status_in.Eval(context))
        s = core._saved_state()
        synced = []
        for g, cut in zip(self._groups, self._cuts):
            part = s[cut]
            discrete_state.set_value(g, part)
            synced.append(part.tobytes())
        self._synced = synced
        self._synced_version = core._version


def add_estimator(builder, config: "ScenarioConfig") -> DancerEstimator:
    """Adds the DancerEstimator to a DiagramBuilder (ports left to the caller to connect)."""
    return builder.AddSystem(DancerEstimator(config))
