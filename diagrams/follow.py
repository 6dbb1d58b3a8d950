"""The follow diagram: the simulated world (leader, sensor, base) around the follower diagram.

The world's sensor is the mocap (measured poses) or, for sensor.kind lrf_scan, the laser
scanners (scans, their pose and time stamp), whose perception is inside the follower: the
sensor's outputs go to the follower inputs of the same names (`diagrams.follower.follower_inputs`).

No math here: the blocks come from `systems/`, each added by its own `add_*` helper, and
every signal is logged at the control period: all of them through one Multiplexer into one
VectorLogSink (one publish event per period instead of one per signal; `log_slices` says
which rows of the sink are which signal). The leader's signals are logged from its `sample`
port (all its outputs concatenated, `systems.leader.PORT_SLICES`): one output callback per
period instead of one per signal.

With the hold (`hold.enabled`): a `systems.hold.Hold` joins the leader's waist and
the base; the synthetic leader is then a `systems.reactive_leader.ReactiveLeader` driven by
the hold's wrench (a recorded leader stays kinematic: it cannot react), and the robot's
`systems.ft_sensor.FtSensor` measures the hold's wrench on it. HOLD_SIGNALS are logged too.
"""

import dataclasses
from typing import Dict, Optional

from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import VectorLogSink

from diagrams import params
from diagrams.scenario import ScenarioConfig
from diagrams.follower import BASE_STATE, FORCE_INPUT, add_follower, follower_inputs
from diagrams.logging import log_ports
from systems.ft_sensor import add_ft_sensor
from systems.hold import add_hold
from systems.leader import PORT_SLICES, add_leader
from systems.mocap_sensor import add_sensor
from systems.omnibase import add_omnibase
from systems.reactive_leader import add_reactive_leader

# Signals logged by every follow diagram: log name -> (block handle, output port name).
LOGGED_SIGNALS = {
    "leader_waist_pose": ("leader", "waist_pose"),
    "leader_waist_velocity": ("leader", "waist_velocity"),
    "leader_tracked_frame": ("leader", "tracked_frame"),
    "leader_tracked_frame_velocity": ("leader", "tracked_frame_velocity"),
    "leader_phase": ("leader", "phase"),
    "leader_left_foot": ("leader", "left_foot"),
    "leader_right_foot": ("leader", "right_foot"),
    "leader_com": ("leader", "com"),
    "leader_cop": ("leader", "cop"),
    "measured_waist_pose": ("sensor", "measured_waist_pose"),
    "measured_feet": ("sensor", "measured_feet"),
    "measurement_status": ("sensor", "measurement_status"),
    "predicted_target": ("estimator", "predicted_target"),
    "current_target": ("estimator", "current_target"),
    "estimated_state": ("estimator", "estimated_state"),
    "estimated_phase": ("estimator", "estimated_phase"),
    "command": ("controller", "command"),
    "solver_status": ("controller", "solver_status"),
    "robot_pose": ("base", "robot_pose"),
    "robot_velocity": ("base", "robot_velocity"),
}

# Logged with the hold (hold.enabled): the true wrench on the robot at its hand (W), the
# hold's stretch, the force sensor's reading, and (reactive leader) where his plan has him.
HOLD_SIGNALS = {
    "hold_wrench_on_robot": ("hold", "wrench_on_robot"),
    "hold_stretch": ("hold", "stretch"),
    "measured_wrench": ("ft_sensor", "measured_wrench"),
}
REACTIVE_LEADER_SIGNALS = {"leader_plan_waist_pose": ("leader_plan", "plan_waist_pose")}


@dataclasses.dataclass
class FollowHandles:
    """What `build_follow_diagram` made: the blocks and, per logged signal, its logger (the
    one VectorLogSink of the concatenated signals, shared) and its rows in that logger."""

    leader: LeafSystem
    sensor: LeafSystem  # MocapSensor, or for lrf_scan the LrfScanner
    estimator: LeafSystem
    controller: LeafSystem
    base: LeafSystem
    loggers: Dict[str, VectorLogSink]
    log_slices: Dict[str, slice] = dataclasses.field(default_factory=dict)
    perception: Optional[LeafSystem] = None  # lrf_scan: the follower's ScanPerception
    hold: Optional[LeafSystem] = None  # hold.enabled: the Hold
    ft_sensor: Optional[LeafSystem] = None  # hold.enabled: the robot's FtSensor


