"""Real motion capture (CMU subject 60, salsa leader) against model (4): how well the
paper's predictor can explain recorded human motion.

Helpers for the recorded-trajectory path of `analysis.prediction`:

- `repair_glitches` / `clean_trajectory`: single- and few-frame spikes of the source (Euler
  flips of the root, SOURCES.md "Glitches") replaced by linear interpolation. Applied to the
  truth and the measurements alike: a glitch is a recording artefact, not motion.
- `load_take`: a take's 100 Hz file as a truth Motion, the toes of its `_ext` file (120 Hz,
  interpolated: `diagrams.recorded.with_ext_points`) in its contact rule
  (`systems.recorded_phases`: ankle, toe or heel on the floor and slow).

Analyses (each measures one hypothesis on truth data, non-causal, offline):

- `truth_state_prediction`: the upper bound of model (4): predictions from truth states
  (zero-phase low-passed positions, central differences) and truth phases, against a
  constant-velocity (CV) prediction from the same states; split into horizons that stay in
  the single support and horizons that cross into the weight transfer; CoP at the ankle, the
  toe, a fraction along the foot, or from the measured CoM acceleration (LIPM inversion
  p = c - xdd / omega^2, one constant per single support).
- `fit_lipm_omega2`: least-squares fit of xdd = omega^2 (c - p) over single support (how much
  of the pelvis acceleration the LIPM explains, and with which omega^2 / z_c).

`analysis.prediction.run_predict` on a trajectory reports `truth_state_upper_bound` (paper and
oracle phase modes, CoP at the ankle) and `control_cv_of_ekf_state` beside Table II.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from diagrams.trajectory_csv import OPTIONAL_POINTS
from systems import lipm
from systems.paper_tables import TABLE_I_PROCESS_STD
from systems.sampling import interp_columns

TAKES = ("04", "14", "15")

# Estimator settings of the recorded-trajectory path (`pbdr predict --trajectory`), on top of
# the sim-velocity scenario. Chosen on take 04 only (tests/test_real_data.py shows them on the
# held-out takes 14 and 15):
# - phase thresholds: the sim's 0.05 / 0.035 m/s are below the speed of a salsa stance foot
#   (retargeted feet slide and pivot at ~0.17 m/s median in contact, p90 0.3 m/s): with them
#   the detector sees single support 5-7 % of the time (truth: 64 %), phase agreement 37 %.
#   0.8 / 0.5 m/s: agreement 58-71 %; 0.5 / 0.3 gave the same Table II within 0.1 cm on 04.
#   No lift-off from the rhythm (the sim's default): it dates swings from 1-4 mm of foot
#   displacement, and these stance feet slide.
# - predictor "phase_aware": (4) until the learned end of the single support, then constant
#   velocity (the paper's predictor, reported beside it as a variant, loses to CV at
#   T = 0.2-0.3 s on every take: salsa's single supports last ~0.25 s).
# - EKF noise: process std 4 x Table I, velocity pseudo-measurement std 0.015 m/s, 5 deg/s.
#   Table I's Q (identified on the paper's waltz) makes the EKF trust model (4), which explains
#   25-48 % of a salsa pelvis's acceleration; on take 04 a smaller Q or a larger R made the
#   prediction worse, 2-16 x Q better, saturating from 4 x. With these the CV prediction of
#   the EKF's own state equals the CV baseline and (4) improves on both: the position gain is
#   the model's, not the filter's (the heading's is the filter's: (4) turns the body only
#   through the swing foot; CV from the EKF heading is as good).
# The waist's Kalman differentiator keeps the sim's settings: with the source's pelvis steps
# spread by `clean_trajectory` they do best on 04 (slower ones, 60 m/s^3 / 5 mm, were needed
# only while those steps locked the estimator's outlier gate out for ~0.5 s).
REAL_DATA_OVERRIDES = (
    "estimator.swing_speed_on_mps=0.8",
    "estimator.swing_speed_off_mps=0.5",
    "estimator.lift_off_from_rhythm=false",
    "estimator.predictor=phase_aware",
    "estimator.process_std=[" + ", ".join(f"{4.0 * v:.6g}" for v in TABLE_I_PROCESS_STD) + "]",
    "estimator.measurement_std=[0.003, 0.015, 0.003, 0.015, 1.0, 5.0]",
)


def take_path(data_dir, take: str, kind: str = "100hz") -> Path:
    """`salsa_leader_cmu60_<take>_<kind>.csv` in data_dir."""
    return Path(data_dir) / f"salsa_leader_cmu60_{take}_{kind}.csv"


# ---------------------------------------------------------------------------------------
# Glitches.


def _running_median(x, window):
    x = np.asarray(x, dtype=float)
    h = window // 2
    xp = np.pad(x, [(h, h)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    stack = np.stack([xp[i:i + len(x)] for i in range(window)])
    return np.median(stack, axis=0)


def repair_glitches(t, x, threshold, window: int = 9, dilate: int = 1):
    """Spikes of a signal replaced by linear interpolation.

    A sample is a glitch when it is farther than `threshold` (norm over the columns) from the
    running median over `window` samples; glitches are dilated by `dilate` samples and
    interpolated from the good samples around them.

    Args:
        t: (K,) times; x: (K,) or (K, n) signal.

    Returns:
        (repaired copy of x, (K,) bool mask of the replaced samples).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    x2 = x.reshape(len(t), -1)
    dev = np.linalg.norm(x2 - _running_median(x2, window), axis=1)
    bad = dev > threshold
    if dilate > 0 and bad.any():
        b = bad.copy()
        for s in range(1, dilate + 1):
            b[s:] |= bad[:-s]
            b[:-s] |= bad[s:]
        bad = b
    out = x2.copy()
    good = ~bad
    if bad.any() and good.sum() >= 2:
        for j in range(out.shape[1]):
            out[bad, j] = np.interp(t[bad], t[good], x2[good, j])
    return out.reshape(x.shape), bad


