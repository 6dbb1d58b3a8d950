"""Estimation and prediction of the leader's motion (paper Sect. III): `EstimatorCore` and
the `DancerEstimator` block that runs it.

The core composes these components, each in its own module, each stepped once per accepted
sensor sample or estimator period:

- `systems.gating.InnovationGate`: is a sample new and usable (outlier gate, heading resolved
  by continuity)? Is it a re-acquisition after a run of rejected samples that agree among
  themselves (then the waist's history is moved onto the run's line, position and velocity,
  and the EKF re-entered)? And the
  predictor's lead while no sample comes (coasting).
- `systems.differentiators`: the waist's velocity pseudo-measurements (`velocity_method`:
  "kalman", a constant-acceleration Kalman filter per axis, no lag at constant acceleration;
  "filtered", cascaded first-order low-passes at `velocity_cutoff_hz`; "polyfit", a causal
  least-squares parabola) and the feet's velocities (`phase_cutoff_hz`; one differentiation
  read by the phase detector and the predictor).
- `systems.phase.PhaseDetector`: single or double support, and on which foot.
- `systems.ekf.LipmEkf`: in single support, the EKF on model (4) in the support foot's CoP
  frame. The CoP is the stance foot's measured position (low-passed); p_s the measured swing
  foot in the CoP frame; the pseudo-measured state is (waist x, xdot, waist y, ydot, heading,
  heading rate), velocities from the waist's differentiator. Process noise
  `estimator.process_std` (paper Table I, degrees converted to radians), measurement noise
  `estimator.measurement_std`. The estimate is kept in W and expressed in the CoP frame of the
  moment, so a change of support foot (a new CoP frame) re-initialises the filter without a
  jump of the world-frame estimate; entering single support from double support initialises it
  from the double-support estimate (again no jump) with the measurement covariance. When the
  EKF takes over is `estimator.ekf_from_reported_phase`.
- Double support: a low-pass of the measured pose that does not lag a pose moving at constant
  velocity: the Kalman differentiator's position ("kalman"), else a first-order low-pass
  (`lowpass_cutoff_hz`) with the filtered velocity as feed-forward.
- `systems.predictor`: N steps of dt. Single support: N applications of (4), the swing foot at
  its constant measured velocity, the CoP fixed (Sect. III-B); double support: constant
  linear and angular velocity. `predictor="phase_aware"` (not in the paper): (4) only until
  the single support's expected end (learned rhythm), constant velocity after.

Times: prediction row j (0..N-1) is the state at `prediction_time[0]` + (j + 1) dt, where
`prediction_time[0]` is the time the estimate refers to (the last accepted sample's time, or
later while coasting on the EKF's time update) plus the lead (0 unless coasting more than a
period or `compensate_latency`); the baseline's row j is at `prediction_time[1]` + (j + 1) dt,
`prediction_time[1]` the last accepted sample's time.

The CoM of the model is identified with the measured waist on the floor plane (what the
robot's sensor sees; the paper's LRF measures the waist).

All numeric state of the core is one flat float vector (`EstimatorCore.layout`, a
`systems.state_vector.VectorLayout` over a Drake namedview) so that the Drake block keeps it in
discrete state. Between packings the core and its components step it as Python floats (a few
numbers each: plain float arithmetic costs a fraction of numpy calls on 2-6 element arrays);
only the EKF's 6x6 covariance is numpy, updated in place in the vector.
tests/test_estimator_equivalence.py checks this code against matrix-form references.
"""


import dataclasses
import math
from typing import List

import numpy as np
from pydrake.systems.framework import LeafSystem

from systems import lipm
from systems.differentiators import (FilteredDifferentiator, KalmanDifferentiator, PolynomialDifferentiator,
                                     as_floats)
from systems.ekf import LipmEkf
from systems.gating import COAST_LIMIT_S, GATE_SIZE, InnovationGate
from systems.lipm import TH, THD, XD, YD, DancerParams, X, Y, unwrap_near_float
from systems.phase import DETECTOR_ORDER, LEFT, PhaseDetector
from systems.predictor import constant_velocity_rows, single_support_rows
from systems.state_vector import FloatWriter, VectorLayout

