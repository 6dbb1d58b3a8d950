"""The `lrf_scan` sensor (paper Sect. VI), world side: four laser scanners on the robot.

Every `sensor.period_s` (0.028 s, the UBG-04LX-F01's scan time) the `LrfScanner` casts the
four scans of `systems/lrf_scan.py` from the robot's current pose against the leader (the
waist ellipse turning with the leader's heading, a leg circle at each foot) and outputs what
a real robot's scanner drivers deliver: the ranges, the robot pose the scan was taken from
(a real robot pairs each scan with its odometry at the scan's time stamp) and that time
stamp. The perception that turns scans into measured poses runs on the robot's computer:
`systems.scan_perception.ScanPerception`, inside the follower diagram (diagrams/follower.py).

The room. `sensor.lrf.room` (`systems/room.py`: walls, tables, passers-by; empty by default)
is cast with the leader at each scan's time, in W, from the scanners' poses on the moving
robot: the waist scanners see what crosses their plane (walls, a passer-by's waist), the leg
scanners theirs (walls, table legs, a passer-by's legs). An empty room casts exactly what the
leader alone gives (same numbers, same random draws). The passer-by's truth is not a port:
it is the pure function `systems.room.passer_waist(passer, t)` of the scenario's room and the
scan time (this block's `scan_time` output; in a run's log.npz the second column of
`measurement_status`, the time of the scan each row's `lrf_scan` and measurement come from),
e.g. `passers_truth(config.sensor.lrf.room, log["measurement_status"][:, 1])`.

Faults. The scan-level faults of `sensor.faults` (systems/faults.py) are the world's and
act here: "delay" (the scanner sees the leader's truth of `size` s ago; the room stays at
the scan's time), "occlusion" (a leg leaves the ray casting), "spurious" (random ranges).
The measurement-level ones act where the measurement is made, in the perception (see
`systems.scan_perception`).

Pure functions carry the math (`lrf_setup`, `cast_lrf_scan`, `flatten_scans`,
`unflatten_scans`, `generator_from_uniforms`), so a test or an analysis can reproduce the
block's stream without Drake; the `LrfScanner` LeafSystem only declares ports, state and
the periodic event and calls them. `systems.mocap_sensor.add_sensor` builds it for sensor.kind
`lrf_scan`.

Randomness. pydrake 1.51 does not call a Python `SetRandomState` override, so (as the mocap
mode does with standard normals) a Drake `RandomSource` (kUniform, `SEED_SIZE` values a
period) feeds the `noise_seed` input; each scan builds a numpy Generator from those uniforms
(`generator_from_uniforms`) for its range noise and drop-outs. `RandomSource` re-seeds
itself in `diagram.SetRandomContext(context, RandomGenerator(seed))`, so runs are
reproducible and seed-dependent. Left unconnected, the block draws the uniforms from a numpy
Generator in its abstract state, seeded by the constructor's `seed`.
"""


import dataclasses
import functools
import math
from typing import TYPE_CHECKING, Dict, List, Optional, Tuple

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.primitives import RandomSource

from systems import faults as _faults
from systems import room as _room
from systems.lrf_scan import LeaderBody, LrfMountConfig, ScannerParams, simulate_scans
from systems.perception import PerceptionConfig
from systems.room import RoomConfig

if TYPE_CHECKING:  # the sensor section lives with the mocap sensor, which imports this module
    from systems.mocap_sensor import SensorConfig

# Uniforms per scan from which the scan's numpy Generator is seeded.
SEED_SIZE = 2


