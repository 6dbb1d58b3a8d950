"""EstimatorCore and DancerEstimator: the prediction is the rollout of the estimate,
re-initialisation at a support switch, the EKF's switch-on option, the block vs the pure core
(every port, prediction times), latency compensation, and the prediction analysis (Table I /
Table II machinery). The EKF, predictor, gate and differentiators have their own test files."""

import dataclasses
import json
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from analysis.prediction import (
    evaluate_prediction,
    identify_process_noise,
    process_noise_from_motion,
    run_predict,
    synthetic_lipm_motion,
)
from diagrams.params import estimator_params
from diagrams.scenario import load_scenario
from systems import lipm
from systems.estimator import DancerEstimator, EstimatorCore, run_core
from systems.mocap_sensor import sample_motion
from systems.phase import PhaseDetector
from test_predictor import brute_force_rollout  # the independent rollout of lipm.step


@pytest.fixture(scope="module")
def config():
    return load_scenario("sim-velocity")




def _params(config, N=None, keep_baseline=False, **settings):
    """The estimator's params of `config`, with settings (the estimator: section) changed."""
    p = estimator_params(config)
    return dataclasses.replace(p, N=p.N if N is None else N, keep_baseline=keep_baseline,
                               settings=dataclasses.replace(p.settings, **settings))


def _synthetic_measurements(config, seed=0, noise=True, **kw):
    motion = synthetic_lipm_motion(estimator_params(config).dancer, dt=config.controller.dt, **kw)
    rng = np.random.default_rng(seed) if noise else None
    meas = sample_motion(motion.t, motion.waist_pose, motion.left_foot, motion.right_foot, config.sensor,
                         rng, t_samples=motion.t)
    return motion, meas


@pytest.mark.parametrize("compensate", [False, True])
def test_core_prediction_in_single_support_is_the_rollout_of_its_estimate(config, compensate):
    motion, meas = _synthetic_measurements(config)
    core = EstimatorCore(_params(config, compensate_latency=compensate))
    status = np.zeros(2)
    checked = 0
    for k in range(len(meas["t"])):
        status[:] = (1.0, meas["t"][k])
        core.step(meas["t"][k], meas["waist"][k], meas["feet"][k], status)
        if not core.double_support and k % 7 == 0:
            det = core.phase
            x_cop = lipm.world_to_cop(core.estimated_state, core.cop)
            swing = meas["feet"][k, 2 * det.swing:2 * det.swing + 2] - core.cop
            v_s = core.foot_velocity.value[2 * det.swing:2 * det.swing + 2]
            # latency compensation: the tick at the sample time is 1 ms before the
            # controller's (controller.offset_s - estimator.offset_s); (4) over it first, the
            # swing foot held, then the N steps
            lead = config.controller.offset_s - config.estimator.offset_s if compensate else 0.0
            assert core.lead_s == pytest.approx(lead, abs=1e-12)
            if compensate:
                x_cop = lipm.step(x_cop, swing, lead, core.params)
            ref = brute_force_rollout(x_cop, core.cop, swing + v_s * lead, v_s, core.dt, core.N, core.params)
            assert np.allclose(core.predicted_states, ref, atol=1e-12)
            d = config.controller.d
            assert np.allclose(core.predicted_target,
                               lipm.tracked_frame(ref[:, [0, 2]], ref[:, 4], d), atol=1e-12)
            checked += 1
    assert checked > 20


def test_phase_aware_predictor_switches_to_constant_velocity_at_the_expected_landing(config):
    motion, meas = _synthetic_measurements(config)
    core = EstimatorCore(_params(config, N=30, predictor="phase_aware"))
    status = np.zeros(2)
    seen = 0
    for k in range(len(meas["t"])):
        status[:] = (1.0, meas["t"][k])
        core.step(meas["t"][k], meas["waist"][k], meas["feet"][k], status)
        rem = core.phase.ss_remaining()
        if not core.double_support and not math.isnan(rem) and 0 < rem < 0.25:
            n_ss = int(round(rem / core.dt))
            tail = core.predicted_states[n_ss:]
            last = core.predicted_states[n_ss - 1] if n_ss > 0 else core.estimated_state
            j = np.arange(1, len(tail) + 1) * core.dt
            assert np.allclose(tail[:, 0], last[0] + last[1] * j)
            assert np.allclose(tail[:, 2], last[2] + last[3] * j)
            seen += 1
    assert seen > 10


# ---------------------------------------------------------------------------------------
# Re-initialisation at a change of support foot


