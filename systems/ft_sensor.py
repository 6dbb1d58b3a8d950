"""The robot's force/torque sensor at its hand: the hold's wrench on the robot, sampled and noisy.

A commercial 6-axis sensor of the size a hand of a partner robot carries: the ATI Mini45
(ATI Industrial Automation, Mini45 F/T transducer, calibration SI-145-5, datasheet figures:
sensing range +-145 N in F_x, F_y and +-5 N m in T_z; resolution 1/16 N in force and
1/752 N m in torque with ATI's Net F/T electronics, which output up to 7 kHz). Only the
planar part is modelled (F_x, F_y, T_z). Defaults: sampled at 1 kHz (the rate of a typical
robot's force loop, well within the sensor's), white Gaussian noise of one resolution step
(1/16 N, 1/752 N m) per axis; the readings held between samples. Range saturation is
modelled (the reading is clipped at the sensing range).

How far these figures are verified: ATI's own Mini45 page (ati-ia.com, "Ranges and
Resolutions") could not be retrieved here. Public third-party documents quoting it agree on
SI-145-5: +-145 N in F_x, F_y (+-290 N in F_z), resolution 1/16 N in force, and 1/752 N m
in torque; they also say what ATI's resolution is: the smallest step after dropping four
counts of noise, not a noise standard deviation, so one resolution step as the noise is a
proxy (one such lab measured, on 20 ms averages at 2 kHz, 0.002 N laterally: about 0.013 N a
sample, five times below the 1/16 N used here: the model's noise is on the safe side). The
+-5 N m in T_z and the Net F/T's 7 kHz are quoted from memory and not verified.

The sensor's noise is isotropic in F_x, F_y, so it is added in W directly (the same
distribution as in the sensor's own frame rotated into W). The randomness comes from a
Drake `RandomSource` ("FtNoise") wired by `add_ft_sensor`, re-seeded by
`SetRandomContext`, as for the mocap (systems/mocap_sensor.py explains why).
"""


import dataclasses
import math

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import RandomSource

FT_MINI45_FORCE_RESOLUTION_N = 1.0 / 16.0  # ATI Mini45 SI-145-5, Net F/T
FT_MINI45_TORQUE_RESOLUTION_NM = 1.0 / 752.0  # ATI Mini45 SI-145-5, Net F/T
FT_MINI45_FORCE_RANGE_N = 145.0  # F_x, F_y
FT_MINI45_TORQUE_RANGE_NM = 5.0  # T_z (from memory, not verified)


@dataclasses.dataclass
class FtSensorConfig:
    """The `hold.sensor` section: the robot's force/torque sensor (ATI Mini45 defaults)."""

    period_s: float = 0.001  # 1 kHz
    offset_s: float = 0.0
    force_noise_std_n: float = FT_MINI45_FORCE_RESOLUTION_N
    torque_noise_std_nm: float = FT_MINI45_TORQUE_RESOLUTION_NM
    force_range_n: float = FT_MINI45_FORCE_RANGE_N
    torque_range_nm: float = FT_MINI45_TORQUE_RANGE_NM

    def validate(self) -> None:
        """Raises ValueError naming the first unusable value (`hold.sensor.` keys)."""
        for key in ("period_s", "force_range_n", "torque_range_nm"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"hold.sensor.{key} must be positive, got {value!r}")
        for key in ("offset_s", "force_noise_std_n", "torque_noise_std_nm"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"hold.sensor.{key} must be non-negative, got {value!r}")


def measure_wrench(wrench, standard_normals, config: FtSensorConfig) -> np.ndarray:
    """The reading (3,) of a true wrench (F_x N, F_y N, tau_z N m): noise added, clipped at
    the sensing range."""
    std = np.array([config.force_noise_std_n, config.force_noise_std_n, config.torque_noise_std_nm])
    limit = np.array([config.force_range_n, config.force_range_n, config.torque_range_nm])
    reading = np.asarray(wrench, float) + std * np.asarray(standard_normals, float)
    return np.clip(reading, -limit, limit)


class FtSensor(LeafSystem):
    """The force/torque sensor on the robot's hand, periodic at config.period_s (offset
    config.offset_s).

    Input ports: `wrench` 3 (F_x N, F_y N, tau_z N m: the true wrench on the robot at its
    hand, W), `noise` 3 (standard normals; from the RandomSource of `add_ft_sensor`;
    unconnected: no noise).
    Output port: `measured_wrench` 3 (N, N, N m, W), a state output port: the last sample,
    held; zero before the first.
    """

    def __init__(self, config: FtSensorConfig):
        super().__init__()
        self.set_name("FtSensor")
        self._config = config
        self._wrench = self.DeclareVectorInputPort("wrench", 3)
        self._noise = self.DeclareVectorInputPort("noise", 3)
        self._state = self.DeclareDiscreteState(3)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period_s, config.offset_s, self._sample)
        self.DeclareStateOutputPort("measured_wrench", self._state)

    def _sample(self, context, discrete_state):
        normals = self._noise.Eval(context) if self._noise.HasValue(context) else np.zeros(3)
        discrete_state.set_value(self._state, measure_wrench(self._wrench.Eval(context), normals, self._config))


def add_ft_sensor(builder, config: FtSensorConfig) -> FtSensor:
    """Adds an `FtSensor` and its noise source (a RandomSource named "FtNoise")."""
    sensor = builder.AddSystem(FtSensor(config))
    noise = builder.AddSystem(RandomSource(RandomDistribution.kGaussian, 3, config.period_s))
    noise.set_name("FtNoise")
    builder.Connect(noise.get_output_port(0), sensor.GetInputPort("noise"))
    return sensor
