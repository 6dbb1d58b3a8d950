"""The predictor on real people: causal predictors of the leader's waist
fitted on the training takes of the CMU salsa corpus and scored on the held-out takes against
constant velocity, on the samples and horizons of `pbdr predict` (`analysis.prediction`).

The question. With truth states and truth phases, model (4) beat constant velocity (CV) by
only 0-10 % at T = 0.3 s on salsa (`analysis.real_data.truth_state_prediction`): the model,
not the estimator, limits the paper's predictor. The goal of the item: 10 % better than CV at
0.2 and 0.3 s on the held-out takes.

Split (`analysis.salsa_corpus`): everything is fitted and chosen on `TRAIN_TAKES` (01-05);
`HELD_OUT_TAKES` (12-15) are only predicted. The training takes' rows are leave-one-take-out
(each predicted by the models fitted on the other four), so no row of the tables is an
in-sample fit.

Samples (`record_take`). A take goes through exactly what `run_predict(trajectory=...)` runs:
the `_ext` toes, `analysis.real_data.clean_trajectory`, the truth phases of the "feet" contact
rule, the artefact mask, the sim-velocity scenario with `REAL_DATA_OVERRIDES`, seed 0, and the
leader -> mocap sensor -> DancerEstimator blocks of `diagrams.estimation` (built here as there,
in the same order, so the sensor noise is the same draw; a second logger keeps the sensor's
measurements, which the predictors below read). One row per prediction from a new sample, as
`predict_motion` keeps them; every score is `analysis.prediction.evaluate_prediction` (truth
single support at the sample, not an artefact, after the 0.5 s warm-up, the horizon inside the
take), so the CV row is run_predict's `baselines.const_velocity` on the same samples (the CLI
checks it against `run_predict` take by take).

What a predictor may read at a sample (`causal_state`, the only door to the data): the
estimator's outputs of that row and earlier rows (its smoothed pose and velocity, the origin
of the CV baseline; its estimated phase; its LIPM prediction) and the sensor's measurements up
to the sample's time. Nothing later: tests/test_predictor_study.py perturbs the future and
checks that no prediction changes, through the whole chain from the trajectory.

Predictors of the waist's floor position at t + T (the columns of the tables):

- `cv`: constant velocity from the estimator's smoothed pose and velocity, p + v T (the
  closed form of run_predict's baseline).
- `lipm`: the shipped estimator's phase-aware prediction (model (4), Kajita et al. 2001 /
  the paper, until the expected end of the single support, constant velocity after), as
  run_predict scores it.
- `cp_nominal`, `cp_fit`: a capture-point step model (`capture_point_predict`). The
  capture point (Pratt et al. 2006; the divergent component of motion of Englsberger et al.
  2015) of the LIPM c'' = omega^2 (c - p) (Kajita et al. 2001) is xi = c + c' / omega: with the
  centre of pressure p held at xi the CoM comes to rest over it, c(t) = xi + (c0 - xi)
  exp(-omega t). In an estimated single support the CoM rolls about the stance foot (the
  measured one of the estimated support) until the expected touch-down (a single support of
  `ss_duration_s` from its detection); the swing foot lands at the capture point of that
  instant plus an offset b (heading frame: forward, and lateral towards the stance foot), and
  the CoM rolls about that foothold for the rest of the horizon; in an estimated double
  support the weight is over the foothold already, xi + b of now. `cp_nominal`: b = 0 (a step
  to the capture point), omega = sqrt(g / z_c) of Table III, `ss_duration_s` the mean
  estimated single support of the training takes; `cp_fit`: the four chosen on the training
  takes (a grid, one set for all horizons).
- `damped_ca`: constant acceleration with fitted gains, p + R(theta) (k_v v_h T + k_a a_h T^2
  / 2) per heading-frame axis (forward, lateral), v_h and a_h the estimator's velocity and its
  difference over 50 ms; k_v, k_a least squares on the training takes, per horizon. k_v < 1 is
  a velocity that does not persist; CV is k_v = 1, k_a = 0.
- `ridge`: CV plus a learned correction (a "phase-conditioned correction of the rollout"):
  ridge regression (Hoerl and Kennard 1970) of truth - CV at t + T in the heading frame,
  mirrored across the heading for a right-foot support (one model for both feet), per horizon,
  on causal features: the velocity, yaw rate and acceleration in the heading frame, the
  measured waist 0.03-0.6 s ago relative to now (`HISTORY_LAGS_S`), the stance and swing
  feet relative to the waist and their velocities, the estimated phase (double support, foot),
  the LIPM rollout's departure from CV, optionally the time since the phase started (groups
  of `FEATURE_SETS`). The feature set and the ridge weight are chosen per horizon by
  leave-one-take-out over the training takes (printed).

Measured (`python -m analysis.predictor_study`, seed 0; held-out mean RMSE, gain over CV at
0.1 / 0.2 / 0.3 s; CV 3.33 / 10.62 / 20.13 cm):

- LIPM phase-aware (shipped): +8.5 / +5.1 / +1.5 %, the baseline row (run_predict's).
- capture point, nominal (nothing fitted but the mean single support, 0.18 s): +11.5 / +14.3
  / +17.4 %; fitted (0.15 s, 5 cm behind the capture point, omega 4.95 1/s): +14.9 / +18.7 /
  +22.1 %.
- damped constant acceleration: +15.4 / +17.4 / +21.4 %; k_v forward / lateral 0.96 / 0.85,
  0.88 / 0.67, 0.77 / 0.50 at the three horizons: the pelvis's velocity does not persist (a
  salsa basic step goes back and forth), which CV and the LIPM (which accelerates the CoM away
  from its pivot) both assume it does.
- ridge residual: +28.7 / +29.2 / +31.2 %, every held-out take above +26 %; the training takes
  leave-one-take-out +29.6 / +31.3 / +33.4 %. The kinematic features alone give 23 / 25 / 29 %
  (LOTO on the training takes), the feet, phase and LIPM terms the rest; the time since the
  phase started adds nothing (-0.5), nor (tried while developing, LOTO) phase interactions of
  every feature, longer history or the capture-point prediction as a feature (within 0.5);
  mirroring for the right foot gave +1.5. The ridge weight does not matter below 0.1.
- What is left (ridge, held-out, 0.3 s: 13.8 cm): forward and lateral alike (9.8 / 9.7 cm per
  heading-frame component); 96 % of the 0.3 s horizons (84 % at 0.2 s) cross into the next
  truth phase (salsa's single supports are short), and those miss by 14.0 cm against 9.9 cm
  for the few that stay inside one single support (CV: 20.4 against 14.2 cm).

References:
    S. Kajita, F. Kanehiro, K. Kaneko, K. Yokoi, H. Hirukawa, "The 3D linear inverted pendulum
    mode: a simple modeling for a biped walking pattern generation", IEEE/RSJ IROS 2001.
    J. Pratt, J. Carff, S. Drakunov, A. Goswami, "Capture point: a step toward humanoid push
    recovery", IEEE-RAS Humanoids 2006.
    J. Englsberger, C. Ott, A. Albu-Schaeffer, "Three-dimensional bipedal walking control
    based on divergent component of motion", IEEE Trans. Robotics 31(2), 2015.
    A. E. Hoerl, R. W. Kennard, "Ridge regression: biased estimation for nonorthogonal
    problems", Technometrics 12(1), 1970.

Run: `python -m analysis.predictor_study` (about 30 s on 2 cores: nine takes recorded, the models
fitted, run_predict once per take for the check; `--no-check` skips that).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
from pathlib import Path
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from analysis.prediction import evaluate_prediction
from systems.lipm import TH, THD, XD, YD, X, Y

HORIZONS = (0.1, 0.2, 0.3)
GOAL_GAIN = 0.10  # the item's goal: 10 % better than CV at 0.2 and 0.3 s on the held-out takes
GOAL_HORIZONS = (0.2, 0.3)
# how far back the acceleration and the feet's velocities difference [s]
DIFFERENCE_WINDOW_S = 0.05
# the measured waist this long ago is a feature of the ridge model [s]
HISTORY_LAGS_S = (0.03, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6)
# the time since the phase started, as a feature, saturates here [s]
ELAPSED_CAP_S = 0.5
# feature groups of the ridge model (`residual_features`) and the sets tried
FEATURE_SETS = {
    "kinematic": ("kinematic",),
    "full": ("kinematic", "feet", "phase", "lipm"),
    "full+timing": ("kinematic", "feet", "phase", "lipm", "timing"),
}
RIDGE_WEIGHTS = (0.1, 1.0, 10.0, 100.0)
# the capture-point model's grid (`fit_capture_point`)
CP_GRID = dict(ss_duration_s=(0.1, 0.15, 0.2, 0.25, 0.3), offset_forward_m=(-0.15, -0.1, -0.05, 0.0, 0.05),
               offset_lateral_m=(-0.05, 0.0, 0.05, 0.1), omega_scale=(1.0, 1.25, 1.5, 1.75, 2.0))
PREDICTORS = ("cv", "lipm", "cp_nominal", "cp_fit", "damped_ca", "ridge")
LABELS = {"cv": "CV", "lipm": "LIPM phase-aware", "cp_nominal": "capture pt nominal",
          "cp_fit": "capture pt fitted", "damped_ca": "damped const-acc", "ridge": "ridge residual"}


# ---------------------------------------------------------------------------------------
# The samples of a take.


@dataclasses.dataclass
class TakeRecord:
    """One take through run_predict's pipeline, with the sensor's measurements kept.

    Attributes:
        take: the take's name.
        dt: predictor step [s]; d: tracked-frame distance [m].
        truth_t (K,), truth_pose (K, 3): the (repaired) recording, the scores' truth.
        scored (K,) bool: truth single support and not an artefact (`evaluate_prediction`'s
            `truth_single_support` as run_predict passes it).
        truth_phase_id (K,) int: the truth phase segment each sample is in (diagnostics).
        sample_t (M,): the times the predictions start from (one row per new sample).
        cv, lipm (M, N, 6): the estimator's constant-velocity baseline and its prediction, W.
        est_phase (M, 2): [double support 0/1, support foot] of the estimator.
        meas_t (S,), meas_waist (S, 3), meas_feet (S, 4): the sensor's valid samples.
        z_c, g: the estimator's nominal model (Table III).
    """

    take: str
    dt: float
    d: float
    truth_t: np.ndarray
    truth_pose: np.ndarray
    scored: np.ndarray
    truth_phase_id: np.ndarray
    sample_t: np.ndarray
    cv: np.ndarray
    lipm: np.ndarray
    est_phase: np.ndarray
    meas_t: np.ndarray
    meas_waist: np.ndarray
    meas_feet: np.ndarray
    z_c: float = 0.9
    g: float = 9.81


def study_config(seed: int = 0):
    """The scenario run_predict uses for a trajectory: sim-velocity + REAL_DATA_OVERRIDES."""
    from analysis.real_data import REAL_DATA_OVERRIDES
    from diagrams.scenario import load_scenario

    config = load_scenario("sim-velocity", list(REAL_DATA_OVERRIDES))
    return dataclasses.replace(config, sim=dataclasses.replace(config.sim, seed=int(seed)))


def _simulate(config, leader_motion, N: int):
    """`diagrams.estimation.simulate_estimation`'s run (the same diagram, so the same noise
    draw), with the sensor's measurements logged too."""
    from pydrake.common import RandomGenerator
    from pydrake.systems.analysis import Simulator

    from diagrams.estimation import ESTIMATOR_SIGNALS, build_estimation_diagram
    from systems.measurement import PORTS as MEASUREMENT_PORTS

    if config.sensor.kind != "mocap":
        raise ValueError(f"the study runs the mocap sensor of run_predict, not {config.sensor.kind!r}")
    diagram, handles = build_estimation_diagram(config, motion=leader_motion, N=N, log_measurements=True)
    logger, rows = handles.logger, handles.rows
    mlogger, mrows = handles.measurement_logger, handles.measurement_rows
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(config.sim.seed))
    simulator.AdvanceTo(min(config.sim.duration_s, float(leader_motion.t[-1])))
    log = logger.FindLog(simulator.get_context())
    values = np.array(log.data()).T
    est = {name: values[:, rows[name]] for name in ESTIMATOR_SIGNALS}
    mlog = mlogger.FindLog(simulator.get_context())
    mvalues = np.array(mlog.data()).T
    meas = {name: mvalues[:, mrows[name]] for name, _ in MEASUREMENT_PORTS}
    return est, meas