class _ScriptedDetector(PhaseDetector):
    """Test harness: phases from a script (the truth)."""

    def __init__(self, base: PhaseDetector, ds, support):
        super().__init__(base.on, base.off)
        self._ds, self._sup, self._k = ds, support, 0

    def update(self, t, feet, foot_velocity):
        super().update(t, feet, foot_velocity)
        self.double_support = bool(self._ds[self._k])
        self.support = int(self._sup[self._k])
        self.swing = -1 if self.double_support else 1 - self.support
        self._k += 1


def test_reinitialises_at_a_support_switch_without_a_jump(config):
    # no double support at all: the support changes foot from one sample to the next
    motion, meas = _synthetic_measurements(config, noise=False, t_ds=0.0, t_stand=0.1)
    core = EstimatorCore(estimator_params(config))
    core.phase = _ScriptedDetector(core.phase, motion.double_support, motion.support)
    status = np.zeros(2)
    est, cops = [], []
    for k in range(len(meas["t"])):
        status[:] = (1.0, meas["t"][k])
        core.step(meas["t"][k], meas["waist"][k], meas["feet"][k], status)
        est.append(core.estimated_state.copy())
        cops.append(core.cop.copy())
    est, cops = np.array(est), np.array(cops)
    truth = motion.waist_pose
    switches = np.flatnonzero((np.diff(motion.support) != 0) & ~motion.double_support[1:]) + 1
    assert len(switches) >= 8
    for k in switches:
        assert np.hypot(*(cops[k] - cops[k - 1])) > 0.1  # a new CoP frame, the other foot
        step_est = est[k, [0, 2]] - est[k - 1, [0, 2]]
        step_true = truth[k, :2] - truth[k - 1, :2]
        assert np.hypot(*(step_est - step_true)) < 2e-3  # no jump in W
        assert np.hypot(*(est[k, [0, 2]] - truth[k, :2])) < 1e-2


# ---------------------------------------------------------------------------------------
# The Drake block


class _Playback(LeafSystem):
    """Zero-order hold of a recorded measurement stream (test harness)."""

    def __init__(self, t, waist, feet):
        super().__init__()
        self._t, self._w, self._f = t, waist, feet
        self.DeclareVectorOutputPort("measured_waist_pose", 3, lambda c, o: o.SetFromVector(self._w[self._k(c)]))
        self.DeclareVectorOutputPort("measured_feet", 4, lambda c, o: o.SetFromVector(self._f[self._k(c)]))
        self.DeclareVectorOutputPort("measurement_status", 2,
                                     lambda c, o: o.SetFromVector([1.0, self._t[self._k(c)]]))

    def _k(self, context):
        return int(np.clip(np.searchsorted(self._t, context.get_time() + 1e-9) - 1, 0, len(self._t) - 1))


@pytest.mark.parametrize("keep_baseline", [False, True])
def test_leaf_system_matches_the_core(config, keep_baseline):
    motion, meas = _synthetic_measurements(config, n_steps=4)
    N = config.controller.N
    est = DancerEstimator(_params(config, keep_baseline=keep_baseline))
    assert est.get_name() == "DancerEstimator"
    sizes = {est.get_output_port(i).get_name(): est.get_output_port(i).size() for i in range(est.num_output_ports())}
    expected = {"predicted_target": 3 * N, "current_target": 3, "estimated_state": 6, "estimated_phase": 2,
                "prediction_time": 2, "predicted_states": 6 * N}
    if keep_baseline:
        expected["baseline_states"] = 6 * N
    assert sizes == expected
    builder = DiagramBuilder()
    play = builder.AddSystem(_Playback(meas["t"], meas["waist"], meas["feet"]))
    builder.AddSystem(est)
    for name in ("measured_waist_pose", "measured_feet", "measurement_status"):
        builder.Connect(play.GetOutputPort(name), est.GetInputPort(name))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = est.GetMyContextFromRoot(sim.get_mutable_context())
    ref = run_core(estimator_params(config), meas["t"], meas["waist"], meas["feet"], keep_baseline=keep_baseline,
                   compensate_latency=None)
    dt = config.controller.dt
    n = len(meas["t"]) - 2
    for k in range(n):
        sim.AdvanceTo(k * dt + config.estimator.offset_s + 0.004)
        assert np.allclose(est.GetOutputPort("predicted_target").Eval(ctx), ref["predicted_target"][k].ravel(),
                           atol=1e-12)
        assert np.allclose(est.GetOutputPort("estimated_state").Eval(ctx), ref["estimated_state"][k], atol=1e-12)
        assert np.allclose(est.GetOutputPort("current_target").Eval(ctx), ref["current_target"][k], atol=1e-12)
        ph = est.GetOutputPort("estimated_phase").Eval(ctx)
        assert ph[0] == float(ref["double_support"][k]) and ph[1] == float(ref["support"][k])
        assert np.array_equal(est.GetOutputPort("predicted_states").Eval(ctx), ref["predicted_states"][k].ravel())
        assert np.array_equal(est.GetOutputPort("prediction_time").Eval(ctx), ref["prediction_time"][k])
        # no coasting, no latency compensation: the predictions start at the sample's time
        assert np.all(ref["prediction_time"][k] == meas["t"][k])
        if keep_baseline:
            assert np.array_equal(est.GetOutputPort("baseline_states").Eval(ctx), ref["baseline_states"][k].ravel())


