"""The float fast paths of systems/lipm.py equal the numpy functions they stand for."""

import math

import numpy as np

from systems import lipm


def test_float_wrapping_equals_numpy_bit_for_bit():
    rng = np.random.default_rng(0)
    angles = np.concatenate([rng.uniform(-50.0, 50.0, 20000), [0.0, math.pi, -math.pi, 3 * math.pi, -1e-300,
                                                                  2 * math.pi, 1e6 + 0.3]])
    refs = np.concatenate([rng.uniform(-50.0, 50.0, 20000), [0.0, 0.0, 0.0, math.pi, 0.0, -math.pi, -2.0]])
    for a, r in zip(angles.tolist(), refs.tolist()):
        assert lipm.wrap_angle_float(a) == lipm.wrap_angle(a)
        assert lipm.unwrap_near_float(a, r) == float(lipm.unwrap_near(a, r))
    assert lipm.wrap_angle_float(-math.pi) == math.pi  # (-pi, pi]