def record_take(trajectory, *, take: str = "", seed: int = 0, horizons: Sequence[float] = HORIZONS,
                sensor_noise: bool = True) -> TakeRecord:
    """A trajectory (`RecordedTrajectory`) through run_predict's pipeline (module docstring);
    sensor_noise False as run_predict's (`analysis.prediction.noise_free`)."""
    from analysis import real_data
    from analysis.prediction import as_leader_motion, motion_from_trajectory, noise_free
    from diagrams.recorded import with_ext_points

    config = study_config(seed)
    if not sensor_noise:
        config = noise_free(config)
    trajectory = with_ext_points(trajectory)
    trajectory, repaired = real_data.clean_trajectory(trajectory)
    motion = motion_from_trajectory(trajectory, "feet")
    valid = real_data.artefact_mask(trajectory, step_times=repaired["pelvis_step_times_s"])
    dt = config.controller.dt
    N = max(max(int(round(T / dt)) for T in horizons), config.controller.N)
    est, meas = _simulate(config, as_leader_motion(motion, config.dancer.z_c), N)
    # one row per prediction from a new sample (`analysis.prediction.predict_motion`)
    pt, bt = est["prediction_time"][:, 0], est["prediction_time"][:, 1]
    keep = np.isfinite(pt) & (np.abs(pt - bt) < 1e-9)
    keep[1:] &= pt[1:] != pt[:-1]
    n = est["predicted_states"].shape[1] // 6
    status = meas["measurement_status"]
    ok = status[:, 0] > 0.5
    ok[1:] &= status[1:, 1] != status[:-1, 1]  # one row per sample
    ds = np.asarray(motion.double_support, dtype=bool)
    label = np.where(ds, 2, np.asarray(motion.support))
    return TakeRecord(
        take=take, dt=dt, d=config.controller.d, truth_t=np.asarray(motion.t, dtype=float),
        truth_pose=np.asarray(motion.waist_pose, dtype=float), scored=~ds & valid,
        truth_phase_id=np.cumsum(np.r_[0, np.diff(label) != 0]), sample_t=pt[keep],
        cv=est["baseline_states"][keep].reshape(-1, n, 6), lipm=est["predicted_states"][keep].reshape(-1, n, 6),
        est_phase=est["estimated_phase"][keep], meas_t=status[ok, 1], meas_waist=meas["measured_waist_pose"][ok],
        meas_feet=meas["measured_feet"][ok], z_c=float(config.dancer.z_c), g=float(config.dancer.g))