# ---------------------------------------------------------------------------------------
# Analysis


def test_process_noise_identification_recovers_model_matched_noise(config):
    params = estimator_params(config).dancer
    std = np.array([0.002, 0.01, 0.001, 0.012, 0.02, 0.1])
    motion = synthetic_lipm_motion(params, dt=0.01, n_steps=40, process_std=std, rng=np.random.default_rng(3))
    ident = process_noise_from_motion(motion, params, dt=0.01)
    assert ident["samples"] > 1000
    assert np.allclose(ident["std"], std, rtol=0.1)
    # and zero without noise
    clean = synthetic_lipm_motion(params, dt=0.01, n_steps=5)
    assert np.allclose(process_noise_from_motion(clean, params, 0.01)["std"], 0.0, atol=1e-9)
    # the raw function on arrays
    r = identify_process_noise(clean.model_state, np.zeros((len(clean.t), 2)), np.zeros(len(clean.t), bool),
                               clean.support, params, 0.01)
    assert r["samples"] == 0


def test_evaluate_prediction_zero_for_perfect_and_cv_exact_on_constant_velocity():
    t = np.arange(300) * 0.01
    pose = np.column_stack([0.5 * t, -0.2 * t, 0.3 * t])
    N = 30
    states = np.zeros((300, N, 6))
    for j in range(N):
        tf = t + (j + 1) * 0.01
        states[:, j, 0], states[:, j, 2], states[:, j, 4] = 0.5 * tf, -0.2 * tf, 0.3 * tf
    ss = np.ones(300, dtype=bool)
    ss[100:120] = False
    result, _ = evaluate_prediction(t, pose, ss, t, states, states, [0.1, 0.2, 0.3], 0.01)
    assert np.allclose(result["pos_rmse_m"], 0, atol=1e-12)
    assert np.allclose(result["baselines"]["const_velocity"]["ang_rmse_deg"], 0, atol=1e-9)
    assert result["samples"][0] == 300 - 50 - 20 - 10  # warm-up, double support, end


def test_run_predict_writes_prediction_json(tmp_path, config, capsys):
    result = run_predict(config=config, horizons=[0.1, 0.2], seed=0, out_dir=tmp_path, sensor_noise=True)
    data = json.loads((tmp_path / "prediction.json").read_text())
    for key in ("horizons_s", "pos_rmse_m", "ang_rmse_deg", "samples", "baselines"):
        assert key in data
    assert set(data["baselines"]["const_velocity"]) >= {"pos_rmse_m", "ang_rmse_deg"}
    assert data["horizons_s"] == [0.1, 0.2]
    assert (tmp_path / "prediction.png").stat().st_size > 1000
    assert "1.01" in capsys.readouterr().out  # the paper's numbers printed beside
    assert result["pos_rmse_m"][0] < 0.03


CMU = __import__("pathlib").Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cmu_salsa"


@pytest.mark.skipif(not (CMU / "salsa_leader_cmu60_14_100hz.csv").is_file(), reason="shared CMU data not present")
def test_run_predict_on_a_recorded_trajectory(tmp_path, config):
    from analysis.prediction import motion_from_trajectory
    from diagrams.trajectory_csv import read_trajectory_csv

    path = CMU / "salsa_leader_cmu60_14_100hz.csv"
    motion = motion_from_trajectory(read_trajectory_csv(path))
    ss = ~motion.double_support
    assert 0.5 < ss.mean() < 0.85  # phases from the feet
    result = run_predict(config=config, trajectory_csv=path, horizons=[0.1, 0.3], seed=0, out_dir=tmp_path,
                         sensor_noise=False, quiet=True)
    assert (tmp_path / "prediction.json").is_file()
    assert all(n > 500 for n in result["samples"])
    assert all(np.isfinite(result["pos_rmse_m"])) and all(np.isfinite(result["baselines"]["const_velocity"]["pos_rmse_m"]))
    assert 0.5 < result["process_noise_identified"]["std_table_units"][5] < 50  # deg/s, Table I order


# ---------------------------------------------------------------------------------------
# Configuration of the velocity pseudo-measurements and the latency compensation


