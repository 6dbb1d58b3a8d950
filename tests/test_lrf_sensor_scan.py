"""The lrf_scan sensor: the world's scanners (systems/lrf_scan_sensor.py) and the follower's
perception (systems/scan_perception.py) wired together: ports, agreement with the pure
functions, seeding through SetRandomContext, invalid scans, a short closed loop."""

import copy

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from diagrams.scenario import LrfSensorConfig, ScenarioConfig, ScenarioError, SensorConfig, load_scenario
from systems.lipm import wrap_angle
from systems.mocap_sensor import add_sensor
from systems.lrf_scan import N_BEAMS
from systems.lrf_scan_sensor import (
    NO_SCAN_TIME_S,
    LrfScanner,
    cast_lrf_scan,
    flatten_scans,
    generator_from_uniforms,
    lrf_setup,
    unflatten_scans,
)
from systems.perception import LrfPerception
from systems.scan_perception import ScanPerception, add_scan_perception, held_measurement
from diagrams import params

PERIOD = 0.028
# A leader standing still, facing +x; the robot on its tracked frame (d = 0.45 m).
WAIST = np.array([0.2, -0.1, 0.0])
LEFT = np.array([0.2, -0.02, 0.0])
RIGHT = np.array([0.2, -0.18, 0.0])
ROBOT = np.array([0.65, -0.1, 0.0])


def _config(**lrf):
    config = ScenarioConfig()
    config.sensor = SensorConfig(kind="lrf_scan", period_s=PERIOD, lrf=LrfSensorConfig(**lrf))
    return config


def measure_lrf_scan(perception, robot, waist, left, right, mounts, body, rng, t, faults=()):
    """Scanner then perception, as the two blocks do one after the other."""
    scans = cast_lrf_scan(robot, waist, left, right, mounts, body, rng, t, faults)
    return scans, perception.update(scans, robot, t)


def _diagram(config, robot=ROBOT, waist=WAIST, left=LEFT, right=RIGHT):
    """The scanner (world) and the perception (follower) wired as in the follow diagram."""
    builder = DiagramBuilder()
    sensor = add_sensor(builder, **params.sensor_params(config))
    perception = add_scan_perception(builder, params.perception_params(config))
    for name in ("scan", "scan_pose", "scan_time"):
        builder.Connect(sensor.GetOutputPort(name), perception.GetInputPort(name))
    for name, value in (("waist_pose", waist), ("left_foot", left), ("right_foot", right),
                        ("robot_pose", robot)):
        src = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(src.get_output_port(0), sensor.GetInputPort(name))
    logs = {name: LogVectorOutput(perception.GetOutputPort(name), builder, PERIOD)
            for name in ("measured_waist_pose", "measured_feet", "measurement_status")}
    logs["scan"] = LogVectorOutput(sensor.GetOutputPort("scan"), builder, PERIOD)
    return builder.Build(), (sensor, perception), logs


def _run(config, seed, duration=0.3, **kw):
    diagram, sensor, logs = _diagram(config, **kw)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    if seed is not None:
        diagram.SetRandomContext(context, RandomGenerator(seed))
    simulator.AdvanceTo(duration)
    return {name: log.FindLog(context).data().T.copy() for name, log in logs.items()}


def test_ports_layout_and_name():
    config = _config()
    diagram, (sensor, perception), _ = _diagram(config)
    assert isinstance(sensor, LrfScanner) and sensor.get_name() == "LrfScanner"

    def ports(block, kind):
        n = getattr(block, f"num_{kind}_ports")()
        port = getattr(block, f"get_{kind}_port")
        return {port(i).get_name(): port(i).size() for i in range(n)}

    assert ports(sensor, "input") == {"waist_pose": 3, "left_foot": 3, "right_foot": 3, "robot_pose": 3,
                                      "noise_seed": 2}
    assert ports(sensor, "output") == {"scan": 4 * N_BEAMS, "scan_pose": 3, "scan_time": 1}
    assert isinstance(perception, ScanPerception) and perception.get_name() == "ScanPerception"
    assert ports(perception, "input") == {"scan": 4 * N_BEAMS, "scan_pose": 3, "scan_time": 1}
    assert ports(perception, "output") == {"measured_waist_pose": 3, "measured_feet": 4, "measurement_status": 2}
    context = diagram.CreateDefaultContext()
    assert sensor.GetOutputPort("scan_time").Eval(sensor.GetMyContextFromRoot(context))[0] == NO_SCAN_TIME_S
    assert np.array_equal(perception.GetOutputPort("measurement_status").Eval(
        perception.GetMyContextFromRoot(context)), [0.0, 0.0])
    flat = np.arange(4 * N_BEAMS, dtype=float)
    parts = unflatten_scans(flat, sensor.mounts)
    assert list(parts) == ["waist_0", "waist_1", "legs_0", "legs_1"]
    assert np.array_equal(flatten_scans(parts, sensor.mounts), flat)


