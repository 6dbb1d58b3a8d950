"""The follower MPC (paper Sect. IV): QP construction, solution, and the Drake LeafSystems.

Every closed form of systems/mpc_qp.py is checked against an independent computation: the
prediction matrices against brute-force rollouts of the models (9)/(19), the constraint rows
against the bounds (16)-(18)/(25)-(27) written out as loops, the QP solution against Clarabel
on a program assembled here from those rollouts and loops.
"""

import copy
import dataclasses
import math

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings, strategies as st
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from diagrams.scenario import ScenarioConfig
from systems.lipm import wrap_angle
from systems.mpc import FollowerMpc, add_controller
from systems.command_bounds import KinematicBounds
from systems.mpc_qp import MpcQp, default_weights
from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND, add_omnibase
from systems.reactive import ReactiveFollower
from diagrams import params

DT = 0.01
N = 10
BOUNDS = KinematicBounds(np.array([1.5, 1.5, math.pi]), np.array([3.0, 3.0, 2 * math.pi]),
                         np.array([105.0, 105.0, math.radians(25200.0)]), True)


# ---------------------------------------------------------------------------------------
# Independent references: rollouts of the models and the bounds written as loops.

def rollout(command_kind, p0, v0, ubar, dt):
    """pbar_r by stepping (9) or (19) one period at a time."""
    u = np.asarray(ubar, float).reshape(-1, 3)
    p = np.array(p0, float)
    v = np.array(v0, float)
    out = []
    for uk in u:
        if command_kind == VELOCITY_COMMAND:
            p = p + uk * dt
        else:
            p = p + v * dt + 0.5 * uk * dt * dt
            v = v + uk * dt
        out.append(p.copy())
    return np.concatenate(out)


def explicit_inequalities(command_kind, ubar, bounds, dt, v0, u1, u2):
    """List of (value, limit) with |value| <= limit required, per (16)-(18) or (25)-(27)."""
    u = np.asarray(ubar, float).reshape(-1, 3)
    hist = {-1: np.asarray(u1, float), -2: np.asarray(u2, float)}
    get = lambda i: u[i] if i >= 0 else hist[i]
    out = []
    for i in range(u.shape[0]):
        if command_kind == VELOCITY_COMMAND:
            out.append((u[i], bounds.v_max))
            out.append((u[i] - get(i - 1), bounds.a_max * dt))
            if bounds.use_jerk:
                out.append((u[i] - 2 * get(i - 1) + get(i - 2), bounds.j_max * dt * dt))
        else:
            out.append((np.asarray(v0) + u[: i + 1].sum(axis=0) * dt, bounds.v_max))
            out.append((u[i], bounds.a_max))
            if bounds.use_jerk:
                out.append((u[i] - get(i - 1), bounds.j_max * dt))
    return out


def explicit_violation(*args):
    return max(float(np.max(np.abs(v) - lim)) for v, lim in explicit_inequalities(*args))


def reference_solution(command_kind, p_h, p0, v0, u1, u2, bounds, dt, weights, accel_cost=0.0):
    """Clarabel on a program built from rollouts and loops, not from MpcQp's matrices."""
    n = p_h.size
    base = rollout(command_kind, p0, v0, np.zeros(n), dt)
    J = np.column_stack([rollout(command_kind, p0, v0, e, dt) - base for e in np.eye(n)])
    r = p_h - base
    P = J.T @ weights @ J
    q = -J.T @ weights @ r
    if accel_cost > 0:
        # accel_cost * sum ||a_i||^2, a_i = u_i (acceleration) or (u_i - u_{i-1})/dt.
        if command_kind == ACCELERATION_COMMAND:
            Ga, ga = np.eye(n), np.zeros(n)
        else:
            Ga = (np.eye(n) - np.eye(n, k=-3)) / dt
            ga = np.zeros(n)
            ga[:3] = -np.asarray(u1) / dt
        P = P + 2 * accel_cost * Ga.T @ Ga
        q = q + 2 * accel_cost * Ga.T @ ga
    # Inequality rows from the loops: each |g(u)| <= lim with g affine, found by probing.
    zero_rows = explicit_inequalities(command_kind, np.zeros(n), bounds, dt, v0, u1, u2)
    g0 = np.concatenate([v for v, _ in zero_rows])
    lim = np.concatenate([l for _, l in zero_rows])
    G = np.column_stack([
        np.concatenate([v for v, _ in explicit_inequalities(command_kind, e, bounds, dt, v0, u1, u2)]) - g0
        for e in np.eye(n)])
    A = np.vstack([G, -G])
    b = np.concatenate([lim - g0, lim + g0])
    scale = 1.0 / np.max(np.diag(P))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-11
    solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P * scale)), q * scale, sp.csc_matrix(A), b,
                                    [clarabel.NonnegativeConeT(A.shape[0])], settings)
    sol = solver.solve()
    assert str(sol.status) == "Solved", sol.status
    return np.array(sol.x), P, q


