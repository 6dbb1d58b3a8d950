"""VectorLayout and FloatWriter (systems/state_vector.py), and the estimator's layout: every
named group of the core's state vector holds what the core's accessors say, and the vector
round-trips through a fresh core."""

import dataclasses

import numpy as np
import pytest

from diagrams.params import estimator_params
from diagrams.scenario import load_scenario
from systems.estimator import OUTPUTS, EstimatorCore
from systems.leader import generate_leader_motion
from systems.mocap_sensor import sample_motion
from systems.state_vector import FloatWriter, VectorLayout


def test_layout_names_fields_and_slices():
    layout = VectorLayout("L", [("a", 1), ("b", 3), ("empty", 0), ("c", 2)])
    assert layout.size == 6 and layout.groups == ("a", "b", "empty", "c")
    assert layout.slices == {"a": slice(0, 1), "b": slice(1, 4), "empty": slice(4, 4), "c": slice(4, 6)}
    assert layout.view.get_fields() == ("a", "b_0", "b_1", "b_2", "c_0", "c_1")
    v = np.arange(6.0)
    view = layout.view(v)
    assert view.a == 0.0 and view.b_2 == 3.0 and view.c_0 == 4.0
    view.c_1 = -1.0  # a view, not a copy
    assert v[5] == -1.0
    assert layout.span("b", "c") == slice(1, 6)


def test_float_writer_writes_the_slice_exactly():
    a = np.zeros(8)
    FloatWriter(a, slice(2, 5)).write(1.5, -2.0, np.pi)
    np.testing.assert_array_equal(a, [0, 0, 1.5, -2.0, np.pi, 0, 0, 0])
    with pytest.raises(ValueError):
        FloatWriter(np.zeros(4, dtype=np.float32), slice(0, 2))


def test_the_cores_named_state_holds_what_its_accessors_say_and_round_trips():
    config = load_scenario("sim-velocity")
    params = dataclasses.replace(estimator_params(config), keep_baseline=True)
    motion = generate_leader_motion(config.leader, seed=2, duration_s=4.0)
    meas = sample_motion(motion.t, motion.waist_pose, motion.left_foot, motion.right_foot, config.sensor,
                         rng=np.random.default_rng(2))
    core = EstimatorCore(params)
    status = np.zeros(2)
    checked_ss = 0
    for k in range(len(meas["t"])):
        status[:] = (1.0, meas["t"][k])
        core.step(meas["t"][k] + 0.001, meas["waist"][k], meas["feet"][k], status)
        if k % 37 != 5:
            continue
        v = core.state_vector()
        L = core.layout
        view = L.view(v)
        assert view.initialised == 1.0 and bool(view.ekf_active) == core.ekf_active
        np.testing.assert_array_equal(v[L.slices["x"]], core.x)
        np.testing.assert_array_equal(v[L.slices["P"]].reshape(6, 6), core.P)
        np.testing.assert_array_equal([view.cop_0, view.cop_1], core.cop)
        np.testing.assert_array_equal(v[L.slices["gate"]], core.gate.state_values())
        for name in OUTPUTS:
            np.testing.assert_array_equal(v[L.slices[name]], np.ravel(getattr(core, name)))
        checked_ss += core.ekf_active
        fresh = EstimatorCore(params)
        fresh.load_state_vector(v)
        np.testing.assert_array_equal(fresh.state_vector(), v)
    assert checked_ss > 2
