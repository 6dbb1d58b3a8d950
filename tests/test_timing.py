"""Timing of the follow diagram: periods, offsets and the sensor-to-command latency.

The blocks run on their own periodic events (sensor.period_s at sensor.offset_s; estimator
and controller at controller.dt with their offsets). These tests count the events that
actually fire in a simulation and measure the latency from a sensor sample to the command
that responds to it.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem

from diagrams.follow import build_follow_diagram
from diagrams.scenario import load_scenario
from systems.estimator import add_estimator
from systems.mocap_sensor import add_sensor
from systems.mpc import add_controller
from systems.omnibase import add_omnibase
from diagrams import params


def _update_times(simulator, diagram, blocks, duration):
    """Times at which each block's discrete state changed, observed with a monitor.

    The simulator stops at every event time; a change seen at the end of a step happened at
    that step's start (Drake applies the updates due at t when the step from t begins).
    """
    times = {name: [] for name in blocks}
    last = {}
    previous_time = [0.0]

    def monitor(root_context):
        now = root_context.get_time()
        for name, block in blocks.items():
            xd = block.GetMyContextFromRoot(root_context).get_discrete_state()
            value = np.concatenate([xd.get_vector(i).value() for i in range(xd.num_groups())])
            if name in last and not np.array_equal(value, last[name], equal_nan=True):
                times[name].append(previous_time[0])
            last[name] = value
        previous_time[0] = now
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.AdvanceTo(duration)
    return {name: np.array(t) for name, t in times.items()}


@pytest.mark.parametrize(
    "overrides",
    [[], ["sensor.offset_s=0.003", "estimator.offset_s=0.005", "controller.offset_s=0.007"]],
)
def test_every_periodic_block_fires_at_its_own_period_and_offset(overrides):
    config = load_scenario("sim-velocity", ["sim.control_start_s=0.0", *overrides])
    diagram, h = build_follow_diagram(config, log=False)
    simulator = Simulator(diagram)
    duration = 0.6
    fired = _update_times(simulator, diagram, {"sensor": h.sensor, "estimator": h.estimator,
                                               "controller": h.controller}, duration)
    expect = {
        "sensor": (config.sensor.period_s, config.sensor.offset_s),
        "estimator": (config.controller.dt, config.estimator.offset_s),
        "controller": (config.controller.dt, config.controller.offset_s),
    }
    for name, (period, offset) in expect.items():
        times = fired[name]
        # Every tick from the offset on, until the last one the simulation completed.
        ticks = np.arange(offset, duration - period, period)
        assert times.size >= ticks.size - 1, name
        np.testing.assert_allclose(np.diff(times), period, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(np.mod(times - offset + 1e-9, period), 1e-9, atol=1e-8, err_msg=name)


class _StepLeader(LeafSystem):
    """A leader standing still whose waist jumps forward by `jump_m` at `t_jump_s`."""

    def __init__(self, t_jump_s, jump_m):
        super().__init__()
        self._t, self._jump = t_jump_s, jump_m
        self.DeclareVectorOutputPort("waist_pose", 3, self._calc_waist)
        self.DeclareVectorOutputPort("left_foot", 3, lambda c, o: o.SetFromVector([0.0, 0.1, 0.0]))
        self.DeclareVectorOutputPort("right_foot", 3, lambda c, o: o.SetFromVector([0.0, -0.1, 0.0]))

    def _calc_waist(self, context, output):
        x = self._jump if context.get_time() >= self._t else 0.0
        output.SetFromVector([x, 0.0, 0.0])


@pytest.mark.parametrize("controller_offset_s", [0.002, 0.006])
def test_sensor_to_command_latency_equals_the_scenario_offsets(controller_offset_s):
    config = load_scenario(
        "sim-velocity",
        [
            "sim.control_start_s=0.0",
            "sensor.noise.waist_position_std_m=0.0",
            "sensor.noise.waist_heading_std_deg=0.0",
            "sensor.noise.foot_position_std_m=0.0",
            f"controller.offset_s={controller_offset_s}",
            f"robot.initial_pose=[{config_d()}, 0.0, 0.0]",
        ],
    )
    t_jump = 0.5035  # between two sensor samples
    builder = DiagramBuilder()
    leader = builder.AddSystem(_StepLeader(t_jump, 0.005))
    sensor = add_sensor(builder, **params.sensor_params(config))
    estimator = add_estimator(builder, params.estimator_params(config))
    controller = add_controller(builder, params.controller_params(config))
    base = add_omnibase(builder, **params.base_params(config))
    for port in ("waist_pose", "left_foot", "right_foot"):
        builder.Connect(leader.GetOutputPort(port), sensor.GetInputPort(port))
    builder.Connect(base.GetOutputPort("robot_pose"), sensor.GetInputPort("robot_pose"))
    for port in ("measured_waist_pose", "measured_feet", "measurement_status"):
        builder.Connect(sensor.GetOutputPort(port), estimator.GetInputPort(port))
    for port in ("predicted_target", "current_target"):
        builder.Connect(estimator.GetOutputPort(port), controller.GetInputPort(port))
    for port in ("robot_pose", "robot_velocity"):
        builder.Connect(base.GetOutputPort(port), controller.GetInputPort(port))
    builder.Connect(controller.GetOutputPort("command"), base.GetInputPort("command"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    commands = []

    def monitor(root_context):
        u = controller.GetOutputPort("command").Eval(controller.GetMyContextFromRoot(root_context))
        commands.append((root_context.get_time(), float(u[0])))
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.AdvanceTo(0.6)
    times = np.array([t for t, _ in commands])
    ux = np.array([u for _, u in commands])
    assert np.all(np.abs(ux[times < t_jump]) < 1e-6), "the robot on target must stand still"
    # The command seen at the end of the step from t_u was computed by the update at t_u.
    moved = np.nonzero(np.abs(ux) > 1e-4)[0]
    assert moved.size, "the command never responded to the jump"
    t_command = times[moved[0] - 1]
    first_sample = np.ceil((t_jump - config.sensor.offset_s) / config.sensor.period_s) * config.sensor.period_s
    first_sample += config.sensor.offset_s
    assert t_command - first_sample == pytest.approx(controller_offset_s - config.sensor.offset_s, abs=1e-9)


def config_d():
    """The tracked frame of a leader at the origin facing +x sits at (d, 0)."""
    return load_scenario("sim-velocity").controller.d