def scenario(kind="velocity", **controller):
    """The paper's QP (the references below write its cost and rows out), changed."""
    config = ScenarioConfig()
    config.controller.profile = "paper"
    config.controller.kind = kind
    for k, v in controller.items():
        setattr(config.controller, k, v)
    return config


# ---------------------------------------------------------------------------------------
# QP construction.

@pytest.mark.parametrize("command_kind", [VELOCITY_COMMAND, ACCELERATION_COMMAND])
def test_prediction_matrix_and_free_response_match_rollout(command_kind):
    rng = np.random.default_rng(1)
    qp = MpcQp(command_kind, N, DT, BOUNDS)
    for _ in range(5):
        p0, v0, u = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3 * N)
        np.testing.assert_allclose(qp.predicted_poses(u, p0, v0), rollout(command_kind, p0, v0, u, DT),
                                   rtol=0, atol=1e-13)


def test_printed_eq10_sum_index_is_a_typo_and_eq20_eq22_are_right():
    rng = np.random.default_rng(2)
    p0, v0, u = rng.normal(size=3), rng.normal(size=3), rng.normal(size=(N, 3))
    true_vel = rollout(VELOCITY_COMMAND, p0, v0, u.ravel(), DT).reshape(N, 3)
    # (10) as printed: p_{k+i} = p_k + sum_{j=1}^{i-1} u_{k+j} dt.
    printed10 = np.array([p0 + u[1:i].sum(axis=0) * DT for i in range(1, N + 1)])
    assert np.max(np.abs(printed10 - true_vel)) > 1e-3
    corrected10 = np.array([p0 + u[0:i].sum(axis=0) * DT for i in range(1, N + 1)])
    np.testing.assert_allclose(corrected10, true_vel, atol=1e-13)
    true_acc = rollout(ACCELERATION_COMMAND, p0, v0, u.ravel(), DT).reshape(N, 3)
    eq20 = np.array([p0 + v0 * i * DT + sum((i - j - 0.5) * u[j] for j in range(i)) * DT**2
                     for i in range(1, N + 1)])
    np.testing.assert_allclose(eq20, true_acc, atol=1e-13)
    C = MpcQp(ACCELERATION_COMMAND, N, DT, BOUNDS).C
    for i in range(1, N + 1):
        for j in range(1, i + 1):  # (22), 1-based blocks
            np.testing.assert_allclose(C[3 * (i - 1):3 * i, 3 * (j - 1):3 * j], (i - j + 0.5) * DT**2 * np.eye(3))