@dataclasses.dataclass
class LrfSensorConfig:
    """The `lrf_scan` sensor (Sect. VI): four Hokuyo scanners on the robot, perception on them.

    Mounts are flat lists of (x m, y m, yaw deg) triples in the robot frame (which follows
    p_h; the leader stands at about (-d, 0) and the scanners look along -x, yaw 180 deg);
    see systems/lrf_scan.py (`LrfMountConfig`, `LeaderBody`, `ScannerParams`) and
    systems/lrf_scan_sensor.py. Waist and leg sizes are the truth leader's; the perception
    keeps its nominal prior.
    """

    waist_mounts: List[float] = dataclasses.field(
        default_factory=lambda: [-0.08, 0.12, 180.0, -0.08, -0.12, 180.0])  # (x m, y m, yaw deg) each
    leg_mounts: List[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.22, 180.0, 0.0, -0.22, 180.0])  # (x m, y m, yaw deg) each
    waist_depth_m: float = 0.25  # truth waist section, along the heading (ANSUR II male, rounded)
    waist_breadth_m: float = 0.32  # across the heading
    leg_radius_m: float = 0.04  # lower leg at the leg scanners' height
    range_noise_scale: float = 1.0  # times the datasheet-derived range noise (0 = ideal ranges)
    dropout_probability: float = 0.002  # random low-intensity error return per hit beam
    # Perception: constant-velocity Kalman smoothing of the fitted waist pose, white-acceleration
    # std per axis (m/s^2, m/s^2, deg/s^2); zeros = off (the raw per-scan fit).
    waist_filter_accel_std: List[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    # ... and a second model of a partner who stands (systems/pose_smoother.py): the std of
    # his sway's speed (m/s, m/s, deg/s); zeros = the one constant-velocity model above.
    waist_filter_still_speed_std: List[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    room: RoomConfig = dataclasses.field(default_factory=RoomConfig)  # what else the scanners see, in W (systems/room.py): walls, tables, passers-by; empty = the leader alone


def _mounts_from_flat(values, key: str) -> Tuple[Tuple[float, float, float], ...]:
    v = [float(x) for x in values]
    if len(v) == 0 or len(v) % 3 != 0:
        raise ValueError(f"sensor.lrf.{key} must hold (x m, y m, yaw deg) triples, got {len(v)} numbers")
    return tuple((v[i], v[i + 1], math.radians(v[i + 2])) for i in range(0, len(v), 3))


def lrf_setup(config: LrfSensorConfig) -> Tuple[LrfMountConfig, LeaderBody, PerceptionConfig]:
    """The scan model and the perception of a `sensor.lrf` section (degrees -> radians).

    Returns:
        (mounts, body, perception_config): the scanners as mounted (their model carrying the
        noise scale and drop-out probability), the truth leader's cross-sections, and the
        perception tuned to the same mounts (its nominal body prior is `LeaderBody()`).
    """
    for key in ("waist_depth_m", "waist_breadth_m", "leg_radius_m"):
        if not getattr(config, key) > 0:
            raise ValueError(f"sensor.lrf.{key} must be positive, got {getattr(config, key)!r}")
    if not (config.range_noise_scale >= 0 and 0 <= config.dropout_probability <= 1):
        raise ValueError("sensor.lrf.range_noise_scale must be >= 0 and dropout_probability in [0, 1]")
    base = ScannerParams()
    scanner = dataclasses.replace(
        base, sigma_per_accuracy=base.sigma_per_accuracy * config.range_noise_scale,
        p_dropout=config.dropout_probability)
    mounts = LrfMountConfig(
        waist_mounts=_mounts_from_flat(config.waist_mounts, "waist_mounts"),
        leg_mounts=_mounts_from_flat(config.leg_mounts, "leg_mounts"),
        scanner=scanner,
    )
    body = LeaderBody(waist_depth_m=config.waist_depth_m, waist_breadth_m=config.waist_breadth_m,
                      leg_radius_m=config.leg_radius_m)
    acc = [float(v) for v in config.waist_filter_accel_std]
    if len(acc) != 3 or min(acc) < 0:
        raise ValueError("sensor.lrf.waist_filter_accel_std must be 3 non-negative numbers")
    still = [float(v) for v in config.waist_filter_still_speed_std]
    if len(still) != 3 or min(still) < 0:
        raise ValueError("sensor.lrf.waist_filter_still_speed_std must be 3 non-negative numbers")
    if max(still) > 0 and min(acc) <= 0:
        raise ValueError("sensor.lrf.waist_filter_still_speed_std needs waist_filter_accel_std on every axis "
                         "(the moving model)")
    perception = PerceptionConfig(mounts=mounts,
                                  waist_filter_accel_std=(acc[0], acc[1], math.radians(acc[2])),
                                  waist_filter_still_speed_std=(still[0], still[1], math.radians(still[2])))
    return mounts, body, perception


def lrf_room(config: LrfSensorConfig) -> Optional[_room.Room]:
    """The checked room of a `sensor.lrf` section (`systems.room.Room`), None when it is empty
    (the scanners then cast the leader alone, exactly as before rooms existed).

    Raises:
        ValueError: one line naming the bad key (sensor.lrf.room.walls[0].height_m ...).
    """
    room = _room.room_from_config(config.room, "sensor.lrf.room")
    return None if room.is_empty() else room


def scan_names(mounts: LrfMountConfig):
    """Scanner names in the order of the flattened `scan` output: waist_0.., then legs_0.."""
    return list(mounts.named_mounts().keys())


def flatten_scans(scans: Dict[str, np.ndarray], mounts: LrfMountConfig) -> np.ndarray:
    """Ranges of all scanners, concatenated in `scan_names` order: (n_scanners * n_beams,)."""
    return np.concatenate([np.asarray(scans[name], dtype=float) for name in scan_names(mounts)])


def unflatten_scans(flat: np.ndarray, mounts: LrfMountConfig) -> Dict[str, np.ndarray]:
    """Inverse of `flatten_scans` (also for (K, n) logged rows: returns (K, n_beams) each)."""
    flat = np.asarray(flat, dtype=float)
    n = mounts.scanner.n_beams
    return {name: flat[..., i * n:(i + 1) * n] for i, name in enumerate(scan_names(mounts))}


def generator_from_uniforms(u) -> np.random.Generator:
    """A numpy Generator seeded from uniforms in [0, 1) (32 bits taken from each)."""
    words = [int(min(max(float(x), 0.0), 1.0 - 1e-16) * 2**32) for x in np.atleast_1d(u)]
    return np.random.default_rng(words)


def cast_lrf_scan(
    robot_pose,
    waist_pose,
    left_foot,
    right_foot,
    mounts: LrfMountConfig,
    body: LeaderBody,
    rng: Optional[np.random.Generator],
    t: Optional[float] = None,
    faults=(),
    room: Optional[_room.Room] = None,
) -> Dict[str, np.ndarray]:
    """One scan instant: the four scans (world side; the perception is `LrfPerception.update`).

    Args:
        robot_pose: (3,) the robot (controlled frame) in W; the scanners ride on it.
        waist_pose: (3,) true waist (x, y, heading) W; the waist ellipse turns with it.
        left_foot, right_foot: (>=2,) true feet W; a leg circle stands on each.
        mounts, body: from `lrf_setup`.
        rng: noise and drop-outs of this scan (None: ideal ranges).
        t: scan time [s] (for the faults and the room's passers-by).
        faults: active `sensor.faults` entries of kind occlusion / spurious (systems/faults.py).
        room: the room (`lrf_room`), cast at time t; None: the leader alone.

    Returns:
        {scanner name: ranges (n_beams,)}.
    """
    rp = np.asarray(robot_pose, dtype=float)
    if faults:
        left_foot, right_foot, _ = _faults.occluded_feet(t, left_foot, right_foot, faults)
    scene = None  # the leader alone
    if room is not None:
        if t is None:
            raise ValueError("cast_lrf_scan needs the scan time t to cast a room (its passers-by move)")
        scene = functools.partial(_room.scene_shapes, room, float(t))  # plane height -> shapes at t
    scans = simulate_scans(rp, waist_pose, np.asarray(left_foot, dtype=float)[:2],
                           np.asarray(right_foot, dtype=float)[:2], mounts, rng=rng, body=body,
                           scene=scene)
    if faults:
        scans = _faults.corrupt_scans(scans, t, faults, rng if rng is not None else np.random.default_rng(0),
                                      mounts.scanner)
    return scans


# The scanner's discrete state: [ranges (n), scan pose (3), scan time (1)].
NO_SCAN_TIME_S = -np.inf  # the `scan_time` before the first scan


class LrfScanner(LeafSystem):
    """Four laser scanners on the robot looking at the leader (sensor.kind lrf_scan, world side).

    Periodic unrestricted update every `sensor.period_s` from `sensor.offset_s`: casts the
    scans (`cast_lrf_scan`) against the leader and the room (`sensor.lrf.room`, at the scan's
    time) with the scan-level faults (delay, occlusion, spurious).

    Input ports: `waist_pose` 3, `left_foot` 3, `right_foot` 3 (truth, W), `robot_pose` 3
    (x m, y m, theta rad W: the base's pose; the scanners ride on it), `noise_seed` 2
    (uniforms in [0, 1) from the RandomSource that `add_lrf_scan_sensor` adds; optional, see
    the module docstring).
    Output ports (held between scans; what a robot's scanner drivers deliver):
      - `scan` (n_scanners * n_beams; 4 x 682 = 2728 with the default mounts) [m]: the
        ranges of the last scan, flattened scanner after scanner in the order waist_0,
        waist_1, legs_0, legs_1, each scanner's beams from its first step (AMIN, -119.5 deg,
        clockwise-most) to its last (AMAX); values below 0.02 m are SCIP error codes * 1e-3
        (`systems/lrf_scan.py`). `unflatten_scans` splits a row back. Zeros before the first.
      - `scan_pose` 3 (x m, y m, theta rad W, theta continuous): the robot's pose when the
        scan was taken (the odometry a real robot pairs with the scan's time stamp).
      - `scan_time` 1 [s]: the scan's time stamp; -inf (`NO_SCAN_TIME_S`) before the first.
    """

    def __init__(self, config: "SensorConfig", seed: int = 0):
        super().__init__()
        self.set_name("LrfScanner")
        if config.kind != "lrf_scan":
            raise ValueError(f"LrfScanner needs sensor.kind 'lrf_scan', got {config.kind!r}")
        self._config = config
        self._mounts, self._body, _ = lrf_setup(config.lrf)
        self._room = lrf_room(config.lrf)
        self._n_scan = len(scan_names(self._mounts)) * self._mounts.scanner.n_beams
        self._waist_in = self.DeclareVectorInputPort("waist_pose", 3)
        self._lfoot_in = self.DeclareVectorInputPort("left_foot", 3)
        self._rfoot_in = self.DeclareVectorInputPort("right_foot", 3)
        self._robot_in = self.DeclareVectorInputPort("robot_pose", 3)
        self._seed_in = self.DeclareVectorInputPort("noise_seed", SEED_SIZE)
        n = self._n_scan
        initial = np.zeros(n + 4)
        initial[-1] = NO_SCAN_TIME_S
        self._scan_index = self.DeclareDiscreteState(initial)
        self._rng_index = self.DeclareAbstractState(AbstractValue.Make(np.random.default_rng(int(seed))))
        # Injected faults (sensor.faults, systems/faults.py); a delay needs the truth's history.
        self._faults = list(config.faults)
        self._delay_index = None
        if _faults.max_delay(self._faults) > 0:
            self._delay_index = self.DeclareAbstractState(AbstractValue.Make(
                _faults.DelayLine(_faults.max_delay(self._faults), config.period_s)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period_s, config.offset_s, self._sample)
        for name, rows in (("scan", slice(0, n)), ("scan_pose", slice(n, n + 3)), ("scan_time", slice(n + 3, n + 4))):
            self.DeclareVectorOutputPort(name, rows.stop - rows.start, self._out(rows),
                                         prerequisites_of_calc={self.xd_ticket()})

    @property
    def config(self) -> "SensorConfig":
        return self._config

    @property
    def mounts(self) -> LrfMountConfig:
        return self._mounts

    @property
    def body(self) -> LeaderBody:
        return self._body

    @property
    def room(self) -> Optional[_room.Room]:
        """The room the scanners see (None: the leader alone)."""
        return self._room

    @property
    def scan_size(self) -> int:
        """Ranges in the `scan` output (n_scanners * n_beams)."""
        return self._n_scan

    def get_noise_input_port(self):
        return self._seed_in

    def _out(self, rows: slice):
        def calc(context, output: BasicVector):
            output.SetFromVector(context.get_discrete_state(self._scan_index).value()[rows])

        return calc

    def _sample(self, context, state):
        if self._seed_in.HasValue(context):
            uniforms = self._seed_in.Eval(context)
        else:
            uniforms = state.get_mutable_abstract_state(self._rng_index).get_value().random(SEED_SIZE)
        t = context.get_time()
        truth = (self._waist_in.Eval(context), self._lfoot_in.Eval(context), self._rfoot_in.Eval(context))
        if self._delay_index is not None:
            line = state.get_mutable_abstract_state(self._delay_index).get_value()
            truth = _faults.delayed_truth(t, *truth, self._faults, line)
        pose = self._robot_in.Eval(context)
        scans = cast_lrf_scan(pose, *truth, self._mounts, self._body, generator_from_uniforms(uniforms), t,
                              _faults.active(self._faults, t), self._room)
        state.get_mutable_discrete_state(self._scan_index).set_value(
            np.concatenate([flatten_scans(scans, self._mounts), pose, [t]]))


def add_lrf_scan_sensor(builder, sensor_config: "SensorConfig", seed: int = 0) -> LrfScanner:
    """Adds the LrfScanner and its seed source (a RandomSource named "SensorNoise",
    kUniform, re-seeded by `SetRandomContext`) to a DiagramBuilder. Returns the scanner."""
    sensor = builder.AddSystem(LrfScanner(sensor_config, seed=seed))
    noise = builder.AddSystem(RandomSource(RandomDistribution.kUniform, SEED_SIZE, sensor_config.period_s))
    noise.set_name("SensorNoise")
    builder.Connect(noise.get_output_port(0), sensor.get_noise_input_port())
    return sensor
