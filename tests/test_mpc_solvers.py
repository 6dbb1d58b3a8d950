"""The two OSQP paths of FollowerMpc: Drake's OsqpSolver per step ("osqp") and the
persistent, warm-started workspace ("osqp_persistent") agree on every step of short closed
loops, and the persistent path's commands satisfy every bound.

Stated tolerance, per axis, relative to the bound of the command's own level (v_max at the
velocity level, a_max at the acceleration level):
  - velocity level: |u_persistent - u_osqp| <= 1e-5 v_max on every step (1.5e-5 m/s;
    measured <= 7e-7 v_max over seeds 0-3);
  - acceleration level: <= 5e-3 a_max on every step and <= 1e-3 a_max on 99% of them
    (measured max 1.4e-3, p99 4.4e-4 over seeds 0-3). Both paths stop at OSQP's eps 1e-6 (or
    polish to the exact active-set solution) on a program whose Hessian condition number is
    ~7e5; where the polish fails, either path's first command is that far from Clarabel's
    too (BENCHMARKS.md, OSQP settings table), so this is OSQP's accuracy, not a bug of
    one path.
"""

import copy
import dataclasses
import math

import numpy as np
import pytest

from analysis.bench import record_inputs, scenario_for
from analysis.metrics import bound_checks, count_bound_violations
from diagrams import params
from diagrams.scenario import ScenarioConfig
from analysis.runs import simulate
from systems.mpc import BOUND_BACKOFF, FollowerMpc
from systems.command_bounds import KinematicBounds
from systems.mpc_qp import AffineUpdate, MpcQp, unwrap_headings
from systems.qp_backends import UnconstrainedCheck

AGREE_RTOL = {"velocity": (1e-5, 1e-5), "acceleration": (5e-3, 1e-3)}  # (every step, 99%)
BOUND_TOL = 1e-9      # the applied command on u_k's own bounds (it is clipped onto them)
SOLUTION_TOL = 1e-5   # the whole horizon's solution on every row (OSQP's eps, unclipped)


@pytest.fixture(scope="module", params=["velocity", "acceleration"])
def recorded(request):
    """(kind, config, inputs of every active step of a 3 s closed loop, persistent path)."""
    config = scenario_for(request.param, 10, "osqp_persistent", 3.0)
    return request.param, config, record_inputs(config)


def _with_solver(config, solver):
    return dataclasses.replace(params.controller_params(config), solver=solver)


def test_the_two_osqp_paths_agree_on_every_step(recorded):
    kind, config, inputs = recorded
    assert len(inputs) >= 190
    persistent = FollowerMpc(_with_solver(config, "osqp_persistent"))
    drake = FollowerMpc(_with_solver(config, "osqp"))
    assert persistent.solver_name == "osqp_persistent"
    assert drake.solver_name == "OSQP"
    b = persistent.qp.bounds
    bound = b.v_max if kind == "velocity" else b.a_max
    every, most = AGREE_RTOL[kind]
    solved_by_osqp = 0
    rel = []
    for step in inputs:
        u_p, status_p, it_p, violated_p = persistent.step(*step)
        u_d, status_d, it_d, violated_d = drake.step(*step)
        assert status_p == 0 and status_d == 0
        assert not violated_p and not violated_d
        rel.append(np.max(np.abs(u_p - u_d) / bound))
        assert rel[-1] <= every, (u_p, u_d)
        solved_by_osqp += it_p > 0
    assert np.percentile(rel, 99) <= most
    assert solved_by_osqp > len(inputs) // 2, "the runs should exercise the solver, not only the free check"


def test_persistent_commands_satisfy_every_bound(recorded):
    kind, config, inputs = recorded
    mpc = FollowerMpc(params.controller_params(config))
    qp = mpc.qp
    for target, pose, velocity, u1, u2 in inputs:
        u, status, _, _ = mpc.step(target, pose, velocity, u1, u2)
        assert status == 0
        # u_k on each bound type, from the bounds written out per type (mpc_qp).
        for _, lo, up in qp.first_command_limits(velocity, u1, u2):
            assert np.all(u >= lo - BOUND_TOL) and np.all(u <= up + BOUND_TOL)
        # The whole horizon solution on every row (no clipping there).
        ubar, ok, _ = mpc.solve_qp(unwrap_headings(target, pose[2]), pose, velocity, u1, u2)
        assert ok
        assert qp.violation(ubar, velocity, u1, u2) <= SOLUTION_TOL


