"""The force-aware followers: the hold's predicted wrench in the MPC cost
(systems/hold_cost.py) against an explicit rollout, the QP's minimizer against a brute-force
least-squares solve, the admittance shift, and the hold metrics."""

import numpy as np
import pytest

from analysis.metrics import hold_metrics
from diagrams import load_scenario, params
from diagrams.follower import follower_inputs
from diagrams.scenario import ScenarioError
from systems.admittance import shifted_targets
from systems.hold_cost import ForceCost, delay_matrix
from systems.command_bounds import KinematicBounds
from systems.mpc_qp import MpcQp
from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND

N, DT = 6, 0.01
K3, D3 = np.array([300.0, 300.0, 37.5]), np.array([15.0, 15.0, 1.9])


def _rollout(kind, ubar, p_r, v_r):
    """Poses at the ends of the N periods and the velocity over each, stepping the paper's
    models (9) and (19) one period at a time."""
    u = ubar.reshape(N, 3)
    p, v = np.array(p_r, float), np.array(v_r, float)
    poses, velocities = [], []
    for i in range(N):
        if kind == VELOCITY_COMMAND:
            p = p + u[i] * DT
            velocities.append(u[i].copy())
        else:
            p = p + v * DT + 0.5 * u[i] * DT**2
            v = v + u[i] * DT
            velocities.append(v.copy())
        poses.append(p.copy())
    return np.array(poses), np.array(velocities)


@pytest.mark.parametrize("kind", [VELOCITY_COMMAND, ACCELERATION_COMMAND])
def test_predicted_wrench_is_the_hold_of_the_rollout(kind):
    rng = np.random.default_rng(1)
    ubar = rng.normal(size=3 * N)
    p_r, v_r = rng.normal(size=3), rng.normal(size=3)
    # targets on a straight line at constant velocity: its velocity is known exactly
    v_h = np.array([0.4, -0.2, 0.5])
    start = rng.normal(size=3)
    targets = np.array([start + v_h * DT * j for j in range(1, N + 1)])
    cost = ForceCost.of(kind, N, DT, K3, D3, weight=1.0)
    poses, velocities = _rollout(kind, ubar, p_r, v_r)
    expected = K3 * (targets - poses) + D3 * (v_h - velocities)
    got = cost.predicted(ubar, targets.reshape(-1), p_r, v_r).reshape(N, 3)
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_delay_matrix_moves_targets_on_a_line_by_the_delay():
    v = np.array([0.3, 0.1, -0.2])
    targets = np.array([v * DT * j for j in range(1, N + 1)]).reshape(-1)
    moved = delay_matrix(N, DT, 0.002) @ targets
    assert moved == pytest.approx(targets + np.tile(v * 0.002, N))
    with pytest.raises(ValueError):
        delay_matrix(N, DT, 0.02)


@pytest.mark.parametrize("kind", [VELOCITY_COMMAND, ACCELERATION_COMMAND])
def test_mpc_minimizes_tracking_plus_force_cost(kind):
    """Unconstrained, the QP's minimizer is the least-squares solution of the stacked
    residuals sqrt(W)(pbar_h - pbar_r) and sqrt(w) f, built here from the rollout."""
    rng = np.random.default_rng(2)
    w = 1e-3
    force = ForceCost.of(kind, N, DT, K3, D3, weight=w)
    big = np.full(3, 1e6)
    qp = MpcQp(kind, N, DT, KinematicBounds(big, big, big, False), extra_cost=force)
    targets, p_r, v_r = rng.normal(size=3 * N), rng.normal(size=3), rng.normal(size=3)
    H, h, _ = qp.cost(targets, p_r, v_r)
    u_qp = np.linalg.solve(H, -h)
    # brute force: residual as an affine function of ubar, probed column by column
    def residual(ubar):
        poses, _ = _rollout(kind, ubar, p_r, v_r)
        tracking = np.sqrt(np.diag(qp.W)) * (targets - poses.reshape(-1))
        return np.concatenate([tracking, np.sqrt(w) * force.predicted(ubar, targets, p_r, v_r)])
    r0 = residual(np.zeros(3 * N))
    J = np.column_stack([residual(e) - r0 for e in np.eye(3 * N)])
    u_ls = np.linalg.lstsq(J, -r0, rcond=None)[0]
    assert u_qp == pytest.approx(u_ls, rel=1e-6, abs=1e-8)


def test_admittance_shifts_every_target_by_the_wrench():
    targets = np.arange(9.0)
    out = shifted_targets(targets, [10.0, -5.0, 2.5], 1000.0, 125.0)
    assert out.reshape(3, 3) == pytest.approx(np.arange(9.0).reshape(3, 3) + [0.01, -0.005, 0.02])


def test_force_settings_and_their_errors():
    for force in ("cost", "cost_predicted", "cost_admittance"):
        config = load_scenario("sim-hold", [f"controller.force={force}"])
        assert params.controller_params(config).force_cost is not None
    for force in ("none", "admittance", "estimator", "observer"):
        config = load_scenario("sim-hold", [f"controller.force={force}"])
        assert params.controller_params(config).force_cost is None
    assert "measured_wrench" in follower_inputs("mocap", "admittance")
    assert "measured_wrench" in follower_inputs("mocap", "cost")  # its targets pass the hold observer
    assert "measured_wrench" not in follower_inputs("mocap", "cost_predicted")
    with pytest.raises(ScenarioError, match="needs the hold"):
        load_scenario("sim-velocity", ["controller.force=cost"])
    with pytest.raises(ScenarioError, match="controller.force must be one of"):
        load_scenario("sim-hold", ["controller.force=magic"])
    with pytest.raises(ScenarioError, match="controller.force_weight must be positive"):
        load_scenario("sim-hold", ["controller.force=cost", "controller.force_weight=0"])


