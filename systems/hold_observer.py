"""The leader's tracked frame seen through the hold: the F/T reading turned into the hold's
stretch and its rate, and the predicted targets corrected by them
(`controller.force: cost`, the force-aware follower, and `observer`).

Why: with the force in the MPC cost (systems/hold_cost.py) the force that remains is the
predicted targets' error, mostly their velocity error: 15 mm/s RMS on sim-hold (the EKF's
velocity from 100 Hz mocap), which the damper turns into D 15 mm/s = 0.22 N, against the
paper's follower's 0.6 N (docs/HOLD.md). The hold itself measures that error: its wrench on
the robot is F = K s + D s_dot (systems/hold.py, per axis), with s = q_L - q_R the stretch.
Given K and D (the same hold model the force cost assumes), the stretch is the force
filtered by the hold's own first-order dynamics,

    s_dot = (F - K s) / D   =>   s(t_i) = a s(t_{i-1}) + (1 - a) Fbar / K,  a = exp(-K h / D)

(h the sensor's period, Fbar the mean of the two readings: exact for F linear over the
period), and its rate is s_dot = (F - K s) / D at the latest reading. With the ATI Mini45's
noise (1/16 N at 1 kHz) the stretch is known to about 20 um and its rate to sigma_F / D =
4 mm/s per reading, an order of magnitude better than the prediction.

From the stretch, the leader's tracked frame now (the hold rests when the robot is on it;
the robot's hand offset r_R, systems/hold.py):

    theta_h = theta_r + s_theta,  p_h = p_r + s_xy - (R(theta_h) - R(theta_r)) r_R
    v_h = v_r + s_dot_xy - (theta_h_dot R'(theta_h) - theta_r_dot R'(theta_r)) r_R

and the predicted targets (on the sample's clock, `delay_s` before the controller's event)
are shifted by the offset of the prediction at the controller's time from it, the position
offset constant over the horizon and the velocity offset integrated along it
(`corrected_targets`). The heading part uses the torsional k_t, c_t the same way.

The math is in plain functions (`stretch_step`, `stretch_rate`, `frame_from_stretch`,
`corrected_targets`); `HoldObserver` declares the ports and the 1 kHz update.
"""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from systems.hold import rotate_offset


def stretch_step(s, f_prev, f_now, stiffness, damping, h: float) -> np.ndarray:
    """The stretch (3,) one sensor period h later from s, the hold's first-order
    D s_dot + K s = F with F linear from f_prev to f_now over the period (exact)."""
    k = np.asarray(stiffness, float)
    c = np.asarray(damping, float)
    s = np.asarray(s, float)
    f0, f1 = np.asarray(f_prev, float), np.asarray(f_now, float)
    lam = k / c
    a = np.exp(-lam * h)
    # s(h) = a s0 + int_0^h e^{-lam (h - t)} F(t) / c dt with F(t) = f0 + (f1 - f0) t / h
    b0 = (1.0 - a) / lam  # int e^{-lam (h - t)} dt
    b1 = (h - b0) / lam / h  # int e^{-lam (h - t)} t / h dt
    return a * s + (f0 * (b0 - b1) + f1 * b1) / c


def stretch_rate(s, f_now, stiffness, damping) -> np.ndarray:
    """s_dot (3,) = (F - K s) / D."""
    return (np.asarray(f_now, float) - np.asarray(stiffness, float) * np.asarray(s, float)) / np.asarray(damping, float)


def frame_from_stretch(robot_pose, robot_velocity, s, s_dot, robot_hand):
    """(p_h (3,), v_h (3,)): the tracked frame and its velocity from the robot's pose and
    velocity and the hold's stretch and rate (module docstring)."""
    pr = np.asarray(robot_pose, float)
    vr = np.asarray(robot_velocity, float)
    th_h = pr[2] + s[2]
    w_h = vr[2] + s_dot[2]
    r_h, r_r = rotate_offset(th_h, robot_hand), rotate_offset(pr[2], robot_hand)
    p = np.empty(3)
    v = np.empty(3)
    p[:2] = pr[:2] + s[:2] - (r_h - r_r)
    p[2] = th_h
    perp = lambda r, w: w * np.array([-r[1], r[0]])
    v[:2] = vr[:2] + s_dot[:2] - (perp(r_h, w_h) - perp(r_r, vr[2]))
    v[2] = w_h
    return p, v