# Stages of the waist's "filtered" differentiation and of the feet's (the phase detector's order).
WAIST_DIFF_ORDER = 2
FOOT_DIFF_ORDER = DETECTOR_ORDER
PREDICTORS = ("paper", "phase_aware")
VELOCITY_METHODS = ("filtered", "polyfit", "kalman")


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
    # Filtered differentiation of the waist's measured pose if velocity_method is "filtered"
    # (two cascaded first-order low-passes).
    velocity_cutoff_hz: float = 8.0
    # The same for the feet, differentiated once for both their readers: the phase detector's
    # foot speeds and the swing foot's velocity in the predictor (model (4)). With 0.2 mm foot
    # noise a still foot's speed stays below 0.022 m/s (99.9 %) at 12 Hz, with ~23 ms of lag
    # (8 Hz: 0.012 m/s, 40 ms; 20 Hz: 0.04 m/s, 16 ms). Chosen on seeds 1-5: 20 Hz agrees best
    # with the truth (0.947) but the loop is worse (max error 0.8-1.05 cm against 0.4-0.56 cm
    # at 8-12 Hz): landing seen late keeps (4) on into the first part of the weight transfer,
    # which predicts it better than the double support's constant velocity. The predictor's
    # swing-foot velocity at 12 Hz too (rather than a separate 8 Hz differentiation), measured
    # on seeds 0-9, 20 s: sim-velocity RMS error after 2 s 1.16 against 1.22 mm, worst 5.5
    # against 11.2 mm; sim-acceleration 1.66 against 1.79 mm, worst 14.6 against 20.8 mm;
    # Table II (seed 0) 0.38 / 1.82 / 5.56 cm against 0.38 / 1.84 / 5.60 cm.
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
    # jerk); landings unchanged. When model (4) starts is `ekf_from_reported_phase` (below).
    lift_off_from_rhythm: bool = True
    # Lift-off also when a foot at rest is farther than this from its settled (averaged)
    # position; 0 = off. 0.8 mm (4 x the foot noise) on seeds 1-5: 0.941 alone (lift-off ~3
    # samples late; the foot moves < 0.3 mm in the first 10 ms), no gain with the rhythm.
    lift_off_displacement_m: float = 0.0
    offset_s: float = 0.001  # event offset after the sensor's sample
    # With no accepted sample for this long the estimate stops coasting and holds, at rest
    # (systems/gating.py: a leader at the gate's 3 m/s^2 is a 0.30 m step off the
    # constant-velocity extrapolation after sqrt(2 * 0.30 / 3) = 0.45 s); .inf: no limit.
    # Scenarios: with controller.profile robust only (diagrams/params.py).
    coast_limit_s: float = COAST_LIMIT_S
    # "paper": N steps of (4) in single support, the dancer assumed to stay in it (Sect. III-B);
    # "phase_aware": (4) until the single support's expected end, then constant velocity
    # (an extension of this implementation, not the paper's).
    predictor: str = "paper"
    # When the EKF (model (4)) takes over from the double-support filter. false: once the
    # swing foot reaches swing_speed_on_mps (`PhaseDetector.swing_confirmed`), the speed
    # threshold's timing, so the loop and Table II are bit for bit those of speed alone
    # whatever the lift-off detection; true: as soon as the detector reports single support
    # (the estimated_phase port), i.e. at the lift-off from the rhythm or displacement.
    # Measured with true: sim-acceleration seed 0 RMS error from 2 s 2.15 against 1.63 mm with
    # a 15 mm excursion at 9.7 s; Table II heading at 0.1 s 0.252 against 0.243 deg (seed 0);
    # likely its CoP at the stance foot's centre, wrong while the leader's CoP is still at the
    # heel. The two are the same without an early lift-off (both lift-off options off).
    ekf_from_reported_phase: bool = False