@pytest.mark.parametrize("command_kind", [VELOCITY_COMMAND, ACCELERATION_COMMAND])
@pytest.mark.parametrize("accel_cost", [0.0, 0.05])
def test_quadratic_form_equals_weighted_tracking_error_plus_accel_term(command_kind, accel_cost):
    rng = np.random.default_rng(3)
    qp = MpcQp(command_kind, N, DT, BOUNDS, accel_cost=accel_cost)
    W = default_weights(N, 20.0)
    np.testing.assert_allclose(np.diag(W)[::3], [20 / 2**j for j in range(1, N + 1)])
    for _ in range(5):
        p_h, p0, v0 = rng.normal(size=3 * N), rng.normal(size=3), rng.normal(size=3)
        u1, u = rng.normal(size=3), rng.normal(size=3 * N)
        H, h, c = qp.cost(p_h, p0, v0, u1)
        e = p_h - rollout(command_kind, p0, v0, u, DT)
        uu = u.reshape(-1, 3)
        acc = uu if command_kind == ACCELERATION_COMMAND else np.diff(np.vstack([u1, uu]), axis=0) / DT
        expected = 0.5 * e @ W @ e + accel_cost * np.sum(acc**2)
        assert 0.5 * u @ H @ u + h @ u + c == pytest.approx(expected, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("command_kind", [VELOCITY_COMMAND, ACCELERATION_COMMAND])
@pytest.mark.parametrize("use_jerk", [True, False])
def test_constraint_rows_encode_the_printed_bounds(command_kind, use_jerk):
    rng = np.random.default_rng(4)
    bounds = copy.copy(BOUNDS)
    bounds.use_jerk = use_jerk
    qp = MpcQp(command_kind, N, DT, bounds)
    for _ in range(20):
        scale = BOUNDS.v_max if command_kind == VELOCITY_COMMAND else BOUNDS.a_max
        u = rng.uniform(-1.2, 1.2, size=(N, 3)) * scale * rng.uniform(0, 0.05)
        u1, u2, v0 = (rng.uniform(-1, 1, 3) * scale * 0.5 for _ in range(3))
        assert qp.violation(u.ravel(), v0, u1, u2) == pytest.approx(
            max(0.0, explicit_violation(command_kind, u.ravel(), bounds, DT, v0, u1, u2)), abs=1e-12)


# ---------------------------------------------------------------------------------------
# QP solution.

def random_instance(command_kind, rng):
    """A feasible state near the bounds' scale: targets up to 0.4 m / 1 rad away."""
    p0 = rng.uniform(-1, 1, 3)
    p_h = np.tile(p0, N) + np.kron(np.linspace(1, 1.5, N), rng.uniform(-0.4, 0.4, 3))
    p_h += rng.normal(scale=0.01, size=3 * N)
    if command_kind == VELOCITY_COMMAND:
        u2 = rng.uniform(-0.5, 0.5, 3) * BOUNDS.v_max
        u1 = u2 + rng.uniform(-0.5, 0.5, 3) * BOUNDS.a_max * DT
        v0 = u1
    else:
        v0 = rng.uniform(-0.4, 0.4, 3) * BOUNDS.v_max
        u1 = rng.uniform(-0.5, 0.5, 3) * BOUNDS.a_max
        u2 = np.zeros(3)
    return p_h, p0, v0, u1, u2


@pytest.mark.parametrize("solver", ["osqp", "osqp_persistent"])
@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
@pytest.mark.parametrize("use_jerk,accel_cost", [(True, 0.0), (False, 0.0), (True, 0.02)])
def test_qp_solution_matches_clarabel_and_satisfies_every_bound(kind, use_jerk, accel_cost, solver):
    rng = np.random.default_rng(5)
    mpc = FollowerMpc(params.controller_params(scenario(kind, use_jerk=use_jerk, accel_cost=accel_cost,
                                                        solver=solver)))
    qp = mpc.qp
    W = default_weights(N, 20.0)
    active = 0
    for _ in range(8):
        p_h, p0, v0, u1, u2 = random_instance(kind, rng)
        ubar, ok, _ = mpc.solve_qp(p_h, p0, v0, u1, u2)
        assert ok
        ref, P, q = reference_solution(kind, p_h, p0, v0, u1, u2, qp.bounds, DT, W, accel_cost)
        scale = np.tile(qp.bounds.v_max if kind == "velocity" else qp.bounds.a_max, N)
        np.testing.assert_allclose(ubar / scale, ref / scale, atol=1e-4)
        np.testing.assert_allclose(ubar[:3] / scale[:3], ref[:3] / scale[:3], atol=1e-5)
        cost = lambda x: 0.5 * x @ P @ x + q @ x
        assert cost(ubar) <= cost(ref) + 1e-7 * (1 + abs(cost(ref)))
        assert explicit_violation(kind, ubar, qp.bounds, DT, v0, u1, u2) < 2e-7
        active += explicit_violation(kind, ref, qp.bounds, DT, v0, u1, u2) > -1e-6
    assert active >= (4 if accel_cost == 0 else 1), "the instances should exercise active bounds"


@pytest.mark.parametrize("solver", ["osqp", "clarabel"])
@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
@pytest.mark.parametrize("accel_cost", [0.0, 0.01])
def test_loose_bounds_give_the_least_squares_solution(kind, accel_cost, solver):
    rng = np.random.default_rng(6)
    config = scenario(kind, accel_cost=accel_cost, v_max=[1e3] * 3, a_max=[1e5] * 3, j_max=[1e8] * 3,
                      solver=solver)
    mpc = FollowerMpc(params.controller_params(config))
    W = default_weights(N, 20.0)
    sqrtW = np.sqrt(W)
    for _ in range(4):
        _, p0, v0, u1, u2 = random_instance(kind, rng)
        # Targets a few mm off the free response: a least-squares optimum of moderate size.
        p_h = rollout(kind, p0, v0, np.zeros(3 * N), DT) + rng.normal(scale=3e-3, size=3 * N)
        ubar, ok, _ = mpc.solve_qp(p_h, p0, v0, u1, u2)
        assert ok
        n = 3 * N
        base = rollout(kind, p0, v0, np.zeros(n), DT)
        J = np.column_stack([rollout(kind, p0, v0, e, DT) - base for e in np.eye(n)])
        rows, rhs = [sqrtW @ J], [sqrtW @ (p_h - base)]
        if accel_cost > 0:
            w = math.sqrt(2 * accel_cost)
            if kind == "acceleration":
                rows.append(w * np.eye(n)); rhs.append(np.zeros(n))
            else:
                D = (np.eye(n) - np.eye(n, k=-3)) / DT
                d = np.zeros(n); d[:3] = u1 / DT
                rows.append(w * D); rhs.append(w * d)
        ls = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        # OSQP's eps 1e-6 on a Hessian of condition up to 7e5 (acceleration level).
        tol = 1e-3 if solver == "osqp" else 1e-5
        assert np.linalg.norm(ubar - ls) <= tol * np.linalg.norm(ls)
        assert np.linalg.norm(ubar[:3] - ls[:3]) <= tol / 10 * np.linalg.norm(ls)
        if accel_cost == 0 and solver == "clarabel":  # C invertible: the poses hit the targets.
            np.testing.assert_allclose(rollout(kind, p0, v0, ubar, DT), p_h, atol=1e-6)


def test_brake_command_respects_bounds_and_stops():
    for command_kind in (VELOCITY_COMMAND, ACCELERATION_COMMAND):
        qp = MpcQp(command_kind, N, DT, BOUNDS)
        v = np.array([1.4, -1.0, 3.0])
        u1 = np.array([1.4, -1.0, 3.0]) if command_kind == VELOCITY_COMMAND else np.array([2.9, -2.9, 6.0])
        u2 = u1 - np.array([0.029, -0.029, 0.06]) if command_kind == VELOCITY_COMMAND else np.zeros(3)
        for _ in range(300):
            u = qp.brake_command(v, u1, u2)
            assert explicit_violation(command_kind, u, BOUNDS, DT, v, u1, u2) < 1e-12
            if command_kind == VELOCITY_COMMAND:
                u2, u1, v = u1, u, u
            else:
                u2, u1, v = u1, u, v + u * DT
        assert np.all(np.abs(v) < 0.02)


# ---------------------------------------------------------------------------------------
# The LeafSystems in small Drake diagrams.

def controller_diagram(config, target, pose=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), with_base=False):
    """Controller fed constant targets; robot state constant or from an Omnibase."""
    builder = DiagramBuilder()
    ctrl = add_controller(builder, params.controller_params(config))
    n = config.controller.N
    target = np.asarray(target, float)
    sources = {}
    sources["predicted_target"] = builder.AddSystem(ConstantVectorSource(np.tile(target, n)))
    sources["current_target"] = builder.AddSystem(ConstantVectorSource(target))
    for name in ("predicted_target", "current_target"):
        builder.Connect(sources[name].get_output_port(), ctrl.GetInputPort(name))
    base = None
    if with_base:
        base = add_omnibase(builder, **params.base_params(config))
        builder.Connect(ctrl.GetOutputPort("command"), base.get_input_port())
        builder.Connect(base.GetOutputPort("robot_pose"), ctrl.GetInputPort("robot_pose"))
        builder.Connect(base.GetOutputPort("robot_velocity"), ctrl.GetInputPort("robot_velocity"))
        vel_log = LogVectorOutput(base.GetOutputPort("robot_velocity"), builder, config.controller.dt)
        pose_log = LogVectorOutput(base.GetOutputPort("robot_pose"), builder, config.controller.dt)
    else:
        for name, value in (("robot_pose", pose), ("robot_velocity", velocity)):
            s = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
            builder.Connect(s.get_output_port(), ctrl.GetInputPort(name))
        vel_log = pose_log = None
    cmd_log = LogVectorOutput(ctrl.GetOutputPort("command"), builder, config.controller.dt)
    status_log = LogVectorOutput(ctrl.GetOutputPort("solver_status"), builder, config.controller.dt)
    diagram = builder.Build()
    return diagram, ctrl, base, sources, dict(cmd=cmd_log, status=status_log, vel=vel_log, pose=pose_log)


