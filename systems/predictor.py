"""The predictor of Sect. III-B: the leader's model states over N steps of dt.

- Single support: N applications of model (4), the swing foot moving at its constant measured
  velocity, the support foot (CoP) fixed (`predict_single_support`, `single_support_rows`).
- Double support, and the constant-velocity baseline: constant linear and angular velocity
  of the pose (`predict_constant_velocity`, `constant_velocity_rows`).
- `states_to_targets`: the tracked frames p_h (d ahead of the waist, the leader's heading).

Row j (0-based) of a prediction is the state (j + 1) dt after the state it starts from.
The `*_rows` forms work on Python floats (a state is 6 floats; n states a flat list of 6 n,
their tracked frames one of 3 n): a rollout of 6 numbers per step costs less in floats than in
numpy calls. tests/test_predictor.py checks them against a brute-force rollout of `lipm.step`.
"""

from __future__ import annotations

import math

import numpy as np

from systems import lipm
from systems.lipm import TH, X, Y


def predict_single_support(x_cop, cop_xy, swing_cop, swing_velocity, dt, n, params, out_world):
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
    """
    # (4) as its affine pieces in p_s (lipm.AffineStep), stepped in float arithmetic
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