@dataclasses.dataclass
class EstimatorParams:
    """What `DancerEstimator` and `EstimatorCore` take (diagrams/params.py `estimator_params`
    builds it from a scenario).

    Attributes:
        dancer: the estimator's nominal model (Table III).
        settings: the scenario's `estimator:` section.
        period_s: the estimator's period, the predictor's step dt (controller.dt) [s].
        N: predictor steps.
        d: the tracked frame's distance ahead of the waist (controller.d) [m].
        sensor_period_s: the sensor's sample period [s] (`run_core` ticks once per sample and
            needs it equal to period_s).
        sensor_offset_s: the sensor's sample offset in the period [s] (`run_core` ticks
            settings.offset_s - sensor_offset_s after each sample, as the diagram does).
        controller_delay_s: from the estimator's tick to the controller's,
            controller.offset_s - estimator.offset_s [s] (`settings.compensate_latency`).
        keep_baseline: also compute, in every phase, the constant-velocity prediction
            (`baseline_states`, and the block's `baseline_states` port), for analysis.
    """

    dancer: DancerParams
    settings: EstimatorConfig
    period_s: float
    N: int
    d: float
    sensor_period_s: float
    controller_delay_s: float
    sensor_offset_s: float = 0.0
    keep_baseline: bool = False


def std_to_si(std6) -> np.ndarray:
    """(x m, xdot m/s, y m, ydot m/s, theta deg, thetadot deg/s) -> SI (rad)."""
    s = np.asarray(std6, dtype=float).copy()
    s[TH] = math.radians(s[TH])
    s[THD] = math.radians(s[THD])
    return s


def waist_differentiator(settings: EstimatorConfig):
    """The waist's differentiator of `settings.velocity_method`."""
    method = settings.velocity_method
    if method == "polyfit":
        return PolynomialDifferentiator(3, int(settings.velocity_window), 2)
    if method == "kalman":
        jerk = np.array(settings.pose_filter_jerk_std, dtype=float)
        noise = np.array(settings.pose_filter_noise_std, dtype=float)
        jerk[2], noise[2] = math.radians(jerk[2]), math.radians(noise[2])
        return KalmanDifferentiator(3, jerk, noise)
    if method == "filtered":
        return FilteredDifferentiator(3, settings.velocity_cutoff_hz, WAIST_DIFF_ORDER)
    raise ValueError(f"velocity_method must be one of {VELOCITY_METHODS}, got {method!r}")


# Outputs, in the order of the state vector's last groups (each one a port of the block).
OUTPUTS = ("predicted_target", "current_target", "estimated_state", "estimated_phase", "prediction_time",
           "predicted_states", "baseline_states")


