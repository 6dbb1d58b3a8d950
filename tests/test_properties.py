"""Property tests (hypothesis) of the MPC's command bounds, the QP against an
independently built program, the frame conversions of systems/lipm.py, and the estimator's
finiteness under random measurement streams with dropouts and garbage.

Example counts are kept small (the file runs in well under 30 s)."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from diagrams import params
from diagrams.scenario import load_scenario
from systems import lipm
from diagrams.params import estimator_params
from systems.estimator import EstimatorCore
from systems.follower_base import FaultWindow
from systems.mpc import FollowerMpc
from systems.qp_backends import FailingBackend, backend_for

SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
TOL = 1e-6


def _config(kind, use_jerk):
    # the paper's QP: independent_first_command below writes its cost and rows out
    config = load_scenario("sim-velocity" if kind == "velocity" else "sim-acceleration", ["controller.profile=paper"])
    config.controller.use_jerk = use_jerk
    config.controller.solver = "osqp_persistent"
    return config


_CONTROLLERS = {}


def _failing(program, N):
    """The controller's backend with every answer reported failed."""
    return FailingBackend(backend_for("osqp_persistent", program, N), [FaultWindow("solver_fail", 0.0, 1.0)],
                          lambda: 0.0)


def controller(kind, use_jerk, fail=False):
    key = (kind, use_jerk, fail)
    if key not in _CONTROLLERS:
        _CONTROLLERS[key] = FollowerMpc(params.controller_params(_config(kind, use_jerk)),
                                        make_backend=_failing if fail else None)
    return _CONTROLLERS[key]


def explicit_first_limits(kind, bounds, dt, v, u1, u2, use_jerk):
    """{name: (lo, up)} of u_k from the paper's rows written out by hand ((16)-(18), (25)-(27))."""
    if kind == "velocity":
        out = {"vel": (-bounds.v_max, bounds.v_max),
               "acc": (u1 - bounds.a_max * dt, u1 + bounds.a_max * dt)}
        if use_jerk:
            c = 2 * u1 - u2
            out["jerk"] = (c - bounds.j_max * dt * dt, c + bounds.j_max * dt * dt)
    else:
        out = {"vel": ((-bounds.v_max - v) / dt, (bounds.v_max - v) / dt),
               "acc": (-bounds.a_max, bounds.a_max)}
        if use_jerk:
            out["jerk"] = (u1 - bounds.j_max * dt, u1 + bounds.j_max * dt)
    return out


vec3 = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array)


@settings(max_examples=200, **SETTINGS)
@given(kind=st.sampled_from(["velocity", "acceleration"]), use_jerk=st.booleans(),
       target_scale=st.floats(0.0, 3.0), target=vec3, pose=vec3, speed=st.floats(0.0, 2.5),
       v_dir=vec3, u1_dir=vec3, u_rate=st.floats(0.0, 1.2), rate_dir=vec3,
       nan_target=st.booleans(), fail=st.booleans())
def test_command_satisfies_every_bound_on_u_k(kind, use_jerk, target_scale, target, pose, speed, v_dir,
                                               u1_dir, u_rate, rate_dir, nan_target, fail):
    """Random targets, start velocities inside and outside the bounds (speed > 1: outside),
    random u_{k-1}, u_{k-2} (rate up to 1.2 x its bound), NaN targets, forced solver failures:
    u_k is finite; inside every bound on u_k where they leave a u_k; else inside the rate
    bounds (acceleration, jerk) and braking towards the velocity bound."""
    ctrl = controller(kind, use_jerk, fail)
    qp = ctrl.qp
    b, dt, N = qp.bounds, qp.dt, qp.N
    if kind == "velocity":
        u1 = u1_dir * b.v_max * speed
        u2 = u1 - rate_dir * b.a_max * dt * u_rate
        v = u1
    else:
        v = v_dir * b.v_max * speed
        u1 = u1_dir * b.a_max * min(u_rate, 1.0)
        u2 = u1
    tgt = np.tile(pose + target * target_scale, N)
    if nan_target:
        tgt[::7] = np.nan
    u, status, _, _ = ctrl.step(tgt, pose, v, u1, u2)
    assert np.isfinite(u).all()
    if nan_target or fail:
        assert status == 1
    lim = explicit_first_limits(kind, b, dt, v, u1, u2, use_jerk)
    lo = np.max([l for l, _ in lim.values()], axis=0)
    up = np.min([h for _, h in lim.values()], axis=0)
    scale = 1.0 + np.abs(lo) + np.abs(up)
    feasible = lo <= up + 1e-12 * scale
    inside = (u >= lo - TOL * scale) & (u <= up + TOL * scale)
    assert inside[feasible].all(), (u, lo, up)
    rates = [lim[k] for k in lim if k != "vel"]
    r_lo = np.max([l for l, _ in rates], axis=0)
    r_up = np.min([h for _, h in rates], axis=0)
    rate_ok = r_lo <= r_up + 1e-12 * scale
    in_rate = (u >= r_lo - TOL * scale) & (u <= r_up + TOL * scale)
    assert in_rate[rate_ok].all(), (u, r_lo, r_up)
    # where the velocity bound gives way, the command goes towards it as fast as allowed
    v_lo, v_up = lim["vel"]
    towards = ~feasible & rate_ok
    nearest = np.clip(np.clip(u, v_lo, v_up), r_lo, r_up)
    assert np.allclose(u[towards], nearest[towards], atol=1e-9), (u, nearest, towards)