def record_corpus_take(take: str, seed: int = 0) -> TakeRecord:
    """`record_take` of a corpus take's leader (`analysis.salsa_corpus.take_csv`)."""
    from analysis.salsa_corpus import take_csv
    from diagrams.trajectory_csv import read_trajectory_csv

    return record_take(read_trajectory_csv(take_csv(take, "leader")), take=take, seed=seed)


# ---------------------------------------------------------------------------------------
# Scoring: run_predict's own function on run_predict's samples.


def horizon_steps(T: float, dt: float) -> int:
    return int(round(T / dt))


def score(rec: TakeRecord, T: float, xy: np.ndarray) -> dict:
    """Position RMSE of a prediction xy (M, 2) of the waist at sample_t + T, by
    `evaluate_prediction` on the record's samples, with the record's CV baseline beside.

    Returns dict: pos_rmse_m, cv_pos_rmse_m, samples, mask (M,) the scored samples, error
    (M, 2) prediction - truth, truth (M, 2) the waist at t + T.
    """
    n = horizon_steps(T, rec.dt)
    states = np.zeros((len(rec.sample_t), n, 6))
    states[:, n - 1, X] = xy[:, 0]
    states[:, n - 1, Y] = xy[:, 1]
    states[:, n - 1, TH] = rec.cv[:, n - 1, TH]
    result, errors = evaluate_prediction(rec.truth_t, rec.truth_pose, rec.scored, rec.sample_t, states,
                                         rec.cv[:, :n], [T], rec.dt, d=rec.d)
    e = errors[float(T)]
    cv = result["baselines"]["const_velocity"]["pos_rmse_m"][0]
    return dict(pos_rmse_m=result["pos_rmse_m"][0], cv_pos_rmse_m=cv,
                samples=result["samples"][0], mask=e["mask"], error=e["lipm"][:, :2], truth=e["truth"][:, :2])


# ---------------------------------------------------------------------------------------
# What is known at a sample.


@dataclasses.dataclass
class CausalState:
    """Per sample i (M rows), what is known at sample_t[i]: rows <= i of the estimator's
    outputs and the measurements up to sample_t[i] (`causal_state`).

    Attributes (W unless said): t (M,); pose (M, 3) the estimator's smoothed waist pose and
    velocity (M, 3) (the CV baseline's origin: baseline row j = pose + velocity (j+1) dt);
    acceleration (M, 2) (velocity now minus DIFFERENCE_WINDOW_S ago); double_support (M,)
    bool and support (M,) int (estimated); elapsed (M,) time since the estimated phase
    started [s]; stance, swing (M, 2) the measured feet of the estimated support and their
    velocities stance_velocity, swing_velocity (M, 2); history (M, L, 2) the measured waist at
    `HISTORY_LAGS_S` ago; lipm (M, N, 2) the estimator's LIPM prediction; dt; z_c, g.
    """

    t: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    double_support: np.ndarray
    support: np.ndarray
    elapsed: np.ndarray
    stance: np.ndarray
    swing: np.ndarray
    stance_velocity: np.ndarray
    swing_velocity: np.ndarray
    history: np.ndarray
    lipm: np.ndarray
    dt: float
    z_c: float = 0.9
    g: float = 9.81

    @property
    def heading(self) -> np.ndarray:
        return self.pose[:, 2]

    @property
    def side(self) -> np.ndarray:
        """(M,) +1 on the left foot (estimated support), -1 on the right: the mirror sign."""
        return np.where(self.support == 0, 1.0, -1.0)


