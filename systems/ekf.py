"""The EKF of single support (paper Sect. III-A): `LipmEkf`, time and measurement updates on
the discretised 3D-LIPM with swing foot, model (4), in the support foot's CoP frame, H = I.

G_k = A_d(p_s,k) with p_s the swing foot in the CoP frame (model (4) is affine in the state:
its Jacobian is A_d itself). With a measured interaction wrench f (the hold's, on the
dancer, torque about the CoM), the time update can take model (2)'s force term too
(`LipmEkf.predict_floats_with_force`: x <- A_d x + B_d p_s + B_f,d f, f held over the period,
B_f,d exact: `force_input_matrix`); the Jacobian is unchanged (f is an input). The measurement update is the Joseph form
P <- (I - K) P (I - K)^T + K R K^T with K = P (P + R)^-1. tests/test_ekf.py checks both
against the matrix form (lipm.discretize, an explicit inverse).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, lapack

from systems import lipm
from systems.lipm import TH, THD, DancerParams
from systems.state_vector import FloatWriter, contiguous


def force_input_matrix(dt: float, p_s, params: DancerParams) -> np.ndarray:
    """B_f,d (6 x 3): the state's change over one period dt from a wrench f (F_x, F_y N,
    tau_z N m about the CoM) held over it, from rest, for model (2) frozen at the swing foot
    p_s (CoP frame): the exact zero-order-hold discretization of `lipm.continuous_matrices`'
    B_f (the augmented matrix exponential)."""
    A, _, B_f = lipm.continuous_matrices(p_s, params)
    M = np.zeros((9, 9))
    M[:6, :6] = A
    M[:6, 6:] = B_f
    return expm(M * float(dt))[:6, 6:]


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
        self.A = np.empty((6, 6))  # A_d(p_s) of the last time update
        self._I = np.eye(6)
        self._tmp = np.empty((6, 6))
        self.innovation = np.zeros(6)
        self._write_innovation = FloatWriter(self.innovation, slice(0, 6))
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
            self._write_A = FloatWriter(self.A, slice(6 * TH, 6 * THD + 6))
        return step

    def predict(self, x, P, p_s) -> None:
        """x <- A_d(p_s) x + B_d(p_s) p_s; P <- A_d P A_d^T + Q (x in the CoP frame)."""
        work = contiguous(P)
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

    def predict_floats_with_force(self, x, P, x_s: float, y_s: float, force) -> tuple:
        """`predict_floats` with model (2)'s force term: the wrench `force` (F_x, F_y N,
        tau_z N m about the CoM) held over the period adds `force_input_matrix` f to the state
        (P as without it: f is a known input). Not on the hot path: B_f,d is computed per call."""
        x_new = self.predict_floats(x, P, x_s, y_s)
        dx = force_input_matrix(self.dt, (x_s, y_s), self.params) @ np.asarray(force, float)
        return tuple(float(a + b) for a, b in zip(x_new, dx))

    def update(self, x, P, z) -> None:
        """Measurement update with z = x + v, v ~ N(0, R) (Joseph form)."""
        work = contiguous(P)
        x[:] = self.update_floats(np.asarray(x, dtype=float).tolist(), work, [float(v) for v in z])
        if work is not P:
            P[:] = work

    def update_floats(self, x, P, z) -> list:
        """`update` for x and z 6-sequences of floats; returns the new x."""
        self._write_innovation.write(*[zi - xi for zi, xi in zip(z, x)])
        np.add(P, self.R, out=self.S)
        Wt = self._Wt
        Kt = Wt[6:]
        # K^T = S^-1 P (P and S symmetric): LAPACK's dgesv, the routine behind np.linalg.solve
        # without its per-call wrapper (same result, a third of the cost on 6x6)
        _, _, Kt[...], info = lapack.dgesv(self.S, P)
        if info != 0:
            raise np.linalg.LinAlgError(f"P + R is singular (dgesv info {info})")
        np.subtract(self._I, Kt, out=Wt[:6])
        dx = self.innovation.dot(Kt).tolist()  # K innovation
        self._D[:6, :6] = P
        Wt.T.dot(self._D, out=self._WD)
        self._WD.dot(Wt, out=P)  # (I - K) P (I - K)^T + K R K^T
        return [xi + di for xi, di in zip(x, dx)]

