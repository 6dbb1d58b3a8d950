"""The base's integration: exact (to rounding) where a fixed-step scheme is used, accurate where not.

The controller's command is discrete state that changes only at its events, and every
simulator step ends at an event (diagrams/scenario.py, SimConfig). So over a control period
[t_k, t_k + dt] the base sees the command logged at t_k until the controller's update at
t_k + offset, then the command logged at t_{k+1}. From the logged pose (and velocity) at t_k
the state at t_{k+1} follows in closed form:

- ideal velocity base (sim-velocity, explicit Euler): pose' = u, a sum of u * h;
- ideal acceleration base (sim-acceleration, RK2): pose'' = u, the quadratic;
- lagged base (servo_lag_s > 0, error-controlled RK3): the matrix exponential of the LTI
  servo model (scipy.linalg.expm), to the integrator's accuracy only.
"""

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from scipy.linalg import expm

from diagrams.follow import build_follow_diagram
from diagrams.scenario import load_scenario
from analysis.runs import simulate
from diagrams.simulate import collect_log, simulator_config

SHORT = ["sim.duration_s=3.0", "sim.control_start_s=0.3", "sim.seed=3"]
# Per control period, ideal bases: a few ulps of the increments (poses ~1 m, steps ~1 cm).
EXACT_ATOL = 1e-12
# Per control period, lagged base under RK3 at accuracy 1e-4 (measured: <= 3.4e-7 m and
# 8.5e-6 m/s on these runs); explicit Euler on the same base misses by more than 1e-5 m.
LAG_POSE_ATOL, LAG_VELOCITY_ATOL = 1e-6, 3e-5


def _run(name, overrides=(), simulator=None):
    """(config, log, applied integration scheme) of a short closed loop; `simulator` forces a
    SimulatorConfig past `simulator_config` (for the negative control)."""
    config = load_scenario(name, [*SHORT, *overrides])
    if simulator is None:
        log, _, stats = simulate(scenario=config)
        return config, log, stats["integration_scheme"]
    diagram, handles = build_follow_diagram(config)
    sim = Simulator(diagram)
    diagram.SetRandomContext(sim.get_mutable_context(), RandomGenerator(config.sim.seed))
    ApplySimulatorConfig(simulator, sim)
    sim.AdvanceTo(config.sim.duration_s)
    return config, collect_log(handles, sim.get_context()), simulator.integration_scheme


def _split(config):
    """The two parts of a control period: before and after the controller's update."""
    h1 = config.controller.offset_s
    return h1, config.controller.dt - h1


def _check_logged_period(log, dt):
    np.testing.assert_allclose(np.diff(log["t"]), dt, atol=1e-12)
    assert np.abs(log["command"]).max() > 0.1, "the controller never moved the base"


def _scheme_overrides(scheme):
    """No override for the scenario file's own scheme, else error-controlled RK3."""
    return [] if scheme == "file" else ["sim.simulator.integration_scheme=runge_kutta3",
                                        "sim.simulator.use_error_control=true"]


@pytest.mark.parametrize("scheme", ["file", "runge_kutta3"])
def test_ideal_velocity_base_pose_is_the_exact_sum_of_the_commands(scheme):
    """sim-velocity's explicit Euler, and the former error-controlled RK3, both integrate
    pose' = u exactly: the pose is the sum of u * h over the logged piecewise-constant
    commands, per period and over the whole run."""
    extra = _scheme_overrides(scheme)
    config, log, applied = _run("sim-velocity", extra)
    assert applied == ("explicit_euler" if scheme == "file" else "runge_kutta3")
    _check_logged_period(log, config.controller.dt)
    h1, h2 = _split(config)
    pose, u = log["robot_pose"], log["command"]
    increments = u[:-1] * h1 + u[1:] * h2
    np.testing.assert_allclose(np.diff(pose, axis=0), increments, rtol=0, atol=EXACT_ATOL)
    exact = pose[0] + np.vstack([np.zeros(3), np.cumsum(increments, axis=0)])
    np.testing.assert_allclose(pose, exact, rtol=0, atol=50 * EXACT_ATOL)
    # The ideal servo's velocity output is the command itself.
    np.testing.assert_array_equal(log["robot_velocity"], u)


@pytest.mark.parametrize("scheme", ["file", "runge_kutta3"])
def test_ideal_acceleration_base_follows_the_exact_quadratic(scheme):
    """sim-acceleration's RK2 (Heun), and error-controlled RK3, integrate pose'' = u exactly:
    v += u h, pose += v h + u h^2 / 2 over each constant piece of the command."""
    extra = _scheme_overrides(scheme)
    config, log, applied = _run("sim-acceleration", extra)
    assert applied == ("runge_kutta2" if scheme == "file" else "runge_kutta3")
    _check_logged_period(log, config.controller.dt)
    h1, h2 = _split(config)
    p, v, u = log["robot_pose"], log["robot_velocity"], log["command"]
    p1 = p[:-1] + v[:-1] * h1 + 0.5 * u[:-1] * h1**2
    v1 = v[:-1] + u[:-1] * h1
    p2 = p1 + v1 * h2 + 0.5 * u[1:] * h2**2
    v2 = v1 + u[1:] * h2
    np.testing.assert_allclose(v[1:], v2, rtol=0, atol=EXACT_ATOL)
    np.testing.assert_allclose(p[1:], p2, rtol=0, atol=EXACT_ATOL)