def logged(log, simulator):
    data = log.FindLog(simulator.get_context())
    return data.sample_times(), data.data().T


def check_command_bounds(kind, cmds, config, robot_velocity=None, tol=1e-9):
    """Commands sampled once per period obey the kind's bounds (and zero history before)."""
    b = params.controller_params(config).bounds
    dt = config.controller.dt
    u = np.vstack([np.zeros((2, 3)), cmds])
    if kind in ("velocity", "velocity_held", "reactive"):
        assert np.all(np.abs(u) <= b.v_max + tol)
        assert np.all(np.abs(np.diff(u, axis=0)) <= b.a_max * dt + tol)
        if b.use_jerk:
            assert np.all(np.abs(np.diff(u, 2, axis=0)) <= b.j_max * dt**2 + tol)
    else:
        assert np.all(np.abs(u) <= b.a_max + tol)
        if b.use_jerk:
            assert np.all(np.abs(np.diff(u, axis=0)) <= b.j_max * dt + tol)
        if robot_velocity is not None:
            assert np.all(np.abs(robot_velocity) <= b.v_max + 1e-6)


@pytest.mark.parametrize("kind", ["velocity", "acceleration", "velocity_held", "acceleration_held", "reactive"])
def test_leaf_system_commands_zero_before_start_and_inside_bounds(kind):
    config = scenario(kind)
    config.sim.control_start_s = 0.1
    diagram, ctrl, _, _, logs = controller_diagram(config, target=[1.0, -0.8, 2.5], pose=[0.0, 0.0, -2.0])
    assert ctrl.get_name() == ("ReactiveFollower" if kind == "reactive" else "FollowerMpc")
    assert not ctrl.HasDirectFeedthrough(ctrl.GetInputPort("predicted_target").get_index(),
                                         ctrl.GetOutputPort("command").get_index())
    sim = Simulator(diagram)
    sim.AdvanceTo(0.6)
    t, cmds = logged(logs["cmd"], sim)
    _, status = logged(logs["status"], sim)
    before = t <= config.sim.control_start_s + 1e-9
    assert np.all(cmds[before] == 0.0) and np.all(status[before, 3] == 0.0)
    assert np.all(status[~before, 3] == 1.0) and np.all(status[~before, 0] == 0.0)
    assert np.any(np.abs(cmds[~before]) > 0.1)  # it does move toward the target
    # Heading error 4.5 rad wraps to -1.78: the robot must turn the short way (negative).
    assert np.all(cmds[~before][5:, 2] < 0)
    check_command_bounds(kind, cmds, config)
    assert ctrl.bound_violations(ctrl.GetMyContextFromRoot(sim.get_context())) == 0


