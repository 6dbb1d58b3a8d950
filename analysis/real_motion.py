"""Why the paper's weights swing on real dancers: both profiles on the corpus, where the
target is within the robot's reach.

    python -m analysis.real_motion [--takes ...] [--scenario sim-velocity] [--figure PNG]
    python -m analysis.real_motion --stand CSV       # a recorded dancer who comes to a stand

Every take of `analysis.salsa_corpus` through the recorded world of the scenario (motion
capture by default, so what is measured is the controller, not the perception), once per
profile. A sample is *within reach* when the paper's target (d in front of the leader) has
moved slower than the robot's v_max (x-y speed, and heading rate) over the REACH_WINDOW_S
before it: a target a follower within the bounds can be on, once it has caught up. Salsa
spins put the target out of reach 10-30% of a take; what the follower does when it comes
back within reach tells the profiles apart. Per take and profile: the mean error overall and
within reach, the robot's RMS speed within reach against the target's own (a robot that
swings about its target moves faster than it), and the stretches within reach of at least
SWING_MIN_S over which the error stays above SWING_M.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

REACH_WINDOW_S = 0.5  # the target slower than v_max over this long before the sample
SWING_M = 0.05  # a stretch within reach whose error stays above this is a swing
SWING_MIN_S = 1.0  # ... when it lasts this long
PROFILES = ("robust", "paper")


def reach_mask(t: np.ndarray, target: np.ndarray, v_max) -> np.ndarray:
    """(K,) bool: the target (K, 3) has moved slower than v_max (m/s, m/s, deg/s; x and y
    each, and the heading) over the last REACH_WINDOW_S."""
    v = np.gradient(target, t, axis=0)
    v_max = np.asarray(v_max, dtype=float)
    slow = np.all(np.abs(v[:, :2]) < v_max[:2], axis=1) & (np.abs(v[:, 2]) < math.radians(v_max[2]))
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(REACH_WINDOW_S / dt)))
    # slow on every sample of the window ending at k
    bad = np.concatenate([[0], np.cumsum(~slow)])
    k = np.arange(len(t))
    return (bad[k + 1] - bad[np.maximum(k + 1 - n, 0)]) == 0


def stretches(mask: np.ndarray) -> List[tuple]:
    """(start, stop) index pairs of the runs of True in mask (stop exclusive)."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def swing_stats(log, control_start_s: float, v_max) -> Dict[str, float]:
    """The within-reach measures of one run's log."""
    t = log["t"]
    keep = t >= control_start_s
    t, target, robot = t[keep], log["leader_tracked_frame"][keep], log["robot_pose"][keep]
    err = np.hypot(*(robot[:, :2] - target[:, :2]).T)
    reach = reach_mask(t, target, v_max)
    speed = lambda x: np.hypot(*np.gradient(x[:, :2], t, axis=0).T)
    robot_speed, target_speed = speed(robot), speed(target)
    dt = float(np.median(np.diff(t)))
    swings = [(a, b) for a, b in stretches(reach & (err > SWING_M)) if (b - a) * dt >= SWING_MIN_S]
    rms = lambda x: float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")
    return {"pos_err_mean_m": float(np.mean(err)), "reach_share": float(np.mean(reach)),
            "reach_err_mean_m": float(np.mean(err[reach])) if reach.any() else float("nan"),
            "reach_robot_speed_rms_mps": rms(robot_speed[reach]), "reach_target_speed_rms_mps": rms(target_speed[reach]),
            "swings": len(swings), "swing_s": float(sum((b - a) * dt for a, b in swings)),
            "t": t, "err": err, "reach": reach}


def run_take(take: str, scenario: str, profile: str) -> dict:
    from analysis.runs import simulate
    from analysis.salsa_corpus import take_csv
    from diagrams.scenario import load_scenario

    config = load_scenario(scenario, ["leader.kind=recorded", f"leader.trajectory='{take_csv(take, 'leader')}'",
                                      "sim.duration_s=600", f"controller.profile={profile}"])
    log, _, _ = simulate(scenario=config)
    return {"take": take, "profile": profile, **swing_stats(log, config.sim.control_start_s, config.controller.v_max)}


# --stand: (scenario, profile, extra overrides, label) of each row
STAND_ROWS = tuple((s, "robust", (), "") for s in ("sim-velocity", "sim-acceleration", "sim-hold",
                                                   "sim-hold-acceleration", "experiment-velocity",
                                                   "experiment-acceleration", "experiment-velocity-room")) + (
    ("experiment-velocity", "robust", ("sensor.lrf.waist_filter_still_speed_std=[0.0, 0.0, 0.0]",),
     ", one waist filter model (no still model)"),
    ("sim-velocity", "paper", (), ""),
    ("sim-acceleration", "paper", (), ""),
    ("experiment-velocity", "paper", (), ""),
)


def last_step_end(traj, position_m: float = 0.005, heading_deg: float = 0.5) -> float:
    """When a recording's pelvis comes to rest for good: its last sample farther than
    position_m or heading_deg from where it ends (the median of its last second) [s]."""
    last = traj.t >= traj.t[-1] - 1.0
    rest_xy = np.median(traj.pelvis[last, :2], axis=0)
    rest_yaw = np.median(traj.pelvis_yaw[last])
    away = ((np.hypot(*(traj.pelvis[:, :2] - rest_xy).T) > position_m)
            | (np.abs(traj.pelvis_yaw - rest_yaw) > math.radians(heading_deg)))
    return float(traj.t[np.flatnonzero(away)[-1]])


