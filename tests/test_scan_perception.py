"""The follower's perception block (systems/scan_perception.py) on scans fed to its inputs
directly, as over LCM where a scan can arrive at any time: each scan is perceived exactly
once, as soon as it is on the inputs, and the measurement-level faults act on its output."""

import numpy as np
from pydrake.systems.analysis import Simulator

from diagrams import params
from diagrams.scenario import FaultConfig, LrfSensorConfig, ScenarioConfig, SensorConfig
from systems.lrf_scan_sensor import cast_lrf_scan, flatten_scans, lrf_setup
from systems.perception import LrfPerception
from systems.scan_perception import ScanPerception, perceive_scan

PERIOD = 0.028
WAIST = np.array([0.2, -0.1, 0.0])
LEFT = np.array([0.2, -0.02, 0.0])
RIGHT = np.array([0.2, -0.18, 0.0])
ROBOT = np.array([0.65, -0.1, 0.0])


def _block(faults=()):
    config = ScenarioConfig()
    config.sensor = SensorConfig(kind="lrf_scan", period_s=PERIOD, lrf=LrfSensorConfig(), faults=list(faults))
    return ScanPerception(params.perception_params(config)), config


def _scans(n, seed=0):
    mounts, body, _ = lrf_setup(LrfSensorConfig())
    rng = np.random.default_rng(seed)
    step = np.array([0.004, 0.0, 0.0])
    return [flatten_scans(cast_lrf_scan(ROBOT + k * step, WAIST + k * step, LEFT + k * step, RIGHT + k * step,
                                        mounts, body, rng), mounts) for k in range(n)]


def _outputs(block, context):
    return np.concatenate([block.GetOutputPort(name).Eval(context)
                           for name in ("measured_waist_pose", "measured_feet", "measurement_status")])


def test_each_scan_is_perceived_once_whenever_it_arrives():
    block, config = _block()
    simulator = Simulator(block)
    context = simulator.get_mutable_context()
    ports = [block.GetInputPort(name) for name in ("scan", "scan_pose", "scan_time")]
    scans = _scans(6)
    ports[0].FixValue(context, scans[0] * 0)
    ports[1].FixValue(context, ROBOT)
    ports[2].FixValue(context, [-np.inf])
    simulator.Initialize()
    assert np.array_equal(_outputs(block, context), np.zeros(9))  # no scan yet
    expected_tracker = LrfPerception(params.perception_params(config).perception)
    row = np.zeros(9)
    # the scans arrive at odd moments (the commit events are at k * 0.028): between them, at
    # one, long after; one scan stays on the inputs over several events (perceived once)
    arrivals = [0.01, 0.03, 0.084, 0.09, 0.14, 0.2]
    step = np.array([0.004, 0.0, 0.0])
    for k, (t_arrive, scan) in enumerate(zip(arrivals, scans)):
        simulator.AdvanceTo(t_arrive)
        stamp = 0.028 * k
        ports[0].FixValue(context, scan)
        ports[1].FixValue(context, ROBOT + k * step)
        ports[2].FixValue(context, [stamp])
        row = perceive_scan(expected_tracker, scan, ROBOT + k * step, stamp, row)
        assert np.array_equal(_outputs(block, context), row), k  # seen at once
        simulator.AdvanceTo(t_arrive + 0.004)
        assert np.array_equal(_outputs(block, context), row), k
    simulator.AdvanceTo(0.4)  # many commit events with the last scan on the inputs
    assert np.array_equal(_outputs(block, context), row)
    assert row[7] == 1.0 and abs(row[8] - 0.028 * 5) < 1e-12
    assert np.hypot(*(row[:2] - (WAIST[:2] + 5 * step[:2]))) < 0.01
    # the committed tracker is the one that saw each scan once: it continues alike
    committed = block.tracker(context)
    assert committed is not expected_tracker
    more = _scans(7, seed=1)[6]
    assert np.array_equal(perceive_scan(committed, more, ROBOT, 0.3, row),
                          perceive_scan(expected_tracker, more, ROBOT, 0.3, row))


def test_a_scan_replaced_before_any_commit_is_lost_like_a_dropped_message():
    block, config = _block()
    context = block.CreateDefaultContext()
    scans = _scans(2)
    block.GetInputPort("scan_pose").FixValue(context, ROBOT)
    for k in (0, 1):  # both before the first event
        block.GetInputPort("scan").FixValue(context, scans[k])
        block.GetInputPort("scan_time").FixValue(context, [0.028 * k])
    fresh = LrfPerception(params.perception_params(config).perception)
    assert np.array_equal(_outputs(block, context), perceive_scan(fresh, scans[1], ROBOT, 0.028, np.zeros(9)))


def test_measurement_faults_act_on_the_perceptions_output():
    faults = [FaultConfig("outlier", 0.0, 1.0, 0.3), FaultConfig("delay", 0.0, 1.0, 0.1)]
    block, config = _block(faults)
    p = params.perception_params(config)
    assert [f.kind for f in p.injected_faults] == ["outlier"]  # the delay is the scanner's
    clean, _ = _block()
    rows = []
    for b in (block, clean):
        context = b.CreateDefaultContext()
        b.GetInputPort("scan").FixValue(context, _scans(1)[0])
        b.GetInputPort("scan_pose").FixValue(context, ROBOT)
        b.GetInputPort("scan_time").FixValue(context, [0.5])
        rows.append(_outputs(b, context))
    assert np.isclose(rows[0][0] - rows[1][0], 0.3) and np.array_equal(rows[0][1:], rows[1][1:])


def test_an_upstream_block_that_depends_on_time_does_not_make_it_perceive_again(monkeypatch):
    """Over LCM the scan comes through Drake's Demultiplexer, whose outputs depend on the
    time: the perception must still run once per scan (it costs ~2-3 ms)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer

    import systems.scan_perception as module

    calls = []
    real = module.perceive_scan
    monkeypatch.setattr(module, "perceive_scan", lambda *a, **k: calls.append(1) or real(*a, **k))
    block, _ = _block()
    builder = DiagramBuilder()
    builder.AddSystem(block)
    scan = _scans(1)[0]
    source = builder.AddSystem(ConstantVectorSource(np.concatenate([scan, ROBOT, [0.0]])))
    split = builder.AddSystem(Demultiplexer([scan.size, 3, 1]))
    builder.Connect(source.get_output_port(0), split.get_input_port(0))
    for i, name in enumerate(("scan", "scan_pose", "scan_time")):
        builder.Connect(split.get_output_port(i), block.GetInputPort(name))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    first = _outputs(block, block.GetMyContextFromRoot(context))
    for t in (0.001, 0.002, 0.01):
        context.SetTime(t)
        assert np.array_equal(_outputs(block, block.GetMyContextFromRoot(context)), first)
    assert len(calls) == 1 and first[7] == 1.0
