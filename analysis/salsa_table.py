"""The recorded world on real motion capture: the CMU salsa leader (subject 60) through every
shipped scenario, and the robot's distance to his real follower (subject 61) of the same take.

    python -m analysis.salsa_table [--takes 04 14 15] [--scenarios ...] [--data DIR]

Prints one Markdown row per take and scenario: tracking error against the paper's target
(the point d in front of the leader), the share of samples where that target's own motion
is beyond the robot's bounds (`target_beyond_bounds_share`), bound violations, MPC
failures, and how far the robot is from the recorded human follower's pelvis. The data are
read in place from ../shared/data/cmu_salsa (mocap.cs.cmu.edu, subjects 60 and 61).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from analysis.runs import simulate
from analysis.view import follower_distance
from diagrams.scenario import load_scenario
from diagrams.trajectory_csv import read_trajectory_csv

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu_salsa"
TAKES = ("04", "14", "15")
SCENARIOS = ("sim-velocity", "sim-acceleration", "experiment-velocity", "experiment-acceleration")


def take_files(data_dir: Path, take: str):
    """(leader CSV, follower CSV) of a take at 100 Hz."""
    return (data_dir / f"salsa_leader_cmu60_{take}_100hz.csv", data_dir / f"salsa_follower_cmu61_{take}_100hz.csv")


def run_recorded(leader_csv, follower_csv, scenario: str, overrides=()) -> dict:
    """The recorded world of `scenario` on a leader's trajectory CSV, the whole recording:
    its metrics, whether every logged signal stayed finite, and the robot's distance to the
    human follower of the same take (`follower_csv`, or None)."""
    config = load_scenario(scenario, ["leader.kind=recorded", f"leader.trajectory='{leader_csv}'",
                                      "sim.duration_s=600", *overrides])
    log, metrics, _ = simulate(scenario=config)
    finite = all(np.all(np.isfinite(v)) for k, v in log.items() if k != "t")
    distance = follower_distance(log, read_trajectory_csv(follower_csv)) if follower_csv else None
    return {"scenario": scenario, "metrics": metrics, "finite": finite, "follower": distance}


def run_take(data_dir: Path, take: str, scenario: str, overrides=()) -> dict:
    """One recorded-world run of a shipped take and its row's numbers (`overrides`: extra --set values)."""
    return {"take": take, **run_recorded(*take_files(data_dir, take), scenario, overrides)}


def markdown(rows) -> str:
    lines = ["| take | scenario | s | pos. err. mean / max [cm] | ang. err. mean [deg] | target beyond bounds: "
             "velocity / accel. / yaw rate | bound violations | MPC failures | NaN | robot to human follower: "
             "mean / p90 [m] |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |"]
    for r in rows:
        m, f = r["metrics"], r["follower"]
        s = m["target_beyond_bounds_share"]
        lines.append(
            f"| {r['take']} | {r['scenario']} | {m['duration_s']:.1f} | {100 * m['pos_err_mean_m']:.1f} / "
            f"{100 * m['pos_err_max_m']:.1f} | {m['ang_err_mean_deg']:.1f} | {100 * s['velocity']:.0f}% / "
            f"{100 * s['acceleration']:.0f}% / {100 * s['yaw_rate']:.0f}% | {m['bound_violations']} | "
            f"{m['mpc_failures']} | {'no' if r['finite'] else 'yes'} | {f['mean_m']:.2f} / {f['p90_m']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--takes", nargs="+", default=list(TAKES), help="CMU takes (04 14 15)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), help="shipped scenarios")
    parser.add_argument("--data", type=Path, default=DATA, help="the cmu_salsa folder")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                        help="scenario override for every run (e.g. controller.profile=robust)")
    args = parser.parse_args(argv)
    missing = [p for t in args.takes for p in take_files(args.data, t) if not p.is_file()]
    if missing:
        sys.stderr.write(f"salsa_table: missing {missing[0]} (the shared CMU data)\n")
        return 2
    rows = [run_take(args.data, take, scenario, args.overrides) for take in args.takes for scenario in args.scenarios]
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