def stand_run(csv, scenario: str, profile: Optional[str] = None, overrides=(), settle_s: float = 1.0,
              after_s: float = 2.0) -> dict:
    """The recorded world on a dancer who comes to a stand (the scenario's own profile, or
    `profile`): when the robot is within 1 cm of the target for good, after his last step,
    and its largest error from settle_s after it (the run ends after_s later)."""
    from analysis.runs import simulate
    from diagrams.scenario import load_scenario
    from diagrams.trajectory_csv import read_trajectory_csv

    stop = last_step_end(read_trajectory_csv(csv))
    config = load_scenario(scenario, ["leader.kind=recorded", f"leader.trajectory='{csv}'",
                                      f"sim.duration_s={stop + settle_s + after_s}",
                                      *([f"controller.profile={profile}"] if profile else []), *overrides])
    log, metrics, _ = simulate(scenario=config)
    t = log["t"]
    err = np.hypot(*(log["leader_tracked_frame"][:, :2] - log["robot_pose"][:, :2]).T)
    above = np.flatnonzero(err >= 0.01)
    late = t >= stop + settle_s
    return {"stop_s": stop, "settled_after_s": float(t[above[-1]] - stop) if len(above) else float("-inf"),
            "never": bool(len(above) and above[-1] == len(t) - 1), "late_max_m": float(err[late].max()),
            "late_rms_m": float(np.sqrt(np.mean(err[late] ** 2))), "bound_violations": metrics["bound_violations"],
            "mpc_failures": metrics["mpc_failures"]}


def stand_markdown(csv) -> str:
    lines = ["| scenario | profile | within 1 cm for good, after the last step | max / RMS error from 1 s after it "
             "[mm] | bound violations |", "| --- | --- | ---: | ---: | ---: |"]
    for scenario, profile, overrides, label in STAND_ROWS:
        r = stand_run(csv, scenario, profile, overrides)
        when = "not by the end" if r["never"] else f"{r['settled_after_s']:.2f} s"
        lines.append(f"| {scenario}{label} | {profile} | {when} | {1000 * r['late_max_m']:.1f} / "
                     f"{1000 * r['late_rms_m']:.1f} | {r['bound_violations']} |")
    return "\n".join(lines)


def markdown(rows: List[dict]) -> str:
    from analysis.salsa_corpus import HELD_OUT_TAKES

    lines = ["| take | profile | mean error [cm] | within reach | mean error within reach [cm] | robot / target "
             "RMS speed within reach [m/s] | swings (within reach >= 1 s, error > 5 cm): count, total [s] |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        take = r["take"] + (" (held out)" if r["take"] in HELD_OUT_TAKES else "")
        lines.append(f"| {take} | {r['profile']} | {100 * r['pos_err_mean_m']:.1f} | {100 * r['reach_share']:.0f}% | "
                     f"{100 * r['reach_err_mean_m']:.1f} | {r['reach_robot_speed_rms_mps']:.2f} / "
                     f"{r['reach_target_speed_rms_mps']:.2f} | {r['swings']}, {r['swing_s']:.1f} |")
    return "\n".join(lines)


def figure(rows: List[dict], path) -> None:
    """The take where the paper profile swings longest: error against time, both profiles,
    the stretches within reach shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from analysis.palette import SERIES, THRESHOLD, TIME_LABEL

    paper = max((r for r in rows if r["profile"] == "paper"), key=lambda r: r["swing_s"])
    robust = next(r for r in rows if r["profile"] == "robust" and r["take"] == paper["take"])
    fig, ax = plt.subplots(figsize=(11, 4.2))
    for a, b in stretches(paper["reach"]):
        ax.axvspan(paper["t"][a] - paper["t"][0], paper["t"][b - 1] - paper["t"][0], color="0.88", lw=0)
    t0 = paper["t"][0]
    ax.plot(paper["t"] - t0, 100 * paper["err"], color=SERIES[0], lw=1.2, label="robot's error, profile paper")
    ax.plot(robust["t"] - t0, 100 * robust["err"], color=SERIES[1], lw=1.2, label="robot's error, profile robust")
    ax.axhline(100 * SWING_M, **THRESHOLD, label=f"{100 * SWING_M:.0f} cm (a swing stays above it for 1 s)")
    ax.fill_between([], [], color="0.88", label=f"target within reach (slower than v_max for {REACH_WINDOW_S} s)")
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel("position error to the paper's target [cm]")
    ax.set_title(f"CMU salsa take {paper['take']} (leader 60), sim-velocity recorded world: the paper's weights "
                 f"swing where the target is within reach ({paper['swings']} swings, {paper['swing_s']:.1f} s)", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Optional[Sequence[str]] = None) -> int:
    from analysis.salsa_corpus import TAKES, takes_problem

    p = argparse.ArgumentParser(prog="python -m analysis.real_motion", description=__doc__.split("\n\n")[0])
    p.add_argument("--takes", nargs="+", default=list(TAKES))
    p.add_argument("--scenario", default="sim-velocity")
    p.add_argument("--figure", default="", metavar="PNG")
    p.add_argument("--stand", default="", metavar="CSV", help="only the stand table, on this trajectory CSV")
    args = p.parse_args(argv)
    if args.stand:
        from diagrams.trajectory_csv import TrajectoryError, read_trajectory_csv

        try:
            read_trajectory_csv(args.stand)
        except TrajectoryError as e:
            sys.stderr.write(f"real_motion: {e}\n")
            return 2
        print(stand_markdown(args.stand))
        return 0
    problem = takes_problem(args.takes)
    if problem:
        sys.stderr.write(f"real_motion: {problem}\n")
        return 2
    rows = [run_take(take, args.scenario, profile) for take in args.takes for profile in PROFILES]
    print(markdown(rows))
    if args.figure:
        figure(rows, args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
