"""Typed scenario configuration, loaded with Drake's `yaml_load_typed`.

A scenario file is YAML with the top-level sections of `ScenarioConfig`. Unknown or mistyped
keys are errors that name the key (Drake's YAML loader rejects them). Angles are in degrees
in the files (names end in `_deg`) and converted to radians by the code that uses them.

Shipped scenarios live in `diagrams/scenarios/NAME.yaml`; `load_scenario(name_or_path)`
takes a name or a path and optional `key.path=value` overrides.
"""


import dataclasses
import difflib
import math
import os
import re
from pathlib import Path
from typing import List, Optional

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

# The sections that configure one block are defined beside the block (the scenario composes them).
from systems.estimator import EstimatorConfig
from systems.faults import FaultConfig
from systems.hold import HoldConfig
from systems.leader import LeaderConfig, LeaderVariabilityConfig  # noqa: F401 (a section of leader)
from systems.lipm import DancerParams
from systems.mocap_sensor import SensorConfig, SensorNoiseConfig  # noqa: F401 (a section of sensor)
from systems.lrf_scan_sensor import LrfSensorConfig
from systems.room import PasserConfig, RoomConfig, TableConfig, WallConfig  # noqa: F401 (sensor.lrf.room)
from systems.room import room_from_config

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

# controller.force (ControllerConfig.force; docs/HOLD.md): every follower and what it does
# with the hold. cost is the force-aware follower (its force cost on the observed targets).
FORCE_MODES = ("none", "cost", "cost_predicted", "admittance", "cost_admittance", "estimator", "observer")
# the hold's wrench in the MPC cost (systems/hold_cost.py)
FORCE_IN_COST = ("cost", "cost_predicted", "cost_admittance")
# the targets corrected by the hold's stretch seen through the F/T sensor (systems/hold_observer.py)
FORCE_OBSERVED = ("cost", "observer")
# the followers that read the F/T sensor (`measured_wrench`)
FORCE_MEASURED = ("cost", "admittance", "cost_admittance", "estimator", "observer")


class _Yaml12FloatLoader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 floats without a dot, such as 1e-6 (PyYAML's YAML
    1.1 resolver would read them as strings)."""


_Yaml12FloatLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _yaml_load(text: str):
    return yaml.load(text, Loader=_Yaml12FloatLoader)


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file and the problem."""




















@dataclasses.dataclass
class ControllerConfig:
    """The follower (Sect. IV); bounds per axis (x m, y m, theta deg)."""

    kind: str = "velocity"  # velocity | acceleration | reactive | velocity_held | acceleration_held
    N: int = 10  # Table III
    dt: float = 0.01  # [s] Table III
    d: float = 0.3  # [m] Table III
    weight_scale: float = 20.0  # W_j = weight_scale / weight_decay^j * I (Sect. V: 20 / 2^j)
    weight_decay: float = 2.0  # Sect. V; 1.0 weights the horizon evenly (not the paper's)
    v_max: List[float] = dataclasses.field(default_factory=lambda: [1.5, 1.5, 180.0])  # Table IV
    a_max: List[float] = dataclasses.field(default_factory=lambda: [3.0, 3.0, 360.0])  # Table IV
    j_max: List[float] = dataclasses.field(default_factory=lambda: [105.0, 105.0, 25200.0])  # Table IV
    use_jerk: bool = True
    accel_cost: float = 0.0  # Sect. VII: weight on the squared commanded acceleration
    solver: str = "osqp_persistent"  # BENCHMARKS.md: 2.4x faster than Drake's OsqpSolver per step
    # Acceleration level: v_{r,k} is the integral of the commands ("command", what the servo
    # loops are sent) or the base's measured velocity ("measured").
    velocity_state: str = "command"
    offset_s: float = 0.002  # event offset after the sensor's sample: sensor-to-command latency
    # robust (the default, of every shipped scenario too; docs/CONTROL.md): even weights
    # weight_scale, Riccati terminal cost, input weight from the robust bandwidth, braking
    # constraint at robust_braking_fraction of a_max. paper: Sect. IV-V as printed (its
    # nearly greedy weights swing on real dancers: docs/CONTROL.md).
    profile: str = "robust"
    # Closed-loop bandwidth omega of the robust profile's LQR, per level (docs/CONTROL.md).
    # Velocity level (integrator, gain omega): pi / (4 * 0.1 s), 45 deg phase margin left
    # with an unknown 100 ms delay.
    robust_bandwidth_velocity_rad_s: float = 7.85
    # Acceleration level (double integrator, natural frequency omega, damping 1/sqrt(2)):
    # delay margin 0.736 / omega = 25 ms on the whole state (60 ms on the pose alone,
    # analysis.control_report); a 100 ms margin (omega 7.4) leaves the robot cm behind the
    # leader: its velocity state is corrected only through the loop.
    robust_bandwidth_acceleration_rad_s: float = 29.4
    # the linear law's deceleration where it meets the braking curve, 2 a_b, is a_max
    robust_braking_fraction: float = 0.5
    # robust: targets and base state predicted to when the command takes effect,
    # robot.servo_lag_s + command_latency_s later (latency the estimator does not see).
    compensate_latency: bool = True
    command_latency_s: float = 0.0
    # The hold's force (needs hold.enabled unless none; FORCE_MODES): none (the paper's
    # follower), cost (the hold's wrench in the MPC cost, weight force_weight [1/N^2],
    # systems/hold_cost.py, predicted from the plan and the targets corrected by the hold's
    # stretch observed through the F/T sensor, systems/hold_observer.py), cost_predicted (the
    # same cost on the estimator's targets alone: no force measured), admittance (the target
    # shifted by the measured wrench over admittance_stiffness_n_per_m /
    # admittance_torsion_nm_per_rad, systems/admittance.py), cost_admittance (cost_predicted
    # and admittance), estimator (model (2)'s force term in the prediction,
    # systems/force_prediction.py), observer (the observer's targets, no force in the cost).
    force: str = "none"
    force_weight: float = 1e-3
    # cost: the wrench's mean square over each period by this many Gauss points per period
    # (systems/hold_cost.py period_force_cost); 0: at the N stage points only (ForceCost.of).
    force_quadrature: int = 0
    # systems/admittance.py: above the hold's own 300 N/m (docs/HOLD.md: 1000 and 500 measured;
    # 500 is better with cost_admittance, worse for admittance alone)
    admittance_stiffness_n_per_m: float = 1000.0
    admittance_torsion_nm_per_rad: float = 125.0