# Each backend's first command against the reference solution (`analysis.qp_reference`:
# Clarabel set for accuracy), per axis relative to the level's own bound: (every step, 99% of
# steps). Measured on these runs (seed 0), max / p99: velocity persistent OSQP 1.1e-9 /
# 6.4e-12, Drake's OSQP 8.5e-7 / 2.1e-7, the controller's Clarabel (1e-9) 2.5e-6 / 4.0e-7;
# acceleration persistent OSQP 1.0e-3 / 2.0e-5, Drake's OSQP 1.7e-3 / 7.7e-4, Clarabel
# 4.6e-6 / 1.3e-6.
AGAINST_CLARABEL = {("velocity", "osqp"): (1e-5, 1e-5), ("acceleration", "osqp"): (5e-3, 1e-3),
                    ("velocity", "clarabel"): (1e-5, 1e-5), ("acceleration", "clarabel"): (1e-4, 1e-5)}


def test_every_backend_agrees_with_clarabel_on_recorded_steps(recorded):
    """Through the backend interface (`solve(h, lo, up)` on one FollowerMpc's program): each
    named chain, and the persistent workspace alone (no unconstrained check, no retry)."""
    from analysis.qp_reference import ReferenceQp
    from systems.qp_backends import PersistentOsqpBackend, backend_for

    kind, config, inputs = recorded
    p = params.controller_params(config)
    loader = FollowerMpc(p)
    reference = ReferenceQp.from_program(loader.program)
    backends = {name: backend_for(name, FollowerMpc(p).program, p.N)
                for name in ("osqp_persistent", "osqp", "clarabel")}
    backends["persistent workspace alone"] = PersistentOsqpBackend.from_program(FollowerMpc(p).program, p.N)
    bound = p.bounds.v_max if kind == "velocity" else p.bounds.a_max
    rel = {name: [] for name in backends}
    solver_calls = 0
    for step in inputs:
        h, lo, up = loader.qp_vectors(*step)
        ref = reference.solve(h, lo, up)
        assert ref.solved
        for name, backend in backends.items():
            result = backend.solve(h, lo, up)
            assert result.solved and result.solve_ms > 0.0, name
            rel[name].append(np.max(np.abs(result.x[:3] - ref.x[:3]) / bound))
            solver_calls += name == "osqp_persistent" and result.iterations > 0
    assert solver_calls > len(inputs) // 2, "the steps should exercise the solver, not only the free check"
    for name, values in rel.items():
        every, most = AGAINST_CLARABEL[(kind, "clarabel" if name == "clarabel" else "osqp")]
        assert np.max(values) <= every and np.percentile(values, 99) <= most, (name, np.max(values))


@pytest.mark.parametrize("solver", ["osqp_persistent", "daqp"])
@pytest.mark.parametrize("name", ["sim-velocity", "sim-acceleration"])
def test_persistent_closed_loop_breaks_no_bound(name, solver):
    config = _load(name, f"controller.solver={solver}", "sim.duration_s=3.0")
    log, metrics, _ = simulate(scenario=config)
    assert metrics["mpc_failures"] == 0
    assert metrics["bound_violations"] == 0
    active = log["solver_status"][:, 3] > 0.5
    first = int(np.argmax(active))
    assert count_bound_violations(bound_checks(config, log["command"][max(0, first - 2):])) == 0
    # solver_status[1] is the whole update's wall time: positive on every active step.
    assert np.all(log["solver_status"][active, 1] > 0.0)


@pytest.mark.parametrize("solver", ["osqp_persistent", "osqp", "clarabel"])
@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_commands_riding_into_the_velocity_bound_keep_every_bound_exactly(solver, kind):
    """A far target: full acceleration into v_max, braked at the jerk bound to meet it exactly,
    where a solution rounded a few 1e-9 too far would make the next period's rate bounds
    demand more than v_max. The program's bounds are backed off by BOUND_BACKOFF, so every
    command keeps the true bounds to rounding (1e-12), not merely to the solver's eps."""
    config = ScenarioConfig()
    config.controller.kind = kind
    config.controller.solver = solver
    mpc = FollowerMpc(params.controller_params(config))
    qp = mpc.qp
    b = qp.bounds
    dt = config.controller.dt
    pose, velocity, u1, u2 = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    target = np.tile([3.0, -3.0, 3.0], config.controller.N)
    commands = []
    for _ in range(120):
        u, status, _, violated = mpc.step(target, pose, velocity, u1, u2)
        assert status == 0 and not violated
        for _, lo, up in qp.first_command_limits(velocity, u1, u2):
            assert np.all(u >= lo - 1e-12) and np.all(u <= up + 1e-12)
        if kind == "velocity":
            pose = pose + u * dt
        else:
            pose = pose + velocity * dt + 0.5 * u * dt * dt
            velocity = velocity + u * dt
            assert np.all(np.abs(velocity) <= b.v_max + 1e-12)
        u2, u1 = u1, u
        commands.append(u)
    commands = np.array(commands)
    # It did ride the bound: the x command reached v_max (velocity) / the velocity did.
    reached = commands[:, 0] if kind == "velocity" else np.cumsum(commands[:, 0]) * dt
    assert reached.max() > b.v_max[0] * (1.0 - 10 * BOUND_BACKOFF)