def _last_at_or_before(times, t):
    """Index of the last entry of `times` (increasing) at or before each t; -1 if none."""
    return np.searchsorted(times, np.asarray(t) + 1e-9) - 1


def causal_state(rec: TakeRecord) -> CausalState:
    """The `CausalState` of every sample of a record: row i reads the estimator's rows <= i
    and the measurements at times <= sample_t[i], nothing else."""
    dt = rec.dt
    t = rec.sample_t
    velocity = rec.cv[:, 0, [XD, YD, THD]]
    pose = rec.cv[:, 0, [X, Y, TH]] - velocity * dt
    j = _last_at_or_before(t, t - DIFFERENCE_WINDOW_S)
    has = j >= 0
    jj = np.maximum(j, 0)
    acceleration = np.zeros((len(t), 2))
    acceleration[has] = (velocity[has, :2] - velocity[jj[has], :2]) / (t[has] - t[jj[has]])[:, None]
    double_support = rec.est_phase[:, 0] > 0.5
    support = np.round(rec.est_phase[:, 1]).astype(int)
    label = np.where(double_support, 2, support)
    elapsed = np.zeros(len(t))
    start = t[0] if len(t) else 0.0
    for i in range(len(t)):
        if i == 0 or label[i] != label[i - 1]:
            start = t[i]
        elapsed[i] = t[i] - start
    k = np.maximum(_last_at_or_before(rec.meas_t, t), 0)
    kb = np.maximum(_last_at_or_before(rec.meas_t, t - DIFFERENCE_WINDOW_S), 0)
    span = np.maximum(rec.meas_t[k] - rec.meas_t[kb], dt)[:, None]
    feet, feet_before = rec.meas_feet[k], rec.meas_feet[kb]
    left = support[:, None] == 0
    stance = np.where(left, feet[:, 0:2], feet[:, 2:4])
    swing = np.where(left, feet[:, 2:4], feet[:, 0:2])
    stance_v = np.where(left, feet[:, 0:2] - feet_before[:, 0:2], feet[:, 2:4] - feet_before[:, 2:4]) / span
    swing_v = np.where(left, feet[:, 2:4] - feet_before[:, 2:4], feet[:, 0:2] - feet_before[:, 0:2]) / span
    history = np.stack([rec.meas_waist[np.maximum(_last_at_or_before(rec.meas_t, t - lag), 0), :2]
                        for lag in HISTORY_LAGS_S], axis=1)
    return CausalState(t=t, pose=pose, velocity=velocity, acceleration=acceleration, double_support=double_support,
                       support=support, elapsed=elapsed, stance=stance, swing=swing, stance_velocity=stance_v,
                       swing_velocity=swing_v, history=history, lipm=rec.lipm[:, :, [X, Y]], dt=dt, z_c=rec.z_c,
                       g=rec.g)


def to_heading(v, heading):
    """World (..., 2) vectors in the heading frame (forward, left)."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)


def from_heading(v, heading):
    """Heading-frame (..., 2) vectors in W (the inverse of `to_heading`)."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


# ---------------------------------------------------------------------------------------
# The models: pure numpy on a CausalState.


def constant_velocity_predict(state: CausalState, T: float) -> np.ndarray:
    """(M, 2) p + v T: run_predict's constant-velocity baseline in closed form."""
    return state.pose[:, :2] + state.velocity[:, :2] * T


def lipm_predict(state: CausalState, T: float) -> np.ndarray:
    """(M, 2) the shipped estimator's prediction (phase-aware model (4)) at T."""
    return state.lipm[:, horizon_steps(T, state.dt) - 1]


def damped_ca_terms(state: CausalState, T: float) -> Tuple[np.ndarray, np.ndarray]:
    """Heading-frame (M, 2) terms v_h T and a_h T^2 / 2 of the damped constant acceleration."""
    th = state.heading
    return to_heading(state.velocity[:, :2], th) * T, to_heading(state.acceleration, th) * (0.5 * T * T)


def damped_ca_predict(state: CausalState, T: float, gains) -> np.ndarray:
    """(M, 2) p + R(theta) (k_v * v_h T + k_a * a_h T^2 / 2), gains = (k_v (2,), k_a (2,)) per
    heading-frame axis (forward, lateral). gains ((1, 1), (0, 0)) is CV; ((1, 1), (1, 1))
    constant acceleration."""
    kv, ka = (np.asarray(g, dtype=float) for g in gains)
    vt, at = damped_ca_terms(state, T)
    return state.pose[:, :2] + from_heading(kv * vt + ka * at, state.heading)


def fit_damped_ca(states: Sequence[CausalState], targets: Sequence[np.ndarray], masks: Sequence[np.ndarray],
                  T: float):
    """Least squares of the gains of `damped_ca_predict` (per axis, no intercept) over the
    masked samples of the given takes; targets (M, 2) the truth at t + T in W."""
    kv, ka = np.zeros(2), np.zeros(2)
    terms = [damped_ca_terms(s, T) for s in states]
    d = [to_heading(y - s.pose[:, :2], s.heading) for s, y in zip(states, targets)]
    for axis in range(2):
        A = np.concatenate([np.column_stack([vt[m, axis], at[m, axis]]) for (vt, at), m in zip(terms, masks)])
        b = np.concatenate([di[m, axis] for di, m in zip(d, masks)])
        kv[axis], ka[axis] = np.linalg.lstsq(A, b, rcond=None)[0]
    return kv, ka


def lipm_pivot(c0, v0, pivot, omega, t):
    """The LIPM c'' = omega^2 (c - p) about a fixed pivot p (Kajita et al. 2001) in closed
    form: (c(t), c'(t)) from c0, v0 (..., 2); t scalar or (...,)."""
    t = np.asarray(t, dtype=float)
    if t.ndim:
        t = t[..., None]
    ch, sh = np.cosh(omega * t), np.sinh(omega * t)
    r = np.asarray(c0) - pivot
    return pivot + r * ch + np.asarray(v0) / omega * sh, r * omega * sh + np.asarray(v0) * ch