# Thresholds of `clean_trajectory`: a dancer's pelvis does not leave its 90 ms running median
# by 1.5 cm (at 1.5 m/s it moves 6.8 cm in 45 ms, but smoothly: the median follows it), nor
# its heading by 8 deg; feet (faster, 3-5 m/s in swing) by 4 cm.
GLITCH_PELVIS_M = 0.015
GLITCH_YAW_DEG = 8.0
GLITCH_FOOT_M = 0.04


def _step_frames(t, pelvis, threshold_m=None):
    """(K,) bool: frames whose pelvis second difference exceeds threshold_m (a step)."""
    threshold_m = ARTEFACT_SECOND_DIFF_M if threshold_m is None else threshold_m
    p = np.asarray(pelvis, dtype=float)[:, :2]
    d2 = np.zeros(len(t))
    d2[1:-1] = np.linalg.norm(p[2:] - 2.0 * p[1:-1] + p[:-2], axis=1)
    return d2 > threshold_m


def clean_trajectory(traj, pelvis_m=GLITCH_PELVIS_M, yaw_deg=GLITCH_YAW_DEG, foot_m=GLITCH_FOOT_M,
                     step_blend_s=0.05):
    """A RecordedTrajectory with its glitch frames repaired (`repair_glitches` per body point:
    the pelvis, the ankles, and the toes and heels where it has them).

    Returns:
        (the repaired trajectory, dict of replaced-sample counts per signal).
    """
    t = traj.t
    pelvis, bp = repair_glitches(t, traj.pelvis, pelvis_m)
    yaw, by = repair_glitches(t, traj.pelvis_yaw, math.radians(yaw_deg))
    # a pelvis glitch (root flip) corrupts position and heading together
    both = bp | by
    good = ~both
    pelvis = np.column_stack([np.interp(t, t[good], pelvis[good, j]) if both.any() else pelvis[:, j]
                              for j in range(3)])
    yaw = np.interp(t, t[good], yaw[good]) if both.any() else yaw
    # steps (a re-solved root jumps and stays, `artefact_mask`): spread over step_blend_s by
    # interpolation, so that no filter sees a non-physical velocity impulse (the scores leave
    # the neighbourhood out anyway)
    steps = _step_frames(t, pelvis)
    blend = np.zeros(len(t), dtype=bool)
    for ta in t[steps]:
        blend |= (t > ta - step_blend_s) & (t < ta + step_blend_s)
    if blend.any():
        keep = ~blend
        pelvis = interp_columns(t, t[keep], pelvis[keep])
        yaw = np.interp(t, t[keep], yaw[keep])
    feet, counts = {}, {}
    for name in ("lfoot", "rfoot") + OPTIONAL_POINTS:  # the ankles, and the toes and heels it has
        if getattr(traj, name) is not None:
            feet[name], bad = repair_glitches(t, getattr(traj, name), foot_m)
            counts[name] = int(bad.sum())
    out = dataclasses.replace(traj, pelvis=pelvis, pelvis_yaw=yaw, **feet)
    return out, {"pelvis": int(both.sum()), "pelvis_step_times_s": [round(float(x), 3) for x in t[steps]],
                 "pelvis_blended": int(blend.sum()), **counts}


