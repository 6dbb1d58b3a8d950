"""LipmEkf (systems/ekf.py): consistency on a model-matched run and the updates against the
matrix form (lipm.discretize, an explicit inverse, the Joseph form written out)."""

import numpy as np
import pytest
from scipy.stats import chi2

from diagrams.params import estimator_params
from diagrams.scenario import load_scenario
from systems import lipm
from systems.ekf import LipmEkf
from systems.estimator import std_to_si


@pytest.fixture(scope="module")
def config():
    return load_scenario("sim-velocity")




def test_ekf_is_consistent_on_a_model_matched_run(config):
    """Truth from (4) with process noise Q, measurements x + v, v ~ N(0, R): the normalised
    estimation error squared stays inside its chi-square band."""
    params = estimator_params(config).dancer
    dt = config.controller.dt
    Q = np.diag(std_to_si(config.estimator.process_std) ** 2)
    R = np.diag(std_to_si(config.estimator.measurement_std) ** 2)
    rng = np.random.default_rng(0)
    runs, steps = 60, 150
    nees = np.zeros((runs, steps))
    Lq, Lr = np.linalg.cholesky(Q), np.linalg.cholesky(R)
    for r in range(runs):
        ekf = LipmEkf(params, dt, Q, R)
        x_true = np.array([-0.05, 0.4, 0.06, -0.1, 0.3, 0.2])
        x = x_true + Lr @ rng.standard_normal(6)
        P = R.copy()
        swing0 = np.array([-0.25, 0.15])
        vs = np.array([1.2, -0.1])
        for k in range(steps):
            p_s = swing0 + vs * ((k % 40) * dt)
            A, B = lipm.discretize(dt, p_s, params)
            x_true = A @ x_true + B @ p_s + Lq @ rng.standard_normal(6)
            ekf.predict(x, P, p_s)
            ekf.update(x, P, x_true + Lr @ rng.standard_normal(6))
            e = x - x_true
            nees[r, k] = e @ np.linalg.solve(P, e)
    mean_per_step = nees.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * runs) / runs
    inside = np.mean((mean_per_step > lo) & (mean_per_step < hi))
    assert inside > 0.9, inside
    lo_all, hi_all = chi2.ppf([0.005, 0.995], 6 * runs * steps) / (runs * steps)
    # time-correlated samples: the overall mean is held to a 5 % band around 6 instead
    assert 6 * 0.95 < nees.mean() < 6 * 1.05, nees.mean()
    assert lo_all < 6 < hi_all


def test_ekf_matches_textbook_update():
    params = lipm.DancerParams()
    Q = np.diag([1e-5, 4e-4, 2e-6, 3e-4, 5e-3, 3e-2])
    R = np.diag([9e-6, 9e-4, 9e-6, 9e-4, 3e-4, 3e-2])
    ekf = LipmEkf(params, 0.01, Q, R)
    rng = np.random.default_rng(1)
    x = rng.standard_normal(6) * 0.1
    M = rng.standard_normal((6, 6))
    P = M @ M.T * 1e-3 + np.eye(6) * 1e-4
    p_s = np.array([0.2, -0.1])
    z = rng.standard_normal(6) * 0.1
    A, B = lipm.discretize(0.01, p_s, params)
    xp = A @ x + B @ p_s
    Pp = A @ P @ A.T + Q
    K = Pp @ np.linalg.inv(Pp + R)
    x_ref = xp + K @ (z - xp)
    P_ref = (np.eye(6) - K) @ Pp
    ekf.predict(x, P, p_s)
    ekf.update(x, P, z)
    assert np.allclose(x, x_ref, atol=1e-12)
    assert np.allclose(P, P_ref, atol=1e-12)


def test_ekf_joseph_update_in_matrix_form_on_a_float_state():
    """update_floats / predict_floats (the core's path) against the matrix form with the
    Joseph covariance update (I - K) P (I - K)^T + K R K^T, several steps, a moving swing foot."""
    params = lipm.DancerParams()
    rng = np.random.default_rng(4)
    Q = np.diag(rng.uniform(1e-6, 1e-3, 6))
    R = np.diag(rng.uniform(1e-6, 1e-2, 6))
    ekf = LipmEkf(params, 0.01, Q, R)
    x = (rng.standard_normal(6) * 0.1).tolist()
    M = rng.standard_normal((6, 6))
    P = np.ascontiguousarray(M @ M.T * 1e-3 + np.eye(6) * 1e-4)
    x_ref, P_ref = np.array(x), P.copy()
    for k in range(20):
        p_s = np.array([0.2 - 0.02 * k, -0.1 + 0.01 * k])
        z = (rng.standard_normal(6) * 0.1).tolist()
        A, B = lipm.discretize(0.01, p_s, params)
        x_ref = A @ x_ref + B @ p_s
        P_ref = A @ P_ref @ A.T + Q
        K = P_ref @ np.linalg.inv(P_ref + R)
        x_ref = x_ref + K @ (np.array(z) - x_ref)
        IK = np.eye(6) - K
        P_ref = IK @ P_ref @ IK.T + K @ R @ K.T
        x = ekf.predict_floats(x, P, float(p_s[0]), float(p_s[1]))
        x = ekf.update_floats(list(x), P, z)
        np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(P, P_ref, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-15)


def test_time_update_with_the_measured_force_is_model_2_integrated():
    """The EKF's time update with a wrench held over the period against model (2)
    (`lipm.continuous_dynamics` with f) integrated by RK4 in small steps, from the same state."""
    from systems.ekf import LipmEkf
    from systems.lipm import DancerParams, continuous_dynamics

    params = DancerParams()
    dt = 0.01
    ekf = LipmEkf(params, dt, np.eye(6) * 1e-6, np.eye(6) * 1e-4)
    x0 = np.array([0.02, 0.3, -0.01, -0.1, 0.4, 0.5])
    p_s = (0.15, -0.2)
    f = np.array([8.0, -5.0, 1.5])
    P = np.eye(6)
    got = ekf.predict_floats_with_force(list(x0), P, p_s[0], p_s[1], f)
    x, n = x0.copy(), 2000
    h = dt / n
    rhs = lambda z: continuous_dynamics(z, p_s, params, f)
    for _ in range(n):
        k1 = rhs(x)
        k2 = rhs(x + h / 2 * k1)
        k3 = rhs(x + h / 2 * k2)
        k4 = rhs(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(got, x, rtol=1e-9, atol=1e-12)
    # and without the force it is the plain time update
    P2 = np.eye(6)
    plain = ekf.predict_floats(list(x0), P2, p_s[0], p_s[1])
    zero = ekf.predict_floats_with_force(list(x0), np.eye(6), p_s[0], p_s[1], np.zeros(3))
    np.testing.assert_allclose(zero, plain, rtol=0, atol=1e-15)