@dataclasses.dataclass(frozen=True)
class CapturePointParams:
    """The capture-point step model (`capture_point_predict`).

    Attributes:
        ss_duration_s: a single support's length from its detection to the touch-down [s].
        offset_forward_m: the next foothold ahead of the capture point (heading frame) [m].
        offset_lateral_m: ... and towards the stance foot's side [m].
        omega: the LIPM's natural frequency [1/s] (sqrt(g / z_c)).
    """

    ss_duration_s: float
    offset_forward_m: float = 0.0
    offset_lateral_m: float = 0.0
    omega: float = math.sqrt(9.81 / 0.9)


def capture_point_predict(state: CausalState, T: float, p: CapturePointParams) -> np.ndarray:
    """(M, 2) the waist at t + T by the capture-point step model (module docstring).

    Single support: the LIPM about the stance foot until the touch-down t_td = max(0,
    ss_duration_s - elapsed); the foothold xi(t_td) + b, b = R(theta) (offset_forward_m,
    side * offset_lateral_m), then the LIPM about it until T. Double support: the LIPM about
    xi(now) + b from now (with b = 0 the CoM settles onto the capture point).
    """
    w = float(p.omega)
    th = state.heading
    c0, v0 = state.pose[:, :2], state.velocity[:, :2]
    b = from_heading(np.column_stack([np.full(len(th), p.offset_forward_m), state.side * p.offset_lateral_m]), th)
    t_td = np.clip(p.ss_duration_s - state.elapsed, 0.0, None)
    t1 = np.minimum(t_td, T)
    c1, v1 = lipm_pivot(c0, v0, state.stance, w, t1)
    c2, _ = lipm_pivot(c1, v1, c1 + v1 / w + b, w, T - t1)
    ss = np.where((T > t_td)[:, None], c2, c1)
    ds, _ = lipm_pivot(c0, v0, c0 + v0 / w + b, w, T)
    return np.where(state.double_support[:, None], ds, ss)


def mean_single_support_s(states: Sequence[CausalState]) -> float:
    """The mean length of the estimated single supports of the given takes [s] (from the
    detection to the next phase; runs cut by a take's end left out)."""
    lengths = []
    for s in states:
        label = np.where(s.double_support, 2, s.support)
        starts = np.flatnonzero(np.r_[True, label[1:] != label[:-1]])
        ends = np.r_[starts[1:], len(label)]
        for a, e in zip(starts[:-1], ends[:-1]):
            if label[a] != 2:
                lengths.append(s.t[e - 1] - s.t[a] + s.dt)
    return float(np.mean(lengths))


def nominal_capture_point(states: Sequence[CausalState]) -> CapturePointParams:
    """b = 0, omega = sqrt(g / z_c) of the estimator's model, the mean estimated single support."""
    s = states[0]
    return CapturePointParams(ss_duration_s=mean_single_support_s(states), omega=math.sqrt(s.g / s.z_c))


def fit_capture_point(states, targets_by_horizon, masks_by_horizon, horizons=HORIZONS, grid=None):
    """The `CapturePointParams` of the grid (`CP_GRID`, omega as a scale of sqrt(g / z_c))
    with the least mean ratio RMSE(model) / RMSE(CV) over the given takes and horizons.

    targets_by_horizon[T][i], masks_by_horizon[T][i]: take i's truth (M, 2) and scored mask.
    Returns (params, that mean ratio).
    """
    grid = grid or CP_GRID
    w0 = math.sqrt(states[0].g / states[0].z_c)

    def rms(e, m):
        return float(np.sqrt(np.mean(np.sum(e[m] ** 2, axis=1))))

    cv_rms = {T: [rms(constant_velocity_predict(s, T) - y, m) for s, y, m in
                  zip(states, targets_by_horizon[T], masks_by_horizon[T])] for T in horizons}
    best = None
    for ss, bf, bl, ws in itertools.product(*(grid[k] for k in ("ss_duration_s", "offset_forward_m",
                                                                 "offset_lateral_m", "omega_scale"))):
        p = CapturePointParams(ss, bf, bl, w0 * ws)
        ratios = [rms(capture_point_predict(s, T, p) - y, m) / c
                  for T in horizons
                  for s, y, m, c in zip(states, targets_by_horizon[T], masks_by_horizon[T], cv_rms[T])]
        value = float(np.mean(ratios))
        if best is None or value < best[1]:
            best = (p, value)
    return best


FEATURE_GROUPS = ("kinematic", "feet", "phase", "lipm", "timing")


def residual_features(state: CausalState, T: float, groups=FEATURE_SETS["full"]) -> np.ndarray:
    """(M, F) the ridge model's features (module docstring), heading frame, lateral
    components mirrored (times `state.side`) so that both feet share one model."""
    unknown = set(groups) - set(FEATURE_GROUPS)
    if unknown:
        raise ValueError(f"unknown feature groups {sorted(unknown)}; known: {', '.join(FEATURE_GROUPS)}")
    th, side = state.heading, state.side
    mirror = np.column_stack([np.ones(len(th)), side])

    def h(v):
        return to_heading(v, th) * mirror

    cols = []
    if "kinematic" in groups:
        cols += [h(state.velocity[:, :2]), (state.velocity[:, 2] * side)[:, None], h(state.acceleration)]
        cols += [h(state.history[:, j] - state.pose[:, :2]) for j in range(state.history.shape[1])]
    if "feet" in groups:
        p = state.pose[:, :2]
        cols += [h(state.stance - p), h(state.swing - p), h(state.stance_velocity), h(state.swing_velocity)]
    if "phase" in groups:
        cols += [state.double_support[:, None].astype(float), side[:, None]]
    if "lipm" in groups:
        cols.append(h(lipm_predict(state, T) - constant_velocity_predict(state, T)))
    if "timing" in groups:
        e = np.minimum(state.elapsed, ELAPSED_CAP_S)
        cols += [e[:, None], (e * state.double_support)[:, None]]
    return np.hstack(cols)


def residual_target(state: CausalState, T: float, truth_xy: np.ndarray) -> np.ndarray:
    """(M, 2) truth - CV at t + T in the mirrored heading frame (what the ridge model fits)."""
    d = to_heading(truth_xy - constant_velocity_predict(state, T), state.heading)
    return d * np.column_stack([np.ones(len(d)), state.side])