class EstimatorCore:
    """The estimator and predictor of Sect. III, stepped once per estimator period.

    Args:
        params: `EstimatorParams`.

    After `step`, read `predicted_target` (N, 3), `current_target` (3,), `estimated_state`
    (6,) in W, `estimated_phase` (2,), `predicted_states` (N, 6) in W, `prediction_time` (2,),
    `baseline_states` (N, 6, with keep_baseline), `initialised`.

    The numeric state is kept in lists of Python floats (`_flags`, `_x`, `_cop`, ...,
    `_outputs`), the components keep theirs likewise: arithmetic on a few numbers costs less
    than numpy calls. `state_vector` packs them into the flat vector of `layout` (P, 6x6, is
    updated in place in it); `x`, `cop`, the outputs above, ... are array copies of them.
    """

    def __init__(self, params: EstimatorParams):
        est = params.settings
        if est.predictor not in PREDICTORS:
            raise ValueError(f"predictor must be one of {PREDICTORS}, got {est.predictor!r}")
        self.settings = est
        self.predictor = est.predictor
        self.ekf_from_reported_phase = bool(est.ekf_from_reported_phase)
        self.params = params.dancer
        self.dt = float(params.period_s)
        self.N = n = int(params.N)
        self.d = float(params.d)
        self.lowpass_cutoff_hz = float(est.lowpass_cutoff_hz)
        # the CoP's low-pass gain per period
        self._cop_gain = 1.0 - math.exp(-2.0 * math.pi * self.lowpass_cutoff_hz * self.dt)
        Q = np.diag(std_to_si(est.process_std) ** 2)
        self.R = np.diag(std_to_si(est.measurement_std) ** 2)
        self.ekf = LipmEkf(self.params, self.dt, Q, self.R)
        self._step_model = lipm.affine_step(self.dt, self.params)
        self.phase = PhaseDetector.from_config(est, LEFT)
        # the feet's velocities: the phase detector's speeds and the predictor's swing foot
        self.foot_velocity = FilteredDifferentiator(4, est.phase_cutoff_hz, FOOT_DIFF_ORDER)
        self.velocity_method = est.velocity_method
        self.waist_diff = waist_differentiator(est)
        self.compensate_latency = bool(est.compensate_latency)
        self.gate = InnovationGate(float(self.R[0, 0]), self.dt, params.controller_delay_s, self.compensate_latency,
                                   est.coast_limit_s)
        self.lead_s = 0.0
        self.keep_baseline = bool(params.keep_baseline)
        self.layout = VectorLayout("EstimatorState", [
            ("initialised", 1), ("ekf_active", 1), ("ekf_support", 1),
            ("x", 6), ("P", 36), ("cop", 2), ("cop_prev", 2), ("swing_prev", 2),
            ("ds_pose", 3), ("waist", 3), ("feet", 4),
            ("phase", self.phase.state_size), ("waist_diff", self.waist_diff.state_size),
            ("foot_velocity", self.foot_velocity.state_size), ("gate", GATE_SIZE),
            ("predicted_target", 3 * n), ("current_target", 3), ("estimated_state", 6), ("estimated_phase", 2),
            ("prediction_time", 2), ("predicted_states", 6 * n),
            ("baseline_states", 6 * n if self.keep_baseline else 0),
        ])
        self._s = self.layout.zeros()
        L = self.layout.slices
        self.P = self._s[L["P"]].reshape(6, 6)
        # what one write each fills (see packed_state)
        self._feet_span = self.layout.span("cop", "feet")
        self._write_head = FloatWriter(self._s, self.layout.span("initialised", "x"))
        self._write_feet = FloatWriter(self._s, self._feet_span)
        self._outputs_span = self.layout.span(OUTPUTS[0], OUTPUTS[-1])
        self._write_rest = FloatWriter(self._s, self.layout.span("phase", OUTPUTS[-1]))  # components, outputs
        self._A = np.empty((6, 6))
        self._B = np.empty((6, 2))
        self._version = 0
        self.reset()

    # -- state vector ---------------------------------------------------------------------

    @property
    def state_size(self) -> int:
        return self.layout.size

    @property
    def version(self) -> int:
        """Bumped by `step`, `reset` and `load_state_vector`: a block that packed the state at
        version v and finds the core still at v knows the core holds what it packed."""
        return self._version

    def state_vector(self) -> np.ndarray:
        """A copy of the full numeric state (components saved into it first)."""
        return self.packed_state().copy()

    def packed_state(self) -> np.ndarray:
        """The state vector itself (not a copy: read it, do not keep or modify it), the float
        state packed into it first."""
        self._write_head.write(*self._flags, *self._x)
        self._write_feet.write(*self._cop, *self._cop_prev, *self._swing_prev, *self._ds_pose, *self._waist,
                               *self._feet)
        self._write_rest.write(*self.phase.state_values(), *self.waist_diff.state_values(),
                               *self.foot_velocity.state_values(), *self.gate.state_values(), *self._outputs)
        return self._s

    def load_state_vector(self, v) -> None:
        self._version += 1
        self._s[:] = v
        L = self.layout.slices
        head = self._s[:L["P"].start].tolist()
        self._flags, self._x = head[:3], head[3:9]
        rest = self._s[self._feet_span].tolist()
        self._cop, self._cop_prev, self._swing_prev = rest[0:2], rest[2:4], rest[4:6]
        self._ds_pose, self._waist, self._feet = rest[6:9], rest[9:12], rest[12:16]
        self.gate.load(self._s[L["gate"]])
        self._outputs = self._s[self._outputs_span].tolist()
        self.phase.load(self._s[L["phase"]])
        self.foot_velocity.load(self._s[L["foot_velocity"]])
        self.waist_diff.load(self._s[L["waist_diff"]])

    def reset(self) -> None:
        self._version += 1
        self._s.fill(0.0)
        self._flags = [0.0, 0.0, 0.0]  # initialised, ekf_active, ekf_support
        self._x = [0.0] * 6  # estimate in W
        self._cop = [0.0, 0.0]
        self._cop_prev = [0.0, 0.0]
        self._swing_prev = [0.0, 0.0]  # swing foot in W at the previous tick
        self._ds_pose = [0.0] * 3
        self._waist = [0.0] * 3  # last measured waist (heading unwrapped)
        self._feet = [0.0] * 4
        self.gate.reset()
        self.phase.reset()
        self.waist_diff.reset()
        self.foot_velocity.reset()
        n = self.N
        # the outputs (OUTPUTS' order): no prediction yet, double support on the left foot
        self._outputs = ([0.0] * (3 * n + 9) + [1.0, float(LEFT)] + [math.nan, math.nan]
                         + [0.0] * (6 * n * (2 if self.keep_baseline else 1)))
        self.packed_state()

    # -- outputs and state as arrays (copies) ----------------------------------------------

    def _output(self, name: str) -> list:
        L, start = self.layout.slices, self._outputs_span.start
        sl = L[name]
        return self._outputs[sl.start - start:sl.stop - start]

    @property
    def predicted_states(self) -> np.ndarray:
        """(N, 6) the predicted model states in W (a copy)."""
        return np.reshape(self._output("predicted_states"), (self.N, 6))

    @property
    def baseline_states(self) -> np.ndarray:
        """(N, 6) the constant-velocity baseline in W (a copy; zeros without keep_baseline)."""
        if not self.keep_baseline:
            return np.zeros((self.N, 6))
        return np.reshape(self._output("baseline_states"), (self.N, 6))

    @property
    def predicted_target(self) -> np.ndarray:
        """(N, 3) the predicted tracked frames p_h in W (a copy)."""
        return np.reshape(self._output("predicted_target"), (self.N, 3))

    @property
    def current_target(self) -> np.ndarray:
        """(3,) the tracked frame p_h of the estimate (a copy)."""
        return np.array(self._output("current_target"))

    @property
    def estimated_state(self) -> np.ndarray:
        """(6,) the estimate in W (a copy)."""
        return np.array(self._output("estimated_state"))

    @property
    def estimated_phase(self) -> np.ndarray:
        """(2,) [double support 0/1, support foot] (a copy)."""
        return np.array(self._output("estimated_phase"))

    @property
    def prediction_time(self) -> np.ndarray:
        """(2,) [t_p, t_b]: predicted row j is at t_p + (j + 1) dt, baseline row j at
        t_b + (j + 1) dt (see the module docstring); nan before the first sample."""
        return np.array(self._output("prediction_time"))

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
    def initialised(self) -> bool:
        return self._flags[0] > 0.5

    @property
    def ekf_active(self) -> bool:
        return self._flags[1] > 0.5

    @property
    def ekf_support(self) -> int:
        return int(round(self._flags[2]))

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
        gate = self.gate
        new, waist_pose = gate.accept(status, as_floats(waist_pose), feet,
                                      self._waist if flags[0] > 0.5 else None, self.waist_diff.value_list,
                                      self._feet)
        if new:
            if gate.shift is not None:
                self._reacquire(gate.shift)
            self._ingest(gate.accepted_t, waist_pose, feet)
        if not flags[0] > 0.5:
            return
        det = self.phase
        single_support = not det.double_support and (self.ekf_from_reported_phase or det.swing_confirmed)
        if single_support:
            x = self._single_support_update(new)
        else:
            flags[1] = 0.0
            ds, v = self._ds_pose, self.waist_diff.value_list
            x = [ds[0], v[0], ds[1], v[1], ds[2], v[2]]
        self._x = x
        lead = self.lead_s = gate.coasting_lead(t, new, flags[1] > 0.5)  # coast without a sample
        if gate.holding:  # past the coasting limit: a target at rest where the estimate was
            x = self._x = gate.hold(x, lead)
            flags[1] = 0.0  # the EKF re-enters from the measurements when they return
            rows, out = [], []
            constant_velocity_rows((x[X], x[Y], x[TH]), (0.0, 0.0, 0.0), self.dt, self.N, rows, out, self.d)
        else:
            rows, out = self._predict(single_support)  # the outputs, in OUTPUTS' order: predicted_target,
        th = x[TH]
        out += (x[X] + self.d * math.cos(th), x[Y] + self.d * math.sin(th), th)  # current_target,
        out += x  # estimated_state,
        out += (float(det.double_support), float(det.support))  # estimated_phase,
        out += (gate.estimate_t + lead, gate.accepted_t)  # prediction_time,
        out += rows  # predicted_states,
        if self.keep_baseline:  # baseline_states
            constant_velocity_rows(self._ds_pose, self.waist_diff.value_list, self.dt, self.N, out, [], self.d)
        self._outputs = out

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
                z = [w[0] - cx, v[0], w[1] - cy, v[1], unwrap_near_float(w[2], x4), v[2]]
                xc = [x0 - cx, x1, x2 - cy, x3, x4, x5]
                x0, x1, x2, x3, x4, x5 = self.ekf.update_floats(xc, self.P, z)
                x0 += cx
                x2 += cy
            x = [x0, x1, x2, x3, x4, x5]
        self._cop_prev = self._cop[:]
        self._swing_prev = swing
        return x

    def _reacquire(self, shift) -> None:
        """The gate's re-acquisition (`InnovationGate.shift` = (a, b): the track at the last
        accepted sample moved by a and its velocity by b, x, y, heading, from the rejected run's
        measurements): the waist's history is moved so, so that the sample about to be ingested
        is not read as motion, and the EKF re-enters single support from the moved estimate
        (P = R, the CoP at the stance foot measured now).

        Only the position is moved: the heading is ambiguous by pi (the LRF's ellipse fit) and
        the gate resolves each measured heading by continuity with the prediction, so a fitted
        heading offset can carry the history across pi/2 and lock the estimate onto the flipped
        heading for good (CMU salsa take 04 through sim-velocity: mean heading error 42 deg ->
        123 deg with the heading moved too); the heading's jump is taken in as any sample's."""
        a, b = shift
        a, b = (a[0], a[1], 0.0), (b[0], b[1], 0.0)
        self.waist_diff.translate(a, b)
        ds = self._ds_pose
        self._ds_pose = [ds[0] + a[0], ds[1] + a[1], ds[2]]
        self._flags[1] = 0.0

    def _ingest(self, ts, waist_pose, feet):
        if self._flags[0] > 0.5:
            heading = unwrap_near_float(waist_pose[2], self._waist[2])
        else:
            heading = waist_pose[2]
        self._waist = waist = [waist_pose[0], waist_pose[1], heading]
        self._feet = feet = feet[:4]
        self.phase.update(ts, feet, self.foot_velocity.push(ts, feet))
        prev_t = self.waist_diff.last_time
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

    def _predict(self, single_support: bool):
        """(rows, targets): the predicted states (a flat list of 6 N) and tracked frames (3 N)."""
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
            vx, vy = self.foot_velocity.value_list[i:i + 2]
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
        return rows, targets