@dataclasses.dataclass
class RobotConfig:
    """The omnidirectional base."""

    # A few cm and degrees off the target (p_h = (0.3, 0, 0) with the leader standing at the
    # origin), as in Fig. 3. The paper's MPC (W_j = 20/2^j) acts almost greedily under its
    # acceleration and jerk bounds: from tens of cm off it falls into a slowly decaying limit
    # cycle (from 40 cm: still 20 cm mean error after 10 s, with a perfect predictor).
    initial_pose: List[float] = dataclasses.field(default_factory=lambda: [0.32, -0.03, 3.0])  # x m, y m, deg
    servo_lag_s: float = 0.0  # first-order velocity servo time constant; 0 = ideal
    # leader.kind recorded: the robot's initial pose in W (x m, y m, deg); empty: as far from
    # the recording's first target pose as initial_pose is from the synthetic leader's.
    recorded_initial_pose: List[float] = dataclasses.field(default_factory=list)
    # The base's own safety (pbdr hil, pbdr follower): with no command for this long, it
    # brakes to rest within the controller's bounds (systems/command_watchdog.py).
    command_timeout_s: float = 0.05


@dataclasses.dataclass
class HilConfig:
    """The hardware boundary over LCM: `pbdr hil` (world and follower in two processes) and
    `pbdr follower` (the follower alone, for a real base). Channels: systems/lcm_signal.py."""

    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"  # loopback multicast, this machine only
    # Each channel is published this long after the event that produced its values.
    publish_delay_s: float = 0.00005
    # The sensor samples this far into each period over LCM (clear of the world's loggers
    # at the period's start), added to sensor.offset_s.
    sample_offset_s: float = 0.005
    # The follower is clocked by its samples (diagrams/hil.py, `run_sample_clocked`): it
    # advances its clock to each sample's time stamp as soon as the sample has arrived, so its
    # estimator and MPC run at once rather than at a fixed wall time after the sample. Their
    # event offsets after the sample over LCM (instead of the simulated loop's
    # estimator.offset_s and controller.offset_s) only order them on that clock.
    estimator_offset_s: float = 0.000001
    controller_offset_s: float = 0.000002
    # The follower's real-time pacing starts this long before the world's clock, so that it
    # never holds back the answer to a sample that has arrived (diagrams/hil.py).
    follower_pacing_lead_s: float = 0.02
    # The follower waits at most this long after a sample for the base state of the same
    # period (both are published at once; a real base may send its state at other times).
    base_state_wait_s: float = 0.0005
    # From the controller's event to its command's effect at the base (the estimator's and
    # the MPC's compute, the link and the world's pickup: `pbdr hil`'s
    # command_applied_latency_ms_p50): the base's measured pose is predicted that far ahead
    # (systems/base_state_predictor.py); 0 = off.
    actuation_delay_s: float = 0.0014
    # `pbdr hil` starts both clocks at the same wall time, this long after the follower
    # process has said it is ready (its diagram built and its simulator initialised: the
    # handshake of analysis/hil_run.py), so a follower that starts slowly on a loaded machine
    # misses no sample; the world is built by then.
    start_delay_s: float = 0.5
    # How long `pbdr hil` waits for the follower process to say it is ready before it gives up.
    ready_timeout_s: float = 120.0
    # SCHED_FIFO priority of both processes while they run (1-99; 0 = the OS's default
    # scheduling), as a robot's control processes run: shields the link's timing from other
    # load on the machine (20 s of sim-velocity beside two busy processes on this 2-core
    # machine: at 0, latency p50 8.7 ms and 146 missed periods; at 20, 3.2 ms and 0). Ignored
    # where the OS refuses it (no CAP_SYS_NICE); both processes mostly sleep, and Linux keeps
    # 5% of each second for other processes whatever they do.
    realtime_priority: int = 20
    # Drake's LcmInterfaceSystem takes in the messages that arrived only between simulator
    # steps, so the world ticks this often to apply a command within this long of its
    # arrival: 5000 steps a second at 0.2 ms, each integrating the base. 0: no ticks, the
    # world waits on the link between its own moments (its samples, their publication) and
    # takes each command in at its arrival (`diagrams.world_clock`; some 300-700 steps a
    # second): two to five times the headroom over real time
    # (`python benchmarks/bench_world_speed.py`), but its samples went out 0.3-1.2 ms later
    # (its caches cold after each wait; BENCHMARKS.md "Fifth pass"), hence not the default.
    # The follower needs neither: it waits on the link.
    poll_period_s: float = 0.0002
    # The sample-clocked follower busy-waits on the link (polling it without sleeping) from
    # this long before its next sample can arrive (the smallest arrival delay of recent
    # samples after their time stamp, a sensor period on), at most twice this long a period,
    # so that its CPU is awake when the sample comes: a process that sleeps until then finds
    # its CPU halted and its caches cold (a VM's idle vCPU), and answers later. 0 = sleep
    # on the link until the sample arrives. Its cost: up to twice this much of one core per
    # sensor period. Off by default: at 0.001 on the 2-core VM beside other load the loop saw
    # each sample 0.02-0.05 ms sooner but answered 0.03-0.19 ms slower (6 of 8 interleaved
    # pairs), for 10% of a core (diagrams/hil.py, LinkWait); on a quiet machine, pinned, no
    # better than the default; and polling through the whole wait answers no sooner than
    # sleeping through it: what is cold after the wait is the caches, not a halted CPU
    # (BENCHMARKS.md, "Fourth pass").
    spin_before_sample_s: float = 0.0
    # The world's steps that start this long before each of its samples are paced by a
    # busy-wait on the wall clock instead of the simulator's sleep, so that the sample, its
    # encoding and publication run on an awake CPU (diagrams/hil.py, SpinPacing). 0 = the
    # simulator's sleep throughout. Its cost: up to this much of one core per sensor period
    # (measured 5-7% of a core at 0.001). Off by default: at 0.001 against 0, in 8
    # interleaved pairs of 20 s sim-velocity runs on the shared 2-core VM (load 0.4-4.6), the
    # command latency was lower in 6 at p50 and p99 and higher in 2 (BENCHMARKS.md, "Third pass"): not
    # clearly better than the runs' noise there; for an A/B on a quiet machine.
    world_spin_before_sample_s: float = 0.0
    # The CPUs each process (all its threads, LCM's receive thread among them) is pinned to
    # while it runs (sched_setaffinity; empty = wherever the OS puts them; CPUs this machine
    # does not offer are left out, none left = not pinned): a control process on a core of its
    # own keeps its caches between periods instead of sharing them with the world.
    world_cpus: List[int] = dataclasses.field(default_factory=list)
    follower_cpus: List[int] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class SimConfig:
    """Simulation run settings."""

    duration_s: float = 20.0
    control_start_s: float = 1.0
    seed: int = 0
    # Drake's integrator settings (ApplySimulatorConfig). The base is the only continuous
    # block and its command is constant between the controller's events (every step ends at
    # one), so an ideal base (robot.servo_lag_s 0) is integrated exactly, to rounding, by a
    # fixed-step scheme of high enough order: explicit Euler for velocity commands (pose' =
    # u), RK2 for acceleration commands (pose'' = u); the sim-* scenario files choose those.
    # With a servo lag no fixed-step scheme is exact: RK3 with error control, the default.
    # `diagrams.simulate.simulator_config` applies this setting only where it is exact or
    # error-controlled (e.g. sim-velocity run with controller.kind acceleration gets RK2).
    simulator: SimulatorConfig = dataclasses.field(
        default_factory=lambda: SimulatorConfig(
            integration_scheme="runge_kutta3", max_step_size=0.01, accuracy=1e-4, use_error_control=True
        )
    )