@dataclasses.dataclass
class RidgeModel:
    """y = [(x - mean) / scale, 1] @ weights (`fit_ridge`)."""

    mean: np.ndarray
    scale: np.ndarray
    weights: np.ndarray

    def predict(self, x: np.ndarray) -> np.ndarray:
        z = (np.asarray(x, dtype=float) - self.mean) / self.scale
        return np.hstack([z, np.ones((len(z), 1))]) @ self.weights


def fit_ridge(x: np.ndarray, y: np.ndarray, weight: float) -> RidgeModel:
    """Ridge regression (Hoerl and Kennard 1970) of y (n, k) on x (n, F): features
    standardised, an unpenalised intercept, penalty `weight` on the standardised weights."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale[scale < 1e-12] = 1.0
    z = np.hstack([(x - mean) / scale, np.ones((len(x), 1))])
    penalty = float(weight) * np.eye(z.shape[1])
    penalty[-1, -1] = 0.0
    return RidgeModel(mean, scale, np.linalg.solve(z.T @ z + penalty, z.T @ y))


def ridge_predict(state: CausalState, T: float, model: RidgeModel, groups) -> np.ndarray:
    """(M, 2) CV plus the ridge model's correction (un-mirrored, back in W)."""
    d = model.predict(residual_features(state, T, groups))
    d = d * np.column_stack([np.ones(len(d)), state.side])
    return constant_velocity_predict(state, T) + from_heading(d, state.heading)


def fit_residual(states, targets, masks, T, groups, weight) -> RidgeModel:
    """`fit_ridge` of `residual_target` on `residual_features` over the masked samples."""
    x = np.vstack([residual_features(s, T, groups)[m] for s, m in zip(states, masks)])
    y = np.vstack([residual_target(s, T, t)[m] for s, t, m in zip(states, targets, masks)])
    return fit_ridge(x, y, weight)


# ---------------------------------------------------------------------------------------
# The study.


def _rms(e, m) -> float:
    return float(np.sqrt(np.mean(np.sum(e[m] ** 2, axis=1)))) if np.any(m) else float("nan")


@dataclasses.dataclass
class Fitted:
    """The models fitted on a set of takes (`fit_models`)."""

    cp_nominal: CapturePointParams
    cp_fit: CapturePointParams
    damped_ca: Dict[float, tuple]
    ridge: Dict[float, RidgeModel]
    ridge_choice: Dict[float, Tuple[str, float]]
    selection: Dict[float, dict]  # LOTO gains of the ridge candidates (when selected here)


def _loto_ridge_gain(states, targets, masks, T, groups, weight) -> float:
    """Mean leave-one-take-out gain over CV of a ridge candidate on the given takes."""
    gains = []
    for i in range(len(states)):
        rest = [j for j in range(len(states)) if j != i]
        model = fit_residual([states[j] for j in rest], [targets[j] for j in rest], [masks[j] for j in rest], T,
                             groups, weight)
        e = ridge_predict(states[i], T, model, groups) - targets[i]
        c = constant_velocity_predict(states[i], T) - targets[i]
        gains.append(1.0 - _rms(e, masks[i]) / _rms(c, masks[i]))
    return float(np.mean(gains))


def fit_models(states, targets, masks, horizons=HORIZONS, ridge_choice=None, cp_grid=None) -> Fitted:
    """Every fitted model on the given takes (targets[T][i], masks[T][i] per take i).

    ridge_choice: {T: (feature set, weight)} to use; None chooses them here by
    leave-one-take-out over these takes (the candidates FEATURE_SETS x RIDGE_WEIGHTS).
    cp_grid: the capture-point model's grid (default CP_GRID).
    """
    selection = {}
    if ridge_choice is None:
        ridge_choice = {}
        for T in horizons:
            table = {(name, w): _loto_ridge_gain(states, targets[T], masks[T], T, groups, w)
                     for name, groups in FEATURE_SETS.items() for w in RIDGE_WEIGHTS}
            ridge_choice[T] = max(table, key=table.get)
            selection[T] = table
    cp_fit, _ = fit_capture_point(states, targets, masks, horizons, cp_grid)
    return Fitted(
        cp_nominal=nominal_capture_point(states), cp_fit=cp_fit,
        damped_ca={T: fit_damped_ca(states, targets[T], masks[T], T) for T in horizons},
        ridge={T: fit_residual(states, targets[T], masks[T], T, FEATURE_SETS[ridge_choice[T][0]], ridge_choice[T][1])
               for T in horizons},
        ridge_choice=dict(ridge_choice), selection=selection)


def predict_all(state: CausalState, T: float, fitted: Fitted) -> Dict[str, np.ndarray]:
    """{predictor: (M, 2)} of every predictor of `PREDICTORS` at one horizon."""
    return {
        "cv": constant_velocity_predict(state, T),
        "lipm": lipm_predict(state, T),
        "cp_nominal": capture_point_predict(state, T, fitted.cp_nominal),
        "cp_fit": capture_point_predict(state, T, fitted.cp_fit),
        "damped_ca": damped_ca_predict(state, T, fitted.damped_ca[T]),
        "ridge": ridge_predict(state, T, fitted.ridge[T], FEATURE_SETS[fitted.ridge_choice[T][0]]),
    }