def build_follow_diagram(config: ScenarioConfig, log: bool = True):
    """Builds the closed loop of the scenario.

    Args:
        config: the resolved scenario.
        log: log every LOGGED_SIGNALS port at the control period (one VectorLogSink of their
            concatenation, see FollowHandles).

    Returns:
        (diagram, handles): the Diagram named "FollowDiagram" and a FollowHandles.
    """
    builder = DiagramBuilder()
    leader_params = params.leader_params(config)
    reactive = params.reactive_leader(config)
    leader = (add_reactive_leader if reactive else add_leader)(builder, **leader_params)
    sensor = add_sensor(builder, **params.sensor_params(config))
    follower, inside = add_follower(builder, config)
    base = add_omnibase(builder, **params.base_params(config, leader_params["motion"]))

    connect = builder.Connect
    if sensor.HasInputPort("leader_sample"):  # mocap: the logged `sample` port, one read for both
        connect(leader.GetOutputPort("sample"), sensor.GetInputPort("leader_sample"))
    else:
        for name in ("waist_pose", "left_foot", "right_foot"):
            connect(leader.GetOutputPort(name), sensor.GetInputPort(name))
    if sensor.HasInputPort("robot_pose"):
        connect(base.GetOutputPort("robot_pose"), sensor.GetInputPort("robot_pose"))
    force_inputs = [name for name in follower_inputs(config.sensor.kind, config.controller.force)
                    if name in FORCE_INPUT]
    for name in follower_inputs(config.sensor.kind):
        connect((base if name in BASE_STATE else sensor).GetOutputPort(name), follower.GetInputPort(name))
    connect(follower.GetOutputPort("command"), base.GetInputPort("command"))
    hold = ft_sensor = None
    if config.hold.enabled:
        hold = add_hold(builder, params.hold_params(config))
        for port, (block, name) in {"leader_pose": (leader, "waist_pose"), "leader_velocity": (leader, "waist_velocity"),
                                    "robot_pose": (base, "robot_pose"),
                                    "robot_velocity": (base, "robot_velocity")}.items():
            connect(block.GetOutputPort(name), hold.GetInputPort(port))
        if reactive:
            connect(hold.GetOutputPort("leader_wrench_about_waist"), leader.GetInputPort("hold_wrench"))
        ft_sensor = add_ft_sensor(builder, config.hold.sensor)
        connect(hold.GetOutputPort("wrench_on_robot"), ft_sensor.GetInputPort("wrench"))
        for name in force_inputs:
            connect(ft_sensor.GetOutputPort("measured_wrench"), follower.GetInputPort(name))

    blocks = dict(leader=leader, sensor=sensor, estimator=inside.estimator, controller=inside.controller, base=base)
    # what the logger reads: the follower's exported outputs, the world's blocks' own (the
    # measured poses: the mocap's, or the follower's perception's)
    sources = dict(blocks, estimator=follower, controller=follower)
    if inside.perception is not None:
        sources["sensor"] = follower
    loggers = {}
    signals = dict(LOGGED_SIGNALS)
    if sensor.HasOutputPort("scan"):  # sensor.kind lrf_scan: the raw ranges too
        signals["lrf_scan"] = ("scanner", "scan")
        sources["scanner"] = sensor
    if hold is not None:
        signals.update(HOLD_SIGNALS)
        sources.update(hold=hold, ft_sensor=ft_sensor)
    if reactive:
        signals.update(REACTIVE_LEADER_SIGNALS)
        sources["leader_plan"] = leader
    log_slices = {}
    if log:
        # the leader's signals from its `sample` port, once for all of them
        ports = {"leader_sample": leader.GetOutputPort("sample")}
        ports.update({log_name: sources[block].GetOutputPort(port)
                      for log_name, (block, port) in signals.items() if block != "leader"})
        if base.velocity_is_command:
            # the ideal velocity base's robot_velocity is its command input, the follower's
            # `command` (a state output port): logged from there, the same values without the
            # base's Python output callback at each publish
            ports["robot_velocity"] = follower.GetOutputPort("command")
        logger, rows = log_ports(builder, ports, config.controller.dt)
        sample = rows.pop("leader_sample")
        for log_name, (block, port) in signals.items():
            if block == "leader":
                within = PORT_SLICES[port]
                log_slices[log_name] = slice(sample.start + within.start, sample.start + within.stop)
        log_slices.update(rows)
        loggers = {log_name: logger for log_name in signals}
    diagram = builder.Build()
    diagram.set_name("FollowDiagram")
    return diagram, FollowHandles(loggers=loggers, log_slices=log_slices, perception=inside.perception,
                                  hold=hold, ft_sensor=ft_sensor, **blocks)
