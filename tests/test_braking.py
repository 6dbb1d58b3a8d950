"""The stop without overshoot (systems.command_bounds.braking_acceleration), checked by rolling it
out: every step within the acceleration and jerk bounds, at rest in about the time the
continuous jerk-limited profile needs, and the velocity never crossing zero."""

import math

import numpy as np
import pytest

from systems.command_bounds import braking_acceleration

DT = 0.01
A_MAX = np.array([3.0, 3.0, 2 * math.pi])  # Table IV
J_MAX = np.array([105.0, 105.0, math.radians(25200.0)])  # Table IV


def _rollout(v, a, steps=120):
    v, a = np.array(v, float), np.array(a, float)
    vs, accs = [v.copy()], [a.copy()]
    for _ in range(steps):
        a_next = braking_acceleration(v, a, DT, A_MAX, J_MAX)
        assert np.all(np.abs(a_next) <= A_MAX + 1e-12)
        assert np.all(np.abs(a_next - a) <= J_MAX * DT * (1 + 1e-9) + 1e-12)
        v, a = v + a_next * DT, a_next
        vs.append(v.copy())
        accs.append(a.copy())
    return np.array(vs), np.array(accs)


def _continuous_stop_time(v, a_max, j_max):
    """Time of the continuous jerk-limited stop from rest acceleration: ramp, hold, ramp."""
    v = abs(v)
    if v <= a_max**2 / j_max:  # triangle: a peaks below a_max
        return 2.0 * math.sqrt(v / j_max)
    return v / a_max + a_max / j_max


@pytest.mark.parametrize("seed", range(6))
def test_a_stop_from_cruise_reaches_rest_without_overshoot_in_about_the_optimal_time(seed):
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(-1.5, 1.5, 3)
    vs, accs = _rollout(v0, np.zeros(3))
    assert np.abs(vs[-1]).max() < 1e-12 and np.abs(accs[-1]).max() < 1e-12
    assert np.all(vs * np.sign(v0) >= -1e-12)  # never past zero
    for i in range(3):
        at_rest = int(np.argmax(np.abs(vs[:, i]) < 1e-12))
        optimal = _continuous_stop_time(v0[i], A_MAX[i], J_MAX[i])
        assert at_rest * DT <= optimal + 3 * DT, (i, at_rest * DT, optimal)


def test_a_stop_that_starts_while_accelerating_still_keeps_the_bounds_and_ends_at_rest():
    vs, accs = _rollout([0.5, -0.2, 1.0], [3.0, -3.0, 2.0])
    assert np.abs(vs[-1]).max() < 1e-12
    assert np.all(vs[:, 0] >= -1e-12) and np.all(vs[:, 1] <= 1e-12)


def test_without_a_jerk_bound_the_stop_is_at_full_deceleration():
    a = braking_acceleration(np.array([1.0, -0.01, 0.0]), np.zeros(3), DT, A_MAX, None)
    assert a == pytest.approx([-3.0, 1.0, 0.0])
