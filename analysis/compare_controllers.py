"""The paper's claim, measured: prediction + MPC against a reactive follower and a held target.

    python -m analysis.compare_controllers [--scenario sim-velocity] [--seeds 0 11] [--duration 20]

Runs each follower on the same leader (same seeds) and prints a Markdown table: position and
orientation error, share of commands at a bound, and command smoothness. The rows:

- reactive: saturated proportional control on the current tracked frame (velocity commands);
- velocity_held / acceleration_held: the MPC fed the current target held over the horizon;
- velocity / acceleration: the MPC fed the predictor's horizon (the paper);
- acceleration + accel cost: Sect. VII's proposed squared-acceleration cost (weight 1e-6
  on sum ||a||^2, against the tracking cost's W~ of order 20 dt^4);
- the MPC rows above run the paper's profile (`controller.profile=paper`: the paper's claim);
  the last two rows are the same predicting MPCs with the scenarios' default, `robust`.
"""

import argparse
import json
import sys

import numpy as np

from diagrams.scenario import load_scenario
from analysis.runs import simulate

PAPER = "controller.profile=paper"
ROWS = (
    ("reactive", "reactive", []),
    ("MPC velocity, held target", "velocity_held", [PAPER]),
    ("MPC velocity, prediction", "velocity", [PAPER]),
    ("MPC acceleration, held target", "acceleration_held", [PAPER]),
    ("MPC acceleration, prediction", "acceleration", [PAPER]),
    ("MPC acceleration, prediction + accel cost", "acceleration", [PAPER, "controller.accel_cost=1e-6"]),
    ("MPC velocity, prediction, robust profile", "velocity", ["controller.profile=robust"]),
    ("MPC acceleration, prediction, robust profile", "acceleration", ["controller.profile=robust"]),
)


def run_rows(scenario: str, seeds, duration_s: float, rows=ROWS, extra=()):
    """Runs every row over the seeds; returns a list of dicts of averaged metrics."""
    results = []
    for label, kind, overrides in rows:
        per_seed = []
        for seed in seeds:
            config = load_scenario(
                scenario,
                [f"controller.kind={kind}", f"sim.seed={seed}", f"sim.duration_s={duration_s}", *overrides, *extra],
            )
            _, metrics, _ = simulate(scenario=config)
            per_seed.append(metrics)
        primary = "acceleration" if kind.startswith("acceleration") else "velocity"
        secondary = "jerk" if kind.startswith("acceleration") else "acceleration"

        def mean(key, sub=None):
            values = [m[key][sub] if sub else m[key] for m in per_seed]
            return float(np.mean(values))

        results.append(
            {
                "label": label,
                "kind": kind,
                "overrides": list(overrides),
                "pos_err_mean_cm": 100 * mean("pos_err_mean_m"),
                "pos_err_max_cm": 100 * max(m["pos_err_max_m"] for m in per_seed),
                "pos_err_rms_after_2s_cm": 100 * float(np.mean([m["pos_err_rms_after_2s_m"] for m in per_seed])),
                "ang_err_mean_deg": mean("ang_err_mean_deg"),
                "ang_err_max_deg": max(m["ang_err_max_deg"] for m in per_seed),
                "saturation_primary": mean("saturation_share", primary),
                "saturation_secondary": mean("saturation_share", secondary),
                "accel_rms": mean("command_smoothness", "accel_rms_xy"),
                "jerk_rms": mean("command_smoothness", "jerk_rms_xy"),
                "bound_violations": int(sum(m["bound_violations"] for m in per_seed)),
                "mpc_failures": int(sum(m["mpc_failures"] for m in per_seed)),
            }
        )
    return results


def markdown_table(results) -> str:
    """The results as a Markdown table."""
    lines = [
        "| follower | pos. err. mean [cm] | pos. err. max [cm] | RMS from 2 s after start [cm] | ang. err. mean [deg] | "
        "ang. err. max [deg] | at bound: command / its derivative | RMS accel. [m/s²] | RMS jerk [m/s³] | bound violations |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in results:
        lines.append(
            f"| {r['label']} | {r['pos_err_mean_cm']:.2f} | {r['pos_err_max_cm']:.2f} | "
            f"{r['pos_err_rms_after_2s_cm']:.2f} | {r['ang_err_mean_deg']:.2f} | {r['ang_err_max_deg']:.2f} | "
            f"{100 * r['saturation_primary']:.0f}% / {100 * r['saturation_secondary']:.0f}% | "
            f"{r['accel_rms']:.2f} | {r['jerk_rms']:.1f} | {r['bound_violations']} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="sim-velocity")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 11])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--json", default=None, help="also write the rows as JSON here")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                        help="scenario override for every run (e.g. controller.profile=robust)")
    args = parser.parse_args(argv)
    results = run_rows(args.scenario, args.seeds, args.duration, extra=args.overrides)
    print(markdown_table(results))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
