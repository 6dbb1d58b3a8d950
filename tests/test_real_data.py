"""Real motion capture (CMU salsa leader) against model (4): the analysis helpers on synthetic
data, and what the recorded-trajectory path achieves on the three takes (skipped without
../shared/data). The estimator settings (`REAL_DATA_OVERRIDES`) were chosen on take 04 only;
takes 14 and 15 are held out."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from analysis import real_data
from analysis.prediction import synthetic_lipm_motion
from diagrams.trajectory_csv import RecordedTrajectory
from systems.lipm import DancerParams

CMU = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cmu_salsa"
HAVE_CMU = all((CMU / f"salsa_leader_cmu60_{k}_100hz.csv").is_file() for k in real_data.TAKES)


# ---------------------------------------------------------------------------------------
# Helpers on synthetic data


def test_repair_glitches_removes_a_spike_and_keeps_smooth_motion():
    t = np.arange(0, 2, 0.01)
    x = np.column_stack([np.sin(3 * t), 0.5 * t])
    bad = x.copy()
    bad[100:102] += [0.07, -0.05]  # a two-frame spike
    fixed, mask = real_data.repair_glitches(t, bad, threshold=0.015)
    assert mask[100] and mask[101] and mask.sum() <= 6
    assert np.max(np.abs(fixed - x)) < 0.002
    same, none = real_data.repair_glitches(t, x, threshold=0.015)
    assert not none.any() and np.array_equal(same, x)


def _trajectory(t, pelvis_xy, yaw=None):
    K = len(t)
    pelvis = np.column_stack([pelvis_xy, np.full(K, 0.9)])
    feet = np.zeros((K, 3))
    return RecordedTrajectory(t=t, pelvis=pelvis, pelvis_yaw=np.zeros(K) if yaw is None else yaw,
                              lfoot=feet.copy(), rfoot=feet.copy(), source="synthetic")


def test_clean_trajectory_repairs_a_root_flip_and_artefact_mask_flags_a_step():
    t = np.arange(0, 3, 0.01)
    xy = np.column_stack([0.5 * t, 0.1 * np.sin(4 * t)])
    yaw = 0.3 * t
    yaw_bad = yaw.copy()
    yaw_bad[150:153] -= 0.8  # the 50 deg root flip of take 04
    xy_bad = xy.copy()
    xy_bad[150:153, 0] += 0.07
    clean, counts = real_data.clean_trajectory(_trajectory(t, xy_bad, yaw_bad))
    assert 3 <= counts["pelvis"] <= 9
    assert np.max(np.abs(clean.pelvis_yaw - yaw)) < 0.01
    assert np.max(np.abs(clean.pelvis[:, :2] - xy)) < 0.002
    assert real_data.artefact_mask(clean).all()  # smooth motion: everything scored
    step = xy.copy()
    step[200:, 1] += 0.03  # a persistent 3 cm jump in one frame
    ok = real_data.artefact_mask(_trajectory(t, step))
    assert not ok[200] and ok[100] and ok[-1]
    assert 0.7 < (~ok).sum() * 0.01 < 0.9  # 0.3 s before, 0.5 s after
    # clean_trajectory spreads the step over +-50 ms (no velocity impulse) and reports it
    smooth, info = real_data.clean_trajectory(_trajectory(t, step))
    assert info["pelvis_step_times_s"] and abs(info["pelvis_step_times_s"][0] - 2.0) < 0.02
    d2 = np.abs(np.diff(smooth.pelvis[:, 1], 2))
    assert d2.max() < 0.004
    assert np.array_equal(real_data.artefact_mask(smooth, step_times=info["pelvis_step_times_s"]), ok)


def test_truth_phases_of_a_trajectory_use_its_toes_unless_asked_for_the_ankle_rule():
    """motion_from_trajectory: a pivot on the ball of the left foot (ankle up 6 cm, the toe
    planted) while the right is in the air: single support on the left with the toes (the
    default rule, "feet"), double support by the ankle rule or without toes."""
    from analysis.prediction import CONTACT_RULES, motion_from_trajectory

    t = np.arange(0, 1, 0.01)
    K = len(t)
    piv = (t >= 0.4) & (t < 0.6)
    lfoot = np.tile([0.0, 0.1, 0.08], (K, 1))
    lfoot[piv, 2] += 0.06
    rfoot = np.tile([0.0, -0.1, 0.08], (K, 1))
    rfoot[(t >= 0.2) & (t < 0.8), 2] += 0.1  # the right foot up
    ltoe = np.tile([0.15, 0.1, 0.02], (K, 1))
    rtoe = rfoot + [0.15, 0.0, -0.06]
    traj = dataclasses.replace(_trajectory(t, np.zeros((K, 2))), lfoot=lfoot, rfoot=rfoot, ltoe=ltoe, rtoe=rtoe)
    assert CONTACT_RULES[0] == "feet"
    feet = motion_from_trajectory(traj)
    ankle = motion_from_trajectory(traj, "ankle")
    bare = motion_from_trajectory(dataclasses.replace(traj, ltoe=None, rtoe=None))
    assert not feet.double_support[piv].any() and np.all(feet.support[piv] == 0)
    assert ankle.double_support[piv].all() and bare.double_support[piv].all()
    assert np.array_equal(ankle.double_support, bare.double_support)
    with pytest.raises(ValueError, match="contact rule"):
        motion_from_trajectory(traj, "height")


def test_clean_trajectory_repairs_the_toes_too():
    t = np.arange(0, 2, 0.01)
    K = len(t)
    toe = np.column_stack([0.3 * t, np.zeros(K), np.full(K, 0.02)])
    bad = toe.copy()
    bad[100] += [0.0, 0.08, 0.0]
    traj = dataclasses.replace(_trajectory(t, np.zeros((K, 2))), ltoe=bad, rtoe=toe.copy())
    clean, counts = real_data.clean_trajectory(traj)
    assert counts["ltoe"] >= 1 and counts["rtoe"] == 0 and "lheel" not in counts
    assert np.max(np.abs(clean.ltoe - toe)) < 1e-3 and clean.lheel is None


def test_truth_state_prediction_on_a_model_matched_walk():
    params = DancerParams()
    motion = synthetic_lipm_motion(params, dt=0.01, n_steps=14, t_ss=0.5, t_ds=0.04, turn_rate_dps=0.0)
    r = real_data.truth_state_prediction(motion, horizons=(0.1, 0.2), params=params, cop="ankle",
                                         phase_mode="paper", cutoff_hz=15.0)
    for T in (0.1, 0.2):
        inside = r[T]["inside"]
        assert inside["samples"] > 100
        # model (4) from (nearly) exact states: far better than CV inside single support
        assert inside["lipm"][0] < 0.3 * inside["cv"][0]
    oracle = real_data.truth_state_prediction(motion, horizons=(0.2,), params=params, cop="ankle",
                                              phase_mode="oracle", cutoff_hz=15.0)
    assert oracle[0.2]["inside"]["lipm"] == r[0.2]["inside"]["lipm"]  # same until the phase ends
    fit = real_data.fit_lipm_omega2(motion, cop="ankle", cutoff_hz=15.0)
    assert fit["r2"] > 0.9
    assert 0.85 < fit["w2"] / (params.g / params.z_c) < 1.15


# ---------------------------------------------------------------------------------------
# The three takes (measured)


@pytest.fixture(scope="module")
def takes(tmp_path_factory):
    if not HAVE_CMU:
        pytest.skip("shared CMU data not present")
    from analysis.prediction import run_predict

    out = {}
    for k in real_data.TAKES:
        d = tmp_path_factory.mktemp(f"take{k}")
        out[k] = run_predict(trajectory_csv=real_data.take_path(CMU, k), horizons=[0.1, 0.2, 0.3], seed=0,
                             out_dir=d, quiet=True)
    return out


@pytest.mark.skipif(not HAVE_CMU, reason="shared CMU data not present")
def test_lipm_beats_constant_velocity_at_short_horizons_on_every_take(takes):
    for k, r in takes.items():
        lipm_pos = np.array(r["pos_rmse_m"])
        cv_pos = np.array(r["baselines"]["const_velocity"]["pos_rmse_m"])
        lipm_ang = np.array(r["ang_rmse_deg"])
        cv_ang = np.array(r["baselines"]["const_velocity"]["ang_rmse_deg"])
        assert r["predictor"] == "phase_aware"
        # position: below CV at every horizon on all takes (measured with the toes' truth
        # phases 8-11 % at 0.1 s, 5-8 % at 0.2 s, 1-5 % at 0.3 s; by the ankle rule 7-9 %,
        # 4-6 %, 1-2 %)
        assert np.all(lipm_pos < cv_pos), k
        assert lipm_pos[0] < 0.95 * cv_pos[0], k
        # heading: below CV at 0.1-0.2 s (1-3 %); at 0.3 s even (within 0.25 %, +0.07 deg on 04)
        assert np.all(lipm_ang[:2] < cv_ang[:2]), k
        assert lipm_ang[2] < 1.005 * cv_ang[2], k
        # the position gain is the model's: CV from the EKF's own state is no better than the
        # baseline; the heading's is the filter's ((4) barely turns the body): CV from the EKF
        # heading is as good as (4) (within 1 %)
        ctrl = r["control_cv_of_ekf_state"]
        assert np.all(lipm_pos < 0.995 * np.array(ctrl["pos_rmse_m"])), k
        assert np.all(np.abs(lipm_ang / np.array(ctrl["ang_rmse_deg"]) - 1.0) < 0.015), k
        # the paper's predictor ((4) over the whole horizon) loses to CV at 0.2-0.3 s: single
        # supports of salsa last ~0.25 s, (4) keeps diverging from the old stance foot
        paper = np.array(r["variants"]["paper"]["pos_rmse_m"])
        assert paper[2] > 1.1 * cv_pos[2], k
        assert r["phase_agreement"] > 0.65, k  # 0.71-0.77 (0.59-0.71 by the ankle rule)


@pytest.mark.skipif(not HAVE_CMU, reason="shared CMU data not present")
def test_the_toes_of_the_ext_files_halve_the_samples_with_no_foot_planted(takes):
    """Leader and follower of each take, 100 Hz files with their `_ext` toes: no foot planted
    by the ankle rule in 22-27% (leader) and 40-56% (follower) of the samples, with the toes
    9-11% and 18-27% (what is left: 30-40 ms weight transfers on toes sliding at 0.4-0.5 m/s,
    above the 0.35 m/s)."""
    from diagrams.recorded import ext_path_for, foot_points, with_ext_points
    from diagrams.trajectory_csv import read_trajectory_csv
    from systems.recorded_phases import no_foot_planted_share

    for k in real_data.TAKES:
        ext = str(ext_path_for(real_data.take_path(CMU, k)))
        opts = takes[k]["trajectory_options"]
        assert opts["contact_rule"] == "feet" and opts["foot_points"] == {"ltoe": ext, "rtoe": ext}, k
        for name, most in ((f"salsa_leader_cmu60_{k}_100hz.csv", 0.12), (f"salsa_follower_cmu61_{k}_100hz.csv", 0.3)):
            traj = with_ext_points(read_trajectory_csv(CMU / name))
            ankle = no_foot_planted_share(traj.t, traj.lfoot, traj.rfoot)
            feet = no_foot_planted_share(traj.t, traj.lfoot, traj.rfoot, **foot_points(traj))
            assert feet < most and feet < 0.55 * ankle, (name, ankle, feet)


@pytest.mark.skipif(not HAVE_CMU, reason="shared CMU data not present")
def test_truth_state_upper_bound_on_every_take(takes):
    for k, r in takes.items():
        ub = r["truth_state_upper_bound"]
        for T in ("0.1", "0.2", "0.3"):
            paper, oracle = ub["paper"][T]["all"], ub["oracle"][T]["all"]
            # with a perfect knowledge of the single support's end, (4) from truth states beats
            # CV (at 0.3 s by 6-9 %; by the ankle rule 0-10 %, take 04 about even)
            assert oracle["lipm"][0] <= 1.001 * oracle["cv"][0], (k, T)
        assert ub["paper"]["0.1"]["all"]["lipm"][0] < ub["paper"]["0.1"]["all"]["cv"][0], k
        assert ub["paper"]["0.3"]["all"]["lipm"][0] > 1.1 * ub["paper"]["0.3"]["all"]["cv"][0], k


@pytest.mark.skipif(not HAVE_CMU, reason="shared CMU data not present")
def test_the_lipm_explains_a_minority_of_the_pelvis_acceleration():
    for k in real_data.TAKES:
        motion, toes, _ = real_data.load_take(CMU, k)
        ankle = real_data.fit_lipm_omega2(motion, toes, "ankle")
        toe = real_data.fit_lipm_omega2(motion, toes, "toe")
        assert 0.0 < ankle["r2"] < 0.5, k  # some of it (better than a constant), a minority
        assert toe["r2"] < ankle["r2"], k  # the toe is a worse CoP than the ankle
        assert ankle["w2"] > 1.1 * 9.81 / 0.9, k  # stiffer than z_c = 0.9 m (z_c 0.47-0.74 m)
