"""analysis.predictor_study: the predictors are causal through the whole chain (trajectory ->
sensor -> estimator -> features), the fits recover known relations, the CV baseline is the
closed form, the capture-point model is the LIPM's, and nothing is fitted on held-out takes.
Synthetic motions only (the corpus study itself is `python -m analysis.predictor_study`)."""

import dataclasses
import math

import numpy as np
import pytest

from analysis import predictor_study as ps
from diagrams.trajectory_csv import RecordedTrajectory

DT = 0.01
SMALL_GRID = dict(ss_duration_s=(0.15, 0.25), offset_forward_m=(-0.05, 0.0), offset_lateral_m=(0.0,),
                  omega_scale=(1.0, 1.5))


def _trajectory(t, pelvis_xy, left, right, yaw=None):
    K = len(t)
    return RecordedTrajectory(t=t, pelvis=np.column_stack([pelvis_xy, np.full(K, 0.95)]),
                              pelvis_yaw=np.zeros(K) if yaw is None else yaw, lfoot=left, rfoot=right)


def _rock_steps(duration=5.0, period=1.0, amplitude=0.12, seed=0):
    """A salsa-like rock step: the pelvis swings back and forth along x (and a little in y);
    each foot in turn swings (0.3 s, raised, fast) while the other stands."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + 1e-9, DT)
    phase = 2 * math.pi * t / period + rng.uniform(0, 0.3)
    pelvis = np.column_stack([amplitude * np.sin(phase) + 0.05 * t, 0.03 * np.sin(0.5 * phase)])
    yaw = 0.2 * np.sin(0.5 * phase)
    feet = []
    for foot, (y0, start) in enumerate(((0.1, 0.0), (-0.1, 0.5))):
        s = np.mod(t / period - start, 1.0) / 0.3  # swing during the first 0.3 of its half
        swing = s < 1.0
        cycle = np.floor(t / period - start)
        x_from = 0.25 * (np.mod(cycle, 2) - 0.5) + 0.05 * cycle * period
        x_to = 0.25 * (np.mod(cycle + 1, 2) - 0.5) + 0.05 * (cycle + 1) * period
        u = np.clip(s, 0.0, 1.0)
        x = np.where(swing, x_from + (x_to - x_from) * (3 * u**2 - 2 * u**3), x_to)
        z = np.where(swing, 0.08 * np.sin(math.pi * u), 0.0)
        feet.append(np.column_stack([x, np.full(len(t), y0), z]))
    return _trajectory(t, pelvis, feet[0], feet[1], yaw)


# ---------------------------------------------------------------------------------------
# The CV baseline on a constant-acceleration path.


def test_cv_baseline_is_the_closed_form_on_a_constant_acceleration_path():
    t = np.arange(0.0, 4.0 + 1e-9, DT)
    a = np.array([0.4, -0.2])
    pelvis = 0.5 * a * t[:, None] ** 2 + np.array([0.3, 0.1]) * t[:, None]
    K = len(t)
    left = np.zeros((K, 3))  # planted throughout
    right = np.column_stack([0.5 * t, np.full(K, -0.2), np.full(K, 0.1)])  # moving: never planted
    rec = ps.record_take(_trajectory(t, pelvis, left, right), take="ca", sensor_noise=False)
    state = ps.causal_state(rec)
    for T in ps.HORIZONS:
        cv = ps.constant_velocity_predict(state, T)
        s = ps.score(rec, T, cv)
        assert s["samples"] > 200
        # the closed form is the estimator's own baseline, on run_predict's samples
        assert s["pos_rmse_m"] == pytest.approx(s["cv_pos_rmse_m"], abs=1e-12)
        # ... and a CV prediction of a constant acceleration misses by |a| T^2 / 2
        assert s["pos_rmse_m"] == pytest.approx(np.hypot(*a) * T * T / 2, rel=0.01)
        # constant acceleration (gains 1) is exact up to the filter's noise
        ca = ps.damped_ca_predict(state, T, ((1.0, 1.0), (1.0, 1.0)))
        assert ps.score(rec, T, ca)["pos_rmse_m"] < 0.05 * s["pos_rmse_m"]


# ---------------------------------------------------------------------------------------
# Causality through the whole chain.


def _all_predictions(state, fitted):
    return {T: ps.predict_all(state, T, fitted) for T in ps.HORIZONS}


def test_no_prediction_reads_the_future():
    traj = _rock_steps()
    rec = ps.record_take(traj, take="a")
    state = ps.causal_state(rec)
    truth = {T: [ps.score(rec, T, ps.constant_velocity_predict(state, T))["truth"]] for T in ps.HORIZONS}
    masks = {T: [ps.score(rec, T, ps.constant_velocity_predict(state, T))["mask"]] for T in ps.HORIZONS}
    fitted = ps.fit_models([state], truth, masks, ridge_choice={T: ("full+timing", 1.0) for T in ps.HORIZONS},
                           cp_grid=SMALL_GRID)
    before = _all_predictions(state, fitted)
    # the future after t_cut changes: pelvis and feet (smoothly: no glitch for the repair to see)
    t_cut = 3.0
    late = np.clip(traj.t - t_cut, 0.0, None)
    bump = 0.3 * late**2
    changed = dataclasses.replace(traj, pelvis=traj.pelvis + np.column_stack([bump, -bump, 0 * bump]),
                                  pelvis_yaw=traj.pelvis_yaw + 0.5 * late**2,
                                  lfoot=traj.lfoot + np.column_stack([bump, 0 * bump, 0 * bump]))
    rec2 = ps.record_take(changed, take="a")
    state2 = ps.causal_state(rec2)
    after = _all_predictions(state2, fitted)
    assert np.array_equal(rec.sample_t, rec2.sample_t)
    past = rec.sample_t <= t_cut - 0.1  # clean_trajectory's glitch windows are centred (+-50 ms)
    future = rec.sample_t > t_cut + 0.1
    assert past.sum() > 200 and future.sum() > 100
    for field in ("pose", "velocity", "acceleration", "stance", "swing", "history", "elapsed"):
        assert np.array_equal(getattr(state, field)[past], getattr(state2, field)[past]), field
    for T in ps.HORIZONS:
        for name in ps.PREDICTORS:
            assert np.array_equal(before[T][name][past], after[T][name][past]), (T, name)
            assert not np.allclose(before[T][name][future], after[T][name][future]), (T, name)


def test_causal_state_reads_no_later_measurement():
    rec = ps.record_take(_rock_steps(duration=3.0), take="a")
    i = len(rec.sample_t) // 2
    spoiled = dataclasses.replace(rec, meas_waist=rec.meas_waist.copy(), meas_feet=rec.meas_feet.copy(),
                                  cv=rec.cv.copy(), lipm=rec.lipm.copy(), est_phase=rec.est_phase.copy())
    later = rec.meas_t > rec.sample_t[i]
    spoiled.meas_waist[later] += 1.0
    spoiled.meas_feet[later] -= 1.0
    spoiled.cv[i + 1:] += 1.0
    spoiled.lipm[i + 1:] += 1.0
    spoiled.est_phase[i + 1:, 0] = 1.0 - spoiled.est_phase[i + 1:, 0]
    a, b = ps.causal_state(rec), ps.causal_state(spoiled)
    for field in ("pose", "velocity", "acceleration", "stance", "swing", "stance_velocity", "swing_velocity",
                  "history", "elapsed", "double_support", "support"):
        assert np.array_equal(getattr(a, field)[:i + 1], getattr(b, field)[:i + 1]), field
    assert not np.array_equal(a.history[i + 1:], b.history[i + 1:])


# ---------------------------------------------------------------------------------------
# The fits recover known relations.


def _random_state(rng, M=3000, N=30):
    th = rng.uniform(-math.pi, math.pi, M)
    support = rng.integers(0, 2, M)
    return ps.CausalState(
        t=np.arange(M) * DT, pose=np.column_stack([rng.normal(size=(M, 2)), th]),
        velocity=np.column_stack([rng.normal(size=(M, 2)), rng.normal(scale=0.5, size=M)]),
        acceleration=rng.normal(size=(M, 2)), double_support=rng.random(M) < 0.3, support=support,
        elapsed=rng.uniform(0, 0.4, M), stance=rng.normal(size=(M, 2)), swing=rng.normal(size=(M, 2)),
        stance_velocity=rng.normal(size=(M, 2)), swing_velocity=rng.normal(size=(M, 2)),
        history=rng.normal(size=(M, len(ps.HISTORY_LAGS_S), 2)), lipm=rng.normal(size=(M, N, 2)), dt=DT)


def test_ridge_recovers_a_known_residual_in_the_mirrored_heading_frame():
    rng = np.random.default_rng(1)
    T = 0.2
    groups = ps.FEATURE_SETS["full+timing"]
    states = [_random_state(rng) for _ in range(2)]
    F = ps.residual_features(states[0], T, groups).shape[1]
    W = rng.normal(scale=0.05, size=(F, 2))
    c = np.array([0.02, -0.01])

    def truth(s):  # CV + a linear residual of the features, mirrored heading frame
        d = ps.residual_features(s, T, groups) @ W + c
        d[:, 1] *= s.side
        return ps.constant_velocity_predict(s, T) + ps.from_heading(d, s.heading)

    targets = [truth(s) for s in states]
    masks = [np.ones(len(s.t), dtype=bool) for s in states]
    model = ps.fit_residual(states, targets, masks, T, groups, weight=1e-6)
    test = _random_state(rng)
    assert np.allclose(ps.ridge_predict(test, T, model, groups), truth(test), atol=1e-8)
    # and a penalty shrinks the correction towards CV
    shrunk = ps.fit_residual(states, targets, masks, T, groups, weight=1e6)
    cv = ps.constant_velocity_predict(test, T)
    assert np.linalg.norm(ps.ridge_predict(test, T, shrunk, groups) - cv) < 0.1 * np.linalg.norm(truth(test) - cv)


def test_damped_ca_fit_recovers_known_gains():
    rng = np.random.default_rng(2)
    T = 0.3
    kv, ka = np.array([0.8, 0.5]), np.array([0.3, 0.2])
    states = [_random_state(rng, M=500) for _ in range(3)]
    targets = [ps.damped_ca_predict(s, T, (kv, ka)) for s in states]
    masks = [np.ones(len(s.t), dtype=bool) for s in states]
    fkv, fka = ps.fit_damped_ca(states, targets, masks, T)
    assert np.allclose(fkv, kv) and np.allclose(fka, ka)


# ---------------------------------------------------------------------------------------
# The capture-point model.


def test_lipm_pivot_is_the_pendulum_and_the_capture_point_brings_it_to_rest():
    w = math.sqrt(9.81 / 0.9)
    c0, v0, p = np.array([0.1, -0.05]), np.array([0.4, 0.3]), np.array([0.02, 0.0])
    # explicit integration of c'' = w^2 (c - p)
    c, v, h = c0.copy(), v0.copy(), 1e-5
    for _ in range(int(0.3 / h)):
        v = v + h * w * w * (c - p)
        c = c + h * v
    cc, vv = ps.lipm_pivot(c0, v0, p, w, 0.3)
    assert np.allclose(cc, c, atol=1e-4) and np.allclose(vv, v, atol=1e-3)
    xi = c0 + v0 / w
    for t in (0.1, 0.5, 3.0):
        ct, vt = ps.lipm_pivot(c0, v0, xi, w, t)
        assert np.allclose(ct, xi + (c0 - xi) * math.exp(-w * t))
        assert np.allclose(vt, v0 * math.exp(-w * t))


def test_capture_point_model_in_each_phase():
    rng = np.random.default_rng(3)
    s = _random_state(rng, M=400)
    w = math.sqrt(9.81 / 0.9)
    T = 0.3
    c0, v0 = s.pose[:, :2], s.velocity[:, :2]
    # double support, b = 0: the CoM settles onto the capture point
    ds = dataclasses.replace(s, double_support=np.ones(400, dtype=bool))
    p = ps.CapturePointParams(ss_duration_s=0.2, omega=w)
    assert np.allclose(ps.capture_point_predict(ds, T, p), c0 + v0 * (1 - math.exp(-w * T)) / w)
    ss = dataclasses.replace(s, double_support=np.zeros(400, dtype=bool))
    # touch-down beyond the horizon: the LIPM about the stance foot throughout
    late = ps.CapturePointParams(ss_duration_s=10.0, omega=w)
    assert np.allclose(ps.capture_point_predict(ss, T, late), ps.lipm_pivot(c0, v0, s.stance, w, T)[0])
    # touch-down now: the step is to the capture point (+ b) at once, as in double support
    b = ps.CapturePointParams(ss_duration_s=0.0, offset_forward_m=0.05, offset_lateral_m=0.02, omega=w)
    assert np.allclose(ps.capture_point_predict(ss, T, b),
                       ps.capture_point_predict(dataclasses.replace(s, double_support=~ss.double_support), T, b))
    # the lateral offset is towards the stance foot: mirrored between the feet
    one = dataclasses.replace(ds, pose=np.column_stack([c0, np.zeros(400)]), velocity=np.zeros((400, 3)))
    d = ps.capture_point_predict(one, T, b) - c0  # at rest, the CoM falls away from the foothold
    k = math.cosh(w * T) - 1.0
    assert np.allclose(d[:, 0], -0.05 * k) and np.allclose(d[:, 1], -0.02 * k * one.side)


# ---------------------------------------------------------------------------------------
# The split.


def test_nothing_is_fitted_on_the_held_out_take():
    records = {k: ps.record_take(_rock_steps(duration=4.0, seed=i), take=k) for i, k in enumerate("abc")}
    study = ps.run_study(records, train=("a", "b"), held_out=("c",), cp_grid=SMALL_GRID)
    spoiled = dict(records)
    spoiled["c"] = dataclasses.replace(records["c"], truth_pose=records["c"].truth_pose + 0.3)
    other = ps.run_study(spoiled, train=("a", "b"), held_out=("c",), cp_grid=SMALL_GRID)
    f, g = study["fitted"], other["fitted"]
    assert f.cp_fit == g.cp_fit and f.cp_nominal == g.cp_nominal and f.ridge_choice == g.ridge_choice
    for T in ps.HORIZONS:
        assert np.array_equal(f.ridge[T].weights, g.ridge[T].weights)
        assert all(np.array_equal(x, y) for x, y in zip(f.damped_ca[T], g.damped_ca[T]))
        assert study["rows"][T]["a"] == other["rows"][T]["a"]  # the training rows too
        assert study["rows"][T]["c"]["cv"] != other["rows"][T]["c"]["cv"]  # the spoiled truth is scored
    text = ps.format_tables(study)
    assert "held-out" in text and "Goal" in text