@dataclasses.dataclass
class ScenarioConfig:
    """A whole scenario: every section of the follow diagram."""

    name: str = "unnamed"
    dancer: DancerParams = dataclasses.field(default_factory=DancerParams)  # Table III
    leader: LeaderConfig = dataclasses.field(default_factory=LeaderConfig)
    sensor: SensorConfig = dataclasses.field(default_factory=SensorConfig)
    estimator: EstimatorConfig = dataclasses.field(default_factory=EstimatorConfig)
    controller: ControllerConfig = dataclasses.field(default_factory=ControllerConfig)
    robot: RobotConfig = dataclasses.field(default_factory=RobotConfig)
    sim: SimConfig = dataclasses.field(default_factory=SimConfig)
    hil: HilConfig = dataclasses.field(default_factory=HilConfig)
    hold: HoldConfig = dataclasses.field(default_factory=HoldConfig)  # off by default: the paper has no hold

    @property
    def leader_seed(self) -> int:
        return self.sim.seed if self.leader.seed is None else self.leader.seed


# ---------------------------------------------------------------------------------------
# Loading and validation.

_KINDS = {
    "sensor.kind": ("mocap", "lrf_scan"),
    "controller.kind": ("velocity", "acceleration", "reactive", "velocity_held", "acceleration_held"),
    "controller.solver": ("osqp", "osqp_persistent", "clarabel", "daqp"),
    "estimator.predictor": ("paper", "phase_aware"),
    "controller.velocity_state": ("command", "measured"),
    "controller.profile": ("paper", "robust"),
    "estimator.velocity_method": ("filtered", "polyfit", "kalman"),
    "leader.kind": ("synthetic", "recorded"),
    "controller.force": FORCE_MODES,
}


