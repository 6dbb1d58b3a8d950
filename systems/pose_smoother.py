"""Smoothing a fitted pose (x, y, heading) that may stand still or dance: a two-model IMM.

Per axis, two models of the motion: "moving", a constant-velocity (CV) Kalman filter driven
by white acceleration (the dancer's own: 1.5 m/s^2, 100 deg/s^2 at a waltz tempo), and
"still", a pose at rest that sways (a random walk of a small speed, its rate held at zero).
One model cannot serve both: the dancer's acceleration lets the scan-to-scan fit noise
through almost unfiltered (a 1 deg heading noise is 8 mm at the target 0.45 m in front of
him), while a model of someone standing would lag a whole step behind a dancer, and a CV
model of small acceleration would take a steady walk for standing. The interacting multiple
model filter (Blom and Bar-Shalom, IEEE TAC 33(8),
1988; Bar-Shalom, Li and Kirubarajan, "Estimation with Applications to Tracking and
Navigation", 2001, Sect. 11.6) runs both models, "still" and "moving", with a Markov chain
between them (mean dwell times in seconds), mixes their states before each step and weighs
their estimates by the likelihood of the measurement under each. The three axes share the
model probability: a person stands or moves as a whole.

Pure numpy; the state is (model, axis, [position, rate]).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional, Tuple

import numpy as np

STILL, MOVING = 0, 1


@dataclasses.dataclass(frozen=True)
class PoseSmootherSettings:
    """Settings of the two-model smoother (per axis: x [m], y [m], heading [rad]).

    Attributes:
        moving_accel_std: white-acceleration std of the moving model (m/s^2, m/s^2, rad/s^2).
        still_speed_std: sway of the still model: the std of its random walk's speed (m/s,
            m/s, rad/s); its rate is zero.
        meas_std: measurement noise std of the fitted pose (m, m, rad).
        still_dwell_s: mean time spent standing before moving again [s].
        moving_dwell_s: mean time spent moving before standing [s].
        initial_rate_std: std of the unknown rates at a (re)start (m/s, m/s, rad/s).
    """

    moving_accel_std: Tuple[float, float, float]
    still_speed_std: Tuple[float, float, float]
    meas_std: Tuple[float, float, float]
    still_dwell_s: float = 2.0
    moving_dwell_s: float = 2.0
    initial_rate_std: Tuple[float, float, float] = (1.0, 1.0, 1.5)


def cv_predict(x: np.ndarray, P: np.ndarray, h: float, accel_var: np.ndarray):
    """CV prediction over h [s] of per-axis states x (A, 2) and covariances P (A, 2, 2) with
    white acceleration of variance accel_var (A,) (piecewise constant over h)."""
    F = np.array([[1.0, h], [0.0, 1.0]])
    G = np.array([0.5 * h * h, h])
    x = x @ F.T
    P = F @ P @ F.T + accel_var[:, None, None] * np.outer(G, G)
    return x, P


def still_predict(x: np.ndarray, P: np.ndarray, h: float, speed_var: np.ndarray):
    """Prediction over h [s] of the still model: the position walks by a white speed of
    variance speed_var (A,), the rate is zero (and certain)."""
    x = np.column_stack([x[:, 0], np.zeros(len(x))])
    P2 = np.zeros_like(P)
    P2[:, 0, 0] = P[:, 0, 0] + speed_var * h * h
    return x, P2


def kalman_position_update(x: np.ndarray, P: np.ndarray, z: np.ndarray, meas_var: np.ndarray):
    """Per-axis update with a position measurement z (A,). Returns (x, P, innovation (A,),
    innovation variance (A,))."""
    S = P[:, 0, 0] + meas_var
    K = P[:, :, 0] / S[:, None]
    nu = z - x[:, 0]
    x = x + K * nu[:, None]
    P = P - K[:, :, None] * P[:, None, 0, :]
    return x, P, nu, S


def switch_matrix(h: float, still_dwell_s: float, moving_dwell_s: float) -> np.ndarray:
    """(2, 2) Markov transition probabilities over h [s]: p[i, j] = P(model j now | i before),
    from exponential dwell times."""
    leave_still = 1.0 - math.exp(-h / still_dwell_s)
    leave_moving = 1.0 - math.exp(-h / moving_dwell_s)
    return np.array([[1.0 - leave_still, leave_still], [leave_moving, 1.0 - leave_moving]])


class PoseSmoother:
    """The two-model IMM smoother of a pose (x, y, heading); `update` once a fit."""

    def __init__(self, settings: PoseSmootherSettings):
        self.settings = settings
        self._still_speed_var = np.asarray(settings.still_speed_std, float) ** 2
        self._moving_accel_var = np.asarray(settings.moving_accel_std, float) ** 2
        self._meas_var = np.asarray(settings.meas_std, float) ** 2
        self.reset()

    def reset(self) -> None:
        self._x: Optional[np.ndarray] = None  # (2 models, 3 axes, 2)
        self._P: Optional[np.ndarray] = None  # (2, 3, 2, 2)
        self._mu = np.array([0.5, 0.5])

    @property
    def still_probability(self) -> float:
        """The probability that the pose stands still (0.5 before the first fit)."""
        return float(self._mu[STILL])

    def start(self, z: np.ndarray) -> np.ndarray:
        """Restarts from the fit z (3,): rates unknown, both models equally likely."""
        z = np.asarray(z, dtype=float)
        P = np.zeros((3, 2, 2))
        P[:, 0, 0] = self._meas_var
        P[:, 1, 1] = np.asarray(self.settings.initial_rate_std, float) ** 2
        self._x = np.stack([np.column_stack([z, np.zeros(3)])] * 2)
        self._P = np.stack([P, P.copy()])
        self._mu = np.array([0.5, 0.5])
        return z.copy()

    def update(self, z: np.ndarray, h: float) -> np.ndarray:
        """One fit z (3,) h [s] after the previous one; returns the smoothed pose (3,)."""
        if self._x is None or not h > 0:
            return self.start(z)
        z = np.asarray(z, dtype=float)
        s = self.settings
        p = switch_matrix(h, s.still_dwell_s, s.moving_dwell_s)
        # mixing: each model starts from the blend of both, weighted by where it came from
        c = p.T @ self._mu  # (2,) predicted model probabilities
        w = p * self._mu[:, None] / np.maximum(c[None, :], 1e-300)  # w[i, j] = P(i before | j now)
        x0 = np.einsum("ij,iak->jak", w, self._x)
        d = self._x[:, None] - x0[None, :]  # (i, j, axis, 2)
        P0 = np.einsum("ij,iakl->jakl", w, self._P) + np.einsum("ij,ijak,ijal->jakl", w, d, d)
        log_l = np.zeros(2)
        for j in range(2):
            if j == STILL:
                x, P = still_predict(x0[j], P0[j], h, self._still_speed_var)
            else:
                x, P = cv_predict(x0[j], P0[j], h, self._moving_accel_var)
            x, P, nu, S = kalman_position_update(x, P, z, self._meas_var)
            self._x[j], self._P[j] = x, P
            log_l[j] = -0.5 * float(np.sum(nu * nu / S + np.log(2.0 * math.pi * S)))
        log_mu = log_l + np.log(np.maximum(c, 1e-300))
        log_mu -= log_mu.max()
        mu = np.exp(log_mu)
        self._mu = mu / mu.sum()
        return np.einsum("j,ja->a", self._mu, self._x[:, :, 0])
