"""Figures of a closed-loop run, in the style of the paper's Figs. 3-6 (and 7-10).

    write_run_figures(log, config, out_dir)

writes errors.png (position-error norm with the support-phase timeline, orientation error),
poses.png (leader tracked frame and robot x, y, theta), commands.png (commands with their
bound lines, and their derivative or integral) and path.png (top view).
"""

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis.metrics import command_derivatives, target_beyond_bounds_share, tracking_errors  # noqa: E402
from systems.lipm import unwrap_near  # noqa: E402
from systems.omnibase import ACCELERATION_COMMAND, command_kind_of_controller  # noqa: E402

_AXES = ("x [m/s]", "y [m/s]", "θ [deg/s]")


def _control_start(ax, t0, label=None):
    ax.axvline(t0, color="tab:green", linestyle=":", linewidth=1.2, label=label)


def _phase_strip(ax, t, phase):
    """Single/double support as a coloured strip (left stance, right stance, double)."""
    ds = phase[:, 0] > 0.5
    right = phase[:, 1] > 0.5
    level = np.where(ds, 0.5, np.where(right, 0.0, 1.0))
    ax.fill_between(t, 0, 1, where=ds, color="0.75", step="mid", label="double support")
    ax.step(t, level, where="mid", color="k", linewidth=0.8)
    ax.set_yticks([0, 0.5, 1])
    ax.set_yticklabels(["R", "DS", "L"])
    ax.set_ylim(-0.15, 1.15)
    ax.set_ylabel("support")