def corrected_targets(predicted, current, p_obs, v_obs, dt: float, delay_s: float):
    """(predicted (3N,), current (3,)) shifted so that the prediction at the controller's
    time (delay_s after the sample: between the current target and the first predicted one)
    and its velocity match the observed (p_obs, v_obs); target j (at j dt - delay_s from
    the controller's time) moves by dp + dv (j dt - delay_s)."""
    P = np.asarray(predicted, float).reshape(-1, 3)
    c = np.asarray(current, float)
    a = float(delay_s) / float(dt)
    p_pred = (1.0 - a) * c + a * P[0]
    v_pred = (P[0] - c) / dt
    dp = np.asarray(p_obs, float) - p_pred
    dv = np.asarray(v_obs, float) - v_pred
    lead = dt * np.arange(1, len(P) + 1, dtype=float)[:, None] - delay_s
    return (P + dp + dv * lead).reshape(-1), c + dp - dv * delay_s


class HoldObserver(LeafSystem):
    """The predicted targets corrected by the hold's stretch observed through the F/T sensor.

    Input ports (W): `predicted_target` 3N, `current_target` 3 (the estimator's), `measured_wrench`
    3 (F_x N, F_y N, tau_z N m on the robot, the `FtSensor` reading, held), `robot_pose` 3,
    `robot_velocity` 3.
    Output ports: `predicted_target` 3N, `current_target` 3 (`corrected_targets`; NaN in,
    NaN out), `stretch` 6 (s and s_dot, extrapolated to the context time).
    Periodic discrete update every sensor period, half a period after the sensor's samples:
    state [s (3), s_dot (3), last reading (3), reading's time (1)].
    """

    def __init__(self, N: int, dt: float, stiffness, damping, robot_hand, sensor_period_s: float,
                 sensor_offset_s: float, delay_s: float):
        super().__init__()
        self.set_name("HoldObserver")
        self._N, self._dt, self._delay = int(N), float(dt), float(delay_s)
        self._k = np.asarray(stiffness, float)
        self._c = np.asarray(damping, float)
        self._hand = tuple(float(v) for v in robot_hand)
        self._h = float(sensor_period_s)
        self._predicted = self.DeclareVectorInputPort("predicted_target", 3 * self._N)
        self._current = self.DeclareVectorInputPort("current_target", 3)
        self._wrench = self.DeclareVectorInputPort("measured_wrench", 3)
        self._pose = self.DeclareVectorInputPort("robot_pose", 3)
        self._velocity = self.DeclareVectorInputPort("robot_velocity", 3)
        self._state = self.DeclareDiscreteState(np.concatenate([np.zeros(9), [-math.inf]]))
        offset = (float(sensor_offset_s) + 0.5 * self._h) % self._h
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, offset, self._update)
        # both target outputs from one evaluation of `corrected_targets` per context change
        self._targets = self.DeclareCacheEntry(
            "the corrected (predicted_target, current_target)",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(3 * self._N + 3)), calc=self._calc_targets),
            prerequisites_of_calc={self.all_sources_ticket()})
        self.DeclareVectorOutputPort("predicted_target", 3 * self._N, self._calc_predicted,
                                     prerequisites_of_calc={self._targets.ticket()})
        self.DeclareVectorOutputPort("current_target", 3, self._calc_current,
                                     prerequisites_of_calc={self._targets.ticket()})
        self.DeclareVectorOutputPort("stretch", 6, lambda c, o: o.SetFromVector(np.concatenate(self._stretch(c))))

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).value()
        f = np.asarray(self._wrench.Eval(context), float)
        s = stretch_step(x[0:3], x[6:9] if math.isfinite(x[9]) else f, f, self._k, self._c, self._h)
        out = np.concatenate([s, stretch_rate(s, f, self._k, self._c), f,
                              [context.get_time() - 0.5 * self._h]])
        discrete_state.set_value(self._state, out)

    def _stretch(self, context):
        x = context.get_discrete_state(self._state).value()
        lag = context.get_time() - x[9] if math.isfinite(x[9]) else 0.0
        return x[0:3] + x[3:6] * lag, x[3:6]

    def _calc_targets(self, context, value):
        s, s_dot = self._stretch(context)
        p, v = frame_from_stretch(self._pose.Eval(context), self._velocity.Eval(context), s, s_dot, self._hand)
        predicted, current = corrected_targets(self._predicted.Eval(context), self._current.Eval(context), p, v,
                                               self._dt, self._delay)
        value.set_value(np.concatenate([np.asarray(predicted, float).ravel(), np.asarray(current, float).ravel()]))

    def _calc_predicted(self, context, output: BasicVector):
        output.SetFromVector(self._targets.Eval(context)[:3 * self._N])

    def _calc_current(self, context, output: BasicVector):
        output.SetFromVector(self._targets.Eval(context)[3 * self._N:])


def add_hold_observer(builder, **kwargs) -> HoldObserver:
    """Adds a `HoldObserver` (keyword arguments of its constructor; its ports are the
    caller's to connect)."""
    return builder.AddSystem(HoldObserver(**kwargs))