def test_hold_metrics_by_hand():
    t = np.arange(0.0, 5.0, 0.01)
    wrench = np.zeros((len(t), 3))
    wrench[:, 0] = 3.0
    wrench[:, 1] = 4.0  # |F| = 5 N everywhere
    wrench[t >= 4.0, 0] = 6.0  # |F| = sqrt(52) over the last second
    wrench[:, 2] = 0.5
    plan = np.zeros((len(t), 3))
    actual = plan.copy()
    actual[:, 1] = 0.002
    log = {"t": t, "hold_wrench_on_robot": wrench, "leader_waist_pose": actual, "leader_plan_waist_pose": plan}
    m = hold_metrics(log, 1.0)
    keep = t >= 1.0
    force = np.hypot(wrench[keep, 0], wrench[keep, 1])
    assert m["hold_force_rms_n"] == pytest.approx(np.sqrt(np.mean(force**2)))
    assert m["hold_force_max_n"] == pytest.approx(np.sqrt(52.0))
    assert m["hold_torque_rms_nm"] == pytest.approx(0.5)
    assert m["leader_deviation_rms_m"] == pytest.approx(0.002)
    assert m["leader_deviation_max_m"] == pytest.approx(0.002)
    assert hold_metrics({"t": t}, 1.0) == {}


def test_force_response_against_the_model_integrated():
    """The predictor's correction: model (2)'s CoM and heading rows driven by a constant
    wrench from rest, integrated with small steps (alpha_s and the swing leg left out)."""
    from systems.force_prediction import force_response
    from systems.lipm import DancerParams

    body = DancerParams()
    wrench, heading, d = np.array([6.0, -3.0, 0.8]), 0.7, 0.3
    got = force_response(wrench, heading, 10, 0.01, body, d)
    w2 = body.g / body.z_c
    h, x, theta = 1e-5, np.zeros(4), np.zeros(2)  # x, xdot, y, ydot from rest
    rows = []
    for step in range(1, 10001):
        x = x + h * np.array([x[1], w2 * x[0] + wrench[0] / body.m, x[3], w2 * x[2] + wrench[1] / body.m])
        theta = theta + h * np.array([theta[1], wrench[2] / body.I])
        if step % 1000 == 0:
            rows.append([x[0] - d * np.sin(heading) * theta[0], x[2] + d * np.cos(heading) * theta[0], theta[0]])
    assert got == pytest.approx(np.array(rows), rel=2e-3, abs=1e-9)


@pytest.mark.parametrize("kind", [VELOCITY_COMMAND, ACCELERATION_COMMAND])
def test_period_force_cost_is_the_hold_within_each_period(kind):
    """The quadrature form: at each Gauss point of each period, sqrt(weight) times the hold's
    wrench of the robot stepped within the period (command held) and a target quadratic in
    time (its predicted samples), evaluated directly from the polynomial."""
    from systems.hold_cost import gauss_points, period_force_cost

    rng = np.random.default_rng(3)
    ubar, p_r, v_r = rng.normal(size=3 * N), rng.normal(size=3), rng.normal(size=3)
    a, b, c = rng.normal(size=(3, 3))
    delay = 0.002
    target = lambda s: a + b * s + c * s * s
    targets = np.array([target(j * DT) for j in range(1, N + 1)]).reshape(-1)
    cost = period_force_cost(kind, N, DT, K3, D3, 1.0, delay_s=delay, order=3)
    got = cost.predicted(ubar, targets, p_r, v_r).reshape(N, 3, 3)
    tau, weights = gauss_points(3)
    assert weights.sum() == pytest.approx(1.0)
    u = ubar.reshape(N, 3)
    p, v = p_r.copy(), v_r.copy()
    for i in range(N):
        for q, x in enumerate(tau):
            if kind == VELOCITY_COMMAND:
                pose, vel = p + u[i] * x * DT, u[i]
            else:
                pose, vel = p + v * x * DT + 0.5 * u[i] * (x * DT) ** 2, v + u[i] * x * DT
            s = (i + x) * DT + delay
            expected = np.sqrt(weights[q]) * (K3 * (target(s) - pose) + D3 * (b + 2 * c * s - vel))
            assert got[i, q] == pytest.approx(expected, rel=1e-9, abs=1e-9)
        if kind == VELOCITY_COMMAND:
            p = p + u[i] * DT
        else:
            p, v = p + v * DT + 0.5 * u[i] * DT**2, v + u[i] * DT


def test_gauss_points_integrate_cubics_exactly():
    from systems.hold_cost import gauss_points

    tau, w = gauss_points(2)
    assert np.sum(w * (1 + tau + tau**2 + tau**3)) == pytest.approx(1 + 1 / 2 + 1 / 3 + 1 / 4)