def run_core(params: EstimatorParams, t, waist, feet, valid=None, keep_baseline=True, compensate_latency=False):
    """Runs an EstimatorCore over a sampled measurement stream, one tick per sample.

    The estimator ticks at params.period_s; this helper needs the sensor period equal to it
    (the sim scenarios) and ticks once per sample, which is what the diagram does with the
    estimator's offset after the sensor's (the ticks are at t + settings.offset_s -
    sensor_offset_s).

    compensate_latency: False (default) predicts to t + (j + 1) dt, the predictor's own
    accuracy (Table II); None takes `settings.compensate_latency` (what the diagram does: t +
    the sample-to-command delay + (j + 1) dt).

    Returns:
        dict of arrays over the M samples: `predicted_states` (M, N, 6), `predicted_target`
        (M, N, 3), `baseline_states` (M, N, 6), `estimated_state` (M, 6), `double_support`
        (M,), `support` (M,), `current_target` (M, 3), `prediction_time` (M, 2).
    """
    if abs(params.sensor_period_s - params.period_s) > 1e-12:
        raise ValueError(f"run_core ticks once per sample: needs sensor_period_s == period_s, got "
                         f"{params.sensor_period_s} and {params.period_s}")
    settings = params.settings
    if compensate_latency is not None:
        settings = dataclasses.replace(settings, compensate_latency=bool(compensate_latency))
    core = EstimatorCore(dataclasses.replace(params, settings=settings, keep_baseline=bool(keep_baseline)))
    tick_offset = (settings.offset_s - params.sensor_offset_s) % params.period_s
    M = len(t)
    n = core.N
    out = dict(
        predicted_states=np.zeros((M, n, 6)),
        predicted_target=np.zeros((M, n, 3)),
        baseline_states=np.zeros((M, n, 6)),
        estimated_state=np.zeros((M, 6)),
        current_target=np.zeros((M, 3)),
        prediction_time=np.zeros((M, 2)),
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
        out["prediction_time"][k] = core.prediction_time
        out["double_support"][k] = core.double_support
        out["support"][k] = core.support
    return out


# ---------------------------------------------------------------------------------------
# The Drake block.


class DancerEstimator(LeafSystem):
    """The Drake block of `EstimatorCore`.

    Inputs: `measured_waist_pose` 3, `measured_feet` 4, `measurement_status` 2.
    Outputs: `predicted_target` 3N, `current_target` 3, `estimated_state` 6,
    `estimated_phase` 2, `prediction_time` 2 ([t_p, t_b], see the module docstring),
    `predicted_states` 6N (the N predicted model states (x, xdot, y, ydot, theta, thetadot) in
    W, row-major (N, 6), row j at t_p + (j + 1) dt) and, with params.keep_baseline,
    `baseline_states` 6N (the constant-velocity baseline, same layout, row j at
    t_b + (j + 1) dt). Periodic discrete update at params.period_s, offset
    settings.offset_s. The core's whole numeric state is the block's discrete state, in
    groups: one per output (each output is a state output port) and the rest
    (`state_vector(context)` joins them).
    """

    def __init__(self, params: EstimatorParams):
        super().__init__()
        self.set_name("DancerEstimator")
        self._core = EstimatorCore(params)
        self._N = self._core.N
        self._waist_in = self.DeclareVectorInputPort("measured_waist_pose", 3)
        self._feet_in = self.DeclareVectorInputPort("measured_feet", 4)
        self._status_in = self.DeclareVectorInputPort("measurement_status", 2)
        self._core.reset()
        self._synced_version = -1  # see _update
        self._synced = b""
        self._synced_outputs = []
        self._packed = None
        self._parts = []
        # The core's flat state vector cut into discrete state groups: one per output (read
        # out by a state output port: no Python callback per evaluation) and the rest before
        # them (the outputs are the layout's last groups, contiguous).
        L = self._core.layout.slices
        names = [name for name in OUTPUTS if L[name].stop > L[name].start]
        cuts = [0] + [L[name].start for name in names] + [L[names[-1]].stop]
        self._cuts = [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
        vector = self._core.state_vector()
        self._groups = [self.DeclareDiscreteState(vector[cut]) for cut in self._cuts]
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, params.settings.offset_s, self._update)
        starts = [cut.start for cut in self._cuts]
        for name in names:
            self.DeclareStateOutputPort(name, self._groups[starts.index(L[name].start)])
        self._vector = np.zeros(self._core.layout.size)

    @property
    def core(self) -> EstimatorCore:
        return self._core

    def state_vector(self, context) -> np.ndarray:
        """The core's flat state vector held in `context` (its groups concatenated)."""
        return np.concatenate([context.get_discrete_state(g).value() for g in self._groups])

    def _update(self, context, discrete_state):
        core = self._core
        # Drake hands the update `discrete_state` initialised to the context's discrete state:
        # its groups, as writable views, are both what the context holds (read) and where the
        # new state goes (written in place, no set_value call).
        values = [discrete_state.get_mutable_value(g) for g in self._groups]
        # The core still holds what this block wrote last (same bytes in the context, no
        # other use of the core since): loading it back would be a no-op, skip it. The first
        # group holds all but the outputs; an initialised core rewrites every output in
        # `step` without reading them, so only before that are the outputs compared too.
        if (core.version != self._synced_version or values[0].tobytes() != self._synced
                or (not core.initialised
                    and any(v.tobytes() != b for v, b in zip(values[1:], self._synced_outputs)))):
            for v, cut in zip(values, self._cuts):
                self._vector[cut] = v
            core.load_state_vector(self._vector)
        core.step(context.get_time(), self._waist_in.Eval(context), self._feet_in.Eval(context),
                  self._status_in.Eval(context))
        s = core.packed_state()
        if s is not self._packed:  # the groups' views of the core's vector
            self._packed = s
            self._parts = [s[cut] for cut in self._cuts]
        parts = self._parts
        for v, part in zip(values, parts):
            v[:] = part
        self._synced = parts[0].tobytes()
        self._synced_outputs = [] if core.initialised else [part.tobytes() for part in parts[1:]]
        self._synced_version = core.version


def add_estimator(builder, params: EstimatorParams) -> DancerEstimator:
    """Adds the DancerEstimator to a DiagramBuilder (ports left to the caller to connect)."""
    return builder.AddSystem(DancerEstimator(params))
