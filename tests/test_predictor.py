"""The predictor (systems/predictor.py) against a brute-force rollout of `lipm.step` and
constant velocity in closed form."""

import numpy as np

from systems import lipm
from systems.predictor import (constant_velocity_rows, predict_constant_velocity, predict_single_support,
                               single_support_rows, states_to_targets)



def brute_force_rollout(x0_cop, cop, swing0_cop, v_s, dt, n, params):
    """Independent loop calling lipm.step, the swing foot moving at constant velocity."""
    out = []
    x = np.array(x0_cop, dtype=float)
    for j in range(n):
        p_s = np.array([swing0_cop[0] + v_s[0] * j * dt, swing0_cop[1] + v_s[1] * j * dt])
        x = lipm.step(x, p_s, dt, params)
        w = x.copy()
        w[0] += cop[0]
        w[2] += cop[1]
        out.append(w)
    return np.array(out)


def test_predictor_equals_brute_force_rollout():
    params = lipm.DancerParams()
    x0 = np.array([0.04, 0.5, -0.03, 0.1, 1.2, 0.5])
    cop = np.array([2.0, -1.0])
    swing0 = np.array([-0.3, 0.12])
    v_s = np.array([1.4, -0.2])
    out = np.zeros((30, 6))
    predict_single_support(x0, cop, swing0, v_s, 0.01, 30, params, out)
    assert np.allclose(out, brute_force_rollout(x0, cop, swing0, v_s, 0.01, 30, params), rtol=0, atol=1e-12)


def test_constant_velocity_predictor():
    out = np.zeros((5, 6))
    predict_constant_velocity(np.array([1.0, 2.0, 3.0]), np.array([0.1, -0.2, 0.3]), 0.01, 5, out)
    j = np.arange(1, 6) * 0.01
    assert np.allclose(out[:, 0], 1.0 + 0.1 * j) and np.allclose(out[:, 4], 3.0 + 0.3 * j)
    assert np.allclose(out[:, 3], -0.2)




def test_float_rows_equal_the_array_forms_and_tracked_frames():
    params = lipm.DancerParams()
    x0 = [0.04, 0.5, -0.03, 0.1, 1.2, 0.5]
    rows, targets = [], []
    single_support_rows(lipm.affine_step(0.01, params), x0, -0.3, 0.12, 1.4, -0.2, 30, 2.0, -1.0, rows, targets, 0.3)
    states = np.reshape(rows, (30, 6))
    np.testing.assert_allclose(states, brute_force_rollout(x0, [2.0, -1.0], [-0.3, 0.12], [1.4, -0.2], 0.01, 30, params),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.reshape(targets, (30, 3)),
                               lipm.tracked_frame(states[:, [0, 2]], states[:, 4], 0.3), rtol=0, atol=1e-12)
    np.testing.assert_allclose(states_to_targets(states, 0.3, np.zeros((30, 3))),
                               lipm.tracked_frame(states[:, [0, 2]], states[:, 4], 0.3), rtol=0, atol=1e-12)
    rows, targets = [], []
    constant_velocity_rows([1.0, 2.0, 3.0], [0.1, -0.2, 0.3], 0.01, 5, rows, targets, 0.3)
    cv = predict_constant_velocity([1.0, 2.0, 3.0], [0.1, -0.2, 0.3], 0.01, 5, np.zeros((5, 6)))
    np.testing.assert_array_equal(np.reshape(rows, (5, 6)), cv)
