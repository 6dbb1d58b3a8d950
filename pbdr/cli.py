"""pbdr: simulate, study and tune the partner-dance-robot follower.

Verbs:
  simulate   run the follow diagram of a scenario; writes log.npz, metrics.json, scenario.yaml, figures
  predict    Table II of the paper (prediction RMSE) for a scenario's leader or a recorded CSV
  leader     the truth leader's motion alone: npz, trajectory CSV, footprint picture
  perceive   the LRF perception, open loop, on the laser scans of a ROS 1 / ROS 2 bag
  import     motion capture (BVH, C3D) to a trajectory CSV
  diagram    export the follow diagram as DOT, SVG and PNG
  sweep      Monte Carlo robustness over seeds and settings (local processes or Dask)
  view       replay a run in Meshcat (live, or a standalone HTML page)
  hil        world and follower in two processes over LCM, in real time
  follower   the follower alone over LCM (for a real base)
  scenarios  the shipped scenarios, one line each
  show       a scenario's resolved settings as YAML, with units and the paper's tables
  bench      speed of the MPC step against the alternatives, and of the closed loop

Bad input (scenario, CSV, bag, command line) gets one line on stderr and exit code 2.
"""

import argparse
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2


class _OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2, with a did-you-mean for
    a mistyped verb or choice."""

    def error(self, message):
        import difflib
        import re

        m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if m:
            choices = re.findall(r"'([^']*)'", m.group(2))
            close = difflib.get_close_matches(m.group(1), choices, n=1, cutoff=0.6)
            if close:
                message += f"; did you mean {close[0]!r}?"
        sys.stderr.write(f"{self.prog}: {message} (see --help)\n")
        sys.exit(EXIT_BAD_INPUT)


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("pbdr")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        return "(not installed)"


def _positive(text, what: str) -> float:
    """A finite positive number, or an argparse error naming `what` it should be."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r} (expected {what})") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def _positive_seconds(text):
    """argparse type: a finite positive number of seconds."""
    return _positive(text, "a positive number of seconds")


def _import_rate(text):
    """argparse type of `pbdr import --rate`: a positive rate [Hz], or `native` (None)."""
    if text.strip().lower() == "native":
        return None
    return _positive(text, "a positive rate in Hz or native")


def _import_origin(text):
    """argparse type of `pbdr import --origin`: `pelvis`, `none` or `X,Y` [m]."""
    if text.strip().lower() in ("pelvis", "none"):
        return text.strip().lower()
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected pelvis, none or X,Y in metres, got {text!r}") from None
    return (x, y)


def _import_floor(text):
    """argparse type of `pbdr import --floor`: `auto`, `lowest`, `none` or a height [m]."""
    if text.strip().lower() in ("auto", "lowest", "none"):
        return text.strip().lower()
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto, lowest, none or a height in metres, got {text!r}") from None


def _add_scenario_args(parser, required=True):
    parser.add_argument("--scenario", required=required, help="shipped scenario name or YAML file")
    parser.add_argument("--seed", type=int, default=None, help="random seed (sets sim.seed)")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override a scenario value, parsed as YAML (repeatable)",
    )


def _add_out_args(parser, default_name):
    parser.add_argument("--out", type=Path, default=None, help=f"run folder (default logs/{default_name}-...)")
    parser.add_argument("--force", action="store_true", help="replace an existing run folder")


