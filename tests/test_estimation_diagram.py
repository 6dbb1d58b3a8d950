"""`pbdr predict`'s execution path: the leader, sensor and estimator blocks run open loop
(diagrams/estimation.py), for every sensor kind and period.

Checked against the offline core (`systems.estimator.run_core`, one tick per sample on a
stream sampled without Drake): with the noise off the two see the same samples, so the same
predictions mean that the diagram's event timing (sensor offset, estimator offset, a sample
taken once and in order) hands each sample to the estimator as the core's loop does.
"""

import numpy as np
import pytest

from analysis.prediction import noise_free, predict_motion
from diagrams import load_scenario, params
from diagrams.estimation import simulate_estimation
from systems.estimator import run_core
from systems.leader import generate_leader_motion
from systems.mocap_sensor import sample_motion


def test_the_blocks_predict_what_the_offline_core_predicts_from_the_same_samples():
    config = noise_free(load_scenario("sim-velocity", ["sim.duration_s=4"]))
    motion = generate_leader_motion(config.leader, config.leader_seed, duration_s=4.0)
    run = simulate_estimation(config, motion=motion)
    stream = sample_motion(motion.t, motion.waist_pose, motion.left_foot, motion.right_foot, config.sensor)
    core = run_core(params.estimator_params(config), stream["t"], stream["waist"], stream["feet"])
    # each logged row holds the estimator's output from the sample before it
    for k in (50, 150, 250, 350):
        t_sample = run["prediction_time"][k]
        i = int(np.argmin(np.abs(stream["t"] - t_sample)))
        assert stream["t"][i] == pytest.approx(t_sample, abs=1e-9)
        assert np.allclose(run["predicted_states"][k], core["predicted_states"][i], atol=1e-9)
        assert np.allclose(run["baseline_states"][k], core["baseline_states"][i], atol=1e-9)


@pytest.mark.parametrize("overrides", [["sensor.period_s=0.005"], ["sensor.period_s=0.02"]])
def test_table_ii_for_a_sensor_faster_or_slower_than_the_estimator(overrides):
    config = load_scenario("sim-velocity", ["sim.duration_s=8", *overrides])
    motion = generate_leader_motion(config.leader, config.leader_seed, duration_s=8.0)
    result, _, run = predict_motion(config, motion, [0.1, 0.2])
    assert all(np.isfinite(result["pos_rmse_m"])) and min(result["samples"]) > 50
    # a prediction is scored once per new sample: at most one per estimator period
    gaps = np.diff(run["prediction_time"])
    assert np.all(gaps > 0) and gaps.min() >= min(config.sensor.period_s, config.controller.dt) - 1e-9
    # the 0.1 s prediction is better than the constant-velocity baseline, as at 10 ms
    assert result["pos_rmse_m"][0] < result["baselines"]["const_velocity"]["pos_rmse_m"][0]


def test_table_ii_with_laser_scans():
    config = load_scenario("experiment-velocity", ["sim.duration_s=6"])
    motion = generate_leader_motion(config.leader, config.leader_seed, duration_s=6.0)
    result, _, _ = predict_motion(config, motion, [0.1, 0.2])
    assert all(np.isfinite(result["pos_rmse_m"])) and min(result["samples"]) > 20
    # scans are noisier than mocap: errors of a few cm at most, not metres
    assert max(result["pos_rmse_m"]) < 0.1
