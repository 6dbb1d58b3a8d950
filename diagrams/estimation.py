"""The estimation diagram: the follow diagram's leader, sensor and estimator, open loop.

    leader ──► sensor ──► [ScanPerception] ──► DancerEstimator ──► loggers
      └─ tracked_frame ─► sensor.robot_pose  (the scanners ride on an ideal follower at p_h)

(the perception for sensor.kind lrf_scan, as in the follower diagram).

The same blocks and the same parameters as `build_follow_diagram` (`diagrams.params`), so
`pbdr predict` measures the estimator that runs in the loop, for every sensor kind and
period. The robot that carries the sensor is replaced by the leader's truth tracked frame:
an ideal follower, so that the prediction is measured apart from the controller. No math
here; the scores are the analysis layer's (`analysis.prediction`).
"""

import dataclasses
from typing import Dict, Optional

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import VectorLogSink

from diagrams import params
from diagrams.logging import log_ports
from diagrams.scenario import ScenarioConfig
from systems.estimator import add_estimator
from systems.leader import LeaderMotion, add_leader
from systems.measurement import PORTS as MEASUREMENT_PORTS
from systems.mocap_sensor import add_sensor
from systems.scan_perception import add_scan_perception

# Estimator ports logged at every estimator period (log name = port name).
ESTIMATOR_SIGNALS = ("predicted_states", "baseline_states", "estimated_state", "estimated_phase",
                     "prediction_time")


@dataclasses.dataclass
class EstimationHandles:
    """What `build_estimation_diagram` made."""

    leader: LeafSystem
    sensor: LeafSystem
    estimator: LeafSystem
    logger: VectorLogSink
    rows: Dict[str, slice]
    perception: Optional[LeafSystem] = None  # sensor.kind lrf_scan
    # with log_measurements: the measurement ports (systems.measurement.PORTS) logged too
    measurement_logger: Optional[VectorLogSink] = None
    measurement_rows: Optional[Dict[str, slice]] = None


def build_estimation_diagram(config: ScenarioConfig, *, motion: Optional[LeaderMotion] = None,
                             N: Optional[int] = None, log_measurements: bool = False):
    """Builds leader -> sensor -> estimator for `config`, logging the estimator.

    Args:
        config: the resolved scenario (its leader is used unless `motion` is given).
        motion: a leader motion to replay (a recording, a test motion).
        N: predictor steps (default controller.N); the constant-velocity baseline is kept.
        log_measurements: also log what the estimator is fed (the measurement ports).

    Returns:
        (diagram, handles): the Diagram named "EstimationDiagram" and EstimationHandles.
    """
    builder = DiagramBuilder()
    leader_params = params.leader_params(config)
    if motion is not None:
        leader_params["motion"] = motion
    leader = add_leader(builder, **leader_params)
    sensor = add_sensor(builder, **params.sensor_params(config))
    estimator = add_estimator(builder, params.estimator_params(config, N=N, keep_baseline=True))
    for name in ("waist_pose", "left_foot", "right_foot"):
        builder.Connect(leader.GetOutputPort(name), sensor.GetInputPort(name))
    if sensor.HasInputPort("robot_pose"):
        builder.Connect(leader.GetOutputPort("tracked_frame"), sensor.GetInputPort("robot_pose"))
    measurements, perception = sensor, None
    if config.sensor.kind == "lrf_scan":
        measurements = perception = add_scan_perception(builder, params.perception_params(config))
        for name in ("scan", "scan_pose", "scan_time"):
            builder.Connect(sensor.GetOutputPort(name), perception.GetInputPort(name))
    for name, _ in MEASUREMENT_PORTS:
        builder.Connect(measurements.GetOutputPort(name), estimator.GetInputPort(name))
    logger, rows = log_ports(builder, {name: estimator.GetOutputPort(name) for name in ESTIMATOR_SIGNALS},
                             config.controller.dt)
    mlogger = mrows = None
    if log_measurements:
        mlogger, mrows = log_ports(builder, {name: measurements.GetOutputPort(name) for name, _ in MEASUREMENT_PORTS},
                                   config.controller.dt, name="log_measurements")
    diagram = builder.Build()
    diagram.set_name("EstimationDiagram")
    return diagram, EstimationHandles(leader=leader, sensor=sensor, estimator=estimator, logger=logger, rows=rows,
                                      perception=perception, measurement_logger=mlogger, measurement_rows=mrows)


def simulate_estimation(config: ScenarioConfig, *, motion: Optional[LeaderMotion] = None,
                        N: Optional[int] = None, duration_s: Optional[float] = None) -> dict:
    """Runs the estimation diagram and returns its log.

    Args:
        config: the resolved scenario (sim.seed seeds the sensor noise).
        motion: a leader motion to replay; its duration caps the run.
        N: predictor steps (default controller.N).
        duration_s: simulated time (default sim.duration_s, at most the motion's end).

    Returns:
        dict of arrays, one row per estimator period (each row is the estimator's output
        after its latest update): "t" (M,), "prediction_time" (M,) the time the predicted
        states start from and "baseline_time" (M,) the baseline's (both the last accepted
        sample's time, unless the estimator coasts; NaN before the first sample),
        "predicted_states" (row j at prediction_time + (j + 1) dt) and "baseline_states"
        (row j at baseline_time + (j + 1) dt), (M, N, 6) in W, "estimated_state" (M, 6),
        "double_support" (M,) bool, "support" (M,) int.
    """
    diagram, handles = build_estimation_diagram(config, motion=motion, N=N)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(config.sim.seed))
    end = config.sim.duration_s if duration_s is None else duration_s
    if motion is not None:
        end = min(end, float(motion.t[-1]))
    simulator.AdvanceTo(end)
    data = handles.logger.FindLog(simulator.get_context())
    t = np.array(data.sample_times())
    values = np.array(data.data()).T
    rows = {name: values[:, handles.rows[name]] for name in ESTIMATOR_SIGNALS}
    n = rows["predicted_states"].shape[1] // 6
    phase = rows["estimated_phase"]
    return {
        "t": t,
        "prediction_time": rows["prediction_time"][:, 0],
        "baseline_time": rows["prediction_time"][:, 1],
        "predicted_states": rows["predicted_states"].reshape(len(t), n, 6),
        "baseline_states": rows["baseline_states"].reshape(len(t), n, 6),
        "estimated_state": rows["estimated_state"],
        "double_support": phase[:, 0] > 0.5,
        "support": np.round(phase[:, 1]).astype(int),
    }