def plot_errors(log, config, path):
    t0 = config.sim.control_start_s
    t, pos_err, ang_err = tracking_errors(log, 0.0)
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1, 2]})
    axes[0].plot(t, pos_err * 100, color="tab:blue")
    axes[0].axhline(1.0, color="0.5", linestyle="--", linewidth=0.8, label="1 cm")
    axes[0].set_ylabel("‖e_pos‖ [cm]")
    axes[0].set_yscale("log")
    axes[0].legend(loc="upper right")
    _phase_strip(axes[1], log["t"], log["leader_phase"])
    axes[2].plot(t, np.degrees(ang_err), color="tab:red")
    axes[2].set_ylabel("|e_θ| [deg]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        _control_start(ax, t0)
    fig.suptitle(f"{config.name}: tracking errors ({config.controller.kind})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_poses(log, config, path):
    t = log["t"]
    target = log["leader_tracked_frame"]
    robot = log["robot_pose"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    labels = ("x [m]", "y [m]", "θ [deg]")
    for i, ax in enumerate(axes):
        a, b = target[:, i], robot[:, i]
        if i == 2:
            a, b = np.degrees(a), np.degrees(b)
        ax.plot(t, a, color="tab:blue", label="leader tracked frame p_h")
        ax.plot(t, b, color="tab:orange", linestyle="--", label="robot p_r")
        ax.set_ylabel(labels[i])
        _control_start(ax, config.sim.control_start_s)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{config.name}: leader and robot poses")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_commands(log, config, path):
    c = config.controller
    t = log["t"]
    u = log["command"]
    scale = np.array([1.0, 1.0, 180.0 / math.pi])
    acceleration_level = command_kind_of_controller(c.kind) == ACCELERATION_COMMAND
    if acceleration_level:
        first, second = c.a_max, c.v_max
        series = u
        other = np.cumsum(u, axis=0) * c.dt
        titles = ("acceleration commands", "velocities (integrated commands)")
        units = ("x [m/s²]", "y [m/s²]", "θ [deg/s²]"), _AXES
    else:
        first, second = c.v_max, c.a_max
        series = u
        other = np.vstack([np.zeros((1, 3)), command_derivatives(u, c.dt)[0]])
        titles = ("velocity commands", "accelerations (numerical differentiation)")
        units = _AXES, ("x [m/s²]", "y [m/s²]", "θ [deg/s²]")
    fig = plt.figure(figsize=(11, 8.5))
    grid = fig.add_gridspec(4, 2, height_ratios=[1, 1, 1, 1.2])
    axes = np.empty((3, 2), dtype=object)
    for i in range(3):
        for col in range(2):
            axes[i, col] = fig.add_subplot(grid[i, col], sharex=axes[0, 0] if (i or col) else None)
    for i in range(3):
        for col, (values, bound) in enumerate(((series, first), (other, second))):
            ax = axes[i, col]
            ax.plot(t, values[:, i] * scale[i], linewidth=0.9)
            for sign in (-1, 1):
                ax.axhline(sign * bound[i], color="k", linestyle=":", linewidth=1.0)
            _control_start(ax, config.sim.control_start_s)
            ax.set_ylabel(units[col][i])
            if i == 0:
                ax.set_title(titles[col])
    _plot_reach(fig.add_subplot(grid[3, :], sharex=axes[0, 0]), log, config)
    fig.suptitle(f"{config.name}: commands (blue) and their bounds (dotted)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_reach(ax, log, config):
    """The target's own motion against the robot's bounds: per kind, the largest ratio over
    the axes of |derivative| / bound (above 1: no follower within the bounds keeps up)."""
    c = config.controller
    t = log["t"]
    velocity = log["leader_tracked_frame_velocity"] if "leader_tracked_frame_velocity" in log else \
        np.gradient(log["leader_tracked_frame"], t, axis=0)
    accel = np.gradient(velocity, t, axis=0)
    v_max, a_max = np.asarray(c.v_max, float), np.asarray(c.a_max, float)
    share = target_beyond_bounds_share(log, config)
    ratios = (("velocity", np.max(np.abs(velocity[:, :2]) / v_max[:2], axis=1), "tab:blue"),
              ("acceleration", np.max(np.abs(accel[:, :2]) / a_max[:2], axis=1), "tab:orange"),
              ("yaw rate", np.abs(velocity[:, 2]) / math.radians(v_max[2]), "tab:green"))
    for (label, ratio, color), key in zip(ratios, ("velocity", "acceleration", "yaw_rate")):
        ax.plot(t, ratio, color=color, linewidth=0.8,
                label=f"target {label} / bound ({100 * share[key]:.1f}% of samples above 1)")
    ax.axhline(1.0, color="k", linestyle=":", linewidth=1.0, label="the robot's bound")
    _control_start(ax, config.sim.control_start_s, label="control start (every panel)")
    ax.set_ylabel("target / bound")
    ax.set_xlabel("t [s]")
    ax.set_title("reach: the truth target's own motion against the robot's bounds (largest axis)")
    ax.legend(fontsize=7, loc="upper right", ncol=2)


def plot_path(log, config, path):
    fig, ax = plt.subplots(figsize=(7, 7))
    w = log["leader_waist_pose"]
    h = log["leader_tracked_frame"]
    r = log["robot_pose"]
    ax.plot(w[:, 0], w[:, 1], color="0.5", linewidth=0.8, label="leader waist")
    ax.plot(h[:, 0], h[:, 1], color="tab:blue", label="tracked frame p_h")
    ax.plot(r[:, 0], r[:, 1], color="tab:orange", linestyle="--", label="robot")
    for foot, color in (("leader_left_foot", "tab:green"), ("leader_right_foot", "tab:red")):
        f = log[foot]
        ax.plot(f[:, 0], f[:, 1], color=color, linewidth=0.5, alpha=0.6)
    step = max(1, len(r) // 40)
    for arr, color in ((h, "tab:blue"), (r, "tab:orange")):
        heading = unwrap_near(arr[::step, 2], 0.0)
        ax.quiver(arr[::step, 0], arr[::step, 1], np.cos(heading), np.sin(heading), color=color,
                  scale=30, width=0.003)
    ax.plot(*r[0, :2], "o", color="tab:orange")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best")
    ax.set_title(f"{config.name}: top view")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_run_figures(log, config, out_dir):
    """Writes errors.png, poses.png, commands.png and path.png into out_dir."""
    out_dir = Path(out_dir)
    plot_errors(log, config, out_dir / "errors.png")
    plot_poses(log, config, out_dir / "poses.png")
    plot_commands(log, config, out_dir / "commands.png")
    plot_path(log, config, out_dir / "path.png")
