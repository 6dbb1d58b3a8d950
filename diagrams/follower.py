"""The follower: what runs on the robot's computer, one Diagram with exported ports.

    mocap:    measured_waist_pose, measured_feet, measurement_status ─────────────┐
    lrf_scan: scan, scan_pose, scan_time ─► ScanPerception ─► (the same three) ───┤
                                                                                  ▼
                              DancerEstimator ── predicted_target, current_target ─┐
                                                                                   ▼
    robot_pose, robot_velocity ─────────────────────────────────────────► FollowerMpc ─► command

Built the same way for every world (as Drake's `MakeHardwareStation` separates the station from
its controllers): `build_follow_diagram` wires it to the simulated world's leader, sensor and
base; `diagrams.hil` wires it to LCM, for the world in another process or a real base.

Exported input ports (what a robot's drivers deliver; W frame, SI, headings continuous), by
sensor.kind (`follower_inputs`):
  - mocap: `measured_waist_pose` 3 (x m, y m, heading rad), `measured_feet` 4 (lx, ly, rx,
    ry m), `measurement_status` 2 ([valid 0/1, sample time s]): the mocap's measured poses.
  - lrf_scan: `scan` (n_scanners * n_beams, 2728 with the default mounts) [m] the ranges of
    the four laser scanners (layout: `systems.scan_perception.ScanPerception`),
    `scan_pose` 3 (x m, y m, theta rad) the robot's pose at the scan's time stamp,
    `scan_time` 1 [s] that time stamp (-inf: no scan yet). The perception inside makes the
    measured poses.
  - both: `robot_pose` 3 (x m, y m, theta rad), `robot_velocity` 3 (m/s, m/s, rad/s).
  - controller.force cost, admittance, cost_admittance, estimator, observer (FORCE_MEASURED):
    `measured_wrench` 3 (F_x N, F_y N, tau_z N m, W) the hand's force/torque sensor; the
    targets pass an `systems.admittance.AdmittanceShift` (estimator: a
    `systems.force_prediction.ForcePrediction`; cost, observer: a
    `systems.hold_observer.HoldObserver`, which reads the base state too) on their way to
    the MPC (the exported targets stay the estimator's).
Exported output ports: `command` 3 (velocity or acceleration of the base by controller.kind),
`solver_status` 4, and for logging `predicted_target` 3N, `current_target` 3,
`estimated_state` 6, `estimated_phase` 2 (docs/INTERFACES.md); for lrf_scan also the
perception's `measured_waist_pose` 3, `measured_feet` 4, `measurement_status` 2.

The world's sensing block is the mocap (poses) or the scanners (scans); the perception of
the scans is the follower's.
"""

import dataclasses
from typing import Optional

from pydrake.systems.framework import DiagramBuilder, LeafSystem

from diagrams import params
from diagrams.scenario import FORCE_MEASURED, FORCE_OBSERVED, ScenarioConfig
from systems.admittance import add_admittance
from systems.estimator import add_estimator
from systems.force_prediction import add_force_prediction
from systems.hold_observer import add_hold_observer
from systems.measurement import PORTS as MEASUREMENT_PORTS
from systems.mpc import add_controller
from systems.scan_perception import add_scan_perception

MEASUREMENTS = tuple(name for name, _ in MEASUREMENT_PORTS)  # measured_waist_pose, measured_feet, measurement_status
SCANS = ("scan", "scan_pose", "scan_time")  # the lrf_scan follower's sensor inputs
BASE_STATE = ("robot_pose", "robot_velocity")
FOLLOWER_OUTPUTS = ("command", "solver_status", "predicted_target", "current_target", "estimated_state",
                    "estimated_phase")


FORCE_INPUT = ("measured_wrench",)  # controller.force admittance: the F/T sensor's reading


def follower_inputs(sensor_kind: str, force: str = "none") -> tuple:
    """The follower's exported input ports for sensor.kind `sensor_kind` (and controller.force
    `force`: a follower that reads the hold's force has `measured_wrench` too)."""
    extra = FORCE_INPUT if force in FORCE_MEASURED else ()
    return (SCANS if sensor_kind == "lrf_scan" else MEASUREMENTS) + BASE_STATE + extra



@dataclasses.dataclass
class FollowerBlocks:
    """The blocks inside a follower diagram (perception: sensor.kind lrf_scan only)."""

    estimator: LeafSystem
    controller: LeafSystem
    perception: Optional[LeafSystem] = None


def make_follower_diagram(config: ScenarioConfig):
    """The follower of `config` as a Diagram named "Follower" with the exported ports above.

    Args:
        config: the scenario (its sensor, dancer, estimator and controller sections are used).

    Returns:
        (diagram, FollowerBlocks).
    """
    builder = DiagramBuilder()
    estimator = add_estimator(builder, params.estimator_params(config))
    controller = add_controller(builder, params.controller_params(config))
    perception = None
    if config.sensor.kind == "lrf_scan":
        perception = add_scan_perception(builder, params.perception_params(config))
        for name in SCANS:
            builder.ExportInput(perception.GetInputPort(name), name)
        for name in MEASUREMENTS:
            builder.Connect(perception.GetOutputPort(name), estimator.GetInputPort(name))
            builder.ExportOutput(perception.GetOutputPort(name), name)
    else:
        for name in MEASUREMENTS:
            builder.ExportInput(estimator.GetInputPort(name), name)
    targets = estimator
    c = config.controller
    if c.force in FORCE_MEASURED:
        if c.force == "estimator":
            targets = add_force_prediction(builder, int(c.N), float(c.dt), float(c.d), config.dancer,
                                           config.hold.leader_hand_m)
        elif c.force in FORCE_OBSERVED:
            targets = add_hold_observer(builder, **params.hold_observer_params(config))
        else:
            targets = add_admittance(builder, int(c.N), c.admittance_stiffness_n_per_m,
                                     c.admittance_torsion_nm_per_rad)
        for name in ("predicted_target", "current_target"):
            builder.Connect(estimator.GetOutputPort(name), targets.GetInputPort(name))
        builder.ExportInput(targets.GetInputPort("measured_wrench"), "measured_wrench")
    for name in ("predicted_target", "current_target"):
        builder.Connect(targets.GetOutputPort(name), controller.GetInputPort(name))
    for name in BASE_STATE:
        builder.ExportInput(controller.GetInputPort(name), name)
        if targets is not estimator and targets.HasInputPort(name):  # the hold observer
            builder.ConnectInput(name, targets.GetInputPort(name))
    for name in ("command", "solver_status"):
        builder.ExportOutput(controller.GetOutputPort(name), name)
    for name in ("predicted_target", "current_target", "estimated_state", "estimated_phase"):
        builder.ExportOutput(estimator.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("Follower")
    return diagram, FollowerBlocks(estimator=estimator, controller=controller, perception=perception)


def add_follower(builder: DiagramBuilder, config: ScenarioConfig):
    """Adds the follower diagram of `config` to `builder`.

    Returns:
        (the follower Diagram as added, FollowerBlocks).
    """
    diagram, blocks = make_follower_diagram(config)
    return builder.AddSystem(diagram), blocks