def test_config_in_degrees_and_yaml():
    mounts, body, perception = lrf_setup(LrfSensorConfig(
        waist_mounts=[-0.1, 0.1, 170.0], leg_mounts=[0.0, 0.2, 180.0, 0.0, -0.2, 190.0],
        waist_depth_m=0.27, range_noise_scale=2.0, dropout_probability=0.01))
    assert mounts.waist_mounts == ((-0.1, 0.1, np.radians(170.0)),)
    assert np.isclose(mounts.leg_mounts[1][2], np.radians(190.0))
    assert body.waist_depth_m == 0.27 and mounts.scanner.p_dropout == 0.01
    assert np.isclose(mounts.scanner.sigma_per_accuracy, 1.0)
    assert perception.mounts is mounts
    with pytest.raises(ValueError, match="triples"):
        lrf_setup(LrfSensorConfig(waist_mounts=[0.0, 0.1]))
    config = load_scenario("experiment-velocity", ["sensor.lrf.leg_radius_m=0.05"])
    assert config.sensor.kind == "lrf_scan" and config.sensor.lrf.leg_radius_m == 0.05
    with pytest.raises(ScenarioError, match="sensor.lrf.nope"):
        load_scenario("experiment-velocity", ["sensor.lrf.nope=1"])
    with pytest.raises(ScenarioError, match="sensor.lrf.leg_mounts must hold"):
        load_scenario("experiment-velocity", ["sensor.lrf.leg_mounts=[1, 2]"])
    with pytest.raises(ScenarioError, match="sensor.lrf.leg_radius_m must be positive"):
        load_scenario("experiment-velocity", ["sensor.lrf.leg_radius_m=0"])


def test_block_matches_the_pure_functions():
    """Every scan of the blocks equals what the pure functions give for the same uniforms."""
    config = _config()
    diagram, (sensor, block), logs = _diagram(config)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(4))
    noise = diagram.GetSubsystemByName("SensorNoise")
    mounts, body, pcfg = lrf_setup(config.sensor.lrf)
    perception = LrfPerception(pcfg)
    state = np.zeros(9)
    for k in range(8):
        t = k * PERIOD
        # The uniforms the sensor's update at t reads: the RandomSource's output before its
        # own update at t (both events happen at t; an update reads the state before them).
        u = noise.get_output_port(0).Eval(noise.GetMyContextFromRoot(context)).copy()
        simulator.AdvanceTo(t + 1e-4)
        scans, out = measure_lrf_scan(perception, ROBOT, WAIST, LEFT, RIGHT, mounts, body,
                                      generator_from_uniforms(u), t)
        state = held_measurement(out, state, t)
        sc = sensor.GetMyContextFromRoot(context)
        assert np.array_equal(sensor.GetOutputPort("scan").Eval(sc), flatten_scans(scans, mounts))
        assert np.array_equal(sensor.GetOutputPort("scan_pose").Eval(sc), ROBOT)
        assert sensor.GetOutputPort("scan_time").Eval(sc)[0] == t
        pc = block.GetMyContextFromRoot(context)
        assert np.array_equal(block.GetOutputPort("measured_waist_pose").Eval(pc), state[0:3])
        assert np.array_equal(block.GetOutputPort("measured_feet").Eval(pc), state[3:7])
        assert np.array_equal(block.GetOutputPort("measurement_status").Eval(pc), state[7:9])
    assert state[7] == 1.0
    assert np.hypot(*(state[:2] - WAIST[:2])) < 0.01
    assert abs(state[2] - WAIST[2]) < np.radians(5)
    assert np.abs(state[3:7] - np.r_[LEFT[:2], RIGHT[:2]]).max() < 0.01


