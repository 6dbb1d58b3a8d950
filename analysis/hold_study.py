"""The hold's study: interaction force, tracking and the leader's deviation per follower,
over seeds; where the remaining force comes from; whether the force shows a step before
the feet do.

    python -m analysis.hold_study --scenario sim-hold --seeds 0-9 [--force none cost admittance]
        [--split] [--steps] [--out FILE]

prints one row per follower (controller.force) with the mean over the seeds of each metric and
the worst bound-violation count, and writes the per-seed metrics as JSON (--out FILE).
--split adds, per follower, the force's parts (`force_split`): the stiffness and damping
terms, the heading's lever, and the predicted targets' error in position and velocity
turned into force. --steps adds, per seed, the lag of the force's and the feet's first sign
of each of the leader's steps behind his lift-off (`step_lags`).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from analysis.run_folder import write_json
from analysis.runs import simulate
from diagrams import load_scenario, params
from diagrams.scenario import FORCE_MODES, ScenarioError


def parse_seeds(text: str):
    """"0-9" or "0,3,5" -> list of ints."""
    if "-" in text:
        a, b = text.split("-", 1)
        return list(range(int(a), int(b) + 1))
    return [int(v) for v in text.split(",") if v.strip()]


AFTER_S = 2.0  # from the control start on, as the metrics' `_after_2s`


def _rms(a) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(np.sum(a * a, axis=-1)))) if a.size else float("nan")


def force_split(log, config) -> dict:
    """The force on the robot (x, y) from AFTER_S after the control start, split [N RMS each]:

    - `stiffness`, `damping`: K (p_h - p_r) and D (v_h - v_r) of the tracked frame;
    - `lever`: the rest (the heading error's lever on the hands; the force cost leaves it out);
    - `prediction_position`, `prediction_velocity`: K and D times the predicted targets'
      error at the log's time (the first predicted target, made from the sample one period
      earlier, against the truth; its velocity the central difference of the current and the
      second predicted target): the force a follower that nulls the predicted force would
      still feel; `prediction`: both together (their sum's RMS);
    - `jerk_bound_share`: the share of periods whose command's second difference is at the
      jerk bound (x or y; velocity level only, else NaN).
    The log's rows: the robot's state at t, the targets predicted from the sample at t - dt
    (checked: `measurement_status`' sample time)."""
    hold = params.hold_params(config)
    K, D = hold.stiffness, hold.damping
    dt = float(config.controller.dt)
    t = log["t"]
    n = len(t)
    keep = t >= config.sim.control_start_s + AFTER_S - 1e-9
    ph, vh = log["leader_tracked_frame"], log["leader_tracked_frame_velocity"]
    pr, vr = log["robot_pose"], log["robot_velocity"]
    wrench = log["hold_wrench_on_robot"][:, :2]
    P = log["predicted_target"].reshape(n, -1, 3)
    P0 = log["current_target"]
    keep = keep & np.isfinite(P).all(axis=(1, 2)) & np.isfinite(P0).all(axis=1)
    stiffness = K * (ph[:, :2] - pr[:, :2])
    damping = D * (vh[:, :2] - vr[:, :2])
    err_p = K * (P[:, 0, :2] - ph[:, :2])
    err_v = D * ((P[:, 1, :2] - P0[:, :2]) / (2.0 * dt) - vh[:, :2])
    out = dict(total=_rms(wrench[keep]), stiffness=_rms(stiffness[keep]), damping=_rms(damping[keep]),
               lever=_rms((wrench - stiffness - damping)[keep]), prediction_position=_rms(err_p[keep]),
               prediction_velocity=_rms(err_v[keep]), prediction=_rms((err_p + err_v)[keep]),
               tracking_velocity_error_mps=_rms((vh[:, :2] - vr[:, :2])[keep]),
               prediction_velocity_error_mps=_rms(err_v[keep] / D))
    lag = log["measurement_status"][keep, 1] - t[keep]
    out["targets_sample_lag_s"] = float(np.median(lag)) if lag.size else float("nan")
    if config.controller.kind == "velocity":
        u = log["command"][keep][:, :2]
        bound = float(config.controller.j_max[0]) * dt * dt  # m/s per period^2 (x, y)
        second = np.abs(np.diff(u, 2, axis=0))
        out["jerk_bound_share"] = float(np.mean(np.any(second >= 0.99 * bound, axis=1))) if len(second) else float("nan")
    else:
        out["jerk_bound_share"] = float("nan")
    return out


def first_crossing(t, signal, start: float, stop: float):
    """The first time in [start, stop] at which `signal` is true, None if never."""
    hit = np.flatnonzero((t >= start) & (t <= stop) & signal)
    return float(t[hit[0]]) if hit.size else None


def step_lags(log, config, sigmas: float = 3.0, after_s: float = 2.5, window_s: float = 0.3) -> dict:
    """When each of the leader's steps shows in the force and in the feet, relative to his
    true lift-off (the truth phase's double support ending; negative: before it).

    For each lift-off t_lo after `after_s` (from the control start on), with t_ref the start
    of the double support before it (his previous touchdown):
    - force: the first log time from t_ref on at which the measured force (F/T reading,
      x and y) has moved from its value at t_ref by more than `sigmas` times the noise of a
      difference of two readings (sqrt(2) sigma_F per axis, over the two axes sqrt(2)
      sigma_F sqrt(2)): |F(t) - F(t_ref)| > sigmas 2 sigma_F;
    - feet: the first log time from t_ref on at which the follower's phase detector turns
      from double to single support (`estimated_phase`: the swing detected from the
      measured feet; the detector's own touchdown comes after t_ref, so its turn is searched
      after it has reported double support).
    Searched up to t_lo + window_s. And as a control of the force's detector, the same test
    from the middle of the single support before (a time with no step coming), over the
    same length as the double support: `false_alarm` per lift-off, whether it fired there.
    Returns per-lift-off lags [s] (None: not seen), the false alarms and the double
    supports' durations."""
    t = log["t"]
    ds = log["leader_phase"][:, 0] > 0.5
    est_ss = log["estimated_phase"][:, 0] < 0.5
    F = log["measured_wrench"][:, :2]
    sigma = float(config.hold.sensor.force_noise_std_n)
    threshold = sigmas * 2.0 * sigma
    t0 = config.sim.control_start_s + after_s
    lift = np.flatnonzero(ds[:-1] & ~ds[1:]) + 1  # first single-support sample
    touch = np.flatnonzero(~ds[:-1] & ds[1:]) + 1  # first double-support sample
    est_lift = np.zeros(len(t), bool)
    est_lift[1:] = ~est_ss[:-1] & est_ss[1:]  # the detector's double -> single support
    force_lags, feet_lags, durations, false_alarm = [], [], [], []
    for i in lift:
        t_lo = float(t[i])
        before = touch[touch < i]
        if t_lo < t0 or not before.size:
            continue
        r = before[-1]
        t_ref = float(t[r])
        moved = np.linalg.norm(F - F[r], axis=1) > threshold
        tf = first_crossing(t, moved, t_ref, t_lo + window_s)
        te = first_crossing(t, est_lift, t_ref, t_lo + window_s)
        force_lags.append(None if tf is None else tf - t_lo)
        feet_lags.append(None if te is None else te - t_lo)
        durations.append(t_lo - t_ref)
        previous = lift[lift < r]
        if previous.size:
            m = (previous[-1] + r) // 2
            quiet = np.linalg.norm(F - F[m], axis=1) > threshold
            false_alarm.append(first_crossing(t, quiet, float(t[m]), float(t[m]) + (t_lo - t_ref)) is not None)
    return dict(force=force_lags, feet=feet_lags, double_support_s=durations, false_alarm=false_alarm,
                threshold_n=threshold)


def _summary(values):
    v = np.array([x for x in values if x is not None], float)
    if not v.size:
        return "-"
    return f"{1e3 * np.mean(v):+.0f} ({1e3 * np.min(v):+.0f} to {1e3 * np.max(v):+.0f})"


def steps_table(per_seed) -> str:
    """A Markdown table of `step_lags` per seed: mean (min to max) lag [ms] of the force's
    and the feet's first sign, how often the force was first, the double supports."""
    lines = ["| seed | lift-offs | force: lag [ms] | feet: lag [ms] | force first | double support [ms] | force fires mid single support |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    pooled = {"force": [], "feet": [], "double_support_s": [], "false_alarm": []}
    first = []
    for seed, lags in per_seed:
        pairs = [(f, e) for f, e in zip(lags["force"], lags["feet"]) if f is not None and e is not None]
        share = np.mean([f < e for f, e in pairs]) if pairs else float("nan")
        first.extend(f < e for f, e in pairs)
        for key in pooled:
            pooled[key].extend(lags[key])
        lines.append(f"| {seed} | {len(lags['force'])} | {_summary(lags['force'])} | {_summary(lags['feet'])} | "
                     f"{share:.0%} | {_summary(lags['double_support_s'])} | {np.mean(lags['false_alarm']):.0%} |")
    lines.append(f"| all | {len(pooled['force'])} | {_summary(pooled['force'])} | {_summary(pooled['feet'])} | "
                 f"{np.mean(first):.0%} | {_summary(pooled['double_support_s'])} | {np.mean(pooled['false_alarm']):.0%} |")
    return "\n".join(lines)


def study(scenario: str, seeds, forces, overrides=(), split: bool = False, steps: bool = False):
    """{force: [metrics per seed]} for `scenario` with controller.force each of `forces`;
    with `split` each seed's metrics hold `force_split` under "force_split", with `steps`
    `step_lags` under "step_lags"."""
    out = {}
    for force in forces:
        rows = []
        for seed in seeds:
            config = load_scenario(scenario, list(overrides) + [f"controller.force={force}", f"sim.seed={seed}"])
            log, metrics, _ = simulate(scenario=config)
            if split:
                metrics["force_split"] = force_split(log, config)
            if steps:
                metrics["step_lags"] = step_lags(log, config)
            rows.append(metrics)
        out[force] = rows
    return out


def split_table(results) -> str:
    """A Markdown table of the mean `force_split` per follower [N RMS; velocities mm/s]."""
    keys = ("total", "stiffness", "damping", "lever", "prediction_position", "prediction_velocity", "prediction")
    lines = ["| controller.force | " + " | ".join(keys) + " | velocity error: tracking / prediction [mm/s] | jerk bound share |",
             "|" + " --- |" * (len(keys) + 3)]
    for force, rows in results.items():
        splits = [r["force_split"] for r in rows if "force_split" in r]
        if not splits:
            continue
        mean = lambda k: np.mean([s[k] for s in splits])
        lines.append(f"| {force} | " + " | ".join(f"{mean(k):.3f}" for k in keys)
                     + f" | {1e3 * mean('tracking_velocity_error_mps'):.1f} / {1e3 * mean('prediction_velocity_error_mps'):.1f}"
                     + f" | {mean('jerk_bound_share'):.2f} |")
    return "\n".join(lines)


def ratio_table(results, reference: str = "none") -> str:
    """Per follower, the range (min-max) and mean over seeds of its force RMS and tracking
    RMS over the reference follower's on the same seed."""
    if reference not in results:
        return ""
    ref = results[reference]
    lines = ["| controller.force | force RMS / none's: min-max (mean) | pos. error RMS / none's: min-max (mean) | seeds halved at no worse tracking |",
             "| --- | --- | --- | --- |"]
    for force, rows in results.items():
        if force == reference:
            continue
        f = np.array([r["hold_force_rms_n"] / q["hold_force_rms_n"] for r, q in zip(rows, ref)])
        e = np.array([r["pos_err_rms_m"] / q["pos_err_rms_m"] for r, q in zip(rows, ref)])
        ok = int(np.sum((f <= 0.5) & (e <= 1.0)))
        lines.append(f"| {force} | {f.min():.2f}-{f.max():.2f} ({f.mean():.2f}) | {e.min():.2f}-{e.max():.2f} ({e.mean():.2f}) | {ok}/{len(f)} |")
    return "\n".join(lines)


def table(results) -> str:
    """A Markdown table: per follower the mean over seeds of the force, tracking and leader
    metrics (bound violations and MPC failures: the largest)."""
    lines = ["| controller.force | force RMS [N] | force RMS after 2 s [N] | force max [N] | torque RMS [N m] | "
             "pos. error RMS [mm] | leader's deviation RMS / max [mm] | bound violations | MPC failures |",
             "|" + " --- |" * 9]
    for force, rows in results.items():
        mean = lambda k: np.mean([r[k] for r in rows])
        lines.append(f"| {force} | {mean('hold_force_rms_n'):.3f} | {mean('hold_force_rms_after_2s_n'):.3f} | "
                     f"{mean('hold_force_max_n'):.2f} | {mean('hold_torque_rms_nm'):.3f} | "
                     f"{1e3 * mean('pos_err_rms_m'):.2f} | {1e3 * mean('leader_deviation_rms_m'):.2f} / "
                     f"{1e3 * mean('leader_deviation_max_m'):.2f} | {max(r['bound_violations'] for r in rows)} | "
                     f"{max(r['mpc_failures'] for r in rows)} |")
    return "\n".join(lines)


def load_results(paths):
    """{force: [metrics per seed]} merged from `--out` JSON files (one scenario), in order."""
    import json

    merged = {}
    for path in paths:
        merged.update(json.loads(Path(path).read_text()))
    order = FORCE_MODES
    return {k: merged[k] for k in sorted(merged, key=lambda k: order.index(k) if k in order else len(order))}


def pareto_figure(panels, path) -> None:
    """Force RMS against tracking error RMS, one marker per seed and follower, one panel per
    scenario (`panels`: [(title, results)]), the mean of each follower as a larger marker;
    the dashed line at half the paper's follower's mean force."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(6.0 * len(panels), 4.6), squeeze=False)
    style = {force: (f"C{i}", "osD^vPX"[i]) for i, force in enumerate(FORCE_MODES)}  # the same in every panel
    for ax, (title, results) in zip(axes[0], panels):
        for i, (force, rows) in enumerate(results.items()):
            color, marker = style.get(force, (f"C{7 + i}", "*"))
            f = np.array([r["hold_force_rms_n"] for r in rows])
            e = 1e3 * np.array([r["pos_err_rms_m"] for r in rows])
            ax.plot(e, f, marker, color=color, alpha=0.45, ms=5)
            ax.plot(e.mean(), f.mean(), marker, color=color, ms=11, mec="k",
                    label=f"{force}: mean {f.mean():.3f} N, {e.mean():.2f} mm (small: seeds)")
        if "none" in results:
            half = 0.5 * np.mean([r["hold_force_rms_n"] for r in results["none"]])
            ax.axhline(half, ls="--", color="0.4", lw=1, label=f"half the paper's follower's mean force ({half:.3f} N)")
        ax.set_xlabel("tracking error RMS [mm]")
        ax.set_ylabel("interaction force RMS [N]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def force_time_figure(logs, path, window=(8.0, 12.0)) -> None:
    """The force on the robot against time for several followers on the same leader and
    seed (`logs`: {label: log}), the leader's double supports shaded, over `window` [s]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, 3.8))
    first = next(iter(logs.values()))
    t = first["t"]
    ds = first["leader_phase"][:, 0] > 0.5
    keep = (t >= window[0]) & (t <= window[1])
    ax.fill_between(t[keep], 0, 1, where=ds[keep], transform=ax.get_xaxis_transform(), color="0.88",
                    label="leader in double support (lift-off at each band's right edge)")
    for label, log in logs.items():
        f = np.linalg.norm(log["hold_wrench_on_robot"][:, :2], axis=1)
        ax.plot(log["t"][keep], f[keep], lw=1.2, label=f"|F| on the robot, controller.force {label}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("interaction force [N]")
    ax.set_xlim(*window)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="sim-hold")
    parser.add_argument("--seeds", default="0-9")
    parser.add_argument("--force", nargs="+", default=["none"])
    parser.add_argument("--set", action="append", default=[], metavar="key.path=value")
    parser.add_argument("--out", default="")
    parser.add_argument("--split", action="store_true", help="the force's parts (force_split)")
    parser.add_argument("--steps", action="store_true", help="force against feet: the step lags (step_lags)")
    parser.add_argument("--merge", nargs="+", default=[], metavar="JSON",
                        help="no runs: the tables of these --out files (one scenario) merged")
    parser.add_argument("--figure", nargs="+", default=[], metavar="TITLE=JSON[,JSON]",
                        help="no runs: the force-against-error figure (--out PNG), a panel per argument")
    parser.add_argument("--time-figure", default="", metavar="PNG",
                        help="the force against time of each --force on the first seed")
    args = parser.parse_args(argv)
    if args.time_figure:
        seed = parse_seeds(args.seeds)[0]
        logs = {force: simulate(scenario=load_scenario(args.scenario, list(args.set) + [
            f"controller.force={force}", f"sim.seed={seed}"]))[0] for force in args.force}
        force_time_figure(logs, args.time_figure)
        return 0
    if args.figure:
        panels = [(arg.split("=", 1)[0], load_results(arg.split("=", 1)[1].split(","))) for arg in args.figure]
        pareto_figure(panels, args.out or "hold_pareto.png")
        return 0
    try:
        if args.merge:
            results = load_results(args.merge)
            args.split = any("force_split" in r for rows in results.values() for r in rows)
            args.steps = any("step_lags" in r for rows in results.values() for r in rows)
            args.out = ""
        else:
            results = study(args.scenario, parse_seeds(args.seeds), args.force, args.set, args.split, args.steps)
    except ScenarioError as e:
        print(f"hold_study: {e}", file=sys.stderr)
        return 2
    print(table(results))
    if "none" in results and len(results) > 1:
        print()
        print(ratio_table(results))
    if args.split:
        print()
        print(split_table(results))
    if args.steps:
        for force, rows in results.items():
            if not all("step_lags" in r for r in rows):
                continue
            print(f"\nstep lags, controller.force {force}:")
            print(steps_table([(r["seed"], r["step_lags"]) for r in rows]))
    if args.out:  # the per-seed metrics
        write_json(Path(args.out), results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
