"""The 3D linear inverted pendulum with swing foot: the dancer model of the paper, Sect. II.

State (paper eq. (1)), in the support-foot (CoP) frame whose axes are parallel to the
world frame W:

    x = (x, xdot, y, ydot, theta, thetadot)

with (x, y) the centre of mass relative to the centre of pressure, theta the absolute
heading. The swing foot p_s = (x_s, y_s) is an input, also in the CoP frame, at height
z_s = 0. The interaction wrench f = (F_x, F_y, tau_z) is an optional input.

Continuous model (2) with alpha_s neglected (as the paper does for waltz):

    xddot     = (g/z_c) x + (g/z_c)(m_s/m) x_s + F_x/m
    yddot     = (g/z_c) y + (g/z_c)(m_s/m) y_s + F_y/m
    thetaddot = (g/z_c)(m_s/I)(x_s y - y_s x) + tau_z/I

Exact discretization (4) with p_s held over a period dt. The printed coefficient a_2 of
the paper reads m_s (1 - s_h)/I; the matrix exponential gives m_s (1 - c_h)/I, which is
what `discretize` uses (checked against scipy.linalg.expm in tests/test_lipm.py).

All frame changes between W and the CoP frame live in this module and nowhere else.
"""


import dataclasses
import math

import numpy as np

# Indices of the state vector (1).
X, XD, Y, YD, TH, THD = range(6)


