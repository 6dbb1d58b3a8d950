"""The two-model pose smoother (systems/pose_smoother.py) against independent math: a plain
Kalman filter written out with full matrices, the steady-state covariance of the discrete
Riccati equation (scipy), and the model probabilities on motions whose model is known."""

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from systems.pose_smoother import PoseSmoother, PoseSmootherSettings, switch_matrix

H = 0.028  # the experiment scanners' period [s]
MEAS = (0.004, 0.004, math.radians(1.0))
MOVING = (1.5, 1.5, math.radians(100.0))
STILL = (0.01, 0.01, math.radians(1.0))  # sway speeds of someone standing


def plain_kalman(zs, h, accel_std, meas_std, rate_std):
    """A per-axis CV Kalman filter, written out with full 2x2 matrices."""
    out = []
    for a in range(zs.shape[1]):
        F = np.array([[1, h], [0, 1]])
        Q = accel_std[a] ** 2 * np.array([[h ** 4 / 4, h ** 3 / 2], [h ** 3 / 2, h ** 2]])
        Hm = np.array([[1.0, 0.0]])
        x = np.array([zs[0, a], 0.0])
        P = np.diag([meas_std[a] ** 2, rate_std[a] ** 2])
        col = [zs[0, a]]
        for z in zs[1:, a]:
            x = F @ x
            P = F @ P @ F.T + Q
            S = Hm @ P @ Hm.T + meas_std[a] ** 2
            K = P @ Hm.T / S
            x = x + (K * (z - Hm @ x)).ravel()
            P = (np.eye(2) - K @ Hm) @ P
            col.append(x[0])
        out.append(col)
    return np.array(out).T


def run(smoother, zs, h=H):
    return np.array([smoother.start(zs[0])] + [smoother.update(z, h) for z in zs[1:]])


def test_a_dancer_far_from_standing_is_the_plain_kalman_filter():
    """While he dances the output is as good as the CV filter's (where his rate passes zero
    the still model may take some weight for a few scans: the errors' std is compared)."""
    rng = np.random.default_rng(0)
    t = np.arange(300) * H
    truth = np.column_stack([0.3 * np.sin(2 * t), 0.2 * t, 1.5 * np.sin(t)])
    zs = truth + rng.normal(size=truth.shape) * MEAS
    s = PoseSmoother(PoseSmootherSettings(moving_accel_std=MOVING, still_speed_std=STILL, meas_std=MEAS))
    ref = plain_kalman(zs, H, MOVING, MEAS, s.settings.initial_rate_std)
    out = run(s, zs)
    late = t > 1.0
    assert s.still_probability < 0.01
    np.testing.assert_allclose(np.std(out[late] - truth[late], axis=0), np.std(ref[late] - truth[late], axis=0),
                               rtol=0.05)


def test_switch_matrix_rows_are_probabilities_with_the_dwell_times():
    p = switch_matrix(0.1, 2.0, 0.5)
    np.testing.assert_allclose(p.sum(1), 1.0)
    assert p[0, 1] == pytest.approx(1 - math.exp(-0.05)) and p[1, 0] == pytest.approx(1 - math.exp(-0.2))


def steady_state_std(h, accel_std, meas_std):
    """The posterior position std of a CV Kalman filter at steady state, from the DARE."""
    F = np.array([[1, h], [0, 1]])
    Q = accel_std ** 2 * np.array([[h ** 4 / 4, h ** 3 / 2], [h ** 3 / 2, h ** 2]]) + 1e-30 * np.eye(2)
    return _posterior_std(F, Q, meas_std)


def random_walk_std(h, speed_std, meas_std):
    """The same for a position that walks by a white speed (the still model)."""
    return _posterior_std(np.eye(1), np.array([[(speed_std * h) ** 2]]), meas_std)


def _posterior_std(F, Q, meas_std):
    Hm = np.eye(F.shape[0])[:1]
    R = np.array([[meas_std ** 2]])
    P_prior = solve_discrete_are(F.T, Hm.T, Q, R)
    K = P_prior @ Hm.T / (Hm @ P_prior @ Hm.T + R)
    return math.sqrt(((np.eye(F.shape[0]) - K @ Hm) @ P_prior)[0, 0])


def test_a_pose_that_stands_is_smoothed_as_the_still_model_predicts():
    """Someone standing (swaying slower than the still model's speed): the still model takes
    over and the output's error is the still filter's steady-state std (DARE), far below the
    measurement's and below what the moving model alone gives."""
    rng = np.random.default_rng(1)
    n = 2000
    t = np.arange(n) * H
    truth = np.column_stack([0.002 * np.sin(0.5 * t), -0.001 * np.cos(0.3 * t), 1.0 + 0.003 * np.sin(0.4 * t)])
    zs = truth + rng.normal(size=truth.shape) * MEAS
    s = PoseSmoother(PoseSmootherSettings(moving_accel_std=MOVING, still_speed_std=STILL, meas_std=MEAS))
    out = run(s, zs)
    assert s.still_probability > 0.9
    late = slice(n // 4, None)
    for a in range(3):
        err = np.std(out[late, a] - truth[late, a])
        expected = random_walk_std(H, STILL[a], MEAS[a])
        assert err == pytest.approx(expected, rel=0.25), a
        assert err < 0.4 * MEAS[a] and err < 0.7 * steady_state_std(H, MOVING[a], MEAS[a])


def test_a_dancer_who_sets_off_is_followed_within_a_few_scans():
    """From standing to a step of 1.5 m/s^2 (the moving model's own acceleration) on x and a
    turn of 100 deg/s^2: the moving model is the likelier within 0.2 s, and the output lags
    the truth by no more than the moving model alone does plus a few millimetres."""
    rng = np.random.default_rng(2)
    n = 400
    t = np.arange(n) * H
    t0 = 3.0
    moving = np.clip(t - t0, 0, None)
    truth = np.column_stack([0.5 * 1.5 * moving ** 2, np.zeros(n), 0.5 * math.radians(100) * moving ** 2])
    truth[t > t0 + 1.0] = truth[t <= t0 + 1.0][-1] + np.outer(t[t > t0 + 1.0] - (t0 + 1.0), [1.5, 0.0, math.radians(100)])
    zs = truth + rng.normal(size=truth.shape) * MEAS
    imm = PoseSmoother(PoseSmootherSettings(moving_accel_std=MOVING, still_speed_std=STILL, meas_std=MEAS))
    mu = []
    out = [imm.start(zs[0])]
    for z in zs[1:]:
        out.append(imm.update(z, H))
        mu.append(imm.still_probability)
    out = np.array(out)
    mu = np.array([0.5] + mu)
    assert np.mean(mu[(t > 1.0) & (t < t0)]) > 0.85  # he stood: the still model was the likelier
    switched = t[(t > t0) & (mu < 0.5)][0]
    assert switched - t0 < 0.2
    ref = plain_kalman(zs, H, MOVING, MEAS, imm.settings.initial_rate_std)
    window = (t > t0) & (t < t0 + 1.5)
    err_imm = np.abs(out[window, 0] - truth[window, 0]).max()
    err_one = np.abs(ref[window, 0] - truth[window, 0]).max()
    assert err_imm <= err_one + 0.005
    assert np.mean(mu[t > t0 + 0.5] < 0.1) > 0.9  # and it stays moving while he moves