def test_reproducible_with_a_seed():
    config = _config()
    a, b, c = (_run(config, s) for s in (7, 7, 8))
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    assert not np.array_equal(a["scan"], c["scan"])
    assert not np.array_equal(a["measured_waist_pose"][-1], c["measured_waist_pose"][-1])


def test_tracker_state_is_a_value():
    """Cloning the context (deep copy of the abstract tracker) continues identically."""
    config = _config()
    diagram, (sensor, perception), _ = _diagram(config)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(2))
    simulator.AdvanceTo(0.1)
    clone = context.Clone()
    simulator.AdvanceTo(0.2)
    sim2 = Simulator(diagram, clone)
    sim2.AdvanceTo(0.2)
    for block, name in ((perception, "measured_waist_pose"), (perception, "measured_feet"), (sensor, "scan")):
        port = block.GetOutputPort(name)
        assert np.array_equal(port.Eval(block.GetMyContextFromRoot(context)),
                              port.Eval(block.GetMyContextFromRoot(clone)))
    tracker = perception.tracker(perception.GetMyContextFromRoot(context))
    other = copy.deepcopy(tracker)  # what a copy of the state's tracker is
    assert isinstance(tracker, LrfPerception) and other is not tracker
    assert other.config is tracker.config  # never mutated: shared


def test_leader_out_of_view_gives_invalid_not_nan():
    config = _config()
    far = WAIST + np.array([8.0, 0.0, 0.0])  # beyond the 5.6 m range
    data = _run(config, 3, waist=far, left=LEFT + [8.0, 0, 0], right=RIGHT + [8.0, 0, 0])
    for name in ("measured_waist_pose", "measured_feet", "measurement_status"):
        assert np.all(np.isfinite(data[name])), name
    assert np.all(data["measurement_status"][:, 0] == 0.0)
    assert np.all(data["measured_waist_pose"] == 0.0)
    # Behind the robot (scanners look along -x_r): nothing seen either.
    data = _run(config, 3, robot=WAIST - [0.45, 0, 0])
    assert np.all(data["measurement_status"][:, 0] == 0.0)
    assert np.all(np.isfinite(data["measured_feet"]))


def test_lost_legs_hold_finite_values():
    """The legs vanish (feet far away) after a good start: invalid, previous values held."""
    mounts, body, pcfg = lrf_setup(LrfSensorConfig())
    perception = LrfPerception(pcfg)
    state = np.zeros(9)
    rng = np.random.default_rng(0)
    for k in range(5):
        _, out = measure_lrf_scan(perception, ROBOT, WAIST, LEFT, RIGHT, mounts, body, rng, k * PERIOD)
        state = held_measurement(out, state, k * PERIOD)
    good = state.copy()
    assert good[7] == 1.0
    for k in range(5, 40):
        _, out = measure_lrf_scan(perception, ROBOT, WAIST, LEFT + [9, 0, 0], RIGHT + [9, 0, 0],
                                  mounts, body, rng, k * PERIOD)
        state = held_measurement(out, state, k * PERIOD)
        assert np.all(np.isfinite(state))
    assert state[7] == 0.0
    assert np.allclose(state[3:7], good[3:7], atol=0.05)  # coasted, then held


def test_short_closed_loop_measured_pose_error_bounded():
    """3 s of experiment-velocity: the sensor's valid measurements stay near the truth."""
    from analysis.runs import simulate

    config = load_scenario("experiment-velocity", ["sim.duration_s=3.0", "sim.seed=3"])
    log, metrics, _ = simulate(scenario=config)
    status = log["measurement_status"]
    valid = status[:, 0] > 0.5
    assert valid.mean() > 0.95
    ts = status[valid, 1]
    truth = np.column_stack([np.interp(ts, log["t"], log["leader_waist_pose"][:, j]) for j in range(3)])
    meas = log["measured_waist_pose"][valid]
    assert np.hypot(*(meas[:, :2] - truth[:, :2]).T).max() < 0.03
    assert np.degrees(np.abs(wrap_angle(meas[:, 2] - truth[:, 2]))).max() < 8.0
    feet = np.column_stack([np.interp(ts, log["t"], log[f][:, j])
                            for f in ("leader_left_foot", "leader_right_foot") for j in range(2)])
    assert np.abs(log["measured_feet"][valid] - feet).max() < 0.03
    assert log["lrf_scan"].shape[1] == 4 * N_BEAMS
    assert metrics["pos_err_max_m"] < 0.2