def run_study(records: Dict[str, TakeRecord], train=None, held_out=None, horizons=HORIZONS, cp_grid=None) -> dict:
    """Fits on `train` (default TRAIN_TAKES), predicts `held_out` (default HELD_OUT_TAKES) and
    the training takes leave-one-take-out; scores all with `score`. cp_grid: `fit_models`'.

    Returns dict: "rows" {T: {take: {predictor: rmse_m, "samples": n}}}, "fitted" (the models
    of all training takes), "check_cv_closed_form_m" (largest |closed-form CV - the
    estimator's baseline| over the scored samples), "limits" (diagnostics), "split".
    """
    from analysis.salsa_corpus import HELD_OUT_TAKES, TRAIN_TAKES

    train = tuple(train or TRAIN_TAKES)
    held_out = tuple(held_out or HELD_OUT_TAKES)
    takes = train + held_out
    states = {k: causal_state(records[k]) for k in takes}
    truth, mask = {}, {}
    for T in horizons:
        for k in takes:
            s = score(records[k], T, constant_velocity_predict(states[k], T))
            truth[T, k], mask[T, k] = s["truth"], s["mask"]

    def fit_on(keys, choice=None):
        return fit_models([states[k] for k in keys], {T: [truth[T, k] for k in keys] for T in horizons},
                          {T: [mask[T, k] for k in keys] for T in horizons}, horizons, choice, cp_grid)

    fitted = fit_on(train)
    per_take_fit = {k: fitted for k in held_out}
    for k in train:  # leave-one-take-out rows of the training takes (the choice of the ridge kept)
        per_take_fit[k] = fit_on([j for j in train if j != k], fitted.ridge_choice)
    rows, check, limits = {}, 0.0, {}
    for T in horizons:
        rows[T] = {}
        n = horizon_steps(T, records[takes[0]].dt)
        for k in takes:
            preds = predict_all(states[k], T, per_take_fit[k])
            m = mask[T, k]
            check = max(check, float(np.max(np.abs(preds["cv"][m] - records[k].cv[m, n - 1][:, [X, Y]]), initial=0.0)))
            rows[T][k] = {name: score(records[k], T, xy)["pos_rmse_m"] for name, xy in preds.items()}
            rows[T][k]["cv_run_predict_rule"] = score(records[k], T, preds["cv"])["cv_pos_rmse_m"]
            rows[T][k]["samples"] = int(m.sum())
        limits[T] = _limits(records, states, {k: per_take_fit[k] for k in held_out}, held_out, T, truth, mask)
    return dict(rows=rows, fitted=fitted, check_cv_closed_form_m=check, limits=limits,
                split={"train": list(train), "held_out": list(held_out)})


def _limits(records, states, fits, takes, T, truth, mask) -> dict:
    """What is left of the error on the held-out takes (pooled samples): RMSE per heading-frame
    axis, and for the horizons inside one truth single support against those crossing into
    the next phase; CV and the best models."""
    out = {}
    for name in ("cv", "cp_fit", "damped_ca", "ridge"):
        parts = {"forward": [], "lateral": [], "inside": [], "crossing": []}
        for k in takes:
            rec, s = records[k], states[k]
            xy = predict_all(s, T, fits[k])[name]
            m = mask[T, k]
            e = to_heading(xy - truth[T, k], s.heading)
            idx0 = np.clip(np.searchsorted(rec.truth_t, s.t + 1e-9) - 1, 0, len(rec.truth_t) - 1)
            idx1 = np.clip(np.searchsorted(rec.truth_t, s.t + T + 1e-9) - 1, 0, len(rec.truth_t) - 1)
            inside = rec.truth_phase_id[idx0] == rec.truth_phase_id[idx1]
            parts["forward"].append(e[m, 0] ** 2)
            parts["lateral"].append(e[m, 1] ** 2)
            parts["inside"].append(np.sum(e[m & inside] ** 2, axis=1))
            parts["crossing"].append(np.sum(e[m & ~inside] ** 2, axis=1))
        out[name] = {key: float(np.sqrt(np.mean(np.concatenate(v)))) if sum(map(len, v)) else float("nan")
                     for key, v in parts.items()}
        out[name]["crossing_share"] = float(sum(len(v) for v in parts["crossing"]) /
                                            sum(len(v) for v in parts["forward"]))
    return out


# ---------------------------------------------------------------------------------------
# The command line.


def _gain(value, cv) -> float:
    return 100.0 * (1.0 - value / cv)


def format_tables(study: dict) -> str:
    """The per-horizon tables: RMSE [cm] and gain over CV [%] per take and split means."""
    train, held = study["split"]["train"], study["split"]["held_out"]
    lines = []
    names = [p for p in PREDICTORS if p != "cv"]
    for T, rows in study["rows"].items():
        lines.append("")
        lines.append(f"T = {T:.1f} s: waist position RMSE [cm] over single support, (gain over CV [%]); "
                     f"train rows leave-one-take-out")
        head = f"{'take':<6}{'split':<9}{'samples':>8}{'CV':>8}" + "".join(f"{LABELS[p]:>20}" for p in names)
        lines.append(head)
        for group, keys in (("train", train), ("held-out", held)):
            for k in keys:
                r = rows[k]
                lines.append(f"{k:<6}{group:<9}{r['samples']:>8d}{100 * r['cv']:>8.2f}" + "".join(
                    f"{100 * r[p]:>11.2f} ({_gain(r[p], r['cv']):+5.1f})" for p in names))
            mean = {p: float(np.mean([rows[k][p] for k in keys])) for p in PREDICTORS}
            worst = {p: min(_gain(rows[k][p], rows[k]["cv"]) for k in keys) for p in names}
            lines.append(f"{'mean':<6}{group:<9}{sum(rows[k]['samples'] for k in keys):>8d}{100 * mean['cv']:>8.2f}"
                         + "".join(f"{100 * mean[p]:>11.2f} ({_gain(mean[p], mean['cv']):+5.1f})" for p in names))
            lines.append(f"{'worst':<6}{group:<9}{'':>16}" + "".join(f"{'':>11} ({worst[p]:+5.1f})" for p in names))
    lines.append("")
    lines.append(f"Goal: {100 * GOAL_GAIN:.0f} % better than CV at "
                 + " and ".join(f"{T:g}" for T in GOAL_HORIZONS) + " s on the held-out takes (mean RMSE; every take):")
    for p in names:
        verdict = []
        for T in GOAL_HORIZONS:
            rows = study["rows"][T]
            g_mean = _gain(np.mean([rows[k][p] for k in held]), np.mean([rows[k]["cv"] for k in held]))
            g_min = min(_gain(rows[k][p], rows[k]["cv"]) for k in held)
            verdict.append(f"T={T:g}: {g_mean:+.1f} % (worst take {g_min:+.1f} %)")
        reached = all(min(_gain(study["rows"][T][k][p], study["rows"][T][k]["cv"]) for k in held) >= 100 * GOAL_GAIN
                      for T in GOAL_HORIZONS)
        lines.append(f"  {LABELS[p]:<20} " + ", ".join(verdict) + ("  reached" if reached else "  not reached"))
    return "\n".join(lines)


