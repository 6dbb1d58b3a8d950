"""Prediction accuracy of the estimator (paper Sect. III, Tables I-II, Fig. 2).

- `identify_process_noise`: the way Table I was made: RMS of the one-step prediction errors
  of model (4) in single support, using truth states.
- `evaluate_prediction`: Table II (position RMSE m, heading RMSE deg at each horizon T) over
  single-support samples against the truth, with a constant-velocity baseline over the same
  samples; the `prediction.json` format of DESIGN.md.
- `plot_prediction`: a Fig. 2 style figure.
- `run_predict`: what `pbdr predict` runs, for a scenario's leader or a recorded CSV.

The estimator runs as it does in the loop: the leader, sensor and `DancerEstimator` blocks of
the scenario (`diagrams.estimation`, open loop), every sensor kind and period; the truth
motion (synthetic or recorded) is replayed by the leader block.

Position errors are errors of the predicted waist (= model CoM) position on the floor;
the tracked frame p_h (d ahead) is reported as well (`target_pos_rmse_m`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from systems import lipm
from systems.lipm import TH, THD, XD, YD, X, Y
from systems.paper_tables import TABLE_I_PROCESS_STD, TABLE_I_UNITS, TABLE_II_PREDICTION_RMSE
from systems.recorded_phases import median3, no_foot_planted_share, recorded_phases
from systems.sampling import interp_columns

# Seconds of the scenario leader's motion that `pbdr predict` scores unless --duration is given.
PREDICT_DURATION_S = 30.0



# ---------------------------------------------------------------------------------------
# Motions. Everything downstream reads these attributes (LeaderMotion has the same names).


@dataclasses.dataclass
class Motion:
    """Truth of a motion on a uniform grid (the LeaderMotion field names).

    Attributes:
        t (K,), waist_pose (K,3), left_foot (K,3), right_foot (K,3), support (K,) int,
        double_support (K,) bool, cop (K,3) or None, model_state (K,6) or None (CoP frame),
        waist_velocity (K,3) or None.
    """

    t: np.ndarray
    waist_pose: np.ndarray
    left_foot: np.ndarray
    right_foot: np.ndarray
    support: np.ndarray
    double_support: np.ndarray
    cop: np.ndarray | None = None
    model_state: np.ndarray | None = None
    waist_velocity: np.ndarray | None = None
    source: str = ""
    valid: np.ndarray | None = None  # (K,) bool: samples usable for scoring (None: all)


def synthetic_lipm_motion(params: lipm.DancerParams, dt=0.01, n_steps=12, t_ss=0.35, t_ds=0.06,
                          dcm_offset=(0.06, 0.035), lateral_speed=0.0, turn_rate_dps=15.0,
                          process_std=None, rng=None, t_stand=0.3) -> Motion:
    """A model-matched walk along +x: model (4) at `dt` in single support, constant velocity
    in double support, the swing foot moving at constant velocity from its old foothold to the
    next. Each foothold is solved (the CoM is linear in it) so that the divergent component of
    motion xi = c + cdot / omega starts the next single support at `dcm_offset` (forward,
    alternating lateral) from the new stance foot: a steady gait.

    Args:
        params: the model the motion obeys.
        dt: grid step [s] (the model's discretisation step, so (4) is exact on it).
        n_steps: number of single-support phases.
        t_ss, t_ds: durations of single and double support [s].
        dcm_offset: (forward, lateral) DCM offset at the start of each SSP [m].
        lateral_speed: initial lateral CoM speed [m/s].
        turn_rate_dps: initial heading rate [deg/s] (heading follows (4) in SSP).
        process_std: optional (6,) SI std of white noise added to every SSP step (model-matched
            noise for consistency checks); None for none.
        rng: numpy Generator for the noise.
        t_stand: initial double support [s].
    """
    w = math.sqrt(params.g / params.z_c)
    n_ss = int(round(t_ss / dt))
    n_ds = int(round(t_ds / dt))
    n_st = int(round(t_stand / dt))
    A = np.empty((6, 6))
    B = np.empty((6, 2))
    xw = np.array([0.0, 0.0, 0.0, lateral_speed, 0.0, math.radians(turn_rate_dps)])
    feet = np.array([[0.0, 0.09], [0.0, -0.09]])  # left, right (xy)
    stance = 1  # first single support on the right foot, the left swings
    # initial velocity so that the DCM sits at the offset from the right foot
    xw[XD] = dcm_offset[0] * w
    xw[YD] = (feet[stance, 1] + dcm_offset[1] * (1 if stance == 0 else -1) - xw[Y]) * w
    rows = []

    def record(support, ds):
        rows.append((xw.copy(), feet.copy(), support, ds))

    def ds_step(state):
        state[X] += state[XD] * dt
        state[Y] += state[YD] * dt
        state[TH] += state[THD] * dt

    def ss_run(state, cop, start, target, noise=False, log=None):
        swing = start.copy()
        for j in range(n_ss):
            swing[:] = start + (target - start) * (j / n_ss)
            if log is not None:
                log(swing)
            p = swing - cop
            lipm.discretize_into(dt, p, params, A, B)
            state[:] = cop_shift(A @ cop_shift(state, -cop) + B @ p, cop)
            if noise and process_std is not None:
                state += rng.standard_normal(6) * process_std
        return state

    for _ in range(n_st):
        record(stance, True)
        ds_step(xw)
    for _step in range(n_steps):
        swing_foot = 1 - stance
        cop = feet[stance].copy()
        start = feet[swing_foot].copy()
        side = 1.0 if swing_foot == 0 else -1.0  # the next stance is the swing foot

        def dcm_after(target):
            s = ss_run(xw.copy(), cop, start, target)
            for _j in range(n_ds):
                ds_step(s)
            return np.array([s[X] + s[XD] / w, s[Y] + s[YD] / w])

        # xi(target) = a + M target; want xi - target = b
        a0 = dcm_after(np.zeros(2))
        M = np.column_stack([dcm_after(np.eye(2)[i]) - a0 for i in range(2)])
        b = np.array([dcm_offset[0], -side * dcm_offset[1]])
        target = np.linalg.solve(M - np.eye(2), b - a0)

        def log_row(swing):
            feet[swing_foot] = swing
            record(stance, False)

        ss_run(xw, cop, start, target, noise=True, log=log_row)
        feet[swing_foot] = target
        stance = swing_foot
        for _j in range(n_ds):
            record(stance, True)
            ds_step(xw)
    K = len(rows)
    t = np.arange(K) * dt
    st = np.array([r[0] for r in rows])
    ft = np.array([r[1] for r in rows])
    support = np.array([r[2] for r in rows], dtype=int)
    ds = np.array([r[3] for r in rows], dtype=bool)
    cop = np.array([ft[k, support[k]] for k in range(K)])
    z = np.zeros((K, 1))
    return Motion(
        t=t,
        waist_pose=st[:, [X, Y, TH]],
        left_foot=np.hstack([ft[:, 0], z]),
        right_foot=np.hstack([ft[:, 1], z]),
        support=support,
        double_support=ds,
        cop=np.hstack([cop, z]),
        model_state=lipm.world_to_cop(st, cop),
        waist_velocity=st[:, [XD, YD, THD]],
        source="synthetic_lipm",
    )


def cop_shift(x, cop_xy):
    out = np.array(x, dtype=float)
    out[X] += cop_xy[0]
    out[Y] += cop_xy[1]
    return out


def resample_motion(motion, dt: float) -> Motion:
    """The motion on a grid of step dt (linear interpolation; phases by nearest earlier)."""
    t = np.arange(motion.t[0], motion.t[-1] + 1e-9, dt)
    idx = np.clip(np.searchsorted(motion.t, t + 1e-9) - 1, 0, len(motion.t) - 1)

    def interp(a):
        if a is None:
            return None
        a = np.asarray(a, dtype=float)
        return interp_columns(t, motion.t, a)

    return Motion(
        t=t, waist_pose=interp(motion.waist_pose), left_foot=interp(motion.left_foot),
        right_foot=interp(motion.right_foot), support=np.asarray(motion.support)[idx],
        double_support=np.asarray(motion.double_support)[idx],
        cop=interp(getattr(motion, "cop", None)), model_state=interp(getattr(motion, "model_state", None)),
        waist_velocity=interp(getattr(motion, "waist_velocity", None)),
        source=getattr(motion, "source", ""),
    )


# ---------------------------------------------------------------------------------------
# Recorded trajectories: truth phases and states from the feet (offline, non-causal).


def zero_phase_lowpass(x, dt, cutoff_hz):
    """Second-order Butterworth low-pass, forwards and backwards. A recording sampled at no
    more than twice the cutoff cannot be low-passed there: TrajectoryError (one line)."""
    from scipy.signal import butter, filtfilt

    from diagrams.trajectory_csv import TrajectoryError

    if not cutoff_hz * 2.0 * dt < 1.0:
        raise TrajectoryError(f"the recording is sampled at {1.0 / dt:.3g} Hz: too slow for the "
                              f"{cutoff_hz:g} Hz low-pass of the analysis (needs more than {2.0 * cutoff_hz:g} Hz)")
    x = np.asarray(x, dtype=float)
    if x.shape[0] <= 6:  # filtfilt's padding needs more samples than 3 * (filter order + 1)
        raise TrajectoryError(f"the recording has {x.shape[0]} samples: too few to low-pass")
    b, a = butter(2, cutoff_hz * 2.0 * dt)
    return filtfilt(b, a, x, axis=0)


# Truth contact rules of a recorded trajectory (`motion_from_trajectory`, `run_predict`):
# "feet" (the default): a foot is planted when its ankle, or its toe or heel where the
# trajectory has them, is on the floor and slow (`systems.recorded_phases`, the recorded
# world's rule); "ankle": the ankle alone (SOURCES.md's rule), the trajectory's toes and heels
# left out.
CONTACT_RULES = ("feet", "ankle")


def trajectory_foot_points(traj, contact_rule: str = "feet") -> dict:
    """The toes and heels the contact rule uses: {name: (K, 3)} of the trajectory's own
    (`diagrams.recorded.foot_points`), none with the "ankle" rule."""
    from diagrams.recorded import foot_points

    if contact_rule not in CONTACT_RULES:
        raise ValueError(f"unknown contact rule {contact_rule!r}; known: {', '.join(CONTACT_RULES)}")
    return foot_points(traj) if contact_rule == "feet" else {}


def motion_from_trajectory(traj, contact_rule: str = "feet", **contact_options) -> Motion:
    """A recorded trajectory with its truth phases from the feet (`systems.recorded_phases`).

    `contact_rule`: one of `CONTACT_RULES` ("feet": the ankles with the trajectory's toes and
    heels where it has them; "ankle": the ankles alone); `contact_options`: the thresholds of
    `systems.recorded_phases.recorded_phases`. Non-causal: the truth labelling of the analysis,
    never used by the estimator.
    """
    t = np.asarray(traj.t, dtype=float)
    feet = [np.asarray(traj.lfoot, dtype=float), np.asarray(traj.rfoot, dtype=float)]
    support, ds = recorded_phases(t, feet[0], feet[1], **trajectory_foot_points(traj, contact_rule),
                                  **contact_options)
    waist = np.column_stack([traj.pelvis[:, 0], traj.pelvis[:, 1], traj.pelvis_yaw])
    return Motion(t=t, waist_pose=waist, left_foot=feet[0], right_foot=feet[1], support=support,
                  double_support=ds, source=getattr(traj, "source", ""))


def truth_model_states(motion, dt: float, cutoff_hz: float = 8.0):
    """Truth model states (1) in the CoP frame for a recorded motion on a grid dt: waist
    positions low-passed (zero phase) and differentiated; CoP = stance ankle (low-passed)."""
    m = resample_motion(motion, dt)
    pose = zero_phase_lowpass(median3(m.waist_pose), dt, cutoff_hz)
    vel = np.gradient(pose, dt, axis=0)
    lf = zero_phase_lowpass(median3(m.left_foot[:, :2]), dt, cutoff_hz)
    rf = zero_phase_lowpass(median3(m.right_foot[:, :2]), dt, cutoff_hz)
    cop = np.where(m.support[:, None] == 0, lf, rf)
    swing = np.where(m.support[:, None] == 0, rf, lf)
    xw = np.column_stack([pose[:, 0], vel[:, 0], pose[:, 1], vel[:, 1], pose[:, 2], vel[:, 2]])
    return m, lipm.world_to_cop(xw, cop), cop, swing


# ---------------------------------------------------------------------------------------
# (a) Process-noise identification (Table I).


def identify_process_noise(model_state, swing_cop, single_support, support, params, dt,
                           cop=None):
    """RMS of the one-step prediction errors of (4) in single support, from truth states.

    Args:
        model_state: (K, 6) truth states in the CoP frame, on a grid dt.
        swing_cop: (K, 2) truth swing foot in the CoP frame.
        single_support: (K,) bool.
        support: (K,) stance foot.
        params: the model used for the prediction (the estimator's nominal one).
        dt: grid step [s].
        cop: optional (K, 2) CoP in W; steps across which it moves by more than 1 cm are
            skipped (a pivot or a relabel, not the model's dynamics).

    Returns:
        dict: `std` (6,) SI, `std_table_units` (6,) (m, m/s, deg, deg/s), `samples`.
    """
    A = np.empty((6, 6))
    B = np.empty((6, 2))
    errs = []
    for k in range(len(model_state) - 1):
        if not (single_support[k] and single_support[k + 1] and support[k] == support[k + 1]):
            continue
        if cop is not None and np.hypot(*(cop[k + 1] - cop[k])) > 0.01:
            continue
        lipm.discretize_into(dt, swing_cop[k], params, A, B)
        pred = A @ model_state[k] + B @ swing_cop[k, :2]
        e = model_state[k + 1] - pred
        e[TH] = lipm.wrap_angle(e[TH])
        errs.append(e)
    errs = np.array(errs)
    std = np.sqrt(np.mean(errs**2, axis=0)) if len(errs) else np.full(6, np.nan)
    table = std.copy()
    table[TH] = math.degrees(std[TH])
    table[THD] = math.degrees(std[THD])
    return dict(std=std.tolist(), std_table_units=table.tolist(), samples=int(len(errs)))


def process_noise_from_motion(motion, params, dt=0.01, cop_source="foot"):
    """Table I for a simulated leader (LeaderMotion, or Motion with model_state and cop).

    Args:
        cop_source: "foot": the CoP frame at the stance foot's position, what the estimator
            assumes (and what a MoCap identification with foot markers sees); "true": the
            leader's true, rolling CoP (then the state is relative to a moving origin).
    """
    m = resample_motion(motion, dt)
    swing_foot = np.where(m.support[:, None] == 0, m.right_foot[:, :2], m.left_foot[:, :2])
    if cop_source == "true":
        cop = m.cop[:, :2]
        state = m.model_state
    elif cop_source == "foot":
        cop = np.where(m.support[:, None] == 0, m.left_foot[:, :2], m.right_foot[:, :2])
        vel = m.waist_velocity
        xw = np.column_stack([m.waist_pose[:, 0], vel[:, 0], m.waist_pose[:, 1], vel[:, 1],
                              m.waist_pose[:, 2], vel[:, 2]])
        state = lipm.world_to_cop(xw, cop)
    else:
        raise ValueError(f"cop_source must be 'foot' or 'true', got {cop_source!r}")
    return identify_process_noise(state, swing_foot - cop, ~m.double_support, m.support, params, dt, cop=cop)


def process_noise_from_trajectory(motion, params, dt=0.01, cutoff_hz=8.0):
    """Table I for a recorded trajectory (truth states by zero-phase filtering)."""
    m, xc, cop, swing = truth_model_states(motion, dt, cutoff_hz)
    return identify_process_noise(xc, swing - cop, ~m.double_support, m.support, params, dt, cop=cop)


# ---------------------------------------------------------------------------------------
# (b) Table II.


def evaluate_prediction(truth_t, truth_pose, truth_single_support, sample_t, predicted_states,
                        baseline_states, horizons, dt, d=0.3, warmup_s=0.5, predicted_ss=None):
    """Prediction RMSE over single-support samples against the truth.

    Args:
        truth_t: (K,) truth times; truth_pose (K, 3) waist (x, y, heading) in W.
        truth_single_support: (K,) bool, truth phase.
        sample_t: (M,) times of the estimator ticks.
        predicted_states: (M, N, 6) predictions in W (step j = t + (j+1) dt).
        baseline_states: (M, N, 6) the constant-velocity baseline.
        horizons: horizons T [s]; N_T = round(T / dt) steps.
        dt: predictor step [s].
        d: tracked-frame distance for `target_pos_rmse_m`.
        warmup_s: samples before truth_t[0] + warmup_s are skipped (filters settling).
        predicted_ss: optional (M,) bool; if given, also restricts to samples where the
            estimator itself was in single support (reported separately).

    Returns:
        the prediction.json dict (DESIGN.md) plus details.
    """
    truth_t = np.asarray(truth_t, dtype=float)
    pose = np.asarray(truth_pose, dtype=float)
    sample_t = np.asarray(sample_t, dtype=float)
    idx = np.clip(np.searchsorted(truth_t, sample_t + 1e-9) - 1, 0, len(truth_t) - 1)
    ss_at_sample = np.asarray(truth_single_support, dtype=bool)[idx]
    N = predicted_states.shape[1]
    result = {"horizons_s": [], "pos_rmse_m": [], "ang_rmse_deg": [], "samples": [],
              "target_pos_rmse_m": [],
              "baselines": {"const_velocity": {"pos_rmse_m": [], "ang_rmse_deg": [], "target_pos_rmse_m": []}},
              "dt_s": dt, "d_m": d, "warmup_s": warmup_s}
    errors = {}
    for T in horizons:
        n = int(round(T / dt))
        if not 1 <= n <= N:
            raise ValueError(f"horizon {T} s needs {n} steps, the predictor has {N}")
        tf = sample_t + n * dt
        mask = ss_at_sample & (tf <= truth_t[-1]) & (sample_t >= truth_t[0] + warmup_s)
        if predicted_ss is not None:
            mask &= np.asarray(predicted_ss, dtype=bool)
        true_f = interp_columns(tf, truth_t, pose)
        rows = {}
        for name, states in (("lipm", predicted_states), ("cv", baseline_states)):
            p = states[:, n - 1][:, [X, Y, TH]]
            e = p - true_f
            e[:, 2] = lipm.wrap_angle(e[:, 2])
            ht = lipm.tracked_frame(p[:, :2], p[:, 2], d)
            tt = lipm.tracked_frame(true_f[:, :2], true_f[:, 2], d)
            et = np.hypot(*(ht[:, :2] - tt[:, :2]).T)
            rows[name] = (e, et)
        el, etl = rows["lipm"]
        ec, etc = rows["cv"]
        m = mask

        def rms(a):
            return float(np.sqrt(np.mean(a[m] ** 2))) if np.any(m) else float("nan")

        result["horizons_s"].append(float(T))
        result["pos_rmse_m"].append(rms(np.hypot(el[:, 0], el[:, 1])))
        result["ang_rmse_deg"].append(math.degrees(rms(el[:, 2])))
        result["target_pos_rmse_m"].append(rms(etl))
        result["samples"].append(int(np.sum(m)))
        b = result["baselines"]["const_velocity"]
        b["pos_rmse_m"].append(rms(np.hypot(ec[:, 0], ec[:, 1])))
        b["ang_rmse_deg"].append(math.degrees(rms(ec[:, 2])))
        b["target_pos_rmse_m"].append(rms(etc))
        errors[float(T)] = dict(mask=m, lipm=el, cv=ec, truth=true_f, t_final=tf)
    return result, errors


def format_table(result, title="") -> str:
    """Table II with the baseline and the paper's numbers beside."""
    lines = [title] if title else []
    hs = result["horizons_s"]
    b = result["baselines"]["const_velocity"]
    head = "                       " + "".join(f"  T={T:.2f}s" for T in hs)
    lines.append(head)

    def row(name, vals, scale, fmt):
        return f"{name:<23}" + "".join(f"{v * scale:{fmt}}" for v in vals)

    if "predictor" in result:
        lines.append(f"(LIPM rows: predictor {result['predictor']!r})")
    lines.append(row("pos RMSE LIPM [cm]", result["pos_rmse_m"], 100, "10.2f"))
    lines.append(row("pos RMSE const-vel [cm]", b["pos_rmse_m"], 100, "10.2f"))
    paper = dict(zip(TABLE_II_PREDICTION_RMSE["horizons_s"], zip(TABLE_II_PREDICTION_RMSE["pos_rmse_m"], TABLE_II_PREDICTION_RMSE["ang_rmse_deg"])))
    pp = [paper.get(round(T, 3), (float("nan"), float("nan"))) for T in hs]
    lines.append(row("pos RMSE paper [cm]", [p[0] for p in pp], 100, "10.2f"))
    lines.append(row("ang RMSE LIPM [deg]", result["ang_rmse_deg"], 1, "10.2f"))
    lines.append(row("ang RMSE const-vel [deg]", b["ang_rmse_deg"], 1, "10.2f"))
    lines.append(row("ang RMSE paper [deg]", [p[1] for p in pp], 1, "10.2f"))
    lines.append(row("p_h pos LIPM [cm]", result["target_pos_rmse_m"], 100, "10.2f"))
    lines.append(row("p_h pos const-vel [cm]", b["target_pos_rmse_m"], 100, "10.2f"))
    lines.append(row("samples", result["samples"], 1, "10.0f"))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# (c) Fig. 2.


def plot_prediction(path, sample_t, errors, horizon, truth_t, truth_pose, title="", window_s=6.0,
                    predictor="paper", clock_offset_s=0.0):
    """Fig. 2 style: prediction errors (left; prediction minus truth) and truth vs prediction
    (right) for one horizon, blank (NaN) outside single support, over a window of `window_s`
    seconds in the middle of the motion (None: all of it); time since the control start
    (`clock_offset_s` on the motion's clock)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from analysis.palette import ROLE, SERIES, TIME_LABEL

    e = errors[float(horizon)]
    m = e["mask"]
    tf = np.asarray(e["t_final"]) - clock_offset_s
    truth_t = np.asarray(truth_t) - clock_offset_s
    pred = e["truth"] + e["lipm"]
    fig, ax = plt.subplots(3, 2, figsize=(13, 7.5), sharex=True, layout="constrained")
    # errors in cm and deg, poses in m and deg
    labels = [("x", "m", 1.0, "cm", 100.0), ("y", "m", 1.0, "cm", 100.0),
              ("θ", "deg", 180.0 / math.pi, "deg", 180.0 / math.pi)]
    name = f"LIPM predictor '{predictor}'"
    for i, (axis, unit, sc, err_unit, err_sc) in enumerate(labels):
        el = np.where(m, e["lipm"][:, i], np.nan) * err_sc
        ec = np.where(m, e["cv"][:, i], np.nan) * err_sc
        ax[i, 0].plot(tf, el, color=SERIES[0], lw=0.8, label=name)
        ax[i, 0].plot(tf, ec, color=SERIES[2], lw=0.6, alpha=0.8, label="constant velocity (baseline)")
        ax[i, 0].axhline(0.0, color="0.6", lw=0.5)
        ax[i, 0].set_ylabel(f"error in {axis} [{err_unit}]")
        tru = truth_pose[:, i] * sc
        ax[i, 1].plot(truth_t, tru, color=ROLE["leader"], lw=1.0, label="truth: the leader's waist")
        # the prediction drawn over the truth (it lies within millimetres of it)
        ax[i, 1].plot(tf, np.where(m, pred[:, i], np.nan) * sc, color=SERIES[0], ls="--", lw=1.2, zorder=3,
                      label=f"{name}, T = {horizon} s ahead")
        ax[i, 1].set_ylabel(f"{axis} [{unit}]")
    where = "the whole run"
    if window_s is not None and truth_t[-1] - truth_t[0] > window_s:
        mid = 0.5 * (truth_t[0] + truth_t[-1])
        where = f"a {window_s:g} s window in the middle of the run (the whole run is too dense to read)"
        for a in ax.ravel():
            a.set_xlim(mid - window_s / 2, mid + window_s / 2)
        for i, (_axis, _unit, sc, _eu, _es) in enumerate(labels):
            sel = (truth_t > mid - window_s / 2) & (truth_t < mid + window_s / 2)
            lo, hi = np.min(truth_pose[sel, i] * sc), np.max(truth_pose[sel, i] * sc)
            pad = 0.05 * (hi - lo) + 1e-3
            ax[i, 1].set_ylim(lo - pad, hi + pad)
    ax[0, 0].set_title(f"error = prediction − truth at t + T, T = {horizon} s (the time axis: t + T)", fontsize=10)
    ax[0, 1].set_title("the leader's waist pose and its prediction", fontsize=10)
    fig.legend(handles=ax[0, 0].get_legend_handles_labels()[0] + ax[0, 1].get_legend_handles_labels()[0],
               loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    ax[2, 0].set_xlabel(TIME_LABEL)
    ax[2, 1].set_xlabel(TIME_LABEL)
    fig.suptitle(f"{title or f'prediction T = {horizon} s'}\n"
                 f"gaps: double support (not scored); {where}")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


# ---------------------------------------------------------------------------------------
# (d) pbdr predict.


PREDICTOR_LABELS = {
    "paper": "LIPM predictor 'paper' (this project, the paper's model (4))",
    "phase_aware": "LIPM predictor 'phase_aware' (this project: model (4)\nuntil single support ends, then constant velocity)",
}


def plot_horizons(path, result, title=""):
    """Table II as a figure: prediction RMSE against the horizon T, position and heading.

    Lines: the block's predictor, the other predictor variants, the constant-velocity
    baseline (all over the same single-support samples); points: the paper's Table II.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from analysis.palette import SERIES

    h = np.asarray(result["horizons_s"])
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6), layout="constrained")
    used = result.get("predictor", "paper")
    series = [(PREDICTOR_LABELS.get(used, f"LIPM predictor '{used}'"), result, SERIES[0], "-")]
    for name, variant in result.get("variants", {}).items():
        series.append((PREDICTOR_LABELS.get(name, f"LIPM predictor '{name}'"), variant, SERIES[1], "--"))
    series.append(("constant velocity (baseline, this project)", result["baselines"]["const_velocity"], SERIES[2], ":"))
    for ax, key, scale, unit in ((axes[0], "pos_rmse_m", 100.0, "position RMSE [cm]"),
                                 (axes[1], "ang_rmse_deg", 1.0, "orientation RMSE [deg]")):
        for label, data, color, style in series:
            ax.plot(h, scale * np.asarray(data[key]), style, color=color, marker="o", ms=3, label=label)
        paper = result.get("paper") or TABLE_II_PREDICTION_RMSE
        ax.plot(paper["horizons_s"], scale * np.asarray(paper[key]), "ks", ms=6, mfc="none",
                label="published: the paper's Table II")
        ax.set_xticks(h)
        ax.set_xticklabels([f"{v:g}" for v in h])
        ax.set_xlabel("horizon T [s]")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        values = np.array([scale * np.asarray(data[key], dtype=float) for _, data, _, _ in series])
        spread = float(np.nanmax(values.max(axis=0) - values.min(axis=0)))
        if spread < 0.05 * float(np.nanmax(np.abs(values))) + 1e-12:
            ax.text(0.03, 0.55, f"the {len(series)} curves of this project coincide\n"
                    f"(within {spread:.2f} {unit.split('[')[1].rstrip(']')} at every horizon)",
                    transform=ax.transAxes, fontsize=9, va="center")
    fig.legend(handles=axes[0].get_legend_handles_labels()[0], loc="outside lower center", ncol=2, fontsize=8,
               frameon=False)
    fig.suptitle(f"Prediction RMSE over single support against the horizon: {title}")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _with(config, **sections):
    """A copy of `config` with some sections' fields replaced: _with(c, sim={"seed": 3})."""
    changes = {name: dataclasses.replace(getattr(config, name), **fields) for name, fields in sections.items()}
    return dataclasses.replace(config, **changes)


def noise_free(config):
    """`config` with its sensor's noise off (mocap noise 0; lrf_scan ideal ranges, no drop-outs)."""
    sensor = config.sensor
    return _with(config, sensor={
        "noise": dataclasses.replace(sensor.noise, waist_position_std_m=0.0, waist_heading_std_deg=0.0,
                                     foot_position_std_m=0.0),
        "lrf": dataclasses.replace(sensor.lrf, range_noise_scale=0.0, dropout_probability=0.0)})


def as_leader_motion(motion, z_c: float):
    """A LeaderMotion to replay for `motion` (a LeaderMotion already, or a `Motion`)."""
    from systems.leader import LeaderMotion, leader_motion_from_samples

    if isinstance(motion, LeaderMotion):
        return motion
    dts = np.diff(motion.t)
    if not np.allclose(dts, np.median(dts), rtol=1e-6, atol=1e-9):
        motion = resample_motion(motion, float(np.median(dts)))
    return leader_motion_from_samples(motion.t, motion.waist_pose, motion.left_foot, motion.right_foot,
                                      motion.support, motion.double_support, z_c=z_c)


def predict_motion(config, motion, horizons, sensor_noise=True, predictor=None):
    """Leader -> sensor -> DancerEstimator blocks (open loop) -> Table II for a truth motion.

    Args:
        config: the scenario; its sensor, estimator and controller (N, dt, d) run, seeded by
            sim.seed.
        motion: the truth (LeaderMotion or Motion), replayed by the leader block.
        horizons: horizons T [s].
        sensor_noise: False turns the sensor's noise off.
        predictor: another `estimator.predictor` than the scenario's (same measurements).

    Returns:
        (result, errors, run): the prediction.json dict, the per-horizon errors, and the
        estimation log of `diagrams.estimation.simulate_estimation` restricted to the
        periods that made a prediction from a new sample.
    """
    from diagrams.estimation import simulate_estimation
    from systems.phase import agreement

    dt = config.controller.dt
    n_max = max(int(round(T / dt)) for T in horizons)
    run_config = config if sensor_noise else noise_free(config)
    if predictor is not None:
        run_config = _with(run_config, estimator={"predictor": predictor})
    run = simulate_estimation(run_config, motion=as_leader_motion(motion, config.dancer.z_c),
                              N=max(n_max, config.controller.N))
    # One row per prediction from a new sample (the first period after each sample; both
    # predictions made from it, not coasting).
    pt = run["prediction_time"]
    keep = np.isfinite(pt) & (np.abs(pt - run["baseline_time"]) < 1e-9)
    keep[1:] &= pt[1:] != pt[:-1]
    run = {k: v[keep] for k, v in run.items()}
    sample_t = run["prediction_time"]
    scored = ~np.asarray(motion.double_support, dtype=bool)
    if getattr(motion, "valid", None) is not None:
        scored &= np.asarray(motion.valid, dtype=bool)  # recording artefacts left out of the scores
    result, errors = evaluate_prediction(
        motion.t, motion.waist_pose, scored, sample_t,
        run["predicted_states"], run["baseline_states"], horizons, dt, d=config.controller.d)
    idx = np.clip(np.searchsorted(motion.t, sample_t + 1e-9) - 1, 0, len(motion.t) - 1)
    result["phase_agreement"] = agreement(run["double_support"], run["support"],
                                          np.asarray(motion.double_support)[idx], np.asarray(motion.support)[idx])
    ss_est, _ = evaluate_prediction(
        motion.t, motion.waist_pose, scored, sample_t,
        run["predicted_states"], run["baseline_states"], horizons, dt, d=config.controller.d,
        predicted_ss=~run["double_support"])
    result["estimator_ss_only"] = {k: ss_est[k] for k in ("pos_rmse_m", "ang_rmse_deg", "samples", "baselines")}
    return result, errors, run


def run_predict(*, config=None, trajectory_csv=None, trajectory=None, horizons=(0.1, 0.2, 0.3), seed=0,
                out_dir=".", sensor_noise: bool = True, quiet: bool = False, repair_glitches: bool = True,
                contact_rule: str = "feet", upper_bound: bool = True):
    """What `pbdr predict` runs. Writes `prediction.json` and `prediction.png` in out_dir.

    Args:
        config: ScenarioConfig (default: the shipped sim-velocity). Its leader is used unless
            a trajectory is given; its dancer/estimator/controller/sensor configure the
            estimator in both cases.
        trajectory_csv: path of a recorded trajectory CSV, or
        trajectory: an already read RecordedTrajectory.
        horizons: horizons T [s].
        seed: leader seed (if the config's leader.seed is unset) and sensor-noise seed.
        out_dir: output folder (must exist or is created).
        sensor_noise: add the sensor config's noise to the measurements.
        repair_glitches: (trajectories) replace the recording's spike frames by interpolation,
            in the truth and the measurements (`analysis.real_data.clean_trajectory`).
        contact_rule: (trajectories) truth contact labelling, one of `CONTACT_RULES`: "feet"
            (ankles, toes and heels; the toes and heels the trajectory lacks come from its
            `_ext` file where there is one, `diagrams.recorded.with_ext_points`) or "ankle".
        upper_bound: (trajectories) also report model (4) from truth states and truth phases
            (`analysis.real_data.truth_state_prediction`), as `truth_state_upper_bound`.

    With a trajectory and no config, the estimator runs with sim-velocity plus
    `analysis.real_data.REAL_DATA_OVERRIDES` (settings for recorded human motion).

    Returns:
        the prediction.json dict.
    """
    from diagrams.scenario import load_scenario

    trajectory_options = None
    if config is None:
        if trajectory is not None or trajectory_csv is not None:
            from analysis.real_data import REAL_DATA_OVERRIDES

            config = load_scenario("sim-velocity", list(REAL_DATA_OVERRIDES))
            trajectory_options = {"estimator_overrides": list(REAL_DATA_OVERRIDES)}
        else:
            config = load_scenario("sim-velocity")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    horizons = [float(h) for h in horizons]
    params = config.dancer  # the estimator's nominal model, Table III
    if trajectory_csv is not None and trajectory is None:
        from diagrams.trajectory_csv import read_trajectory_csv

        trajectory = read_trajectory_csv(trajectory_csv)
    upper = None
    if trajectory is not None:
        from analysis import real_data
        from diagrams.recorded import ext_path_for, foot_points, with_ext_points

        source = str(getattr(trajectory, "source", trajectory_csv))
        opts = trajectory_options or {}
        opts.update(repair_glitches=bool(repair_glitches), contact_rule=contact_rule)
        own = set(foot_points(trajectory))
        if contact_rule == "feet":
            trajectory = with_ext_points(trajectory)
        if repair_glitches:
            trajectory, opts["repaired_samples"] = real_data.clean_trajectory(trajectory)
        points = trajectory_foot_points(trajectory, contact_rule)
        opts["foot_points"] = {p: "trajectory" if p in own else str(ext_path_for(source)) for p in points}
        motion = motion_from_trajectory(trajectory, contact_rule)
        opts["no_foot_planted_share"] = no_foot_planted_share(motion.t, motion.left_foot, motion.right_foot,
                                                              **points)
        if repair_glitches:
            motion.valid = real_data.artefact_mask(trajectory, step_times=opts["repaired_samples"]["pelvis_step_times_s"])
            opts["unscored_samples"] = int((~motion.valid).sum())
        noise_id = process_noise_from_trajectory(motion, params, config.controller.dt)
        if upper_bound:
            upper = {mode: real_data.truth_state_prediction(motion, horizons, params, cop="ankle", phase_mode=mode)
                     for mode in ("paper", "oracle")}
            upper = {mode: {str(T): v for T, v in r.items()} for mode, r in upper.items()}
        trajectory_options = opts
    else:
        from systems.leader import generate_leader_motion

        leader_seed = config.leader.seed if config.leader.seed is not None else int(seed)
        motion = generate_leader_motion(config.leader, leader_seed, duration_s=config.sim.duration_s)
        source = f"scenario {config.name}, leader seed {leader_seed}"
        noise_id = process_noise_from_motion(motion, params, config.controller.dt)
        noise_id["true_cop_frame"] = process_noise_from_motion(motion, params, config.controller.dt, "true")
    config = _with(config, sim={"seed": int(seed)})
    result, errors, run = predict_motion(config, motion, horizons, sensor_noise=sensor_noise)
    if trajectory is not None:
        # control: CV from the EKF's own state (is a gain of (4) the model's or the filter's?)
        est = run["estimated_state"]
        steps = np.arange(1, run["predicted_states"].shape[1] + 1) * config.controller.dt
        cv_ekf = np.empty_like(run["predicted_states"])
        for ip, iv in ((X, XD), (Y, YD), (TH, THD)):
            cv_ekf[:, :, ip] = est[:, ip, None] + est[:, iv, None] * steps
            cv_ekf[:, :, iv] = est[:, iv, None]
        scored = ~np.asarray(motion.double_support, dtype=bool)
        if motion.valid is not None:
            scored &= motion.valid
        ctrl, _ = evaluate_prediction(motion.t, motion.waist_pose, scored, run["prediction_time"], cv_ekf,
                                      run["baseline_states"],
                                      horizons, config.controller.dt, d=config.controller.d)
        result["control_cv_of_ekf_state"] = {k: ctrl[k] for k in ("pos_rmse_m", "ang_rmse_deg")}
    # the other predictor on the same measurement stream, for comparison
    from systems.estimator import PREDICTORS

    used = config.estimator.predictor
    result["predictor"] = used
    result["variants"] = {}
    for other in PREDICTORS:
        if other != used:
            r, _, _ = predict_motion(config, motion, horizons, sensor_noise=sensor_noise, predictor=other)
            result["variants"][other] = {k: r[k] for k in ("pos_rmse_m", "ang_rmse_deg", "target_pos_rmse_m",
                                                            "samples")}
    result["source"] = source
    result["seed"] = int(seed)
    result["sensor_noise"] = bool(sensor_noise)
    result["paper"] = TABLE_II_PREDICTION_RMSE
    result["process_noise_identified"] = noise_id
    result["process_noise_table_I"] = list(TABLE_I_PROCESS_STD)
    if trajectory_options is not None:
        result["trajectory_options"] = trajectory_options
    if upper is not None:
        result["truth_state_upper_bound"] = upper
    (out_dir / "prediction.json").write_text(json.dumps(result, indent=2))
    plot_horizons(out_dir / "prediction_horizons.png", result, title=source)
    h_plot = min(horizons, key=lambda h: abs(h - 0.1))
    plot_prediction(out_dir / "prediction.png", run["prediction_time"], errors, h_plot, motion.t, motion.waist_pose,
                    title=f"{source}: the '{used}' predictor's prediction T = {h_plot} s ahead",
                    predictor=used, clock_offset_s=float(motion.t[0]) + config.sim.control_start_s)
    if not quiet:
        print(format_table(result, f"Prediction RMSE over single support ({source}), paper Table II beside"))
        ids = noise_id["std_table_units"]
        print("identified process std (Table I units): " + ", ".join(
            f"{v:.4g} {u} (paper {p:g})" for v, u, p in zip(ids, TABLE_I_UNITS, list(TABLE_I_PROCESS_STD))))
        for name, r in result["variants"].items():
            print(f"predictor {name!r} (same samples): pos RMSE [cm] "
                  + " ".join(f"{v * 100:.2f}" for v in r["pos_rmse_m"])
                  + ", ang RMSE [deg] " + " ".join(f"{v:.2f}" for v in r["ang_rmse_deg"]))
        print(f"phase agreement with truth: {result['phase_agreement'] * 100:.1f} %")
        if "control_cv_of_ekf_state" in result:
            c = result["control_cv_of_ekf_state"]
            print("control, CV from the EKF state: pos RMSE [cm] " + " ".join(f"{v * 100:.2f}" for v in c["pos_rmse_m"])
                  + ", ang RMSE [deg] " + " ".join(f"{v:.2f}" for v in c["ang_rmse_deg"]))
        if upper is not None:
            for mode, r in upper.items():
                print(f"truth states, truth phases ({mode}): pos RMSE [cm] LIPM/CV "
                      + " ".join(f"{r[str(T)]['all']['lipm'][0]:.2f}/{r[str(T)]['all']['cv'][0]:.2f}" for T in horizons)
                      + ", ang [deg] " + " ".join(f"{r[str(T)]['all']['lipm'][1]:.2f}/{r[str(T)]['all']['cv'][1]:.2f}"
                                                  for T in horizons))
    return result