@dataclasses.dataclass
class DancerParams:
    """Body parameters of the dancer model.

    Defaults are the paper's Table III (predictor parameters).

    Attributes:
        m: main body mass [kg].
        m_s: swing-foot (leg) mass [kg].
        I: yaw inertia of the body about the vertical [kg m^2].
        z_c: constant height of the centre of mass [m].
        g: gravity acceleration [m/s^2].
    """

    m: float = 55.0  # Table III
    m_s: float = 10.0  # Table III
    I: float = 2.5  # Table III
    z_c: float = 0.9  # Table III
    g: float = 9.81

    def validate(self) -> None:
        """Raises ValueError naming the first non-positive parameter."""
        for name in ("m", "m_s", "I", "z_c", "g"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")


def continuous_matrices(p_s, params: DancerParams):
    """The bilinear model (3) frozen at a swing-foot position.

    Args:
        p_s: swing foot (x_s, y_s) in the CoP frame [m].
        params: the dancer's body parameters.

    Returns:
        (A, B, B_f): xdot = A x + B p_s + B_f f, with A (6x6), B (6x2), B_f (6x3).
    """
    x_s, y_s = float(p_s[0]), float(p_s[1])
    w2 = params.g / params.z_c
    k = w2 * params.m_s / params.I
    A = np.zeros((6, 6))
    A[X, XD] = 1.0
    A[XD, X] = w2
    A[Y, YD] = 1.0
    A[YD, Y] = w2
    A[TH, THD] = 1.0
    A[THD, X] = -k * y_s
    A[THD, Y] = k * x_s
    B = np.zeros((6, 2))
    B[XD, 0] = w2 * params.m_s / params.m
    B[YD, 1] = w2 * params.m_s / params.m
    B_f = np.zeros((6, 3))
    B_f[XD, 0] = 1.0 / params.m
    B_f[YD, 1] = 1.0 / params.m
    B_f[THD, 2] = 1.0 / params.I
    return A, B, B_f


def continuous_dynamics(x, p_s, params: DancerParams, f=None):
    """Time derivative of the state, model (2) with alpha_s neglected.

    Args:
        x: state (6,) in the CoP frame.
        p_s: swing foot (x_s, y_s) in the CoP frame [m].
        params: the dancer's body parameters.
        f: optional interaction wrench (F_x [N], F_y [N], tau_z [N m]); zero if None.

    Returns:
        xdot (6,).
    """
    A, B, B_f = continuous_matrices(p_s, params)
    xdot = A @ np.asarray(x, dtype=float) + B @ np.asarray(p_s, dtype=float)[:2]
    if f is not None:
        xdot = xdot + B_f @ np.asarray(f, dtype=float)
    return xdot


def discretize_into(dt: float, p_s, params: DancerParams, A_d: np.ndarray, B_d: np.ndarray):
    """Writes the exact discretization (4) into preallocated A_d (6x6) and B_d (6x2).

    Args:
        dt: sampling period [s].
        p_s: swing foot (x_s, y_s) in the CoP frame, held over the period [m].
        params: the dancer's body parameters.
        A_d: output, overwritten.
        B_d: output, overwritten.
    """
    x_s, y_s = float(p_s[0]), float(p_s[1])
    m, m_s, I = params.m, params.m_s, params.I
    a1 = np.sqrt(params.z_c / params.g)
    s_h = np.sinh(dt / a1)
    c_h = np.cosh(dt / a1)
    a2 = m_s * (1.0 - c_h) / I  # printed as (1 - s_h): a typo, see module docstring
    a3 = m_s * (dt - a1 * s_h) / I
    a4 = -m_s * s_h / (a1 * I)
    b1 = m_s * (c_h - 1.0) / m
    b2 = m_s * s_h / (m * a1)
    b3 = m_s**2 / (m * I) * (dt**2 / (2.0 * a1**2) + 1.0 - c_h)
    b4 = params.g * m_s**2 / (params.z_c * I * m) * (s_h * a1 - dt)
    A_d.fill(0.0)
    A_d[X, X] = A_d[XD, XD] = A_d[Y, Y] = A_d[YD, YD] = c_h
    A_d[X, XD] = A_d[Y, YD] = a1 * s_h
    A_d[XD, X] = A_d[YD, Y] = s_h / a1
    A_d[TH, :] = (a2 * y_s, a3 * y_s, -a2 * x_s, -a3 * x_s, 1.0, dt)
    A_d[THD, :] = (a4 * y_s, a2 * y_s, -a4 * x_s, -a2 * x_s, 0.0, 1.0)
    B_d.fill(0.0)
    B_d[X, 0] = B_d[Y, 1] = b1
    B_d[XD, 0] = B_d[YD, 1] = b2
    B_d[TH, :] = (b3 * y_s, -b3 * x_s)
    B_d[THD, :] = (-b4 * y_s, b4 * x_s)


class AffineStep:
    """The exact discretization (4) for one dt, split into its affine pieces in p_s:
    A_d(p_s) = A0 + x_s Ax + y_s Ay, with B_d(p_s) p_s = (b1 x_s, b2 x_s, b1 y_s, b2 y_s, 0, 0)
    (the theta rows of B_d(p_s) p_s cancel). The constants depend on dt and the body only,
    so they are computed once; `advance` steps a state in plain float arithmetic (no numpy
    calls), `matrix_into` writes A_d(p_s) with the same entries as `discretize_into`.

    Use `affine_step(dt, params)` for a cached instance.
    """

    __slots__ = ("dt", "c", "cs", "sc", "a2", "a3", "a4", "b1", "b2", "A0", "Ax", "Ay")

    def __init__(self, dt: float, params: DancerParams):
        A0 = np.empty((6, 6))
        B = np.empty((6, 2))
        discretize_into(dt, (0.0, 0.0), params, A0, B)
        Ax = np.empty((6, 6))
        discretize_into(dt, (1.0, 0.0), params, Ax, B)
        Ax -= A0
        Ay = np.empty((6, 6))
        b1, b2 = float(B[X, 0]), float(B[XD, 0])
        discretize_into(dt, (0.0, 1.0), params, Ay, B)
        Ay -= A0
        self.dt = float(dt)
        self.c = float(A0[X, X])
        self.cs = float(A0[X, XD])  # a1 s_h
        self.sc = float(A0[XD, X])  # s_h / a1
        self.a2 = float(Ay[TH, X])
        self.a3 = float(Ay[TH, XD])
        self.a4 = float(Ay[THD, X])
        self.b1, self.b2 = b1, b2
        self.A0, self.Ax, self.Ay = A0, Ax, Ay

    def matrix_into(self, x_s: float, y_s: float, A_d: np.ndarray) -> np.ndarray:
        """A_d(p_s) into A_d (6x6), entry for entry what `discretize_into` writes."""
        A_d[:] = self.A0
        a2, a3, a4 = self.a2, self.a3, self.a4
        A_d[TH, X] = a2 * y_s
        A_d[TH, XD] = a3 * y_s
        A_d[TH, Y] = -a2 * x_s
        A_d[TH, YD] = -a3 * x_s
        A_d[THD, X] = a4 * y_s
        A_d[THD, XD] = a2 * y_s
        A_d[THD, Y] = -a4 * x_s
        A_d[THD, YD] = -a2 * x_s
        return A_d

    def advance(self, x, x_s: float, y_s: float):
        """One step of (4) on a 6-sequence of floats; returns the new state as a tuple."""
        x0, x1, x2, x3, x4, x5 = x
        c, cs, sc, a2, a3, a4 = self.c, self.cs, self.sc, self.a2, self.a3, self.a4
        return (c * x0 + cs * x1 + self.b1 * x_s,
                sc * x0 + c * x1 + self.b2 * x_s,
                c * x2 + cs * x3 + self.b1 * y_s,
                sc * x2 + c * x3 + self.b2 * y_s,
                y_s * (a2 * x0 + a3 * x1) - x_s * (a2 * x2 + a3 * x3) + x4 + self.dt * x5,
                y_s * (a4 * x0 + a2 * x1) - x_s * (a4 * x2 + a2 * x3) + x5)

    def rollout_into(self, x0, x_s: float, y_s: float, v_x: float, v_y: float, n: int, out,
                     offset_x: float = 0.0, offset_y: float = 0.0):
        """n steps of (4), step j holding the swing foot at (x_s + v_x j dt, y_s + v_y j dt);
        writes x_1..x_n into out[:n] (rows of 6) with (offset_x, offset_y) added to the CoM
        position (e.g. the CoP, for the result in W). Returns the last state (CoP frame)."""
        dt = self.dt
        x = tuple(float(v) for v in x0)
        rows = []
        for j in range(n):
            x = self.advance(x, x_s + v_x * j * dt, y_s + v_y * j * dt)
            rows.append((x[0] + offset_x, x[1], x[2] + offset_y, x[3], x[4], x[5]))
        if n:
            out[:n] = rows
        return x


_AFFINE_CACHE = {}


def affine_step(dt: float, params: DancerParams) -> AffineStep:
    """A cached `AffineStep` for (dt, the body's parameters)."""
    key = (float(dt), params.m, params.m_s, params.I, params.z_c, params.g)
    step_ = _AFFINE_CACHE.get(key)
    if step_ is None:
        if len(_AFFINE_CACHE) > 64:
            _AFFINE_CACHE.clear()
        step_ = _AFFINE_CACHE[key] = AffineStep(dt, params)
    return step_


def discretize(dt: float, p_s, params: DancerParams):
    """Exact discretization (4) of the model with p_s held constant over dt.

    Args:
        dt: sampling period [s].
        p_s: swing foot (x_s, y_s) in the CoP frame [m].
        params: the dancer's body parameters.

    Returns:
        (A_d, B_d): x_{k+1} = A_d x_k + B_d p_s, shapes (6, 6) and (6, 2).
    """
    A_d = np.empty((6, 6))
    B_d = np.empty((6, 2))
    discretize_into(dt, p_s, params, A_d, B_d)
    return A_d, B_d


def step(x, p_s, dt: float, params: DancerParams):
    """One step of (4): x_{k+1} = A_d(p_s) x_k + B_d(p_s) p_s."""
    A_d, B_d = discretize(dt, p_s, params)
    return A_d @ np.asarray(x, dtype=float) + B_d @ np.asarray(p_s, dtype=float)[:2]


def rollout(x0, p_s_sequence, dt: float, params: DancerParams):
    """Repeated application of (4), the single-support predictor of Sect. III-B.

    Args:
        x0: initial state (6,) in the CoP frame.
        p_s_sequence: (N, 2) swing-foot positions in the CoP frame, one per step.
        dt: sampling period [s].
        params: the dancer's body parameters.

    Returns:
        (N, 6) states x_1..x_N.
    """
    p_s_sequence = np.atleast_2d(np.asarray(p_s_sequence, dtype=float))
    out = np.empty((p_s_sequence.shape[0], 6))
    A_d = np.empty((6, 6))
    B_d = np.empty((6, 2))
    x = np.asarray(x0, dtype=float).copy()
    for i, p_s in enumerate(p_s_sequence):
        discretize_into(dt, p_s, params, A_d, B_d)
        x = A_d @ x + B_d @ p_s[:2]
        out[i] = x
    return out


# ---------------------------------------------------------------------------------------
# Frames. World W: x, y on the floor, z up, theta counter-clockwise. The CoP frame has its
# origin at the centre of pressure (on the floor) and axes parallel to W.


def world_to_cop(x_world, cop_xy):
    """Model state from world coordinates to the CoP frame.

    Args:
        x_world: (..., 6) state with the CoM position in W: (x, xdot, y, ydot, th, thd).
        cop_xy: (..., 2) centre of pressure in W [m].

    Returns:
        (..., 6) the same state with the CoM position relative to the CoP.
    """
    out = np.array(x_world, dtype=float, copy=True)
    cop_xy = np.asarray(cop_xy, dtype=float)
    out[..., X] -= cop_xy[..., 0]
    out[..., Y] -= cop_xy[..., 1]
    return out


def cop_to_world(x_cop, cop_xy):
    """Inverse of `world_to_cop`."""
    out = np.array(x_cop, dtype=float, copy=True)
    cop_xy = np.asarray(cop_xy, dtype=float)
    out[..., X] += cop_xy[..., 0]
    out[..., Y] += cop_xy[..., 1]
    return out


def point_world_to_cop(p_world, cop_xy):
    """A floor point (..., 2) from W to the CoP frame."""
    return np.asarray(p_world, dtype=float)[..., :2] - np.asarray(cop_xy, dtype=float)[..., :2]


def point_cop_to_world(p_cop, cop_xy):
    """A floor point (..., 2) from the CoP frame to W."""
    return np.asarray(p_cop, dtype=float)[..., :2] + np.asarray(cop_xy, dtype=float)[..., :2]


def wrap_angle(angle):
    """Wraps angles to (-pi, pi]."""
    a = np.asarray(angle, dtype=float)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return wrapped if wrapped.ndim else float(wrapped)


def unwrap_near(angle, reference):
    """The representative of `angle` (mod 2 pi) closest to `reference`."""
    return np.asarray(reference) + wrap_angle(np.asarray(angle) - np.asarray(reference))


def wrap_angle_float(angle: float) -> float:
    """`wrap_angle` for one Python float, without numpy (the same arithmetic: Python's float %
    is numpy's np.mod); for the estimator's per-sample code, where a numpy call costs more
    than the arithmetic."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


def unwrap_near_float(angle: float, reference: float) -> float:
    """`unwrap_near` for two Python floats, without numpy (see `wrap_angle_float`)."""
    return reference + (math.pi - (math.pi - (angle - reference)) % (2.0 * math.pi))


def tracked_frame(waist_xy, heading, d: float):
    """The tracked frame p_h: the waist moved d forward along the heading (Sect. IV).

    Args:
        waist_xy: (..., 2) waist position in W [m].
        heading: (...) leader heading [rad].
        d: distance in front of the leader [m].

    Returns:
        (..., 3) p_h = (x_h, y_h, theta_h) in W, theta_h = heading (not wrapped).
    """
    waist_xy = np.asarray(waist_xy, dtype=float)
    heading = np.asarray(heading, dtype=float)
    out = np.empty(waist_xy.shape[:-1] + (3,))
    out[..., 0] = waist_xy[..., 0] + d * np.cos(heading)
    out[..., 1] = waist_xy[..., 1] + d * np.sin(heading)
    out[..., 2] = heading
    return out


def tracked_frame_velocity(waist_velocity_xy, heading, heading_rate, d: float):
    """Time derivative of `tracked_frame` given waist velocity and heading rate."""
    v = np.asarray(waist_velocity_xy, dtype=float)
    heading = np.asarray(heading, dtype=float)
    w = np.asarray(heading_rate, dtype=float)
    out = np.empty(v.shape[:-1] + (3,))
    out[..., 0] = v[..., 0] - d * np.sin(heading) * w
    out[..., 1] = v[..., 1] + d * np.cos(heading) * w
    out[..., 2] = w
    return out
