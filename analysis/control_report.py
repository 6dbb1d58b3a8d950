"""The control analysis of docs/CONTROL.md: both controller profiles (paper, robust) side by side.

    .venv/bin/python -m analysis.control_report [--sims] [--seeds] [--figures docs/figures]

Prints Markdown:

- eigenvalues: the closed loop of the unconstrained MPC (its explicit linear gain, found by
  probing the QP's affine cost, `systems.mpc_qp.AffineUpdate`) on one axis of the
  tracking error, resting target, both levels, both profiles;
- the robust bandwidth per period: the robust profile at 10 ms and 28 ms, both levels, its
  bandwidth as configured and capped per period (`systems.mpc_qp.robust_bandwidth`);
- recovery region: the initial (error, velocity) pairs, one axis, resting target, ideal base
  (p += u dt, or the double integrator at the acceleration level), from which each profile is
  below 1 cm for good within 2 s: the largest initial error recovered at each initial velocity;
- `--sims`: the closed loop of sim-velocity / sim-acceleration (seed 0, 20 s) from the
  nominal start, 40 cm and 1 m off: first below 1 cm, below 1 cm for good, max error and share
  >= 1 cm after 2 s (and after 1.5 s / 2.5 s, the issue-14 criteria of 40 cm / 1 m);
- `--seeds`: sim-velocity / sim-acceleration, seeds 0-9 and 11, 20 s, robust profile.

Figures (with `--figures DIR`): control_phase_plane.png (the paper profile's limit cycle
against the robust profile, error and command in the phase plane, with the braking curve) and
control_recovery_region.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from analysis.metrics import first_time_below, time_to_threshold
from diagrams.params import controller_params
from diagrams.scenario import load_scenario
from systems.mpc import FollowerMpc, build_qp
from systems.mpc_qp import AffineUpdate, MpcQp
from systems.omnibase import ACCELERATION_COMMAND

PROFILES = ("paper", "robust")
LEVELS = (("velocity", "sim-velocity"), ("acceleration", "sim-acceleration"))
THRESHOLD_M = 0.01
STARTS = (("nominal (3.6 cm off)", None), ("40 cm off", [0.72, -0.03, 3.0]), ("1 m off", [1.3, -0.03, 3.0]))


def params_of(scenario: str, profile: str, overrides=()):
    return controller_params(load_scenario(scenario, [f"controller.profile={profile}", *overrides]))


def closed_loop_matrix(params, qp=None) -> np.ndarray:
    """One axis (x) of the unconstrained MPC in closed loop with the ideal base, resting target
    at 0: the state (p, u_{k-1}) at the velocity level, (p, v, u_{k-1}) at the acceleration
    level; the command u_k = first block of -hessian^-1 h, h from `AffineUpdate` (of `qp`
    if given, else of the controller's own QP)."""
    g_p, g_v, g_u1 = explicit_gain(params, qp)
    dt = params.dt
    if params.kind.startswith("acceleration"):
        # p+ = p + dt v + dt^2/2 u, v+ = v + dt u, u1+ = u (u = g_p p + g_v v + g_u1 u1).
        k = np.array([g_p, g_v, g_u1])
        A = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
        B = np.array([0.5 * dt * dt, dt, 1.0])
    else:
        k = np.array([g_p, g_u1])
        A = np.array([[1.0, 0.0], [0.0, 0.0]])
        B = np.array([dt, 1.0])
    return A + np.outer(B, k)


def explicit_gain(params, qp=None):
    """(g_p, g_v, g_u1): one axis of the unconstrained MPC's first command,
    u_k = g_p (p - target) + g_v v + g_u1 u_{k-1} (resting target), of `qp` if given, else
    of the controller's own QP."""
    if qp is None:
        qp = FollowerMpc(dataclasses.replace(params, faults=())).qp
    gain = -np.linalg.inv(qp.hessian)[0] @ AffineUpdate.of(qp).H_state
    return gain[0], gain[3], gain[6]


def delay_margin_steps(params, max_steps: int = 100, qp=None) -> int:
    """The largest pose-measurement delay (whole periods) with which the unconstrained loop
    stays stable (spectral radius < 1): u_k = g_p p_{k-d} + g_v v_k + g_u1 u_{k-1}; the
    acceleration level's v is the controller's own integrated reference (not delayed)."""
    g_p, g_v, g_u1 = explicit_gain(params, qp)
    dt = params.dt
    acc = params.kind.startswith("acceleration")
    last = 0
    for d in range(0, max_steps + 1):
        # state: p_k, p_{k-1}, .., p_{k-d}, v_k, u_{k-1}
        n = d + 3
        A = np.zeros((n, n))
        iv, iu = d + 1, d + 2
        k = np.zeros(n)
        k[d] += g_p
        k[iv] += g_v if acc else 0.0
        k[iu] += g_u1
        if acc:
            A[0, 0], A[0, iv] = 1.0, dt
            A[0] += 0.5 * dt * dt * k
            A[iv, iv] = 1.0
            A[iv] += dt * k
        else:
            A[0, 0] = 1.0
            A[0] += dt * k
            A[iv] = k
        for j in range(1, d + 1):
            A[j, j - 1] = 1.0
        A[iu] = k
        if np.abs(np.linalg.eigvals(A)).max() < 1.0 - 1e-9:
            last = d
        else:
            break
    return last


def ideal_loop(params, e0: float, v0: float, duration_s: float = 3.0):
    """The MPC (`FollowerMpc.step`, no Drake context) against an ideal base, one axis off: the
    target rests at the origin, the robot starts at x = e0 with velocity v0 (the previous two
    commands v0 at the velocity level). Returns (t, error x, velocity, command)."""
    mpc = FollowerMpc(dataclasses.replace(params, faults=()))
    qp = mpc.qp
    dt, N = qp.dt, qp.N
    acc = qp.command_kind == ACCELERATION_COMMAND
    target = np.zeros(3 * N)
    p = np.array([e0, 0.0, 0.0])
    v = np.array([v0, 0.0, 0.0])
    u1 = np.zeros(3) if acc else v.copy()
    u2 = u1.copy()
    steps = int(round(duration_s / dt))
    ts, es, vs, us = [], [], [], []
    for k in range(steps):
        ts.append(k * dt)
        es.append(p[0])
        vs.append(v[0])
        u, _, _, _ = mpc.step(target, p, v, u1, u2)
        if acc:
            p = p + v * dt + 0.5 * u * dt * dt
            v = v + u * dt
        else:
            p = p + u * dt
            v = u.copy()
        u2, u1 = u1, u
        us.append(u[0])
    return np.array(ts), np.array(es), np.array(vs), np.array(us)


def settle_time(t, e):
    return time_to_threshold(t, np.abs(e), THRESHOLD_M, 0.0)


def recovery_region(params, errors, velocities, within_s=2.0):
    """Boolean grid (velocities x errors): below 1 cm for good within `within_s`."""
    ok = np.zeros((len(velocities), len(errors)), bool)
    for i, v0 in enumerate(velocities):
        for j, e0 in enumerate(errors):
            t, e, _, _ = ideal_loop(params, e0, v0, within_s + 1.0)
            s = settle_time(t, e)
            ok[i, j] = s is not None and s <= within_s
    return ok


def eigen_table():
    lines = ["| level | profile | bandwidth [rad/s] | closed-loop eigenvalues (unconstrained, one axis) | max modulus "
             "| delay margin (pose measurement) [ms] |",
             "| --- | --- | ---: | --- | ---: | ---: |"]
    for kind, scenario in LEVELS:
        for profile in PROFILES:
            params = params_of(scenario, profile)
            eig = np.linalg.eigvals(closed_loop_matrix(params))
            eig = eig[np.argsort(-np.abs(eig))]
            text = ", ".join(f"{z.real:.4f}{z.imag:+.4f}j" if abs(z.imag) > 1e-9 else f"{z.real:.4f}" for z in eig)
            stable = np.abs(eig).max() < 1.0 - 1e-9
            margin = f"{1000 * delay_margin_steps(params) * params.dt:.0f}" if stable else "unstable (not < 1)"
            omega = f"{build_qp(params).bandwidth_rad_s:g}" if profile == "robust" else "-"
            lines.append(f"| {kind} | {profile} | {omega} | {text} | {np.abs(eig).max():.4f} | {margin} |")
    return "\n".join(lines)


# The shipped designs per level and period: (level, period label, scenario).
PERIODS = (("velocity", "10 ms", "sim-velocity"), ("velocity", "28 ms", "experiment-velocity"),
           ("acceleration", "10 ms", "sim-acceleration"), ("acceleration", "28 ms", "experiment-acceleration"))


def uncapped_qp(params) -> MpcQp:
    """The controller's QP with the robust bandwidth as configured, not capped per period
    (`systems.mpc_qp.robust_bandwidth`): the design before the cap."""
    qp = build_qp(params)
    return MpcQp(qp.command_kind, qp.N, qp.dt, qp.bounds, weight_scale=params.weight_scale,
                 accel_cost=params.accel_cost, weight_decay=params.weight_decay, profile=params.profile,
                 bandwidth_rad_s=params.bandwidth_rad_s, braking_fraction=params.braking_fraction,
                 extra_cost=params.force_cost, per_period_bandwidth=False)


def _eig_text(eig):
    return ", ".join(f"{z.real:.4f}{z.imag:+.4f}j" if abs(z.imag) > 1e-9 else f"{z.real:.4f}" for z in eig)


def period_table():
    """The robust profile at both periods and levels, its bandwidth as configured (before the
    per-period cap) and as the MPC uses it: the unconstrained loop's eigenvalues from the
    explicit gain, and the spectral radius with 1 and 2 periods of delay on the whole
    tracking-error state (`late_state_radius`, the cap's criterion)."""
    lines = ["| level | period | bandwidth | omega [rad/s] | omega dt | closed-loop eigenvalues (explicit gain, one axis) "
             "| max modulus | spectral radius, whole state 1 / 2 periods late | delay margin (pose) [ms] |",
             "| --- | --- | --- | ---: | ---: | --- | ---: | ---: | ---: |"]
    for kind, period, scenario in PERIODS:
        params = params_of(scenario, "robust")
        for label, qp in (("as configured (before)", uncapped_qp(params)), ("per period (after)", build_qp(params))):
            eig = np.linalg.eigvals(closed_loop_matrix(params, qp))
            eig = eig[np.argsort(-np.abs(eig))]
            w = qp.bandwidth_rad_s
            late = " / ".join(f"{late_state_radius(params, qp, d):.3f}" for d in (1, 2))
            stable = np.abs(eig).max() < 1.0 - 1e-9
            margin = f"{1000 * delay_margin_steps(params, qp=qp) * qp.dt:.0f}" if stable else "unstable"
            lines.append(f"| {kind} | {period} ({scenario}) | {label} | {w:.2f} | {w * qp.dt:.3f} | {_eig_text(eig)} "
                         f"| {np.abs(eig).max():.4f} | {late} | {margin} |")
    return "\n".join(lines)


def late_state_radius(params, qp, delay_periods: int) -> float:
    """Spectral radius of the unconstrained loop of `closed_loop_matrix` when the explicit
    gain acts on the state (p, and v at the acceleration level) of `delay_periods` periods
    before (u_{k-1} is the controller's own, not delayed): the per-period cap's criterion
    (`systems.mpc_qp.max_bandwidth_period_product`) on the MPC as built, its other cost terms
    (accel_cost) included."""
    g_p, g_v, g_u1 = explicit_gain(params, qp)
    dt, d = params.dt, int(delay_periods)
    acc = params.kind.startswith("acceleration")
    n_x = 2 if acc else 1
    n = n_x * (d + 1) + 1  # x_k, .., x_{k-d}, u_{k-1}
    k = np.zeros(n)
    k[n_x * d] = g_p
    if acc:
        k[n_x * d + 1] = g_v
    k[-1] = g_u1
    M = np.zeros((n, n))
    if acc:
        M[0, 0], M[0, 1], M[1, 1] = 1.0, dt, 1.0
        M[0] += 0.5 * dt * dt * k
        M[1] += dt * k
    else:
        M[0, 0] = 1.0
        M[0] += dt * k
    for j in range(1, d + 1):
        M[n_x * j:n_x * (j + 1), n_x * (j - 1):n_x * j] = np.eye(n_x)
    M[-1] = k
    return float(np.abs(np.linalg.eigvals(M)).max())


REGION_ERRORS = np.array([0.05, 0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0, 1.2, 1.5])
REGION_VELOCITIES = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])  # > 0: away from the target