def _positive(config: ScenarioConfig):
    """(key, value) pairs that must be strictly positive."""
    c = config
    yield "dancer.m", c.dancer.m
    yield "dancer.m_s", c.dancer.m_s
    yield "dancer.I", c.dancer.I
    yield "dancer.z_c", c.dancer.z_c
    yield "dancer.g", c.dancer.g
    yield "leader.body.m", c.leader.body.m
    yield "leader.body.m_s", c.leader.body.m_s
    yield "leader.body.I", c.leader.body.I
    yield "leader.body.z_c", c.leader.body.z_c
    yield "leader.body.g", c.leader.body.g
    yield "leader.tempo_bpm", c.leader.tempo_bpm
    yield "leader.step_length_m", c.leader.step_length_m
    yield "leader.preparation_beats", c.leader.preparation_beats
    yield "sensor.period_s", c.sensor.period_s
    yield "estimator.velocity_cutoff_hz", c.estimator.velocity_cutoff_hz
    yield "estimator.phase_cutoff_hz", c.estimator.phase_cutoff_hz
    yield "estimator.lowpass_cutoff_hz", c.estimator.lowpass_cutoff_hz
    yield "controller.N", c.controller.N
    yield "controller.dt", c.controller.dt
    yield "controller.weight_scale", c.controller.weight_scale
    yield "controller.weight_decay", c.controller.weight_decay
    yield "controller.robust_bandwidth_velocity_rad_s", c.controller.robust_bandwidth_velocity_rad_s
    yield "controller.robust_bandwidth_acceleration_rad_s", c.controller.robust_bandwidth_acceleration_rad_s
    yield "controller.robust_braking_fraction", c.controller.robust_braking_fraction
    for name in ("v_max", "a_max", "j_max"):
        for i, v in enumerate(getattr(c.controller, name)):
            yield f"controller.{name}[{i}]", v
    for i, v in enumerate(c.estimator.process_std):
        yield f"estimator.process_std[{i}]", v
    for i, v in enumerate(c.estimator.measurement_std):
        yield f"estimator.measurement_std[{i}]", v
    for name in ("pose_filter_jerk_std", "pose_filter_noise_std"):
        for i, v in enumerate(getattr(c.estimator, name)):
            yield f"estimator.{name}[{i}]", v
    yield "sim.duration_s", c.sim.duration_s


def _validate_lrf(lrf: "LrfSensorConfig") -> None:
    """The `sensor.lrf` section (used by sensor.kind lrf_scan; checked for every kind)."""
    for key in ("waist_mounts", "leg_mounts"):
        n = len(getattr(lrf, key))
        if n == 0 or n % 3:
            raise ScenarioError(f"sensor.lrf.{key} must hold (x m, y m, yaw deg) triples, got {n} numbers")
    for key in ("waist_depth_m", "waist_breadth_m", "leg_radius_m"):
        if not getattr(lrf, key) > 0:
            raise ScenarioError(f"sensor.lrf.{key} must be positive, got {getattr(lrf, key)!r}")
    if not lrf.range_noise_scale >= 0 or not 0 <= lrf.dropout_probability <= 1:
        raise ScenarioError("sensor.lrf.range_noise_scale must be >= 0 and dropout_probability in [0, 1]")
    if len(lrf.waist_filter_accel_std) != 3 or min(lrf.waist_filter_accel_std) < 0:
        raise ScenarioError("sensor.lrf.waist_filter_accel_std must be 3 non-negative numbers")
    try:  # the room's walls, tables, passers-by (systems/room.py checks them and names the key)
        room_from_config(lrf.room, "sensor.lrf.room")
    except ValueError as e:
        raise ScenarioError(str(e)) from None