@pytest.mark.parametrize("kind", ["velocity", "acceleration", "reactive"])
def test_closed_loop_with_base_reaches_target_inside_bounds(kind):
    config = scenario(kind)
    config.sim.control_start_s = 0.05
    config.robot.initial_pose = [0.1, 0.1, -10.0]
    target = np.array([0.0, 0.2, math.radians(-30.0)])
    diagram, ctrl, base, _, logs = controller_diagram(config, target, with_base=True)
    sim = Simulator(diagram)
    sim.AdvanceTo(3.0)
    _, cmds = logged(logs["cmd"], sim)
    _, vel = logged(logs["vel"], sim)
    _, status = logged(logs["status"], sim)
    check_command_bounds(kind, cmds, config, robot_velocity=vel)
    pose = base.GetOutputPort("robot_pose").Eval(base.GetMyContextFromRoot(sim.get_context()))
    np.testing.assert_allclose(pose, target, atol=5e-3)
    assert np.all(status[:, 0] == 0)


@pytest.mark.parametrize("kind", ["velocity", "acceleration", "reactive"])
def test_nan_target_falls_back_to_braking_inside_bounds(kind):
    config = scenario(kind)
    config.sim.control_start_s = 0.02
    config.robot.initial_pose = [0.0, 0.0, 0.0]
    diagram, ctrl, base, sources, logs = controller_diagram(config, [3.0, -3.0, 3.0], with_base=True)
    sim = Simulator(diagram)
    sim.AdvanceTo(0.8)  # moving fast toward the far target
    root = sim.get_mutable_context()
    vel0 = base.GetOutputPort("robot_velocity").Eval(base.GetMyContextFromRoot(root))
    assert np.linalg.norm(vel0[:2]) > 1.0
    for src in sources.values():
        ctx = src.GetMyMutableContextFromRoot(root)
        value = np.full_like(src.get_source_value(ctx).get_value(), np.nan)
        src.get_mutable_source_value(ctx).set_value(value)
    sim.AdvanceTo(2.5)
    t, cmds = logged(logs["cmd"], sim)
    _, status = logged(logs["status"], sim)
    _, vel = logged(logs["vel"], sim)
    check_command_bounds(kind, cmds, config, robot_velocity=vel)
    after = t > 0.8 + config.controller.dt
    assert np.all(status[after, 0] == 1.0) and np.all(status[t < 0.79][2:, 0] == 0.0)
    assert np.all(np.abs(vel[-1]) < 1e-3)  # brought to rest


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_headings_across_pi_do_not_glitch(kind):
    """Target heading rotating steadily through +-pi, fed wrapped; the robot must follow smoothly."""
    config = scenario(kind)
    config.sim.control_start_s = 0.0
    n = config.controller.N
    rate = 1.0  # rad/s
    builder = DiagramBuilder()
    ctrl = add_controller(builder, params.controller_params(config))
    from pydrake.systems.framework import LeafSystem

    class RotatingTarget(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorOutputPort("predicted", 3 * n, self.calc_pred)
            self.DeclareVectorOutputPort("current", 3, self.calc_cur)

        def pose(self, t):
            return np.array([0.0, 0.0, float(wrap_angle(math.pi - 1.5 + rate * t))])

        def calc_pred(self, context, out):
            t = context.get_time()
            out.SetFromVector(np.concatenate([self.pose(t + (j + 1) * config.controller.dt) for j in range(n)]))

        def calc_cur(self, context, out):
            out.SetFromVector(self.pose(context.get_time()))

    src = builder.AddSystem(RotatingTarget())
    config.robot.initial_pose = [0.0, 0.0, math.degrees(math.pi - 1.5)]
    base = add_omnibase(builder, **params.base_params(config))
    builder.Connect(src.GetOutputPort("predicted"), ctrl.GetInputPort("predicted_target"))
    builder.Connect(src.GetOutputPort("current"), ctrl.GetInputPort("current_target"))
    builder.Connect(ctrl.GetOutputPort("command"), base.get_input_port())
    builder.Connect(base.GetOutputPort("robot_pose"), ctrl.GetInputPort("robot_pose"))
    builder.Connect(base.GetOutputPort("robot_velocity"), ctrl.GetInputPort("robot_velocity"))
    pose_log = LogVectorOutput(base.GetOutputPort("robot_pose"), builder, config.controller.dt)
    vel_log = LogVectorOutput(base.GetOutputPort("robot_velocity"), builder, config.controller.dt)
    sim = Simulator(builder.Build())
    sim.AdvanceTo(2.0)  # crosses +pi at t = 1.5
    t, pose = logged(pose_log, sim)
    _, vel = logged(vel_log, sim)
    truth = math.pi - 1.5 + rate * t
    assert np.max(np.abs(pose[:, 2] - truth)) < 0.1  # continuous heading, no 2 pi jump
    settled = t > 1.2  # after the start-up transient of accelerating to the target's rate
    assert np.max(np.abs(pose[settled, 2] - truth[settled])) < 1e-3
    assert np.max(np.abs(vel[settled, 2] - rate)) < 0.01  # no spin the long way round


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), command_kind=st.sampled_from([VELOCITY_COMMAND, ACCELERATION_COMMAND]),
       use_jerk=st.booleans())
