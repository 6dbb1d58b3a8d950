"""The one place where a scenario becomes the blocks' own parameters.

Each block in `systems/` takes its own small settings (a dataclass or a few named values),
never the whole `ScenarioConfig`; the functions here read the sections a block needs and
return what its `add_*` helper takes. Units change here where the files use degrees.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from diagrams import recorded
from diagrams.scenario import FORCE_IN_COST, ScenarioConfig
from systems.estimator import EstimatorParams
from systems.faults import MEASUREMENT_FAULTS
from systems.follower_base import CONTROLLER_FAULTS, ControllerParams, FaultWindow
from systems import hold as hold_block
from systems.hold import HoldParams, impedance_vectors
from systems.hold_cost import ForceCost, period_force_cost
from systems.lrf_scan_sensor import lrf_setup
from systems.command_bounds import KinematicBounds
from systems.omnibase import ACCELERATION_COMMAND, command_kind_of_controller
from systems.scan_perception import ScanPerceptionParams


def leader_params(config: ScenarioConfig) -> dict:
    """Keyword arguments of `systems.leader.add_leader` (besides the builder); for leader.kind
    recorded, `motion` is the recording (`diagrams.recorded`)."""
    motion = None
    if config.leader.kind == "recorded":
        motion = recorded.load_recorded_leader(config.leader.trajectory, config.dancer.z_c)
    return dict(leader_config=config.leader, seed=config.leader_seed, duration_s=config.sim.duration_s,
                d=config.controller.d, motion=motion)


def hold_params(config: ScenarioConfig) -> HoldParams:
    """The argument of `systems.hold.add_hold`: the `hold` section, with the robot's hand
    placed so that the hold rests on the tracked frame (controller.d)."""
    return hold_block.hold_params(config.hold, config.controller.d)


def hold_observer_params(config: ScenarioConfig) -> dict:
    """Keyword arguments of `systems.hold_observer.add_hold_observer` (controller.force
    cost, observer: FORCE_OBSERVED): the hold's impedance and the robot's hand (the observer's model
    of the hold), the F/T sensor's period and offset, and the targets' clock (the sample's
    time, controller.offset_s - sensor.offset_s before the controller's event)."""
    c = config.controller
    hold = hold_params(config)
    stiffness, damping = impedance_vectors(hold)
    return dict(N=int(c.N), dt=float(c.dt), stiffness=stiffness, damping=damping, robot_hand=hold.robot_hand,
                sensor_period_s=float(config.hold.sensor.period_s), sensor_offset_s=float(config.hold.sensor.offset_s),
                delay_s=max(0.0, float(c.offset_s) - float(config.sensor.offset_s)))


def reactive_leader(config: ScenarioConfig) -> bool:
    """Whether the world's leader feels the hold: the hold is on and the leader is the
    synthetic one (a recording is kinematic: it cannot react)."""
    return bool(config.hold.enabled) and config.leader.kind == "synthetic"


def sensor_params(config: ScenarioConfig) -> dict:
    """Keyword arguments of `systems.mocap_sensor.add_sensor` (besides the builder)."""
    return dict(sensor_config=config.sensor, seed=config.sim.seed)


def perception_params(config: ScenarioConfig) -> ScanPerceptionParams:
    """The argument of `systems.scan_perception.add_scan_perception` (sensor.kind lrf_scan):
    the perception of sensor.lrf, the scanners' period and offset, and the measurement-level
    faults of sensor.faults (`systems.faults.MEASUREMENT_FAULTS`)."""
    _, _, perception = lrf_setup(config.sensor.lrf)
    faults = tuple(f for f in config.sensor.faults if f.kind in MEASUREMENT_FAULTS)
    return ScanPerceptionParams(perception=perception, period_s=float(config.sensor.period_s),
                                offset_s=float(config.sensor.offset_s), injected_faults=faults)


def base_params(config: ScenarioConfig, leader_motion=None) -> dict:
    """Keyword arguments of `systems.omnibase.add_omnibase` (besides the builder).

    Args:
        config: the scenario.
        leader_motion: for leader.kind recorded, the recording (`leader_params(...)["motion"]`;
            loaded again if not given): the initial pose is then taken relative to its first
            target pose (`diagrams.recorded`) unless robot.recorded_initial_pose is given.
    """
    x, y, theta_deg = config.robot.initial_pose
    pose = [x, y, math.radians(theta_deg)]
    if config.leader.kind == "recorded":
        if config.robot.recorded_initial_pose:
            x, y, theta_deg = config.robot.recorded_initial_pose
            pose = [x, y, math.radians(theta_deg)]
        else:
            if leader_motion is None:
                leader_motion = leader_params(config)["motion"]
            offset = recorded.first_target_offset(config.leader, config.leader_seed, config.controller.d,
                                                  config.robot.initial_pose)
            pose = recorded.recorded_initial_pose(leader_motion, config.controller.d, offset)
    return dict(command_kind=command_kind_of_controller(config.controller.kind),
                servo_lag_s=config.robot.servo_lag_s, initial_pose=pose)


def estimator_params(config: ScenarioConfig, *, N: int = None, keep_baseline: bool = False) -> EstimatorParams:
    """The argument of `systems.estimator.add_estimator` (besides the builder).

    Args:
        config: the scenario.
        N: predictor steps (default controller.N: what the MPC reads).
        keep_baseline: also predict the constant-velocity baseline (for Table II).
    """
    settings = config.estimator
    if config.controller.profile != "robust":
        # The coasting limit is part of the robust follower: the paper's estimator (Sect. III)
        # coasts on (4) without one, and the paper profile's runs stay as they were.
        settings = dataclasses.replace(settings, coast_limit_s=math.inf)
    return EstimatorParams(
        dancer=dataclasses.replace(config.dancer), settings=settings,
        period_s=config.controller.dt, N=config.controller.N if N is None else int(N), d=config.controller.d,
        sensor_period_s=config.sensor.period_s, sensor_offset_s=config.sensor.offset_s,
        controller_delay_s=config.controller.offset_s - config.estimator.offset_s, keep_baseline=keep_baseline)


def controller_params(config: ScenarioConfig) -> ControllerParams:
    """The argument of `systems.mpc.add_controller` (besides the builder): the controller
    section in SI units (theta bounds from degrees), the control start, and the
    controller-side faults of sensor.faults ("solver_fail", "nan_target") as windows."""
    c = config.controller

    def si(values):
        v = np.array(values, dtype=float)
        v[2] = math.radians(v[2])
        return v

    bounds = KinematicBounds(si(c.v_max), si(c.a_max), si(c.j_max), bool(c.use_jerk))
    faults = tuple(FaultWindow(f.kind, float(f.start_s), float(f.duration_s))
                   for f in config.sensor.faults if f.kind in CONTROLLER_FAULTS)
    force_cost = None
    if c.force in FORCE_IN_COST:
        args = (command_kind_of_controller(c.kind), int(c.N), float(c.dt), *impedance_vectors(hold_params(config)),
                float(c.force_weight))
        delay = max(0.0, float(c.offset_s) - float(config.sensor.offset_s))
        force_cost = (period_force_cost(*args, delay_s=delay, order=int(c.force_quadrature)) if c.force_quadrature
                      else ForceCost.of(*args, delay_s=delay))
    return ControllerParams(kind=c.kind, N=int(c.N), dt=float(c.dt), bounds=bounds, force_cost=force_cost,
                            weight_scale=float(c.weight_scale), weight_decay=float(c.weight_decay),
                            accel_cost=float(c.accel_cost), solver=c.solver,
                            velocity_state=c.velocity_state, offset_s=float(c.offset_s),
                            profile=c.profile,
                            bandwidth_rad_s=float(c.robust_bandwidth_acceleration_rad_s
                                                  if command_kind_of_controller(c.kind) == ACCELERATION_COMMAND
                                                  else c.robust_bandwidth_velocity_rad_s),
                            braking_fraction=float(c.robust_braking_fraction),
                            effect_delay_s=(float(config.robot.servo_lag_s) + float(c.command_latency_s)
                                            if c.compensate_latency else 0.0),
                            control_start_s=float(config.sim.control_start_s), faults=faults)