# ---------------------------------------------------------------------------------------
# Truth-state upper bound of model (4).


def _lowpass(x, dt, cutoff_hz):
    from analysis.prediction import zero_phase_lowpass
    from systems.recorded_phases import median3

    return zero_phase_lowpass(median3(np.asarray(x, dtype=float)), dt, cutoff_hz)


def _phase_segments(motion):
    """(K,) id of the phase (single support on a foot / double support) each sample is in."""
    lab = np.where(motion.double_support, 2, motion.support)
    return np.cumsum(np.r_[0, np.diff(lab) != 0])


def truth_cop(motion, toes=None, cop="ankle", cutoff_hz=8.0, params=None):
    """(K, 2) CoP in W over the motion (on the stance foot of `motion.support`).

    cop: "ankle"; "toe" (needs toes); a float f: ankle + f (toe - ankle) (along the foot);
    "acc_step": the LIPM inversion p = (c + (m_s/m) s - xdd / omega^2) / (1 + m_s/m) averaged
    over each single support (one constant per step, non-causal, an oracle);
    "acc_causal": the same averaged from the start of the single support to the sample (what
    a filter could know), the stance ankle for the first 50 ms.
    """
    dt = float(np.median(np.diff(motion.t)))
    L = _lowpass(motion.left_foot[:, :2], dt, cutoff_hz)
    R = _lowpass(motion.right_foot[:, :2], dt, cutoff_hz)
    sup = np.asarray(motion.support)[:, None]
    ankle = np.where(sup == 0, L, R)
    if isinstance(cop, (int, float)) or cop == "toe":
        if toes is None:
            raise ValueError("a toe-based CoP needs the toes")
        LT = _lowpass(toes[0][:, :2], dt, cutoff_hz)
        RT = _lowpass(toes[1][:, :2], dt, cutoff_hz)
        toe = np.where(sup == 0, LT, RT)
        f = 1.0 if cop == "toe" else float(cop)
        return ankle + f * (toe - ankle)
    if cop == "ankle":
        return ankle
    if cop not in ("acc_step", "acc_causal"):
        raise ValueError(f"unknown CoP {cop!r}")
    params = params or lipm.DancerParams()
    w2 = params.g / params.z_c
    c = _lowpass(motion.waist_pose[:, :2], dt, cutoff_hz)
    acc = np.gradient(np.gradient(c, dt, axis=0), dt, axis=0)
    swing = np.where(sup == 0, R, L)
    r = params.m_s / params.m
    p = (c + r * swing - acc / w2) / (1.0 + r)
    out = ankle.copy()
    seg = _phase_segments(motion)
    ss = ~np.asarray(motion.double_support, dtype=bool)
    n0 = int(round(0.05 / dt))
    for s in np.unique(seg[ss]):
        idx = np.flatnonzero(seg == s)
        if cop == "acc_step":
            out[idx] = p[idx].mean(axis=0)
        else:
            cs = np.cumsum(p[idx], axis=0) / np.arange(1, len(idx) + 1)[:, None]
            out[idx] = np.where(np.arange(len(idx))[:, None] < n0, ankle[idx], cs)
    return out