def region_table(regions):
    head = "| level | profile | " + " | ".join(f"v0 {v:+.1f} m/s" for v in REGION_VELOCITIES) + " |"
    lines = [head, "| --- | --- |" + " ---: |" * len(REGION_VELOCITIES)]
    for (kind, profile), ok in regions.items():
        cells = []
        for i in range(len(REGION_VELOCITIES)):
            bad = np.nonzero(~ok[i])[0]
            largest = REGION_ERRORS[ok[i]].max() if ok[i].any() else 0.0
            gap = bad.size and ok[i][bad[0]:].any()
            cells.append(f"{largest:.2f}" + ("*" if gap else "") if ok[i].any() else "none")
        lines.append(f"| {kind} | {profile} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sim_row(scenario, profile, pose, seed=0):
    from analysis.runs import simulate

    overrides = [f"controller.profile={profile}", f"sim.seed={seed}", "sim.duration_s=20"]
    if pose is not None:
        overrides.append(f"robot.initial_pose=[{pose[0]}, {pose[1]}, {pose[2]}]")
    config = load_scenario(scenario, overrides)
    log, metrics, _ = simulate(scenario=config)
    from analysis.metrics import tracking_errors

    t, e, _ = tracking_errors(log, config.sim.control_start_s)
    t0 = config.sim.control_start_s
    out = dict(first=first_time_below(t, e, THRESHOLD_M, t0), good=time_to_threshold(t, e, THRESHOLD_M, t0),
               mean_cm=100 * float(e.mean()), violations=metrics["bound_violations"],
               failures=metrics["mpc_failures"])
    for after in (1.5, 2.0, 2.5):
        late = t >= t0 + after - 1e-9
        out[f"max_{after}"] = 1000 * float(e[late].max())
        out[f"share_{after}"] = 100 * float(np.mean(e[late] >= THRESHOLD_M))
    return out


def _s(x):
    return "never" if x is None else f"{x:.2f}"


def sims_table():
    lines = ["| level | profile | start | first < 1 cm [s] | < 1 cm for good [s] | max err after 2 s [mm] "
             "| share >= 1 cm after 1.5 / 2 / 2.5 s [%] | mean err [cm] | bound violations | mpc failures |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for kind, scenario in LEVELS:
        for profile in PROFILES:
            for label, pose in STARTS:
                r = sim_row(scenario, profile, pose)
                lines.append(f"| {kind} | {profile} | {label} | {_s(r['first'])} | {_s(r['good'])} | {r['max_2.0']:.1f} "
                             f"| {r['share_1.5']:.1f} / {r['share_2.0']:.1f} / {r['share_2.5']:.1f} | {r['mean_cm']:.2f} "
                             f"| {r['violations']} | {r['failures']} |")
                print(lines[-1], file=sys.stderr, flush=True)
    return "\n".join(lines)


SEEDS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 11)


def seeds_table(profile="robust"):
    lines = ["| level | profile | seeds | worst share >= 1 cm after 2 s [%] | worst max err after 2 s [mm] "
             "| worst mean err [cm] | bound violations | mpc failures |", "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for kind, scenario in LEVELS:
        rows = [sim_row(scenario, profile, None, seed) for seed in SEEDS]
        lines.append(f"| {kind} | {profile} | {', '.join(map(str, SEEDS))} | {max(r['share_2.0'] for r in rows):.1f} "
                     f"| {max(r['max_2.0'] for r in rows):.2f} | {max(r['mean_cm'] for r in rows):.3f} "
                     f"| {sum(r['violations'] for r in rows)} | {sum(r['failures'] for r in rows)} |")
        print(lines[-1], file=sys.stderr, flush=True)
    return "\n".join(lines)


def phase_plane_figure(path: Path, e0=0.4):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 6.2))
    for ax, (kind, scenario) in zip(axes, LEVELS):
        robust = params_of(scenario, "robust")
        a_b = robust.braking_fraction * robust.bounds.a_max[0]
        for profile, color in (("paper", "tab:red"), ("robust", "tab:blue")):
            t, e, v, u = ideal_loop(params_of(scenario, profile), e0, 0.0, 4.0)
            ax.plot(100 * e, v, color=color, linewidth=1.2,
                    label=f"{profile} profile: error and velocity, {e0*100:.0f} cm start at rest, 4 s")
            # the direction of travel: an arrowhead every 0.4 s along the path
            every = max(1, int(round(0.4 / (t[1] - t[0]))))
            for k in range(every // 2, len(t) - 1, every):
                if abs(e[k + 1] - e[k]) < 1e-5 and abs(v[k + 1] - v[k]) < 1e-4:
                    continue  # at rest: no direction to show
                ax.annotate("", xy=(100 * e[k + 1], v[k + 1]), xytext=(100 * e[k], v[k]),
                            arrowprops=dict(arrowstyle="-|>", color=color, lw=0, mutation_scale=11))
            ax.plot(100 * e[-1], v[-1], "s", color=color, markersize=6, label=f"{profile} profile at 4 s")
        ax.plot(100 * e0, 0.0, "o", color="black", markersize=6, label=f"start (both): {e0*100:.0f} cm, at rest")
        s = np.linspace(0, e0, 200)
        ax.plot(100 * s, -np.sqrt(2 * a_b * s), "k--", linewidth=0.9,
                label=f"braking curve v = -sqrt(2 a_b e), a_b = {a_b:.1f} m/s^2 (robust's limit)")
        ax.plot(100 * s, -np.sqrt(2 * robust.bounds.a_max[0] * s), ":", color="0.4", linewidth=0.9,
                label="v = -sqrt(2 a_max e): faster than this, even full braking passes the target")
        ax.axvspan(-1, 1, color="0.9", label="|error| < 1 cm")
        ax.axhline(-robust.bounds.v_max[0], color="0.6", linewidth=0.8, label="-v_max")
        ax.set_xlabel("error x_robot - x_target [cm]")
        ax.set_ylabel("robot velocity (velocity level: the command) [m/s]")
        ax.set_title(f"{kind} level, resting target, ideal base")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=1)
        ax.grid(alpha=0.3)
    fig.suptitle("Why the paper profile limit-cycles: it reaches the target too fast to stop (red orbits); "
                 "the robust one brakes along the curve (blue)\narrowheads every 0.4 s: the direction of travel",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def region_figure(path: Path, regions):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(regions), figsize=(4 * len(regions), 4), sharey=True)
    for ax, ((kind, profile), ok) in zip(axes, regions.items()):
        ax.imshow(ok, origin="lower", aspect="auto", cmap="RdYlGn", vmin=0, vmax=1,
                  extent=[-0.5, len(REGION_ERRORS) - 0.5, -0.5, len(REGION_VELOCITIES) - 0.5])
        ax.set_xticks(range(len(REGION_ERRORS)))
        ax.set_xticklabels([f"{x:g}" for x in REGION_ERRORS], rotation=90)
        ax.set_yticks(range(len(REGION_VELOCITIES)))
        ax.set_yticklabels([f"{v:+.1f}" for v in REGION_VELOCITIES])
        ax.set_xlabel("initial error [m]")
        ax.set_title(f"{kind}, {profile}")
    axes[0].set_ylabel("initial velocity, + away from the target [m/s]")
    fig.suptitle("green: below 1 cm for good within 2 s; red: not (one axis, resting target, ideal base)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.control_report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sims", action="store_true", help="closed-loop sim-* runs from three starts")
    p.add_argument("--seeds", action="store_true", help="robust profile, seeds 0-9 and 11")
    p.add_argument("--figures", type=Path, default=None, help="folder for the PNG figures")
    p.add_argument("--no-region", action="store_true", help="skip the recovery-region grid")
    args = p.parse_args(argv)
    print("### Closed-loop eigenvalues of the unconstrained MPC\n")
    print(eigen_table())
    print("\n### The robust bandwidth per period\n")
    print(period_table())
    regions = {}
    if not args.no_region:
        for kind, scenario in LEVELS:
            for profile in PROFILES:
                regions[(kind, profile)] = recovery_region(params_of(scenario, profile), REGION_ERRORS, REGION_VELOCITIES)
        print("\n### Recovery region: largest initial error [m] recovered (< 1 cm for good) within 2 s\n")
        print("(* : some smaller errors at that velocity are not recovered)\n")
        print(region_table(regions))
    if args.sims:
        print("\n### Closed loop, seed 0, 20 s\n")
        print(sims_table())
    if args.seeds:
        print("\n### Closed loop, seeds\n")
        print(seeds_table())
    if args.figures:
        args.figures.mkdir(parents=True, exist_ok=True)
        phase_plane_figure(args.figures / "control_phase_plane.png")
        if regions:
            region_figure(args.figures / "control_recovery_region.png", regions)
    return 0


if __name__ == "__main__":
    sys.exit(main())