def validate(config: ScenarioConfig) -> None:
    """Raises ScenarioError (without the file name) on the first unusable value."""
    for key, value in _positive(config):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ScenarioError(f"{key} must be positive, got {value!r}")
    for key, allowed in _KINDS.items():
        section, field = key.split(".")
        value = getattr(getattr(config, section), field)
        if value not in allowed:
            raise ScenarioError(f"{key} must be one of {', '.join(allowed)}, got {value!r}")
    lengths = {
        "controller.v_max": (config.controller.v_max, 3),
        "controller.a_max": (config.controller.a_max, 3),
        "controller.j_max": (config.controller.j_max, 3),
        "estimator.process_std": (config.estimator.process_std, 6),
        "estimator.measurement_std": (config.estimator.measurement_std, 6),
        "estimator.pose_filter_jerk_std": (config.estimator.pose_filter_jerk_std, 3),
        "estimator.pose_filter_noise_std": (config.estimator.pose_filter_noise_std, 3),
        "robot.initial_pose": (config.robot.initial_pose, 3),
        "leader.start_pose": (config.leader.start_pose, 3),
    }
    if config.robot.recorded_initial_pose:
        lengths["robot.recorded_initial_pose"] = (config.robot.recorded_initial_pose, 3)
    for key, (value, n) in lengths.items():
        if len(value) != n:
            raise ScenarioError(f"{key} must have {n} entries, got {len(value)}")
    _validate_lrf(config.sensor.lrf)
    for key, value in (
        ("sensor.offset_s", config.sensor.offset_s),
        ("estimator.offset_s", config.estimator.offset_s),
        ("controller.offset_s", config.controller.offset_s),
        ("robot.servo_lag_s", config.robot.servo_lag_s),
        ("sim.control_start_s", config.sim.control_start_s),
        ("controller.accel_cost", config.controller.accel_cost),
        ("controller.command_latency_s", config.controller.command_latency_s),
        ("leader.double_support_fraction", config.leader.double_support_fraction),
    ):
        if not (math.isfinite(value) and value >= 0):
            raise ScenarioError(f"{key} must be non-negative, got {value!r}")
    limit = config.estimator.coast_limit_s
    if not (isinstance(limit, (int, float)) and not isinstance(limit, bool) and limit > 0):  # NaN fails too
        raise ScenarioError(f"estimator.coast_limit_s must be positive (.inf: no limit), got {limit!r}")
    if not config.leader.double_support_fraction < 1.0:
        raise ScenarioError("leader.double_support_fraction must be below 1")
    for key, offset, period in (
        ("sensor.offset_s", config.sensor.offset_s, config.sensor.period_s),
        ("estimator.offset_s", config.estimator.offset_s, config.controller.dt),
        ("controller.offset_s", config.controller.offset_s, config.controller.dt),
    ):
        if offset >= period:
            raise ScenarioError(f"{key} must be below its period {period} s, got {offset}")
    if config.controller.offset_s < config.estimator.offset_s:
        raise ScenarioError("controller.offset_s must not be before estimator.offset_s")
    if not (isinstance(config.estimator.velocity_window, int) and config.estimator.velocity_window >= 3):
        raise ScenarioError(f"estimator.velocity_window must be an integer of at least 3, got {config.estimator.velocity_window!r}")
    if not config.leader.routine:
        raise ScenarioError("leader.routine must name at least one figure")
    est = config.estimator
    if not (est.swing_speed_on_mps > est.swing_speed_off_mps >= 0):
        raise ScenarioError(
            "estimator.swing_speed_on_mps must exceed estimator.swing_speed_off_mps >= 0, got "
            f"{est.swing_speed_on_mps} and {est.swing_speed_off_mps}")
    lift_off = est.lift_off_displacement_m
    if not (math.isfinite(lift_off) and lift_off >= 0):
        raise ScenarioError(f"estimator.lift_off_displacement_m must be non-negative, got {lift_off}")
    from systems.choreography import FIGURES

    for i, name in enumerate(config.leader.routine):
        if name not in FIGURES:
            raise ScenarioError(f"leader.routine[{i}]: unknown waltz figure {name!r} "
                                f"(known: {', '.join(sorted(FIGURES))})")
    for key, seed in (("sim.seed", config.sim.seed), ("leader.seed", config.leader.seed)):
        if seed is not None and not 0 <= seed < 2**32:
            raise ScenarioError(f"{key} must be a non-negative integer below 2^32, got {seed}")
    _validate_faults(config.sensor)
    _validate_hil(config.hil)
    try:
        config.hold.validate()
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    _validate_force(config)