def truth_state_prediction(motion, horizons=(0.1, 0.2, 0.3), params=None, toes=None, cop="ankle",
                           phase_mode="paper", cutoff_hz=8.0, warmup_s=0.5):
    """Model (4) from truth states and truth phases against CV from the same states.

    Truth state at sample k: waist (x, y, heading) zero-phase low-passed at cutoff_hz, its
    central-difference velocity; CoP `truth_cop(cop)`; the swing foot (low-passed) and its
    velocity, moved at constant velocity over the horizon (Sect. III-B). Errors against the
    median-of-3 waist pose (unfiltered) at k + n.

    phase_mode: "paper" ((4) over the whole horizon) or "oracle" ((4) until the truth single
    support ends, then constant velocity: the phase-aware predictor with a perfect rhythm).

    Returns:
        dict horizon -> {"all" | "inside" | "crossing": {"lipm": (pos cm, heading deg),
        "cv": (pos cm, heading deg), "samples": n}}; "inside": the horizon ends in the same
        single support it starts in.
    """
    from systems.recorded_phases import median3

    params = params or lipm.DancerParams()
    t = np.asarray(motion.t, dtype=float)
    dt = float(np.median(np.diff(t)))
    pose = _lowpass(motion.waist_pose, dt, cutoff_hz)
    vel = np.gradient(pose, dt, axis=0)
    truth = median3(motion.waist_pose)
    cop_w = truth_cop(motion, toes, cop, cutoff_hz, params)
    sup = np.asarray(motion.support)[:, None]
    L = _lowpass(motion.left_foot[:, :2], dt, cutoff_hz)
    R = _lowpass(motion.right_foot[:, :2], dt, cutoff_hz)
    swing = np.where(sup == 0, R, L)
    swing_v = np.gradient(swing, dt, axis=0)
    ss = ~np.asarray(motion.double_support, dtype=bool)
    if getattr(motion, "valid", None) is not None:
        ss &= np.asarray(motion.valid, dtype=bool)
    seg = _phase_segments(motion)
    # samples left in the current single support (for the oracle)
    left = np.zeros(len(t), dtype=int)
    for k in range(len(t) - 2, -1, -1):
        left[k] = left[k + 1] + 1 if seg[k + 1] == seg[k] else 0
    A = np.empty((6, 6))
    B = np.empty((6, 2))
    p = np.empty(2)
    out = {}
    for T in horizons:
        n = int(round(T / dt))
        rows = []
        for k in range(len(t) - n):
            if not ss[k] or t[k] < t[0] + warmup_s:
                continue
            x = np.array([pose[k, 0] - cop_w[k, 0], vel[k, 0], pose[k, 1] - cop_w[k, 1], vel[k, 1],
                          pose[k, 2], vel[k, 2]])
            n_ss = n if phase_mode == "paper" else min(n, left[k])
            for j in range(n_ss):
                p[:] = swing[k] - cop_w[k] + swing_v[k] * j * dt
                lipm.discretize_into(dt, p, params, A, B)
                x = A @ x + B @ p
            rest = (n - n_ss) * dt
            pl = np.array([x[0] + cop_w[k, 0] + x[1] * rest, x[2] + cop_w[k, 1] + x[3] * rest, x[4] + x[5] * rest])
            pc = pose[k] + vel[k] * n * dt
            rows.append((pl - truth[k + n], pc - truth[k + n], seg[k + n] == seg[k]))
        el = np.array([r[0] for r in rows])
        ec = np.array([r[1] for r in rows])
        inside = np.array([r[2] for r in rows], dtype=bool)

        def score(e, m):
            if not m.any():
                return (float("nan"), float("nan"))
            return (100.0 * float(np.sqrt(np.mean(np.sum(e[m, :2] ** 2, axis=1)))),
                    math.degrees(float(np.sqrt(np.mean(lipm.wrap_angle(e[m, 2]) ** 2)))))

        res = {}
        for name, m in (("all", np.ones(len(rows), dtype=bool)), ("inside", inside), ("crossing", ~inside)):
            res[name] = {"lipm": score(el, m), "cv": score(ec, m), "samples": int(m.sum())}
        out[float(T)] = res
    return out


