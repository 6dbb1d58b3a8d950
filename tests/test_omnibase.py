"""The omnidirectional base: step responses against the analytic solutions of its servo model."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from diagrams.scenario import ScenarioConfig
from systems.omnibase import Omnibase, add_omnibase
from diagrams import params

P0 = np.array([0.6, -0.3, math.radians(20.0)])
U = np.array([0.4, -0.7, 1.3])  # a step command at t = 0


def analytic(kind, tau, t):
    """(pose, velocity) of the servo model after a step U from rest at P0."""
    if kind == "velocity":
        if tau == 0:
            return P0 + U * t, U.copy()
        e = math.exp(-t / tau)
        return P0 + U * (t - tau * (1 - e)), U * (1 - e)
    if tau == 0:
        return P0 + 0.5 * U * t * t, U * t
    e = math.exp(-t / tau)
    return P0 + U * (0.5 * t * t - tau * t + tau * tau * (1 - e)), U * (t - tau * (1 - e))


def step_response(kind, tau, times):
    builder = DiagramBuilder()
    base = builder.AddSystem(Omnibase(kind, tau, P0))
    src = builder.AddSystem(ConstantVectorSource(U))
    builder.Connect(src.get_output_port(), base.get_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    ctx = base.GetMyContextFromRoot(sim.get_context())
    out = []
    for t in times:
        sim.AdvanceTo(t)
        out.append((np.array(base.GetOutputPort("robot_pose").Eval(ctx)),
                    np.array(base.GetOutputPort("robot_velocity").Eval(ctx))))
    return base, out


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
@pytest.mark.parametrize("tau", [0.0, 0.05])
def test_step_response_matches_analytic_servo_model(kind, tau):
    times = [0.0, 0.01, 0.05, 0.2, 1.0]
    base, out = step_response(kind, tau, times)
    assert base.get_name() == "Omnibase"
    for t, (pose, vel) in zip(times, out):
        p_ref, v_ref = analytic(kind, tau, t)
        np.testing.assert_allclose(pose, p_ref, atol=1e-7, err_msg=f"pose at t={t}")
        np.testing.assert_allclose(vel, v_ref, atol=1e-7, err_msg=f"velocity at t={t}")


def test_lag_makes_velocity_trail_the_command():
    _, out = step_response("velocity", 0.05, [0.05])
    _, vel = out[0]
    np.testing.assert_allclose(vel, U * (1 - math.exp(-1)), rtol=1e-6)  # 63 % after one tau


def test_ports_and_state_sizes():
    for kind, tau, n in (("velocity", 0.0, 3), ("velocity", 0.1, 6), ("acceleration", 0.0, 6),
                         ("acceleration", 0.1, 9)):
        base = Omnibase(kind, tau, P0)
        assert base.num_input_ports() == 1 and base.get_input_port().size() == 3
        assert base.GetOutputPort("robot_pose").size() == 3
        assert base.GetOutputPort("robot_velocity").size() == 3
        ctx = base.CreateDefaultContext()
        assert ctx.num_continuous_states() == n
        np.testing.assert_allclose(ctx.get_continuous_state_vector().CopyToVector()[:3], P0)
        # Only the ideal velocity servo passes the command straight to the velocity output.
        assert base.HasDirectFeedthrough(0, base.GetOutputPort("robot_velocity").get_index()) == (
            kind == "velocity" and tau == 0.0)
        assert base.velocity_is_command == (kind == "velocity" and tau == 0.0)
        if base.velocity_is_command:  # the velocity is the command itself
            base.get_input_port().FixValue(ctx, [0.3, -0.2, 0.1])
            np.testing.assert_array_equal(base.GetOutputPort("robot_velocity").Eval(ctx), [0.3, -0.2, 0.1])
        assert not base.HasDirectFeedthrough(0, base.GetOutputPort("robot_pose").get_index())
    with pytest.raises(ValueError):
        Omnibase("jerk", 0.0, P0)
    with pytest.raises(ValueError):
        Omnibase("velocity", -0.1, P0)


@pytest.mark.parametrize("controller_kind,expected", [
    ("velocity", "velocity"), ("velocity_held", "velocity"), ("reactive", "velocity"),
    ("acceleration", "acceleration"), ("acceleration_held", "acceleration")])
def test_add_omnibase_takes_kind_lag_and_pose_in_degrees_from_config(controller_kind, expected):
    config = ScenarioConfig()
    config.controller.kind = controller_kind
    config.robot.initial_pose = [1.0, 2.0, 90.0]
    config.robot.servo_lag_s = 0.03
    builder = DiagramBuilder()
    base = add_omnibase(builder, **params.base_params(config))
    assert base.command_kind == expected and base.servo_lag_s == 0.03
    pose = base.GetOutputPort("robot_pose").Eval(base.CreateDefaultContext())
    np.testing.assert_allclose(pose, [1.0, 2.0, math.pi / 2])


def test_heading_is_not_wrapped():
    builder = DiagramBuilder()
    base = builder.AddSystem(Omnibase("velocity", 0.0, [0.0, 0.0, 3.0]))
    src = builder.AddSystem(ConstantVectorSource([0.0, 0.0, 2.0]))
    builder.Connect(src.get_output_port(), base.get_input_port())
    sim = Simulator(builder.Build())
    sim.AdvanceTo(1.0)
    pose = base.GetOutputPort("robot_pose").Eval(base.GetMyContextFromRoot(sim.get_context()))
    assert pose[2] == pytest.approx(5.0, abs=1e-9)