def test_explicit_euler_chosen_for_sim_velocity_is_replaced_where_it_would_not_be_exact():
    """The file's fixed-step choice holds only for the base it was made for."""
    assert simulator_config(load_scenario("sim-velocity")).integration_scheme == "explicit_euler"
    assert simulator_config(load_scenario("sim-acceleration")).integration_scheme == "runge_kutta2"
    accel = simulator_config(load_scenario("sim-velocity", ["controller.kind=acceleration"]))
    assert (accel.integration_scheme, accel.use_error_control) == ("runge_kutta2", False)
    for name, extra in (("sim-velocity", ["robot.servo_lag_s=0.04"]),
                        ("sim-acceleration", ["robot.servo_lag_s=0.04"]),
                        ("experiment-velocity", []), ("experiment-acceleration", [])):
        lagged = simulator_config(load_scenario(name, extra))
        assert (lagged.integration_scheme, lagged.use_error_control) == ("runge_kutta3", True), name


def _lagged_errors(config, log):
    """Per-period errors (pose, velocity) of the logged lagged base against the matrix
    exponential of its servo model from the logged state at the period's start."""
    tau, acceleration = config.robot.servo_lag_s, config.controller.kind.startswith("acceleration")
    h1, h2 = _split(config)
    p, v, u = log["robot_pose"], log["robot_velocity"], log["command"]
    if acceleration:  # per axis (p, v, v_ref, u): v_ref' = u, v' = (v_ref - v) / tau
        A = np.array([[0, 1, 0, 0], [0, -1 / tau, 1 / tau, 0], [0, 0, 0, 1], [0, 0, 0, 0.0]])
        v_ref = np.vstack([np.zeros(3), np.cumsum(u[:-1] * h1 + u[1:] * h2, axis=0)])  # exact
        x = np.stack([p[:-1], v[:-1], v_ref[:-1], u[:-1]], axis=-1)
    else:  # per axis (p, v, u): v' = (u - v) / tau
        A = np.array([[0, 1, 0], [0, -1 / tau, 1 / tau], [0, 0, 0.0]])
        x = np.stack([p[:-1], v[:-1], u[:-1]], axis=-1)
    x = x @ expm(A * h1).T
    x[..., -1] = u[1:]
    x = x @ expm(A * h2).T
    return np.abs(x[..., 0] - p[1:]).max(), np.abs(x[..., 1] - v[1:]).max()


@pytest.mark.parametrize("name,extra", [("sim-velocity", ["robot.servo_lag_s=0.04"]),
                                        ("sim-acceleration", ["robot.servo_lag_s=0.04"])])
def test_lagged_base_matches_the_matrix_exponential_to_the_integrators_accuracy(name, extra):
    config, log, applied = _run(name, extra)
    assert applied == "runge_kutta3"
    _check_logged_period(log, config.controller.dt)
    pose_error, velocity_error = _lagged_errors(config, log)
    assert pose_error < LAG_POSE_ATOL and velocity_error < LAG_VELOCITY_ATOL, (pose_error, velocity_error)


def test_explicit_euler_on_a_lagged_base_is_not_exact():
    """Negative control: the check above does see a scheme that is not exact for the lag."""
    euler = SimulatorConfig(integration_scheme="explicit_euler", max_step_size=0.01, use_error_control=False)
    config, log, _ = _run("sim-velocity", ["robot.servo_lag_s=0.04"], simulator=euler)
    pose_error, _ = _lagged_errors(config, log)
    assert pose_error > 10 * LAG_POSE_ATOL


def test_euler_and_rk3_runs_differ_first_by_rounding_only():
    """The closed loop amplifies bit-level differences (the QP solver's iterations), so runs
    under the two exact schemes drift apart; where they first differ it is by rounding."""
    _, euler, _ = _run("sim-velocity")
    _, rk3, _ = _run("sim-velocity", ["sim.simulator.integration_scheme=runge_kutta3",
                                      "sim.simulator.use_error_control=true"])
    for name in ("leader_waist_pose", "measured_waist_pose", "measured_feet"):
        np.testing.assert_array_equal(euler[name], rk3[name])
    diff = np.abs(euler["robot_pose"] - rk3["robot_pose"]).max(axis=1)
    first = np.flatnonzero(diff)
    assert first.size == 0 or diff[first[0]] < 1e-15, diff[first[:3]]
