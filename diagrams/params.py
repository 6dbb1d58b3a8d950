"""The one place where a scenario becomes the blocks' own parameters.

Each block in `systems/` takes its own small settings (a dataclass or a few named values),
never the whole `ScenarioConfig`; the functions here read the sections a block needs and
return what its `add_*` helper takes. Units change here where the files use degrees.
"""

from __future__ import annotations

import math

from diagrams.scenario import ScenarioConfig
from systems.estimator import EstimatorParams
from systems.lipm import DancerParams
from systems.omnibase import command_kind_of_controller


def leader_params(config: ScenarioConfig) -> dict:
    """Keyword arguments of `systems.leader.add_leader` (besides the builder)."""
    return dict(leader_config=config.leader, seed=config.leader_seed, duration_s=config.sim.duration_s,
                d=config.controller.d)


def sensor_params(config: ScenarioConfig) -> dict:
    """Keyword arguments of `systems.lrf.add_sensor` (besides the builder)."""
    return dict(sensor_config=config.sensor, seed=config.sim.seed)


def base_params(config: ScenarioConfig) -> dict:
    """Keyword arguments of `systems.omnibase.add_omnibase` (besides the builder)."""
    x, y, theta_deg = config.robot.initial_pose
    return dict(command_kind=command_kind_of_controller(config.controller.kind),
                servo_lag_s=config.robot.servo_lag_s, initial_pose=[x, y, math.radians(theta_deg)])


def estimator_params(config: ScenarioConfig) -> EstimatorParams:
    """The argument of `systems.estimator.add_estimator` (besides the builder); without the
    baseline (`dataclasses.replace(..., keep_baseline=True)` adds it)."""
    d = config.dancer
    return EstimatorParams(
        dancer=DancerParams(m=d.m, m_s=d.m_s, I=d.I, z_c=d.z_c, g=d.g), settings=config.estimator,
        period_s=config.controller.dt, N=config.controller.N, d=config.controller.d,
        sensor_period_s=config.sensor.period_s, sensor_offset_s=config.sensor.offset_s,
        controller_delay_s=config.controller.offset_s - config.estimator.offset_s)


def controller_params(config: ScenarioConfig):
    """The argument of `systems.mpc.add_controller` (besides the builder)."""
    return config
