"""The follower: what runs on the robot's computer, one Diagram with exported ports.

    measured_waist_pose ─┐
    measured_feet ───────┼─► DancerEstimator ── predicted_target, current_target ─┐
    measurement_status ──┘                                                         ▼
    robot_pose, robot_velocity ─────────────────────────────────────────────► FollowerMpc ─► command

Built the same way for every world (as Drake's `MakeHardwareStation` separates the station from
its controllers): `build_follow_diagram` wires it to the simulated world's leader, sensor and
base; `diagrams.hil` wires it to LCM, for the world in another process or a real base.

Exported input ports (what a robot's drivers deliver; W frame, SI, headings continuous):
`measured_waist_pose` 3 (x m, y m, heading rad), `measured_feet` 4 (lx, ly, rx, ry m),
`measurement_status` 2 ([valid 0/1, sample time s]), `robot_pose` 3 (x m, y m, theta rad),
`robot_velocity` 3 (m/s, m/s, rad/s).
Exported output ports: `command` 3 (velocity or acceleration of the base by controller.kind),
`solver_status` 4, and for logging `predicted_target` 3N, `current_target` 3,
`estimated_state` 6, `estimated_phase` 2 (docs/INTERFACES.md).

The sensing block itself (mocap poses, or laser scans with their perception) is the world's:
the follower takes the measured poses.
"""

import dataclasses

from pydrake.systems.framework import DiagramBuilder, LeafSystem

from diagrams import params
from diagrams.scenario import ScenarioConfig
from systems.estimator import add_estimator
from systems.mpc import add_controller

FOLLOWER_INPUTS = ("measured_waist_pose", "measured_feet", "measurement_status", "robot_pose", "robot_velocity")
FOLLOWER_OUTPUTS = ("command", "solver_status", "predicted_target", "current_target", "estimated_state",
                    "estimated_phase")


@dataclasses.dataclass
class FollowerBlocks:
    """The blocks inside a follower diagram."""

    estimator: LeafSystem
    controller: LeafSystem


def make_follower_diagram(config: ScenarioConfig):
    """The follower of `config` as a Diagram named "Follower" with the exported ports above.

    Args:
        config: the scenario (its dancer, estimator and controller sections are used).

    Returns:
        (diagram, FollowerBlocks).
    """
    builder = DiagramBuilder()
    estimator = add_estimator(builder, params.estimator_params(config))
    controller = add_controller(builder, params.controller_params(config))
    for name in ("measured_waist_pose", "measured_feet", "measurement_status"):
        builder.ExportInput(estimator.GetInputPort(name), name)
    for name in ("predicted_target", "current_target"):
        builder.Connect(estimator.GetOutputPort(name), controller.GetInputPort(name))
    for name in ("robot_pose", "robot_velocity"):
        builder.ExportInput(controller.GetInputPort(name), name)
    for name in ("command", "solver_status"):
        builder.ExportOutput(controller.GetOutputPort(name), name)
    for name in ("predicted_target", "current_target", "estimated_state", "estimated_phase"):
        builder.ExportOutput(estimator.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("Follower")
    return diagram, FollowerBlocks(estimator=estimator, controller=controller)


def add_follower(builder: DiagramBuilder, config: ScenarioConfig):
    """Adds the follower diagram of `config` to `builder`.

    Returns:
        (the follower Diagram as added, FollowerBlocks).
    """
    diagram, blocks = make_follower_diagram(config)
    return builder.AddSystem(diagram), blocks