def _validate_force(config: ScenarioConfig) -> None:
    """controller.force and its settings."""
    c = config.controller
    if c.force != "none" and not config.hold.enabled:
        raise ScenarioError(f"controller.force {c.force} needs the hold (hold.enabled: true)")
    if c.force != "none" and c.kind == "reactive":
        raise ScenarioError(f"controller.force {c.force} needs an MPC controller.kind, got reactive")
    for key in ("force_weight", "admittance_stiffness_n_per_m", "admittance_torsion_nm_per_rad"):
        value = getattr(c, key)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ScenarioError(f"controller.{key} must be positive, got {value!r}")
    q = c.force_quadrature
    if not (isinstance(q, int) and not isinstance(q, bool) and 0 <= q <= 8):
        raise ScenarioError(f"controller.force_quadrature must be an integer from 0 to 8, got {q!r}")
    if q and c.force in FORCE_IN_COST and c.N < 3:
        raise ScenarioError(f"controller.force_quadrature {q} needs controller.N >= 3, got {c.N}")


def _validate_hil(hil: HilConfig) -> None:
    if not (isinstance(hil.lcm_url, str) and "://" in hil.lcm_url):
        raise ScenarioError(f"hil.lcm_url must be an LCM URL such as udpm://239.255.76.67:7667?ttl=0, got {hil.lcm_url!r}")
    for key in ("publish_delay_s", "sample_offset_s", "estimator_offset_s", "controller_offset_s",
                "base_state_wait_s", "actuation_delay_s", "start_delay_s", "follower_pacing_lead_s",
                "spin_before_sample_s", "world_spin_before_sample_s", "poll_period_s"):
        value = getattr(hil, key)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ScenarioError(f"hil.{key} must be non-negative, got {value!r}")
    value = hil.ready_timeout_s
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ScenarioError(f"hil.ready_timeout_s must be positive, got {value!r}")
    if hil.controller_offset_s < hil.estimator_offset_s:
        raise ScenarioError("hil.controller_offset_s must not be before hil.estimator_offset_s")
    for key in ("world_cpus", "follower_cpus"):
        cpus = getattr(hil, key)
        if not (isinstance(cpus, list) and all(isinstance(c, int) and not isinstance(c, bool) and c >= 0
                                               for c in cpus)):
            raise ScenarioError(f"hil.{key} must be a list of CPU numbers (non-negative integers), got {cpus!r}")
    p = hil.realtime_priority
    if not (isinstance(p, int) and not isinstance(p, bool) and 0 <= p <= 99):
        raise ScenarioError(f"hil.realtime_priority must be an integer from 0 to 99, got {p!r}")


FAULT_KINDS = ("dropout", "spurious", "occlusion", "delay", "heading_flip", "outlier", "garbage",
               "solver_fail", "nan_target")


def _validate_faults(sensor: "SensorConfig") -> None:
    """The `sensor.faults` list."""
    for i, f in enumerate(sensor.faults):
        key = f"sensor.faults[{i}]"
        if f.kind not in FAULT_KINDS:
            raise ScenarioError(f"{key}.kind must be one of {', '.join(FAULT_KINDS)}, got {f.kind!r}")
        for name in ("start_s", "duration_s", "size"):
            if not math.isfinite(getattr(f, name)):
                raise ScenarioError(f"{key}.{name} must be finite, got {getattr(f, name)!r}")
        if f.start_s < 0 or not f.duration_s > 0:
            raise ScenarioError(f"{key}: start_s must be >= 0 and duration_s positive, got {f.start_s}, {f.duration_s}")
        if f.kind == "spurious" and (sensor.kind != "lrf_scan" or not 0 < f.size <= 1):
            raise ScenarioError(f"{key}: spurious needs sensor.kind lrf_scan and size (share of beams) in (0, 1], got {sensor.kind}, {f.size}")
        if f.kind == "delay" and not 0 <= f.size <= 1.0:
            raise ScenarioError(f"{key}: delay size must be in [0, 1] s, got {f.size}")
        if f.kind == "occlusion" and f.leg not in ("left", "right"):
            raise ScenarioError(f"{key}.leg must be left or right, got {f.leg!r}")