# ---------------------------------------------------------------------------------------
# The QP against Clarabel on an independently built program


def independent_first_command(kind, bounds, N, dt, W, target, pose, v, u1, u2, use_jerk, accel_cost):
    """Clarabel on a program written out step by step with Drake symbolic expressions (no
    MpcQp matrices): poses by (9)/(19), cost sum_j W_j |p_j - target_j|^2, rows (16)-(18) or
    (25)-(27) as loops. Returns u_k, or None if Clarabel finds no solution."""
    prog = MathematicalProgram()
    u = prog.NewContinuousVariables(N, 3, "u")
    p = [pose[i] for i in range(3)]
    vel = [v[i] for i in range(3)]
    cost = 0
    prev1, prev2 = list(u1), list(u2)
    for k in range(N):
        for i in range(3):
            if kind == "velocity":
                p[i] = p[i] + u[k, i] * dt
            else:
                p[i] = p[i] + vel[i] * dt + 0.5 * u[k, i] * dt * dt
                vel[i] = vel[i] + u[k, i] * dt
            cost = cost + 0.5 * W[k] * (p[i] - target[k, i]) ** 2
            if kind == "velocity":
                prog.AddLinearConstraint(u[k, i], -bounds.v_max[i], bounds.v_max[i])
                prog.AddLinearConstraint(u[k, i] - prev1[i], -bounds.a_max[i] * dt, bounds.a_max[i] * dt)
                if use_jerk:
                    J = bounds.j_max[i] * dt * dt
                    prog.AddLinearConstraint(u[k, i] - 2 * prev1[i] + prev2[i], -J, J)
                if accel_cost:
                    cost = cost + accel_cost * ((u[k, i] - prev1[i]) / dt) ** 2
            else:
                prog.AddLinearConstraint(vel[i], -bounds.v_max[i], bounds.v_max[i])
                prog.AddLinearConstraint(u[k, i], -bounds.a_max[i], bounds.a_max[i])
                if use_jerk:
                    prog.AddLinearConstraint(u[k, i] - prev1[i], -bounds.j_max[i] * dt, bounds.j_max[i] * dt)
                if accel_cost:
                    cost = cost + accel_cost * u[k, i] ** 2
        prev2, prev1 = prev1, [u[k, i] for i in range(3)]
    # scaled to O(1) (W~ is O(dt^2) resp. O(dt^4)): Clarabel's tolerances are absolute
    prog.AddQuadraticCost(cost * (1.0 / dt ** (2 if kind == "velocity" else 4)), is_convex=True)
    solver = ClarabelSolver()
    options = SolverOptions()
    for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(solver.id(), name, 1e-10)
    result = solver.Solve(prog, None, options)
    if not result.is_success():
        return None
    return result.GetSolution(u)[0]


@settings(max_examples=40, **SETTINGS)
@given(kind=st.sampled_from(["velocity", "acceleration"]), use_jerk=st.booleans(),
       target=vec3, target_scale=st.floats(0.0, 0.5), speed=st.floats(0.0, 0.9), v_dir=vec3, u1_dir=vec3)
def test_qp_matches_an_independent_solver_where_feasible(kind, use_jerk, target, target_scale, speed, v_dir, u1_dir):
    ctrl = controller(kind, use_jerk)
    qp, c = ctrl.qp, _config(kind, use_jerk).controller
    b, dt, N = qp.bounds, qp.dt, qp.N
    pose = np.array([0.1, -0.2, 0.3])
    if kind == "velocity":
        u1 = u2 = u1_dir * b.v_max * speed
        v = u1
    else:
        v = v_dir * b.v_max * speed
        u1 = u2 = u1_dir * b.a_max * speed
    steps = np.arange(1, N + 1)[:, None] / N
    target_seq = pose + steps * target * target_scale  # a target moving away along a line
    W = [c.weight_scale / c.weight_decay ** j for j in range(1, N + 1)]
    ref = independent_first_command(kind, b, N, dt, W, target_seq, pose, v, u1, u2, use_jerk, c.accel_cost)
    assume(ref is not None)
    u, status, _, _ = ctrl.step(target_seq.reshape(-1), pose, v, u1, u2)
    assert status == 0
    level = b.v_max if kind == "velocity" else b.a_max
    # OSQP's eps 1e-6 on Hessians of condition up to ~7e5 (tests/test_mpc_solvers.py)
    tol = 1e-5 if kind == "velocity" else 5e-3
    assert np.all(np.abs(u - ref) <= tol * level), (u, ref)