def test_the_benchmarks_leaf_update_replays_what_step_computes(recorded):
    """`pbdr bench`'s "FollowerMpc update" row runs the LeafSystem's own update on a context
    with the recorded inputs and history (the velocity reference included): same commands
    as `step` on those inputs, so its accuracy column measures the solver, not the replay."""
    from analysis.bench import method_leaf_update

    kind, config, inputs = recorded
    prepare, run, result = method_leaf_update(config, "osqp_persistent")
    mpc = FollowerMpc(params.controller_params(config))
    for step in inputs:
        prepare(step)
        u_leaf = result(run(step))[0]
        np.testing.assert_allclose(u_leaf, mpc.step(*step)[0], rtol=0, atol=1e-12)


def _load(name, *overrides):
    from diagrams.scenario import load_scenario

    return load_scenario(name, list(overrides))


# ---------------------------------------------------------------------------------------
# The fast update's pieces against the direct formulas.

BOUNDS = KinematicBounds(np.array([1.5, 1.5, math.pi]), np.array([3.0, 3.0, 2 * math.pi]),
                         np.array([105.0, 105.0, math.radians(25200.0)]), True)


@pytest.mark.parametrize("command_kind", ["velocity", "acceleration"])
@pytest.mark.parametrize("use_jerk,accel_cost", [(True, 0.0), (False, 0.0), (True, 0.02)])
def test_affine_maps_equal_cost_and_bounds(command_kind, use_jerk, accel_cost):
    bounds = copy.copy(BOUNDS)
    bounds.use_jerk = use_jerk
    qp = MpcQp(command_kind, 7, 0.01, bounds, accel_cost=accel_cost)
    maps = AffineUpdate.of(qp)
    rng = np.random.default_rng(0)
    for _ in range(10):
        target, s = rng.normal(size=21), rng.normal(size=12)
        _, h, _ = qp.cost(target, s[0:3], s[3:6], s[6:9])
        lo, up = qp.constraint_bounds(s[3:6], s[6:9], s[9:12])
        np.testing.assert_allclose(maps.H_target @ target + maps.H_state @ s, h, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(maps.lower0 + maps.B_state @ s, lo, rtol=0, atol=1e-14)
        np.testing.assert_allclose(maps.upper0 + maps.B_state @ s, up, rtol=0, atol=1e-14)


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_update_vectors_and_first_command_interval_match_mpc_qp(kind):
    config = ScenarioConfig()
    config.controller.profile = "paper"  # the row layout below is the paper's (no braking rows)
    config.controller.kind = kind
    config.controller.solver = "osqp_persistent"
    mpc = FollowerMpc(params.controller_params(config))
    qp = mpc.qp
    rng = np.random.default_rng(1)
    for _ in range(10):
        pose = rng.normal(size=3) * [1, 1, 10]
        target = rng.normal(size=30) * 3  # headings far from continuous: unwrapping matters
        velocity, u1, u2 = rng.normal(size=(3, 3))
        h_mpc, lo_mpc, up_mpc = mpc.qp_vectors(target, pose, velocity, u1, u2)
        _, h, _ = qp.cost(unwrap_headings(target, pose[2]), pose, velocity, u1)
        lo, up = qp.constraint_bounds(velocity, u1, u2)
        np.testing.assert_allclose(h_mpc, mpc.cost_scale * h, rtol=1e-9, atol=1e-9 * np.max(np.abs(h_mpc)))
        # The program's bounds: the true ones shrunk by (i + 1) BOUND_BACKOFF of each row's
        # bound on the rows of horizon period i (blocks of 3N rows, 3 per period).
        half = np.where(np.isfinite(up - lo), 0.5 * (up - lo), 0.0)
        period = np.arange(len(lo)) % 30 // 3
        np.testing.assert_allclose(lo_mpc, lo + BOUND_BACKOFF * (period + 1) * half, atol=1e-14)
        np.testing.assert_allclose(up_mpc, up - BOUND_BACKOFF * (period + 1) * half, atol=1e-14)
        assert (lo_mpc > lo).all() and (up_mpc < up).all()
        # The command is clipped onto the true interval of u_k.
        lo0, up0 = qp.first_command_interval(velocity, u1, u2)
        np.testing.assert_allclose(mpc.loaded_first_interval(), (lo0, up0), atol=1e-12)


def _unconstrained_step(solver):
    """(mpc, target, pose, u1, u2): the MPC with `solver` and a step whose unconstrained
    optimum breaks no row (the robot on a target drifting at 2 cm/s, its commands that drift)."""
    config = ScenarioConfig()
    config.controller.solver = solver
    mpc = FollowerMpc(params.controller_params(config))
    pose = np.array([0.2, -0.1, 0.3])
    target = np.tile(pose, 10) + np.kron(np.arange(1, 11), [2e-4, -1e-4, 1e-4])
    u1 = u2 = np.array([0.02, -0.01, 0.01])
    return mpc, target, pose, u1, u2


@pytest.mark.parametrize("solver", ["osqp", "osqp_persistent"])
def test_unconstrained_steps_are_exact_and_print_nothing(solver, capfd):
    """A step whose unconstrained optimum is feasible needs no solver; nothing reaches stdout
    (OSQP's polish prints "Polishing not needed ..." unconditionally when no row is active)."""
    mpc, target, pose, u1, u2 = _unconstrained_step(solver)
    ubar, ok, iterations = mpc.solve_qp(target, pose, u1, u1, u2)
    assert ok and iterations == 0
    H, h, _ = mpc.qp.cost(target, pose, u1, u1)
    np.testing.assert_allclose(ubar, np.linalg.solve(H, -h), rtol=1e-8, atol=1e-12)
    for _ in range(20):
        mpc.step(target, pose, u1, u1, u2)
    out, _ = capfd.readouterr()
    assert "Polishing" not in out and out == ""


def test_daqp_answers_an_unconstrained_step_exactly_without_the_screen():
    """DAQP's chain has no `UnconstrainedCheck` (`backend_for`): on a step whose unconstrained
    optimum breaks no row, DAQP itself returns -H^-1 h (to rounding) after one scan."""
    pytest.importorskip("daqp")
    mpc, target, pose, u1, u2 = _unconstrained_step("daqp")
    assert not isinstance(mpc.backend, UnconstrainedCheck)
    ubar, ok, iterations = mpc.solve_qp(target, pose, u1, u1, u2)
    assert ok and iterations == 1
    H, h, _ = mpc.qp.cost(target, pose, u1, u1)
    np.testing.assert_allclose(ubar, np.linalg.solve(H, -h), rtol=1e-10, atol=1e-13)


def test_daqp_equals_the_reference_on_every_recorded_step(recorded):
    """DAQP (active set: exact on its active set) against the reference solution
    (`analysis.qp_reference`): the first command equal to 1e-8 in command units on every step
    (measured on seed 0: 6.8e-12 velocity, 2.5e-10 acceleration), and the whole horizon on
    every row to 1e-8."""
    from analysis.qp_reference import ReferenceQp
    from systems.qp_backends import DaqpBackend, ProgramVectors

    kind, config, inputs = recorded
    p = params.controller_params(config)
    loader = FollowerMpc(p)
    reference = ReferenceQp.from_program(loader.program)
    daqp = DaqpBackend.from_program(FollowerMpc(p).program)
    A = ProgramVectors(loader.program).A
    iterations = []
    for step in inputs:
        h, lo, up = loader.qp_vectors(*step)
        ref, got = reference.solve(h, lo, up), daqp.solve(h, lo, up)
        assert ref.solved and got.solved
        assert np.max(np.abs(got.x[:3] - ref.x[:3])) <= 1e-8
        iterations.append(got.iterations)
        rows = A @ got.x
        assert np.all(rows >= lo - 1e-8) and np.all(rows <= up + 1e-8)
    assert np.median(iterations) > 0, "the steps should exercise the active set"


def test_daqp_reports_an_infeasible_qp_as_failed_and_recovers_from_cold():
    from systems.qp_backends import DaqpBackend

    config = scenario_for("velocity", 10, "daqp", 3.0)
    p = params.controller_params(config)
    mpc = FollowerMpc(p)
    assert mpc.solver_name == "daqp"
    backend = DaqpBackend.from_program(FollowerMpc(p).program)
    inputs = record_inputs(config)
    h, lo, up = mpc.qp_vectors(*inputs[50])
    bad_lo, bad_up = lo.copy(), up.copy()
    bad_lo[0], bad_up[0] = 1.0, -1.0  # an empty row: infeasible
    assert not backend.solve(h, bad_lo, bad_up).solved
    assert backend.solve(h, lo, up).solved