def test_projection_of_arbitrary_commands_stays_feasible_forever(seed, command_kind, use_jerk):
    """Reactive/fallback projection, fed wild desired commands, never leaves the bounds
    (recursive feasibility of the braking-safe interval, `MpcQp.braking_safe_interval`)."""
    rng = np.random.default_rng(seed)
    bounds = copy.copy(BOUNDS)
    bounds.use_jerk = use_jerk
    qp = MpcQp(command_kind, N, DT, bounds)
    u1 = u2 = v = np.zeros(3)
    scale = bounds.v_max if command_kind == VELOCITY_COMMAND else bounds.a_max
    desired = np.zeros(3)
    for k in range(200):
        if rng.uniform() < 0.05:  # held for ~20 steps: long enough to reach v_max
            desired = rng.choice([-3, -1, 0, 1, 3]) * scale * rng.uniform(0.5, 1, 3)
        if k % 100 > 85:
            u = qp.brake_command(v, u1, u2)
        else:
            u, empty = qp.project_first_command(desired, v, u1, u2)
            assert not np.any(empty)
        assert explicit_violation(command_kind, u, bounds, DT, v, u1, u2) < 1e-12
        if command_kind == VELOCITY_COMMAND:
            u2, u1, v = u1, u, u
        else:
            u2, u1, v = u1, u, v + u * DT


def test_reactive_is_proportional_on_the_wrapped_error_when_bounds_are_loose():
    config = scenario("reactive", v_max=[1e3] * 3, a_max=[1e5] * 3, j_max=[1e8] * 3)
    config.sim.control_start_s = 0.0
    ctrl = ReactiveFollower(params.controller_params(config))
    assert ctrl.gain == pytest.approx(1.0 / (config.controller.N * config.controller.dt))
    diagram, ctrl, _, _, logs = controller_diagram(config, target=[0.3, -0.2, 3.0], pose=[0.1, 0.1, -3.0])
    sim = Simulator(diagram)
    sim.AdvanceTo(0.05)
    _, cmds = logged(logs["cmd"], sim)
    error = np.array([0.2, -0.3, wrap_angle(6.0)])  # 6 rad wraps to -0.283: turn the short way
    np.testing.assert_allclose(cmds[-1], ctrl.gain * error, rtol=1e-12)


# ---------------------------------------------------------------------------------------
# The block's params, the held-target baseline, the acceleration level's velocity state,
# and the controller-side faults.

def test_controller_params_are_si_and_carry_the_controller_faults():
    from systems.faults import FaultConfig
    from systems.follower_base import ControllerParams, FaultWindow

    config = scenario("acceleration", v_max=[1.0, 2.0, 90.0], a_max=[3.0, 4.0, 180.0],
                      j_max=[50.0, 60.0, 720.0], use_jerk=False, solver="osqp")
    config.sim.control_start_s = 0.7
    config.sensor.faults = [FaultConfig(kind="dropout", start_s=1.0, duration_s=0.1),
                            FaultConfig(kind="solver_fail", start_s=2.0, duration_s=0.3),
                            FaultConfig(kind="nan_target", start_s=3.0, duration_s=0.2)]
    p = params.controller_params(config)
    assert isinstance(p, ControllerParams)
    np.testing.assert_allclose(p.bounds.v_max, [1.0, 2.0, math.pi / 2])
    np.testing.assert_allclose(p.bounds.a_max, [3.0, 4.0, math.pi])
    np.testing.assert_allclose(p.bounds.j_max, [50.0, 60.0, 4 * math.pi])
    assert not p.bounds.use_jerk and p.kind == "acceleration" and p.solver == "osqp"
    assert p.control_start_s == 0.7 and p.offset_s == config.controller.offset_s
    assert p.faults == (FaultWindow("solver_fail", 2.0, 0.3), FaultWindow("nan_target", 3.0, 0.2))
    assert p.cost_scale == 1000.0
    with pytest.raises(ValueError):
        dataclasses.replace(p, kind="greedy")
    with pytest.raises(ValueError):
        dataclasses.replace(p, velocity_state="estimated")
    with pytest.raises(ValueError):
        dataclasses.replace(p, faults=(FaultWindow("dropout", 0.0, 1.0),))