@pytest.mark.parametrize("override, message", [
    ("estimator.velocity_method=spline", "velocity_method"),
    ("estimator.velocity_window=2", "velocity_window"),
    ("estimator.pose_filter_jerk_std=[5.0, 0.0, 115.0]", "pose_filter_jerk_std"),
    ("estimator.pose_filter_noise_std=[0.0001, 0.0001]", "pose_filter_noise_std"),
    ("estimator.phase_cutoff_hz=0", "phase_cutoff_hz"),
])
def test_estimator_options_are_validated(override, message):
    from diagrams.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=message):
        load_scenario("sim-velocity", [override])


@pytest.mark.parametrize("method", ["filtered", "polyfit", "kalman"])
def test_every_velocity_method_runs_in_the_block_and_round_trips_its_state(config, method):
    cfg = load_scenario("sim-velocity", [f"estimator.velocity_method={method}"])
    motion, meas = _synthetic_measurements(cfg, n_steps=4)
    a = EstimatorCore(estimator_params(cfg))
    status = np.zeros(2)
    for k in range(120):
        status[:] = (1.0, meas["t"][k])
        a.step(meas["t"][k], meas["waist"][k], meas["feet"][k], status)
    b = EstimatorCore(estimator_params(cfg))
    b.load_state_vector(a.state_vector())
    for k in range(120, 160):
        status[:] = (1.0, meas["t"][k])
        a.step(meas["t"][k], meas["waist"][k], meas["feet"][k], status)
        b.step(meas["t"][k], meas["waist"][k], meas["feet"][k], status)
    assert np.array_equal(a.predicted_target, b.predicted_target)
    truth = motion.waist_pose[159]
    assert np.hypot(*(a.estimated_state[[0, 2]] - truth[:2])) < 5e-3


def test_latency_compensation_predicts_to_the_controllers_times(config):
    """With the compensation the prediction is for sample + (controller.offset_s -
    sensor.offset_s) + j dt: on a constant-velocity stream, exactly the uncompensated one
    moved by that delay."""
    t = np.arange(200) * 0.01
    v = np.array([0.4, -0.2, 0.3])
    waist = np.column_stack([v[0] * t, v[1] * t, v[2] * t])
    feet = np.tile([0.0, 0.05, 0.0, -0.05], (200, 1))  # standing: double support throughout
    on = run_core(estimator_params(config), t, waist, feet, compensate_latency=True, keep_baseline=False)
    off = run_core(estimator_params(config), t, waist, feet, compensate_latency=False, keep_baseline=False)
    delay = config.controller.offset_s - config.sensor.offset_s
    assert np.all(on["double_support"][50:])
    np.testing.assert_allclose(on["predicted_states"][150:, :, [0, 2, 4]],
                               off["predicted_states"][150:, :, [0, 2, 4]] + v * delay, atol=1e-6)
    # and the prediction_time output says so: the tick (estimator.offset_s - sensor.offset_s
    # after the sample) plus the controller's delay after it
    np.testing.assert_allclose(on["prediction_time"][150:, 0], t[150:] + delay, atol=1e-12)
    np.testing.assert_allclose(off["prediction_time"][150:, 0], t[150:], atol=0)


@pytest.mark.parametrize("on_reported", [False, True])
def test_ekf_starts_when_ekf_from_reported_phase_says(config, on_reported):
    """false: the EKF runs exactly while the detector reports single support and the swing is
    confirmed (swing speed reached); true: exactly while the detector reports single support
    (its lift-off from the rhythm comes first)."""
    from systems.leader import generate_leader_motion

    motion = generate_leader_motion(config.leader, seed=1, duration_s=10.0)
    meas = sample_motion(motion.t, motion.waist_pose, motion.left_foot, motion.right_foot, config.sensor,
                         rng=np.random.default_rng(1))
    core = EstimatorCore(_params(config, ekf_from_reported_phase=on_reported, lift_off_from_rhythm=True))
    status = np.zeros(2)
    reported_only = 0
    for k in range(len(meas["t"])):
        status[:] = (1.0, meas["t"][k])
        core.step(meas["t"][k], meas["waist"][k], meas["feet"][k], status)
        det = core.phase
        reported = not det.double_support
        reported_only += reported and not det.swing_confirmed
        expected = reported and (on_reported or det.swing_confirmed)
        assert core.ekf_active == expected, k
        assert bool(core.estimated_phase[0]) == det.double_support  # the port reports the detector's phase
    assert reported_only > 5  # the two options differ on this stream


def test_unknown_options_are_refused(config):
    for key, value in (("predictor", "oracle"), ("velocity_method", "spline")):
        with pytest.raises(ValueError, match=key):
            EstimatorCore(_params(config, **{key: value}))
