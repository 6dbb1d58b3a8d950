"""The truth leader's motion, written for people and for other tools.

`write_leader_run(config, out_dir)` writes

- `leader.npz`: every array of `systems.leader.LeaderMotion` (plus the footholds as arrays);
- `leader.csv`: the trajectory CSV of DESIGN.md at 100 Hz (header
  `t,pelvis_x,pelvis_y,pelvis_z,pelvis_yaw,lfoot_x,lfoot_y,lfoot_z,rfoot_x,rfoot_y,rfoot_z`,
  SI units; pelvis = waist = CoM horizontal position, pelvis_z = z_c plus the figures' rise
  and fall, pelvis_yaw = the leader's heading, unwrapped);
- `leader.png`: footprints (oriented by the foot's heading, left blue, right red, numbered by
  step), the CoM path with heading arrows, figure names; heading and speed against time;

and returns a summary dict (see `summarize`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Dict

import numpy as np

from analysis.figures import FOOT_COLOURS
from systems.leader import FOOT_LENGTH_M, FOOT_WIDTH_M, LeaderMotion, generate_leader_motion

CSV_HEADER = "t,pelvis_x,pelvis_y,pelvis_z,pelvis_yaw,lfoot_x,lfoot_y,lfoot_z,rfoot_x,rfoot_y,rfoot_z"
CSV_RATE_HZ = 100.0
LEFT_COLOUR = FOOT_COLOURS["left"]
RIGHT_COLOUR = FOOT_COLOURS["right"]
FIGURE_ABBREVIATIONS = {
    "closed_change_forward": "CC fwd",
    "closed_change_backward": "CC back",
    "natural_turn": "natural",
    "reverse_turn": "reverse",
    "box_step": "box",
}


def summarize(motion: LeaderMotion) -> Dict[str, float]:
    """Pace, step rate and turn totals of a leader motion.

    Keys: duration_s, mean_waist_speed_mps, peak_waist_speed_mps, peak_turn_rate_deg_s,
    steps, steps_per_minute, mean_step_duration_s, double_support_share,
    natural_turn_total_deg, reverse_turn_total_deg (signed, summed over the figures danced up
    to the end), net_turn_deg, distance_m (path length of the waist), seed.
    """
    speed = np.hypot(motion.waist_velocity[:, 0], motion.waist_velocity[:, 1])
    steps = [f for f in motion.footholds if f.index >= 0 and f.t_weight <= motion.t[-1]]
    starts = [f.t_weight for f in steps]
    durations = np.diff(starts) if len(starts) > 1 else np.array([np.nan])
    natural = sum(f.turn for f in steps if f.figure == "natural_turn")
    reverse = sum(f.turn for f in steps if f.figure == "reverse_turn")
    dxy = np.diff(motion.waist_pose[:, :2], axis=0)
    return {
        "duration_s": motion.duration,
        "mean_waist_speed_mps": float(speed.mean()),
        "peak_waist_speed_mps": float(speed.max()),
        "peak_turn_rate_deg_s": float(np.degrees(np.abs(motion.waist_velocity[:, 2]).max())),
        "steps": len(steps),
        "steps_per_minute": float(60.0 / np.mean(durations)),
        "mean_step_duration_s": float(np.mean(durations)),
        "double_support_share": float(np.mean(motion.double_support[motion.step_index >= 0])),
        "natural_turn_total_deg": float(np.degrees(natural)),
        "reverse_turn_total_deg": float(np.degrees(reverse)),
        "net_turn_deg": float(np.degrees(motion.waist_pose[-1, 2] - motion.waist_pose[0, 2])),
        "distance_m": float(np.hypot(dxy[:, 0], dxy[:, 1]).sum()),
        "seed": motion.seed,
    }


def trajectory_csv_rows(motion: LeaderMotion, rate_hz: float = CSV_RATE_HZ) -> np.ndarray:
    """(n, 11) rows of the trajectory CSV, sampled at rate_hz from t = 0."""
    t = np.arange(0.0, motion.t[-1] + 1e-9, 1.0 / rate_hz)
    s = motion.sample(t)
    return np.column_stack([
        t, s["waist_pose"][:, 0], s["waist_pose"][:, 1], s["pelvis_height"], s["waist_pose"][:, 2],
        s["left_foot"], s["right_foot"],
    ])


def _foot_outline(x, y, yaw, left: bool):
    """A shoe outline (toe wider than heel, slightly inswept) centred at (x, y), along yaw."""
    u = np.linspace(0.0, 2.0 * np.pi, 40)
    a = FOOT_LENGTH_M / 2.0
    px = a * np.cos(u)
    half_w = FOOT_WIDTH_M / 2.0 * (0.78 + 0.22 * np.cos(u))  # toe (cos>0) wider
    py = half_w * np.sin(u)
    py += (0.012 if left else -0.012) * np.clip(np.cos(u), 0, None) ** 2  # big toe inside
    c, s = np.cos(yaw), np.sin(yaw)
    return x + c * px - s * py, y + s * px + c * py


def plot_leader(motion: LeaderMotion, path: Path, title: str = "") -> None:
    """Footprints, CoM path, heading arrows, figure names; heading and speed against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(13, 9.5))
    gs = fig.add_gridspec(3, 1, height_ratios=[3.2, 1, 1], hspace=0.35)
    ax = fig.add_subplot(gs[0])
    steps = [f for f in motion.footholds if f.t_touchdown <= motion.t[-1]]
    for f in steps:
        left = f.foot == 0
        colour = LEFT_COLOUR if left else RIGHT_COLOUR
        xs, ys = _foot_outline(f.position[0], f.position[1], f.yaw, left)
        ax.fill(xs, ys, color=colour, alpha=0.18 if f.index >= 0 else 0.35, lw=0)
        ax.plot(xs, ys, color=colour, lw=0.8)
        label = "S" if f.index < 0 else str(f.index + 1)
        ax.text(f.position[0], f.position[1], label, fontsize=6.5, ha="center", va="center", color="k")
    # Figure names at their first step, offset to the side of the path.
    for f in steps:
        if f.index >= 0 and f.step_in_figure == 1:
            name = f.figure.replace("_", " ") + (" (link)" if f.inserted else "")
            ax.annotate(name, xy=(f.position[0], f.position[1]), xytext=(8, 10),
                        textcoords="offset points", fontsize=7, color="0.25",
                        arrowprops=dict(arrowstyle="-", color="0.6", lw=0.5))
    com = motion.com
    ax.plot(com[:, 0], com[:, 1], color="k", lw=1.2, label="CoM / waist")
    ax.plot(motion.cop[:, 0], motion.cop[:, 1], color="tab:green", lw=0.6, alpha=0.8, label="CoP")
    k = np.arange(0, len(motion.t), max(1, int(round(0.35 / motion.dt))))
    th = motion.waist_pose[k, 2]
    ax.quiver(com[k, 0], com[k, 1], np.cos(th), np.sin(th), angles="xy", scale_units="xy",
              scale=1 / 0.12, width=0.0022, color="0.2", label="heading")
    ax.plot([], [], color=LEFT_COLOUR, lw=4, alpha=0.5, label="left foot")
    ax.plot([], [], color=RIGHT_COLOUR, lw=4, alpha=0.5, label="right foot")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or "Truth leader: footprints (numbered steps), CoM path, heading")

    ax2 = fig.add_subplot(gs[1])
    t = motion.t
    ax2.plot(t, np.degrees(motion.waist_pose[:, 2]), color="k", lw=1.2)
    _shade_double_support(ax2, motion)
    by_index = {f.index: f for f in motion.footholds}
    for f in steps:
        if f.index >= 0 and f.step_in_figure == 1:
            t_start = by_index[f.index - 1].t_weight if f.index > 0 else t[0]
            ax2.axvline(t_start, color="0.45", lw=0.7, ls=":")
            ax2.text(t_start, 1.02, FIGURE_ABBREVIATIONS.get(f.figure, f.figure),
                     transform=ax2.get_xaxis_transform(), fontsize=7, ha="left", va="bottom")
    ax2.set_ylabel("heading [deg]")
    ax2.grid(alpha=0.3)
    ax2.set_xlim(t[0], t[-1])
    ax3 = fig.add_subplot(gs[2], sharex=ax2)
    speed = np.hypot(motion.waist_velocity[:, 0], motion.waist_velocity[:, 1])
    ax3.plot(t, speed, color="tab:purple", lw=1.0, label="waist speed [m/s]")
    ax3.plot(t, np.abs(motion.waist_velocity[:, 2]) / np.pi, color="tab:orange", lw=1.0,
             label="|turn rate| [180 deg/s]")
    _shade_double_support(ax3, motion)
    ax3.set_xlabel("t [s]  (grey: double support)")
    ax3.legend(loc="upper right", fontsize=8)
    ax3.grid(alpha=0.3)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _shade_double_support(ax, motion: LeaderMotion) -> None:
    ds = motion.double_support.astype(int)
    edges = np.flatnonzero(np.diff(np.r_[0, ds, 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        ax.axvspan(motion.t[a], motion.t[min(b, len(motion.t) - 1)], color="0.85", lw=0)


def write_leader_run(config, out_dir: Path, dt_s: float = 0.001) -> dict:
    """Generates the scenario's leader and writes leader.npz, leader.csv, leader.png.

    Args:
        config: `diagrams.scenario.ScenarioConfig` (uses leader, leader_seed, sim.duration_s).
        out_dir: folder to write into (created if missing).
        dt_s: grid period of the generated motion [s].

    Returns:
        The `summarize` dict (also written as leader_summary.json).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    motion = generate_leader_motion(config.leader, config.leader_seed, dt_s=dt_s,
                                    duration_s=config.sim.duration_s)
    arrays = motion.arrays()
    fh = [f for f in motion.footholds]
    arrays.update(
        foothold_index=np.array([f.index for f in fh]),
        foothold_foot=np.array([f.foot for f in fh]),
        foothold_position=np.array([f.position for f in fh]),
        foothold_yaw=np.array([f.yaw for f in fh]),
        foothold_t_touchdown=np.array([f.t_touchdown for f in fh]),
        foothold_t_weight=np.array([f.t_weight for f in fh]),
        foothold_turn=np.array([f.turn for f in fh]),
        foothold_figure=np.array([f.figure for f in fh]),
        foothold_step_in_figure=np.array([f.step_in_figure for f in fh]),
        params=np.array([motion.params.m, motion.params.m_s, motion.params.I, motion.params.z_c,
                         motion.params.g]),
    )
    np.savez_compressed(out_dir / "leader.npz", **arrays)
    rows = trajectory_csv_rows(motion)
    np.savetxt(out_dir / "leader.csv", rows, delimiter=",", header=CSV_HEADER, comments="", fmt="%.6f")
    summary = summarize(motion)
    plot_leader(motion, out_dir / "leader.png",
                title=f"Truth leader, scenario {config.name}, seed {motion.seed}: "
                f"{summary['mean_waist_speed_mps']:.2f} m/s mean, "
                f"{summary['steps_per_minute']:.0f} steps/min")
    (out_dir / "leader_summary.json").write_text(json.dumps(summary, indent=2))
    return summary