@pytest.mark.parametrize("kind,command_kind", [("velocity", VELOCITY_COMMAND), ("velocity_held", VELOCITY_COMMAND),
                                               ("acceleration", ACCELERATION_COMMAND),
                                               ("acceleration_held", ACCELERATION_COMMAND),
                                               ("reactive", VELOCITY_COMMAND)])
def test_each_controller_kind_sends_its_command_kind(kind, command_kind):
    builder = DiagramBuilder()
    ctrl = add_controller(builder, params.controller_params(scenario(kind)))
    assert ctrl.command_kind == command_kind
    if kind != "reactive":
        assert ctrl.qp.command_kind == command_kind


def leaf_context(ctrl, t, predicted, current, pose, velocity):
    """A context of the controller alone at time t with its inputs fixed."""
    context = ctrl.CreateDefaultContext()
    for name, value in (("predicted_target", predicted), ("current_target", current),
                        ("robot_pose", pose), ("robot_velocity", velocity)):
        ctrl.GetInputPort(name).FixValue(context, np.asarray(value, float))
    context.SetTime(t)
    return context


def command_after_update(ctrl, context):
    """u_k of the periodic update from this context (group 0 of the discrete state)."""
    return np.array(ctrl.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).value())


@pytest.mark.parametrize("kind", ["velocity_held", "acceleration_held"])
def test_held_kinds_track_the_current_target_repeated_not_the_prediction(kind):
    """The "_held" baseline feeds the MPC current_target repeated N times: its command is
    `step` on that, and the predicted_target input (a different motion here) is ignored."""
    config = scenario(kind)
    p = params.controller_params(config)
    ctrl = FollowerMpc(p)
    reference = FollowerMpc(p)
    current = np.array([0.25, -0.1, 0.3])
    predicted = np.concatenate([current + j * np.array([0.02, 0.015, -0.01]) for j in range(1, N + 1)])
    pose, velocity = np.array([0.2, -0.05, 0.25]), np.array([0.1, 0.05, -0.1])
    u1, u2 = np.array([0.05, -0.02, 0.03]), np.array([0.04, -0.02, 0.02])
    context = leaf_context(ctrl, p.control_start_s + 0.5, predicted, current, pose, velocity)
    ctrl.set_history(context, u1, u2, velocity)
    u = command_after_update(ctrl, context)
    held = reference.step(np.tile(current, N), pose, velocity, u1, u2)[0]
    followed = reference.step(predicted, pose, velocity, u1, u2)[0]
    assert np.max(np.abs(held - followed)) > 1e-3  # the two inputs ask for different commands
    np.testing.assert_allclose(u, held, rtol=0, atol=1e-9)


def test_acceleration_level_velocity_state_measured_uses_the_base_velocity():
    """velocity_state "measured": v_{r,k} is the robot_velocity input; "command" (default):
    the controller's own integral of its commands, whatever the base measures."""
    # The target moves at v_t; the base measures a little more, the reference is a little
    # less (servo lag): small errors, so the commands are interior (not at a bound).
    v_t = np.array([0.05, -0.02, 0.03])
    predicted = np.concatenate([v_t * j * DT for j in range(1, N + 1)])
    pose = np.zeros(3)
    measured, reference_v = v_t + 0.001, v_t - 0.002
    u1 = u2 = np.zeros(3)
    for state, used in (("measured", measured), ("command", reference_v)):
        p = params.controller_params(scenario("acceleration", velocity_state=state))
        ctrl, reference = FollowerMpc(p), FollowerMpc(p)
        context = leaf_context(ctrl, p.control_start_s + 0.5, predicted, predicted[:3], pose, measured)
        ctrl.set_history(context, u1, u2, reference_v)
        values = ctrl.EvalUniquePeriodicDiscreteUpdate(context)
        u = np.array(values.get_vector(0).value())
        other = measured if used is reference_v else reference_v
        expected = reference.step(predicted, pose, used, u1, u2)[0]
        assert np.max(np.abs(expected - reference.step(predicted, pose, other, u1, u2)[0])) > 0.1
        np.testing.assert_allclose(u, expected, rtol=0, atol=1e-9)
        # Either way the integrated reference goes on integrating the commands.
        context.SetDiscreteState(values)
        np.testing.assert_allclose(ctrl.velocity_reference(context), reference_v + u * p.dt, rtol=0, atol=1e-15)


