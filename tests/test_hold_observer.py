"""The hold observer (systems/hold_observer.py): the stretch recovered from the hold's wrench
against the stretch that made it, the tracked frame recovered from the stretch against the
leader's own tracked frame, and the targets' correction against its definition."""

import numpy as np
import pytest

from systems import lipm
from systems.hold import HoldParams, hold_stretch, hold_wrench, impedance_vectors
from systems.hold_observer import corrected_targets, frame_from_stretch, stretch_rate, stretch_step

PARAMS = HoldParams(robot_hand=(-0.05, -0.10))
K, D = impedance_vectors(PARAMS)


def test_stretch_step_solves_the_first_order_hold_exactly():
    """D s_dot + K s = F with F linear over the period: against fine explicit Euler."""
    s0, f0, f1, h = np.array([0.002, -0.001, 0.01]), np.array([0.5, -0.2, 0.03]), np.array([0.9, 0.1, -0.02]), 0.001
    s, n = s0.copy(), 20000
    for i in range(n):
        f = f0 + (f1 - f0) * (i + 0.5) / n
        s = s + (h / n) * (f - K * s) / D
    assert stretch_step(s0, f0, f1, K, D, h) == pytest.approx(s, rel=1e-6, abs=1e-12)


def test_the_stretch_is_recovered_from_the_force_it_makes():
    """s(t) = A sin(w t) makes F = K s + D s_dot; the observer's recursion from s(0) gives s
    back within the linear interpolation's error of F (O(h^2)), and s_dot from the last F."""
    h, w = 0.001, 2 * np.pi * 1.5
    A = np.array([0.003, -0.002, 0.02])
    t = np.arange(0.0, 2.0 + h / 2, h)
    s_true = A * np.sin(w * t)[:, None]
    s_dot_true = A * w * np.cos(w * t)[:, None]
    F = K * s_true + D * s_dot_true
    s = s_true[0].copy()
    for i in range(1, len(t)):
        s = stretch_step(s, F[i - 1], F[i], K, D, h)
    assert s == pytest.approx(s_true[-1], abs=1e-3 * np.abs(A).max())
    assert stretch_rate(s, F[-1], K, D) == pytest.approx(s_dot_true[-1], abs=0.02 * np.abs(A * w).max())


def test_the_frame_from_the_stretch_is_the_leaders_tracked_frame():
    """The hold rests on the tracked frame (systems/hold.py: r_R = r_L - (d, 0)), so the
    robot's pose plus the stretch gives the leader's tracked frame and its velocity."""
    rng = np.random.default_rng(4)
    d = 0.3
    params = HoldParams(leader_hand=(0.25, -0.10), robot_hand=(0.25 - d, -0.10))
    for _ in range(20):
        leader, leader_v = rng.normal(size=3), rng.normal(size=3)
        robot, robot_v = leader + rng.normal(scale=0.05, size=3), rng.normal(size=3)
        s, s_dot = hold_stretch(leader, leader_v, robot, robot_v, params)
        p, v = frame_from_stretch(robot, robot_v, s, s_dot, params.robot_hand)
        assert p[:2] == pytest.approx(lipm.tracked_frame(leader[:2], leader[2], d)[:2], abs=1e-12)
        assert p[2] == pytest.approx(leader[2], abs=1e-12)
        assert v[:2] == pytest.approx(lipm.tracked_frame_velocity(leader_v[:2], leader[2], leader_v[2], d)[:2], abs=1e-12)
        assert v[2] == pytest.approx(leader_v[2], abs=1e-12)
        # and the wrench the hold makes is the one the stretch stands for
        assert -hold_wrench(leader, leader_v, robot, robot_v, params) == pytest.approx(K * s + D * s_dot)


def test_corrected_targets_meet_the_observation_at_the_controllers_time():
    dt, delay, N = 0.01, 0.002, 5
    rng = np.random.default_rng(5)
    start, v = rng.normal(size=3), rng.normal(size=3)
    current = start
    predicted = np.array([start + v * dt * j for j in range(1, N + 1)]).reshape(-1)
    p_obs, v_obs = start + v * delay + rng.normal(scale=1e-3, size=3), v + rng.normal(scale=1e-2, size=3)
    P, c = corrected_targets(predicted, current, p_obs, v_obs, dt, delay)
    P = P.reshape(N, 3)
    # the corrected line passes through p_obs at the controller's time with slope v_obs
    assert (1 - delay / dt) * c + (delay / dt) * P[0] == pytest.approx(p_obs, abs=1e-12)
    assert np.diff(np.vstack([c, P]), axis=0) / dt == pytest.approx(np.tile(v_obs, (N, 1)), abs=1e-9)
    # an observation that agrees with the prediction changes nothing
    P2, c2 = corrected_targets(predicted, current, start + v * delay, v, dt, delay)
    assert P2 == pytest.approx(predicted, abs=1e-12) and c2 == pytest.approx(current, abs=1e-12)