def _parser():
    from analysis.prediction import PREDICT_DURATION_S

    parser = _OneLineParser(prog="pbdr", description=__doc__.split("\n\n")[0],
                            epilog="Bad input (scenario, CSV, bag, command line) gets one line on stderr and exit "
                                   "code 2. `pbdr VERB --help` for a verb's options; `pbdr bench --help` "
                                   "for the benchmark's.",
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"pbdr {_version()}")
    verbs = parser.add_subparsers(dest="verb", required=True, parser_class=_OneLineParser)

    p = verbs.add_parser("simulate", help="simulate the follow diagram")
    _add_scenario_args(p, required=False)
    p.add_argument("--trajectory", type=Path, default=None,
                   help="the recorded world: replay this trajectory CSV as the leader (sets leader.kind "
                        "recorded; the scenario, default sim-velocity, supplies sensor, controller and robot)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (sets sim.duration_s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    _add_out_args(p, "simulate")

    p = verbs.add_parser("predict", help="prediction RMSE (Table II) with a constant-velocity baseline")
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument("--scenario", help="shipped scenario name or YAML file (its leader)")
    group.add_argument("--trajectory", type=Path, help="recorded motion in the trajectory CSV format")
    p.add_argument("--seed", type=int, default=None, help="random seed (sets sim.seed)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario value, parsed as YAML (repeatable)")
    p.add_argument("--horizons", type=_positive_seconds, nargs="+", default=[0.1, 0.2, 0.3],
                   help="prediction horizons T [s]")
    p.add_argument("--no-noise", action="store_true", help="feed the estimator noise-free measurements")
    p.add_argument("--contact-rule", choices=("feet", "ankle"), default="feet",
                   help="(--trajectory) the truth phases' contact rule: feet (ankle, toe or heel on the floor, "
                        "default) or ankle (the ankle alone); prediction.json gives the share with no foot planted")
    p.add_argument("--duration", type=float, default=None,
                   help=f"seconds of leader motion (scenario only; sets sim.duration_s, default {PREDICT_DURATION_S:g})")
    _add_out_args(p, "predict")

    p = verbs.add_parser("leader", help="the truth leader's motion alone")
    _add_scenario_args(p)
    p.add_argument("--duration", type=float, default=None, help="seconds of motion (sets sim.duration_s)")
    _add_out_args(p, "leader")

    p = verbs.add_parser("perceive",
                         help="the LRF perception, open loop, on recorded laser scans (ROS 1/2 bags)")
    p.add_argument("--bag", required=True, type=Path,
                   help="a ROS 1 bag (.bag) or a ROS 2 bag (its folder, or its .db3 / .mcap file)")
    p.add_argument("--topic", dest="topics", action="append", required=True, metavar="TOPIC",
                   help="a sensor_msgs/LaserScan topic, one a leg scanner (repeatable; the first is the "
                        "reference: one track row a scan of it, in its frame)")
    p.add_argument("--scenario", default=None,
                   help="take this scenario's sensor.lrf leg mounts for the topics, in order (default: "
                        "every scanner at the identity)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a value of --scenario, parsed as YAML (repeatable)")
    p.add_argument("--scan-odometry", action="store_true",
                   help="the robot moved and the bag has no odometry: register the first topic's scans "
                        "to each other for its motion")
    p.add_argument("--no-figures", action="store_true", help="skip perceive.png")
    _add_out_args(p, "perceive")

    p = verbs.add_parser("import", help="motion capture (BVH, C3D) to a trajectory CSV")
    p.add_argument("file", type=Path, metavar="FILE", help="a BVH or C3D file (told apart by its content)")
    p.add_argument("--out", type=Path, required=True, metavar="CSV", help="the trajectory CSV to write")
    p.add_argument("--rate", type=_import_rate, default=100.0, metavar="HZ|native",
                   help="output rate by linear interpolation [Hz] (default 100), or native: the source's frames")
    p.add_argument("--max-gap", type=float, default=0.1, metavar="S",
                   help="C3D: the longest marker gap filled by a spline [s] (default 0.1); longer ones are refused")
    p.add_argument("--scale", type=float, default=1.0, metavar="S",
                   help="multiplies every position (BVH: file units to metres; default 1)")
    p.add_argument("--pelvis-offset", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="BVH: where the root joint sits from the pelvis, in the root's frame and BVH units "
                        "(pelvis = scale (root - R_root c); SOURCES.md's c of the salsa files)")
    p.add_argument("--joints", default=None, metavar="ROLE=JOINT,...",
                   help="BVH: joint names, e.g. pelvis=Hips,lfoot=LeftFoot,rfoot=RightFoot,ltoe=...,rtoe=... "
                        "(default: the Poser-style or CMU/cgspeed names)")
    p.add_argument("--floor", type=_import_floor, default="auto", metavar="auto|lowest|none|Z",
                   help="lowest: z = 0 at the 1st percentile of the lowest toe/heel (else ankle); none; or the "
                        "floor's height [m]; auto (default): lowest for a BVH, none for a C3D")
    p.add_argument("--origin", type=_import_origin, default="pelvis", metavar="pelvis|none|X,Y",
                   help="pelvis (default): x, y shifted so that the pelvis starts at (0, 0); none; or X,Y [m] subtracted")
    p.add_argument("--up", choices=("auto", "x", "y", "z"), default=None,
                   help="C3D: the file's up axis (default auto: the axis along which the pelvis is above the ankles)")
    p.add_argument("--subject", default=None, help="C3D: the Subject: prefix of the markers, for a file of several")
    p.add_argument("--force", action="store_true", help="replace an existing CSV")

    p = verbs.add_parser("diagram", help="export the follow diagram (DOT, SVG, PNG)")
    p.add_argument("--scenario", required=True, help="shipped scenario name or YAML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario value, parsed as YAML (repeatable)")
    _add_out_args(p, "diagram")

    p = verbs.add_parser("scenarios", help="the shipped scenarios, one line each")

    p = verbs.add_parser("show", help="a scenario's resolved settings as YAML, with units and the paper's tables")
    p.add_argument("scenario", metavar="NAME|FILE", help="shipped scenario name or YAML file")
    p.add_argument("--seed", type=int, default=None, help="random seed (sets sim.seed)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario value, parsed as YAML (repeatable)")
    p = verbs.add_parser("view", help="replay a run in Meshcat (live, or a standalone HTML page)")
    p.add_argument("run_dir", type=Path, help="a run folder of pbdr simulate (or of pbdr perceive)")
    p.add_argument("--html", type=Path, default=None, metavar="FILE", help="write a standalone page instead of serving")
    p.add_argument("--port", type=int, default=None, help="Meshcat port (default: first free from 7000)")
    p.add_argument("--follower", type=Path, default=None, metavar="CSV",
                   help="show a recorded human follower (trajectory CSV of the same take) beside the robot")

    verbs.add_parser("bench", help="benchmark tables (see pbdr bench --help)", add_help=False)

    p = verbs.add_parser("hil", help="world and follower in two processes over LCM, in real time")
    _add_scenario_args(p)
    p.add_argument("--duration", type=float, default=None, help="seconds (sets sim.duration_s)")
    p.add_argument("--kill-follower-at", type=_positive_seconds, default=None, metavar="S",
                   help="kill the follower process at this simulated time (the base must brake to rest)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    _add_out_args(p, "hil")

    p = verbs.add_parser("follower", help="the follower alone over LCM, in real time (for a real base)")
    _add_scenario_args(p)
    p.add_argument("--lcm", default=None, metavar="URL", help="LCM URL (default: the scenario's hil.lcm_url)")
    p.add_argument("--duration", type=_positive_seconds, default=None,
                   help="seconds to run (default: until interrupted)")
    start = p.add_mutually_exclusive_group()
    start.add_argument("--start-at", type=float, default=None, metavar="WALL",
                       help="wall time (seconds since the epoch) at which the follower's clock starts")
    start.add_argument("--start-on-stdin", action="store_true",
                       help="once ready, say so on stdout and read the start time from stdin (pbdr hil's handshake)")
    p.add_argument("--log", type=Path, default=None, metavar="FILE", help="write the follower's log (npz) here")

    p = verbs.add_parser("sweep", help="Monte Carlo sweep over seeds and settings")
    p.add_argument("--sweep", required=True, type=Path, help="sweep YAML file (see diagrams/sweeps/)")
    p.add_argument("--local-cluster", action="store_true",
                   help="run on a Dask LocalCluster of --workers processes (default: a process pool)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: cores)")
    p.add_argument("--scheduler", default=None, help="Dask distributed scheduler address (tcp://host:port)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_out_args(p, "sweep")
    return parser


def _config(args):
    from diagrams.scenario import Override, ScenarioError, load_scenario

    overrides = []
    trajectory = getattr(args, "trajectory", None)
    if args.verb == "simulate":
        if trajectory is not None:
            overrides += [Override("leader.kind=recorded", f"--trajectory {trajectory}"),
                          Override(f"leader.trajectory={_yaml_string(trajectory.resolve())}", f"--trajectory {trajectory}")]
        elif args.scenario is None:
            raise ScenarioError("give --scenario NAME|FILE or --trajectory CSV")
    overrides += [Override(text) for text in args.overrides]
    if getattr(args, "seed", None) is not None:
        overrides.append(Override(f"sim.seed={args.seed}", f"--seed {args.seed}"))
    duration = getattr(args, "duration", None)
    if duration is None and args.verb == "predict":
        from analysis.prediction import PREDICT_DURATION_S

        duration = PREDICT_DURATION_S
    if duration is not None:
        overrides.append(Override(f"sim.duration_s={duration}", f"--duration {duration:g}"))
    return load_scenario(args.scenario or "sim-velocity", overrides)


def _yaml_string(path) -> str:
    """A path as a YAML string scalar (quoted: a path may look like a number or hold ': ')."""
    return "'" + str(path).replace("'", "''") + "'"


def _latency_parts_line(metrics: dict) -> str:
    """Whose the latency of a `pbdr hil` run is: how late the world sent its samples and how
    long the follower took to answer (p50 / p99; the parts measured in the run)."""
    parts = []
    for key, text in (("measurement_publish_lag_ms", "the world sent its samples {} ms late"),
                      ("follower_compute_ms", "the follower answered in {} ms")):
        p50, p99 = metrics.get(f"{key}_p50"), metrics.get(f"{key}_p99")
        if p50 is not None and p99 is not None:
            parts.append(text.format(f"{p50:.2f} / {p99:.2f}"))
    return "of it: " + "; ".join(parts) + " (p50 / p99)" if parts else ""


def _follower_line(summary: dict, log_file) -> str:
    """The line `pbdr follower` ends with (`analysis.hil_run.follower_summary`)."""
    line = f"pbdr follower: {'interrupted; ' if summary['interrupted'] else ''}answered {summary['samples_answered']} samples"
    if summary["last_sample_s"] is not None:
        line += f" (the last at {summary['last_sample_s']:.2f} s)"
    if summary["answer_ms_p50"] is not None:
        line += f", its answer p50 {summary['answer_ms_p50']:.2f} / p99 {summary['answer_ms_p99']:.2f} ms"
    if log_file is not None:
        line += f"; log written to {log_file}"
    return line


def _reach_line(share: dict) -> str:
    """The summary line on how much of the target's motion the robot's bounds cannot follow."""
    text = ", ".join(f"{kind} {100 * value:.1f}%" for kind, value in share.items())
    if max(share.values()) > 0.0:
        return f"target beyond the robot's bounds: {text} of samples (no follower within them can keep up there)"
    return f"target within the robot's bounds ({text} beyond)"


def _default_out(verb, config_name):
    import time

    return Path("logs") / f"{verb}-{config_name}-{time.strftime('%Y%m%d-%H%M%S')}"


def _run(args) -> int:
    from analysis.run_folder import RunFolderError, atomic_run_folder, check_out_dir, record_run

    if args.verb == "predict" and args.trajectory is not None:
        from diagrams.trajectory_csv import read_trajectory_csv

        trajectory = read_trajectory_csv(args.trajectory)
        from analysis.prediction import run_predict

        config = None
        if args.overrides or args.seed is not None:
            from diagrams.scenario import load_scenario

            extra = list(args.overrides) + ([f"sim.seed={args.seed}"] if args.seed is not None else [])
            from analysis.real_data import REAL_DATA_OVERRIDES

            # The recorded-motion estimator settings first, so --set can change them.
            config = load_scenario("sim-velocity", list(REAL_DATA_OVERRIDES) + extra)
        out = args.out or _default_out("predict", Path(args.trajectory).stem)
        check_out_dir(out, args.force)
        from diagrams.trajectory_csv import TrajectoryError

        with atomic_run_folder(out, args.force) as tmp:
            try:
                run_predict(
                    config=config,
                    trajectory=trajectory,
                    horizons=args.horizons,
                    seed=args.seed or 0,
                    out_dir=tmp,
                    sensor_noise=not args.no_noise,
                    contact_rule=args.contact_rule,
                )
            except TrajectoryError as e:  # the analysis's own refusal: name the file
                raise TrajectoryError(f"{args.trajectory}: {e}") from None
            record_run(tmp, "predict", config, trajectory=str(args.trajectory), horizons_s=list(args.horizons))
        print(f"wrote {out}")
        return 0

    if args.verb == "perceive":
        from analysis.perceive import run_perceive
        from diagrams.scenario import Override, ScenarioError, load_scenario

        if args.overrides and args.scenario is None:
            raise ScenarioError(f"--set {args.overrides[0]}: --set changes a scenario; give --scenario NAME|FILE")
        config = (load_scenario(args.scenario, [Override(text) for text in args.overrides])
                  if args.scenario is not None else None)
        out = args.out or _default_out("perceive", Path(args.bag).stem)
        check_out_dir(out, args.force)
        with atomic_run_folder(out, args.force) as tmp:
            metrics = run_perceive(bag=args.bag, topics=args.topics, out_dir=tmp, config=config,
                                   figures=not args.no_figures, scan_odometry=args.scan_odometry)
        trajectory = metrics["trajectory"]
        print(f"wrote {out}: {metrics['scans']} scans, partner valid {100 * metrics['partner_valid_share']:.1f}% "
              f"(lost {metrics['partner_losses']}x, found again {metrics['partner_reacquisitions']}x), "
              f"perception p50 {metrics['scan_time_ms_p50']:.2f} / p99 {metrics['scan_time_ms_p99']:.2f} ms a scan")
        if trajectory["written"]:
            print(f"  trajectory.csv: {trajectory['csv_rows']} rows at {trajectory['rate_hz']:g} Hz over "
                  f"{trajectory['duration_s']:.2f} s from {trajectory['scans']} valid scans (the longest of "
                  f"{trajectory['stretches']} valid stretches)")
        else:
            print(f"  no trajectory.csv: {trajectory['why_not_written']}")
        return 0

    if args.verb == "import":
        from analysis.mocap_import import parse_joints
        from analysis.mocap_import import run as run_import

        summary = run_import(path=args.file, out=args.out, force=args.force, rate_hz=args.rate,
                             max_gap_s=args.max_gap, scale=args.scale,
                             joints=parse_joints(args.joints) if args.joints else None,
                             pelvis_offset=args.pelvis_offset, floor=args.floor, origin=args.origin,
                             up=args.up, subject=args.subject)
        extra = f", with {', '.join(summary['points'])}" if summary["points"] else ""
        print(f"wrote {args.out}: {summary['rows']} rows at {summary['rate_hz']:g} Hz over "
              f"{summary['duration_s']:.2f} s{extra} ({summary['detail']}; source {summary['source_rate_hz']:g} Hz)")
        return 0

    if args.verb == "view":
        from analysis.view import view_run

        result = view_run(args.run_dir, html_path=args.html, port=args.port, follower_csv=args.follower)
        if args.html is not None:
            print(f"wrote {args.html} ({result.html_bytes / 1e6:.1f} MB)")
        return 0

    if args.verb == "sweep":
        from analysis.sweep import load_sweep, run_sweep

        sweep = load_sweep(args.sweep)
        if args.workers is not None and args.workers < 1:
            raise RunFolderError(f"--workers must be at least 1, got {args.workers}")
        out = args.out or _default_out("sweep", Path(args.sweep).stem)
        check_out_dir(out, args.force)
        with atomic_run_folder(out, args.force) as tmp:
            summary = run_sweep(sweep, tmp, workers=args.workers, scheduler=args.scheduler,
                                local_cluster=args.local_cluster,
                                progress=not args.quiet)
            (tmp / "sweep.yaml").write_bytes(Path(args.sweep).read_bytes())  # the sweep as run
            record_run(tmp, "sweep", None, sweep_file=str(args.sweep))
        print(f"wrote {out}")
        for s in summary:
            print(
                f"  {s['setting']}: pos_err_mean {100 * s['pos_err_mean_m_mean']:.2f} cm "
                f"[{100 * s['pos_err_mean_m_ci_low']:.2f}, {100 * s['pos_err_mean_m_ci_high']:.2f}], "
                f"bound_violations {s['bound_violations']}, unhandled failures {s['unhandled_failures']}, "
                f"MPC update p99.9 (largest run) {s['mpc_solve_ms_p999_max']:.2f} ms"
            )
        import json

        throughput = json.loads((out / "throughput.json").read_text())
        print(f"  {throughput['runs']} runs in {throughput['wall_time_s']:.0f} s on {throughput['executor']} "
              f"({throughput['workers']} workers): {throughput['runs_per_minute']:.1f} runs/min")
        return 0

    if args.verb == "scenarios":
        from diagrams.scenario_doc import shipped_scenarios

        rows = shipped_scenarios()
        width = max(len(name) for name, _ in rows)
        for name, line in rows:
            print(f"{name:<{width}}  {line}")
        return 0

    if args.verb == "show":
        from diagrams.scenario_doc import annotated_scenario

        sys.stdout.write(annotated_scenario(_config(args)))
        return 0

    if args.verb == "follower":
        import math

        from analysis.hil_run import announced_start, run_follower, start_time_from_stdin

        config = _config(args)
        url = args.lcm or config.hil.lcm_url
        # pbdr hil's handshake (its stdout carries the ready line alone), or the banner once ready
        start = start_time_from_stdin if args.start_on_stdin else announced_start(config, url, args.start_at)
        summary = run_follower(scenario=config, url=url,
                               duration_s=args.duration if args.duration is not None else math.inf,
                               start_at=start, log_file=args.log)
        if not args.start_on_stdin:
            print(_follower_line(summary, args.log), flush=True)
        return 130 if summary["interrupted"] else 0

    config = _config(args)
    out = args.out or _default_out(args.verb, config.name)
    check_out_dir(out, args.force)
    if args.verb == "simulate":
        from analysis.runs import run

        with atomic_run_folder(out, args.force) as tmp:
            metrics = run(scenario=config, out_dir=tmp, quiet=args.quiet, figures=not args.no_figures)
        print(
            f"wrote {out}: pos_err_mean {metrics['pos_err_mean_m'] * 100:.2f} cm, "
            f"ang_err_mean {metrics['ang_err_mean_deg']:.2f} deg, "
            f"bound_violations {metrics['bound_violations']}, mpc_failures {metrics['mpc_failures']}"
        )
        print("  " + _reach_line(metrics["target_beyond_bounds_share"]))
    elif args.verb == "predict":
        from analysis.prediction import run_predict

        with atomic_run_folder(out, args.force) as tmp:
            run_predict(
                config=config,
                trajectory=None,
                horizons=args.horizons,
                seed=config.sim.seed,
                out_dir=tmp,
                sensor_noise=not args.no_noise,
            )
            record_run(tmp, "predict", config, horizons_s=list(args.horizons))
        print(f"wrote {out}")
    elif args.verb == "hil":
        from analysis.hil_run import FollowerProcessError, run_hil

        try:
            with atomic_run_folder(out, args.force) as tmp:
                metrics = run_hil(scenario=config, out_dir=tmp, kill_follower_at_s=args.kill_follower_at,
                                  figures=not args.no_figures)
                record_run(tmp, "hil", config)
        except FollowerProcessError as e:
            sys.stderr.write(f"pbdr hil: {e}; no run folder written\n")
            return 1
        line = (f"wrote {out}: command latency p50 {metrics['command_latency_ms_p50']:.2f} ms, "
                f"p99 {metrics['command_latency_ms_p99']:.2f} ms, missed periods {metrics['missed_periods']}")
        if "pos_err_mean_m" in metrics:
            line += (f", pos_err_mean {metrics['pos_err_mean_m'] * 100:.2f} cm, "
                     f"bound_violations {metrics['bound_violations']}")
        print(line)
        parts = _latency_parts_line(metrics)
        if parts:
            print("  " + parts)
    elif args.verb == "leader":
        from analysis.leader_report import write_leader_run

        with atomic_run_folder(out, args.force) as tmp:
            summary = write_leader_run(config, tmp)
            record_run(tmp, "leader", config)
        print(f"wrote {out}: " + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in summary.items()))
    elif args.verb == "diagram":
        from analysis.diagram_export import export_diagram

        with atomic_run_folder(out, args.force) as tmp:
            export_diagram(config, tmp)
            record_run(tmp, "diagram", config)
        print(f"wrote {out}")
    return 0


# The verbs whose Ctrl-C goes through a relay thread (`pbdr.interrupts`): those that solve
# with OSQP in this process, whose C library would otherwise take the SIGINT. Their waits
# are short (the relay cannot cut a blocking system call short).
RELAYED_VERBS = ("follower", "simulate")


def main(argv=None) -> int:
    """Entry point of the `pbdr` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] and argv[0] in RELAYED_VERBS:
        # before any import that starts threads (numpy's), so that they inherit the block
        from pbdr.interrupts import relayed_interrupts

        with relayed_interrupts():
            return _main(argv)
    return _main(argv)


def _main(argv) -> int:
    if argv[:1] == ["bench"]:
        # The benchmark has its own options (pbdr bench --help).
        from analysis.bench import main as bench_main

        return bench_main(argv[1:])
    args = _parser().parse_args(argv)
    from analysis.mocap_import import MocapError
    from analysis.perceive import PerceiveError
    from systems.lcm_signal import LinkError
    from analysis.run_folder import RunFolderError
    from analysis.scan_bags import BagError
    from analysis.sweep import SweepError
    from diagrams.trajectory_csv import TrajectoryError
    from analysis.view import ViewError
    from diagrams.scenario import ScenarioError

    try:
        return _run(args)
    except (ScenarioError, TrajectoryError, RunFolderError, SweepError, ViewError, BagError, PerceiveError,
            LinkError, MocapError) as e:
        sys.stderr.write(f"pbdr {args.verb}: {e}\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        writes_folder = args.verb not in ("follower", "view", "show", "scenarios", "bench")
        sys.stderr.write(f"pbdr {args.verb}: interrupted" + ("; no run folder written\n" if writes_folder else "\n"))
        return 130


if __name__ == "__main__":
    sys.exit(main())