def resolve_scenario_path(name_or_path: str) -> Path:
    """A shipped scenario's file from its name, or the given path."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or os.sep in str(name_or_path):
        if not candidate.is_file():
            raise ScenarioError(f"{name_or_path}: no such scenario file")
        return candidate
    shipped = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not shipped.is_file():
        shipped_names = sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
        close = difflib.get_close_matches(str(name_or_path), shipped_names, n=1, cutoff=0.6)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ScenarioError(f"{name_or_path}: no such scenario ({hint}shipped: {', '.join(shipped_names)})")
    return shipped


def _parse_override(text: str):
    if "=" not in text:
        raise ScenarioError(f"expected key.path=value, got {text!r}")
    key, value = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ScenarioError("empty key")
    try:
        parsed = _yaml_load(value) if value.strip() else ""
    except yaml.YAMLError as e:
        raise ScenarioError(f"{key}: value is not YAML ({str(e).splitlines()[0]})") from None
    return key.split("."), parsed


def _apply_override(tree: dict, path: List[str], value, template) -> None:
    """Sets tree[path] = value, checking that the path exists in the dataclass template."""
    node = tree
    obj = template
    for i, part in enumerate(path):
        if not _is_section(obj) or part not in _field_names(obj):
            if not _is_section(obj):
                raise ScenarioError(f"{'.'.join(path[:i])} is not a section")
            raise ScenarioError(f"no such key {'.'.join(path[: i + 1])!r}"
                                + _did_you_mean(path, i, template))
        obj = getattr(obj, part)
        if i == len(path) - 1:
            node[part] = value
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"{'.'.join(path[: i + 1])} is not a section")


def _did_you_mean(path: List[str], i: int, template) -> str:
    """" (did you mean 'controller.N'?)" for a key path whose part i is unknown: the closest
    name there, and the rest of the path where it exists in that section."""
    node = template
    for part in path[:i]:
        node = getattr(node, part)
    close = difflib.get_close_matches(path[i], sorted(_field_names(node)), n=1, cutoff=0.6)
    if not close:
        return ""
    fixed, node = path[:i] + close, getattr(node, close[0])
    for part in path[i + 1:]:
        if not (_is_section(node) and part in _field_names(node)):
            break
        fixed.append(part)
        node = getattr(node, part)
    return f" (did you mean '{'.'.join(fixed)}'?)"


def _field_names(template):
    """Field names of a dataclass or of a Drake bound struct (which lists `__fields__`)."""
    if dataclasses.is_dataclass(template):
        return {f.name for f in dataclasses.fields(template)}
    return {f.name for f in getattr(type(template), "__fields__", ())}


def _is_section(value) -> bool:
    return dataclasses.is_dataclass(value) or hasattr(type(value), "__fields__")


# The keys whose value is a list of sections: (the section's class, what its items are called).
_LIST_ITEMS = {
    "sensor.faults": (FaultConfig, "faults"),
    "sensor.lrf.room.walls": (WallConfig, "walls"),
    "sensor.lrf.room.tables": (TableConfig, "tables"),
    "sensor.lrf.room.passers": (PasserConfig, "passers-by"),
}


def _check_keys(tree: dict, template, prefix: str = "") -> None:
    """Names the first key of `tree` that the section `template` does not have."""
    names = _field_names(template)
    for key, value in tree.items():
        if key not in names:
            where = f"section {prefix[:-1]!r}" if prefix else "the top level"
            close = difflib.get_close_matches(str(key), sorted(names), n=1, cutoff=0.6)
            hint = f"did you mean '{prefix}{close[0]}'? " if close else ""
            raise ScenarioError(f"unknown key '{prefix}{key}' in {where} ({hint}known: {', '.join(sorted(names))})")
        child = getattr(template, key)
        item_type = _LIST_ITEMS.get(f"{prefix}{key}")
        if item_type is not None and value is not None:  # a list of sections: each item's keys
            noun = item_type[1]
            if not isinstance(value, list):
                raise ScenarioError(f"{prefix}{key} must be a list of {noun}, got {value!r}")
            for i, item in enumerate(value):
                if not isinstance(item, dict):
                    raise ScenarioError(f"{prefix}{key}[{i}] must be a mapping, got {item!r}")
                _check_keys(item, item_type[0](), f"{prefix}{key}[{i}].")
            continue
        if _is_section(child):
            if not isinstance(value, dict):
                raise ScenarioError(f"{prefix}{key} must be a section (a mapping), got {value!r}")
            _check_keys(value, child, f"{prefix}{key}.")
        else:
            _check_type(f"{prefix}{key}", value, child)


def _check_type(key: str, value, default) -> None:
    """A leaf value of the type of its default (named in the error; ints accepted for floats)."""
    number = (int, float)
    if default is None or value is None:
        return
    if isinstance(default, bool):
        ok, want = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, want = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(default, float):
        ok, want = isinstance(value, number) and not isinstance(value, bool), "a number"
    elif isinstance(default, str):
        ok, want = isinstance(value, str), "a string"
    elif isinstance(default, list):
        ok, want = isinstance(value, list), "a list"
        if ok and default and isinstance(default[0], float):
            ok, want = all(isinstance(v, number) and not isinstance(v, bool) for v in value), "a list of numbers"
    else:
        return
    if not ok:
        raise ScenarioError(f"{key}: expected {want} for '{key.rsplit('.', 1)[-1]}', got {value!r}")


def read_yaml_mapping(path: Path, error=ScenarioError, allow_empty: bool = True) -> dict:
    """The top-level mapping of a YAML file; `error` with one line naming the file otherwise.

    Args:
        path: the file.
        error: the exception class to raise (ScenarioError, SweepError, ...).
        allow_empty: an empty file is an empty mapping (else an error).
    """
    try:
        text = path.read_text()
    except OSError as e:
        raise error(f"{path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text (UTF-8) file") from None
    if not allow_empty and not text.strip():
        raise error(f"{path}: empty file")
    try:
        tree = _yaml_load(text)
    except yaml.YAMLError as e:
        raise error(f"{path}: malformed YAML: {' '.join(str(e).split())}") from None
    if tree is None:
        tree = {}
    if not isinstance(tree, dict):
        raise error(f"{path}: expected a mapping of sections at the top level")
    return tree


@dataclasses.dataclass(frozen=True)
class Override:
    """A `key.path=value` override and where it came from (for the error that names it).

    Attributes:
        text: "key.path=value", the value parsed as YAML.
        source: how the user gave it, e.g. "--duration -1"; empty: "--set <text>".
    """

    text: str
    source: str = ""

    @property
    def key(self) -> str:
        return self.text.split("=", 1)[0].strip()

    @property
    def origin(self) -> str:
        return self.source or f"--set {self.text}"


def _as_override(item) -> Override:
    return item if isinstance(item, Override) else Override(str(item))


def _typed(tree: dict) -> "ScenarioConfig":
    """The ScenarioConfig of a checked tree, validated (ScenarioError without a location)."""
    try:
        config = yaml_load_typed(schema=ScenarioConfig, data=yaml.safe_dump(tree))
    except (RuntimeError, ValueError, TypeError, AssertionError, KeyError) as e:
        raise ScenarioError(" ".join(str(e).split())) from None
    validate(config)
    return config


def _culprit(message: str, overrides: List[Override]) -> Optional[Override]:
    """The override a validation message is about: the last one whose key the message names
    (the message starts with the key, e.g. "controller.N must be positive")."""
    first = message.split(" ", 1)[0].rstrip(":")
    for item in reversed(overrides):
        key = item.key
        if first == key or first.startswith(key + ".") or first.startswith(key + "[") \
                or key.startswith(first + "."):
            return item
    return overrides[-1] if len(overrides) == 1 else None


def load_scenario(name_or_path: str, overrides: Optional[List] = None) -> ScenarioConfig:
    """Loads a scenario by shipped name or file path, with `key.path=value` overrides.

    Args:
        name_or_path: a shipped scenario's name (e.g. "sim-velocity") or a YAML file.
        overrides: strings "key.path=value" (the value parsed as YAML), or `Override`s that
            also say where they came from.

    Returns:
        The validated ScenarioConfig.

    Raises:
        ScenarioError: with a one-line message naming where the bad value came from: the
            file, or the override (`--set ...`, `--duration ...`) that made it bad.
    """
    path = resolve_scenario_path(name_or_path)
    tree = read_yaml_mapping(path, ScenarioError)
    tree.setdefault("name", path.stem)
    template = ScenarioConfig()
    items = [_as_override(o) for o in overrides or []]
    # The file alone first: a problem there is the file's, whatever the overrides say.
    try:
        _check_keys(tree, template)
        config = _typed(tree)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
    if items:
        for item in items:
            try:
                key_path, value = _parse_override(item.text)
                _apply_override(tree, key_path, value, template)
            except ScenarioError as e:
                raise ScenarioError(f"{item.origin}: {e}") from None
        try:
            _check_keys(tree, template)
            config = _typed(tree)
        except ScenarioError as e:
            culprit = _culprit(str(e), items)
            where = culprit.origin if culprit else "the overrides (" + ", ".join(i.origin for i in items) + ")"
            raise ScenarioError(f"{where} (on {path.name}): {e}") from None
    if config.leader.kind == "recorded":
        _cap_at_recording(config)
    return config


def _cap_at_recording(config: ScenarioConfig) -> None:
    """leader.kind recorded: checks the trajectory file (a bad one is a ScenarioError naming
    it) and caps sim.duration_s at the recording's length."""
    from diagrams.trajectory_csv import TrajectoryError, read_trajectory_csv

    if not config.leader.trajectory:
        raise ScenarioError("leader.kind recorded needs leader.trajectory (a trajectory CSV)")
    try:
        trajectory = read_trajectory_csv(config.leader.trajectory)
    except TrajectoryError as e:
        raise ScenarioError(f"leader.trajectory: {e}") from None
    config.sim.duration_s = min(config.sim.duration_s, float(trajectory.t[-1] - trajectory.t[0]))


def dump_scenario(config: ScenarioConfig) -> str:
    """The resolved scenario as YAML text that `load_scenario` reads back."""
    return yaml_dump_typed(config)