def format_fitted(study: dict) -> str:
    f = study["fitted"]
    lines = ["", f"Fitted on the training takes {', '.join(study['split']['train'])} only:"]
    for name, p in (("capture point nominal", f.cp_nominal), ("capture point fitted", f.cp_fit)):
        lines.append(f"  {name}: single support {p.ss_duration_s:.3f} s, foothold offset forward "
                     f"{100 * p.offset_forward_m:+.0f} cm, towards the stance foot {100 * p.offset_lateral_m:+.0f} cm, "
                     f"omega {p.omega:.2f} 1/s (sqrt(g/z_c) = {math.sqrt(9.81 / 0.9):.2f})")
    for T, (kv, ka) in f.damped_ca.items():
        w = f.cp_nominal.omega
        lines.append(f"  damped const-acc T={T:g}: k_v forward {kv[0]:.3f} lateral {kv[1]:.3f}, k_a forward "
                     f"{ka[0]:.3f} lateral {ka[1]:.3f} (capture point's velocity factor (1-exp(-wT))/(wT) = "
                     f"{(1 - math.exp(-w * T)) / (w * T):.3f})")
    for T, (name, weight) in f.ridge_choice.items():
        cand = f.selection.get(T, {})
        lines.append(f"  ridge T={T:g}: features {name!r}, weight {weight:g}; leave-one-take-out gains [%]: "
                     + ", ".join(f"{n}/{w:g} {100 * g:.1f}" for (n, w), g in cand.items()))
    return "\n".join(lines)


def format_limits(study: dict) -> str:
    lines = ["", "What is left (held-out takes pooled): RMSE [cm] of the forward / lateral component (heading frame), "
             "then position RMSE [cm] of the horizons inside one truth single support / crossing into the next phase"]
    for T, lim in study["limits"].items():
        share = next(iter(lim.values()))["crossing_share"]
        lines.append(f"  T={T:g} s ({100 * share:.0f} % of the samples cross): " + "; ".join(
            f"{LABELS[n]} {100 * v['forward']:.1f}/{100 * v['lateral']:.1f}, {100 * v['inside']:.1f}/"
            f"{100 * v['crossing']:.1f}" for n, v in lim.items()))
    return "\n".join(lines)


def run_predict_rows(takes, horizons=HORIZONS) -> dict:
    """{take: {"lipm": [...], "cv": [...]}} of `analysis.prediction.run_predict` (the baseline row)."""
    import tempfile

    from analysis.prediction import run_predict
    from analysis.salsa_corpus import take_csv
    from diagrams.trajectory_csv import read_trajectory_csv

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k in takes:
            r = run_predict(trajectory=read_trajectory_csv(take_csv(k, "leader")), horizons=horizons,
                            out_dir=Path(tmp) / k, quiet=True, upper_bound=False)
            out[k] = {"lipm": r["pos_rmse_m"], "cv": r["baselines"]["const_velocity"]["pos_rmse_m"],
                      "samples": r["samples"]}
    return out


def format_check(study: dict, rp: dict) -> str:
    """This study's CV and LIPM rows against run_predict's, take by take."""
    worst = 0.0
    for i, T in enumerate(study["rows"]):
        for k, r in rp.items():
            row = study["rows"][T][k]
            worst = max(worst, abs(row["cv"] - r["cv"][i]), abs(row["lipm"] - r["lipm"][i]),
                        abs(row["cv_run_predict_rule"] - r["cv"][i]))
            if row["samples"] != r["samples"][i]:
                worst = math.inf
    lines = ["", "Baseline row: run_predict on every take, position RMSE [cm] LIPM phase-aware / CV (gain %) at "
             + ", ".join(f"{T:g}" for T in study["rows"]) + " s"]
    for k, r in rp.items():
        lines.append(f"  {k}: " + "   ".join(f"{100 * a:.2f} / {100 * b:.2f} ({_gain(a, b):+.1f})"
                                          for a, b in zip(r["lipm"], r["cv"])))
    lines.append(f"  this study's CV and LIPM rows and sample counts equal run_predict's: largest difference "
                 f"{100 * worst:.2e} cm" + ("" if worst < 1e-9 else "  MISMATCH"))
    lines.append(f"  closed-form CV p + v T against the estimator's baseline rows: largest difference "
                 f"{100 * study['check_cv_closed_form_m']:.1e} cm")
    return "\n".join(lines)


def _jsonable(study: dict, rp: Optional[dict]) -> dict:
    f = study["fitted"]
    return {"split": study["split"], "horizons_s": list(study["rows"]),
            "rows": {str(T): {k: dict(r) for k, r in rows.items()} for T, rows in study["rows"].items()},
            "fitted": {"cp_nominal": dataclasses.asdict(f.cp_nominal), "cp_fit": dataclasses.asdict(f.cp_fit),
                       "damped_ca": {str(T): [[float(v) for v in kv], [float(v) for v in ka]]
                                     for T, (kv, ka) in f.damped_ca.items()},
                       "ridge_choice": {str(T): list(c) for T, c in f.ridge_choice.items()}},
            "limits": {str(T): v for T, v in study["limits"].items()}, "run_predict": rp}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.predictor_study", description=__doc__.splitlines()[0])
    parser.add_argument("--no-check", action="store_true", help="skip running run_predict on every take")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    from analysis.salsa_corpus import HELD_OUT_TAKES, TRAIN_TAKES, corpus_missing

    missing = corpus_missing(TRAIN_TAKES + HELD_OUT_TAKES)
    if missing is not None:
        print(f"predictor_study: the corpus is missing {missing}", file=sys.stderr)
        return 2
    records = {k: record_corpus_take(k) for k in TRAIN_TAKES + HELD_OUT_TAKES}
    study = run_study(records)
    print(f"The predictor on real people: CMU salsa leader (subject 60); fitted and chosen on the training takes "
          f"{', '.join(TRAIN_TAKES)}; held out: {', '.join(HELD_OUT_TAKES)} (never fitted on)")
    rp = None
    if not args.no_check:
        rp = run_predict_rows(TRAIN_TAKES + HELD_OUT_TAKES)
        print(format_check(study, rp))
    print(format_tables(study))
    print(format_fitted(study))
    print(format_limits(study))
    if args.json is not None:
        args.json.write_text(json.dumps(_jsonable(study, rp), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