# ---------------------------------------------------------------------------------------
# Frames


finite = st.floats(-50.0, 50.0, allow_nan=False)


@settings(max_examples=50, **SETTINGS)
@given(x=st.tuples(*[finite] * 6).map(np.array), cop=st.tuples(finite, finite).map(np.array),
       p=st.tuples(finite, finite).map(np.array), angle=st.floats(-100.0, 100.0), ref=st.floats(-100.0, 100.0))
def test_frame_conversions_round_trip(x, cop, p, angle, ref):
    np.testing.assert_allclose(lipm.cop_to_world(lipm.world_to_cop(x, cop), cop), x, atol=1e-12)
    np.testing.assert_allclose(lipm.world_to_cop(lipm.cop_to_world(x, cop), cop), x, atol=1e-12)
    back = lipm.point_cop_to_world(lipm.point_world_to_cop(p, cop), cop)
    np.testing.assert_allclose(back, p, atol=1e-12)
    # velocities and heading untouched by the frame change
    np.testing.assert_array_equal(lipm.world_to_cop(x, cop)[[1, 3, 4, 5]], x[[1, 3, 4, 5]])
    w = lipm.wrap_angle(angle)
    assert -math.pi < w <= math.pi + 1e-12
    assert abs(math.remainder(w - angle, 2 * math.pi)) < 1e-9
    near = float(lipm.unwrap_near(angle, ref))
    assert abs(near - ref) <= math.pi + 1e-9 and abs(math.remainder(near - angle, 2 * math.pi)) < 1e-9
    # the tracked frame moves d along the heading and back
    ph = lipm.tracked_frame(p, angle, 0.3)
    np.testing.assert_allclose(ph[:2] - 0.3 * np.array([math.cos(angle), math.sin(angle)]), p, atol=1e-12)


# ---------------------------------------------------------------------------------------
# The estimator under random streams


@pytest.fixture(scope="module")
def est_config():
    return load_scenario("sim-velocity")


event = st.sampled_from(["ok", "ok", "ok", "ok", "dropout", "nan", "inf", "huge", "flip", "stale", "back",
                         "foot_jump"])


@settings(max_examples=40, **SETTINGS)
@given(events=st.lists(st.tuples(event, st.integers(1, 40)), min_size=3, max_size=12),
       speed=st.floats(0.0, 1.0), turn=st.floats(-2.0, 2.0), seed=st.integers(0, 1000))
def test_estimator_outputs_stay_finite_under_random_streams(est_config, events, speed, turn, seed):
    core = EstimatorCore(estimator_params(est_config))
    rng = np.random.default_rng(seed)
    t = 0.0
    for kind, count in events:
        for _ in range(count):
            t += 0.01
            waist = np.array([speed * t, 0.1 * math.sin(3 * t), turn * t]) + 1e-4 * rng.standard_normal(3)
            phase = math.sin(2 * math.pi * t)
            feet = np.array([waist[0] + 0.1 * max(phase, 0), 0.1, waist[0] + 0.1 * max(-phase, 0), -0.1])
            valid, ts = 1.0, t
            if kind == "dropout":
                valid = 0.0
            elif kind == "nan":
                waist[rng.integers(3)] = np.nan
                feet[rng.integers(4)] = np.nan
            elif kind == "inf":
                waist[0] = np.inf
            elif kind == "huge":
                waist[:2] += rng.uniform(-1e6, 1e6, 2)
                feet += rng.uniform(-1e3, 1e3, 4)
            elif kind == "flip":
                waist[2] += math.pi
            elif kind == "stale":
                ts = t - 0.01 * rng.integers(1, 5)  # an old sample again
            elif kind == "back":
                ts = t - 1.0
            elif kind == "foot_jump":
                feet[:2] += 2.0
            core.step(t + 0.001, waist, feet, np.array([valid, ts]))
            for out in (core.predicted_target, core.current_target, core.estimated_state,
                        core.estimated_phase, core.P):
                assert np.isfinite(out).all(), (kind, t)