def fit_lipm_omega2(motion, toes=None, cop="ankle", cutoff_hz=6.0, margin_s=0.5, params=None):
    """Least squares of model (2)'s xdd = w2 ((c - p) + (m_s/m)(s - p)) over single support
    (both axes stacked; s the swing foot, m_s/m of `params`, default Table III).

    Returns dict: w2 [1/s^2], z_c_equivalent = g / w2 [m], r2 (share of the acceleration's
    variance explained), r2_nominal (with the nominal w2 = 9.81 / 0.9), samples.
    """
    params = params or lipm.DancerParams()
    t = np.asarray(motion.t, dtype=float)
    dt = float(np.median(np.diff(t)))
    c = _lowpass(motion.waist_pose[:, :2], dt, cutoff_hz)
    acc = np.gradient(np.gradient(c, dt, axis=0), dt, axis=0)
    p = truth_cop(motion, toes, cop, cutoff_hz)
    sup = np.asarray(motion.support)[:, None]
    swing = np.where(sup == 0, _lowpass(motion.right_foot[:, :2], dt, cutoff_hz),
                     _lowpass(motion.left_foot[:, :2], dt, cutoff_hz))
    c = c + (params.m_s / params.m) * (swing - p)  # (c - p) + (m_s/m)(s - p) = this - p
    sel = ~np.asarray(motion.double_support, dtype=bool)
    m = int(round(margin_s / dt))
    sel[:m] = False
    sel[-m:] = False
    d = (c - p)[sel].ravel()
    a = acc[sel].ravel()
    w2 = float(np.dot(d, a) / np.dot(d, d))
    var = float(np.sum((a - a.mean()) ** 2))
    w2n = params.g / params.z_c
    return {"w2": w2, "z_c_equivalent": params.g / w2, "r2": 1.0 - float(np.sum((a - w2 * d) ** 2)) / var,
            "r2_nominal": 1.0 - float(np.sum((a - w2n * d) ** 2)) / var, "samples": int(sel.sum()),
            "acc_rms": float(np.sqrt(np.mean(a ** 2)))}


def load_take(data_dir, take, repair=True, contact_rule="feet"):
    """(motion, toes, repair counts) of a take's 100 Hz file, glitches repaired if asked.

    toes: (ltoe, rtoe) (K, 3) of its `_ext` file, or None without one; `contact_rule`: one of
    `analysis.prediction.CONTACT_RULES`.
    """
    from analysis.prediction import motion_from_trajectory
    from diagrams.recorded import with_ext_points
    from diagrams.trajectory_csv import read_trajectory_csv

    traj = with_ext_points(read_trajectory_csv(take_path(data_dir, take)))
    info = {}
    if repair:
        traj, info = clean_trajectory(traj)
    toes = (traj.ltoe, traj.rtoe) if traj.ltoe is not None and traj.rtoe is not None else None
    motion = motion_from_trajectory(traj, contact_rule)
    if repair:
        motion.valid = artefact_mask(traj, step_times=info["pelvis_step_times_s"])
        info["unscored_samples"] = int((~motion.valid).sum())
    return motion, toes, info


# Discontinuities that interpolation cannot repair: steps of the pelvis (a re-solved root: 04
# at 2.21 and 2.33 s jumps by 3-4 cm in one frame and stays). A second difference above this
# (100 m/s^2 at 100 Hz) is not motion.
ARTEFACT_SECOND_DIFF_M = 0.01


def artefact_mask(traj, threshold_m=ARTEFACT_SECOND_DIFF_M, before_s=0.3, after_s=0.5, step_times=None):
    """(K,) bool, True where a sample is usable for scoring: False within [t_a - before_s,
    t_a + after_s] of a pelvis step (second difference of the pelvis xy above threshold_m, or
    the given `step_times`, e.g. `clean_trajectory`'s, which smooths the steps it finds),
    i.e. the horizons that end after it and the filters' settling after it."""
    t = np.asarray(traj.t, dtype=float)
    if step_times is None:
        step_times = t[_step_frames(t, traj.pelvis, threshold_m)]
    ok = np.ones(len(t), dtype=bool)
    for ta in step_times:
        ok &= ~((t >= ta - before_s) & (t <= ta + after_s))
    return ok