@pytest.mark.parametrize("state", ["measured", "command"])
def test_velocity_state_in_closed_loop_with_a_lagging_servo(state):
    """Acceleration level, servo lag 50 ms: with "measured" every update's v_{r,k} is the
    base's velocity at that time; with "command" it is the integral of the commands sent so
    far; the two differ there (the servo lags its reference)."""
    config = scenario("acceleration", velocity_state=state)
    config.sim.control_start_s = 0.02
    config.robot.servo_lag_s = 0.05
    config.robot.initial_pose = [0.0, 0.0, 0.0]
    diagram, ctrl, base, _, logs = controller_diagram(config, [0.5, -0.4, 0.6], with_base=True)
    ctrl.input_trace = []
    sim = Simulator(diagram)
    base_velocity = []
    t_k = config.controller.offset_s
    while t_k < 0.6:
        sim.AdvanceTo(t_k)
        base_velocity.append(base.GetOutputPort("robot_velocity").Eval(
            base.GetMyContextFromRoot(sim.get_context())).copy())
        t_k += config.controller.dt
    sim.AdvanceTo(t_k - 0.5 * config.controller.dt)
    trace = ctrl.input_trace
    first = round((config.sim.control_start_s - config.controller.offset_s) / config.controller.dt)
    measured = np.array(base_velocity[first:first + len(trace)])
    used = np.array([v for _, _, v, _, _ in trace])
    commands = np.array([u1 for _, _, _, u1, _ in trace[1:]])
    integrated = np.vstack([np.zeros(3), np.cumsum(commands, axis=0) * config.controller.dt])
    assert len(trace) >= 50 and np.max(np.abs(measured - integrated)) > 0.02  # the lag shows
    if state == "measured":
        np.testing.assert_allclose(used, measured, rtol=0, atol=1e-12)
    else:
        np.testing.assert_allclose(used, integrated, rtol=0, atol=1e-12)


def test_solver_fail_windows_make_the_block_fall_back_exactly_inside_them():
    """A "solver_fail" window (FailingBackend around the solver): status 1 (the fallback, its
    commands inside every bound) at exactly the updates inside [start, start + duration),
    solved everywhere else; the run goes on to the target."""
    from systems.faults import FaultConfig
    from systems.qp_backends import FailingBackend

    config = scenario("velocity")
    config.sim.control_start_s = 0.02
    config.robot.initial_pose = [0.0, 0.0, 0.0]
    start, duration = 0.3, 0.12
    config.sensor.faults = [FaultConfig(kind="solver_fail", start_s=start, duration_s=duration)]
    diagram, ctrl, _, _, logs = controller_diagram(config, [0.8, -0.6, 0.7], with_base=True)
    assert isinstance(ctrl.backend, FailingBackend)
    sim = Simulator(diagram)
    sim.AdvanceTo(1.5)
    t, status = logged(logs["status"], sim)
    _, cmds = logged(logs["cmd"], sim)
    _, vel = logged(logs["vel"], sim)
    # The logger samples at k dt; the update it shows happened at (k - 1) dt + offset.
    update_time = t - config.controller.dt + config.controller.offset_s
    inside = (update_time >= start - 1e-9) & (update_time < start + duration - 1e-9)
    active = status[:, 3] > 0.5
    assert inside.sum() == round(duration / config.controller.dt)
    assert np.all(status[inside, 0] == 1.0)
    assert np.all(status[active & ~inside, 0] == 0.0)
    check_command_bounds("velocity", cmds, config, robot_velocity=vel)
    assert ctrl.bound_violations(ctrl.GetMyContextFromRoot(sim.get_context())) == 0


def test_nan_target_windows_make_the_block_brake_inside_them():
    from systems.faults import FaultConfig

    config = scenario("acceleration")
    config.sim.control_start_s = 0.02
    config.robot.initial_pose = [0.0, 0.0, 0.0]
    config.sensor.faults = [FaultConfig(kind="nan_target", start_s=0.2, duration_s=0.1)]
    diagram, ctrl, _, _, logs = controller_diagram(config, [0.8, -0.6, 0.7], with_base=True)
    ctrl.input_trace = []
    sim = Simulator(diagram)
    sim.AdvanceTo(0.6)
    t, status = logged(logs["status"], sim)
    _, cmds = logged(logs["cmd"], sim)
    update_time = t - config.controller.dt + config.controller.offset_s
    inside = (update_time >= 0.2 - 1e-9) & (update_time < 0.3 - 1e-9)
    assert inside.sum() == 10 and np.all(status[inside, 0] == 1.0)
    assert np.all(status[(status[:, 3] > 0.5) & ~inside, 0] == 0.0)
    nan_steps = [np.isnan(target).all() for target, *_ in ctrl.input_trace]
    assert sum(nan_steps) == 10
    check_command_bounds("acceleration", cmds, config)
