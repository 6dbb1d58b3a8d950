"""Real dancers: the nine CMU salsa takes through the predictor and the followers.

    python -m analysis.real_table [--takes 01 02 ...] [--jobs N] [--json FILE]

The corpus is `analysis.salsa_corpus`: the couple's raw BVH takes (CMU subjects 60, the
leader, and 61, his follower; mocap.cs.cmu.edu) imported by `pbdr import` into trajectory
CSVs. The split is fixed there: takes 01-05 are for tuning, 12-15 are held out and reported
apart; nothing is chosen on them. For every take it prints:

- **prediction** (`pbdr predict --trajectory`, the recorded-motion estimator settings of
  `analysis.real_data`): position RMSE at 0.1 / 0.2 / 0.3 s of the phase-aware LIPM predictor
  (the shipped one), the paper's predictor and constant velocity on the same single-support
  samples (Table II's measure);
- **closed loop** (`pbdr simulate --trajectory`, the whole take): `sim-velocity` (motion
  capture) and `experiment-velocity` (laser scanners and their perception), each with the
  `robust` profile (every shipped scenario's default) and the paper's: mean and max position
  error against the paper's target, the shares of the take where that target's own motion is
  beyond the robot's bounds (velocity / acceleration / yaw rate), bound violations, MPC
  failures, any NaN, and the robot's distance to the real human follower of the take.

A last line totals the bound violations, MPC failures and runs with a NaN.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Dict, List, Optional, Sequence

SCENARIOS = ("sim-velocity", "experiment-velocity")
PROFILES = ("robust", "paper")
HORIZONS_S = (0.1, 0.2, 0.3)


def prediction(take: str) -> dict:
    """`pbdr predict --trajectory` on the take's leader: RMSE per horizon of the shipped
    (phase-aware) predictor, the paper's and constant velocity [m]."""
    import tempfile

    from analysis.prediction import run_predict
    from analysis.salsa_corpus import take_csv
    from diagrams.trajectory_csv import read_trajectory_csv

    with tempfile.TemporaryDirectory() as tmp:
        r = run_predict(trajectory=read_trajectory_csv(take_csv(take, "leader")), horizons=HORIZONS_S,
                        out_dir=tmp, quiet=True, upper_bound=False)
    return {"take": take, "phase_aware_m": r["pos_rmse_m"], "paper_m": r["variants"]["paper"]["pos_rmse_m"],
            "const_velocity_m": r["baselines"]["const_velocity"]["pos_rmse_m"], "samples": r["samples"]}


def closed_loop(take: str, scenario: str, profile: str) -> dict:
    """The recorded world of `scenario` with `profile` on the take's leader, the whole take."""
    from analysis.salsa_corpus import take_csv
    from analysis.salsa_table import run_recorded

    r = run_recorded(take_csv(take, "leader"), take_csv(take, "follower"), scenario,
                     [f"controller.profile={profile}"])
    m = r["metrics"]
    return {"take": take, "scenario": scenario, "profile": profile, "duration_s": m["duration_s"],
            "pos_err_mean_m": m["pos_err_mean_m"], "pos_err_max_m": m["pos_err_max_m"],
            "ang_err_mean_deg": m["ang_err_mean_deg"], "beyond": m["target_beyond_bounds_share"],
            "bound_violations": m["bound_violations"], "mpc_failures": m["mpc_failures"],
            "finite": r["finite"], "follower": r["follower"]}


def _task(args):
    kind, rest = args[0], args[1:]
    return prediction(*rest) if kind == "prediction" else closed_loop(*rest)


def run(*, takes: Sequence[str], jobs: int = 1) -> Dict[str, List[dict]]:
    """Every take's prediction and closed loops (`jobs` processes)."""
    tasks = [("prediction", t) for t in takes] + [("loop", t, s, p) for t in takes for s in SCENARIOS
                                                  for p in PROFILES]
    # import every take first (the cache), so the workers do not import the same file twice
    from analysis.salsa_corpus import take_csv

    for t in takes:
        take_csv(t, "leader"), take_csv(t, "follower")
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            results = list(pool.map(_task, tasks))
    else:
        results = [_task(x) for x in tasks]
    return {"prediction": [r for r in results if "phase_aware_m" in r],
            "loops": [r for r in results if "scenario" in r]}


def _split(take: str) -> str:
    from analysis.salsa_corpus import HELD_OUT_TAKES

    return "held out" if take in HELD_OUT_TAKES else "tuning"


def _cm(values) -> str:
    return " / ".join(f"{100 * v:.2f}" for v in values)


def prediction_markdown(rows: List[dict]) -> str:
    lines = ["| take | split | samples (fewest of the horizons) | phase-aware LIPM, T = 0.1 / 0.2 / 0.3 s [cm] | paper's predictor [cm] | "
             "constant velocity [cm] | phase-aware against constant velocity, 0.2 / 0.3 s |",
             "| --- | --- | ---: | --- | --- | --- | ---: |"]
    for r in rows:
        gain = [1.0 - a / c for a, c in zip(r["phase_aware_m"][1:], r["const_velocity_m"][1:])]
        lines.append(f"| {r['take']} | {_split(r['take'])} | {min(r['samples'])} | {_cm(r['phase_aware_m'])} | "
                     f"{_cm(r['paper_m'])} | {_cm(r['const_velocity_m'])} | "
                     f"{100 * gain[0]:+.1f}% / {100 * gain[1]:+.1f}% |")
    return "\n".join(lines)


def loops_markdown(rows: List[dict]) -> str:
    lines = ["| take | split | scenario | profile | s | pos. err. mean / max [cm] | ang. err. mean [deg] | target "
             "beyond bounds: velocity / accel. / yaw rate | bound violations | MPC failures | NaN | robot to "
             "human follower: mean / p90 [m] |",
             "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |"]
    for r in rows:
        b, f = r["beyond"], r["follower"]
        lines.append(
            f"| {r['take']} | {_split(r['take'])} | {r['scenario']} | {r['profile']} | {r['duration_s']:.1f} | "
            f"{100 * r['pos_err_mean_m']:.1f} / {100 * r['pos_err_max_m']:.1f} | {r['ang_err_mean_deg']:.1f} | "
            f"{100 * b['velocity']:.0f}% / {100 * b['acceleration']:.0f}% / {100 * b['yaw_rate']:.0f}% | "
            f"{r['bound_violations']} | {r['mpc_failures']} | {'no' if r['finite'] else 'yes'} | "
            f"{f['mean_m']:.2f} / {f['p90_m']:.2f} |")
    return "\n".join(lines)


def totals_line(rows: List[dict]) -> str:
    return (f"{len(rows)} closed loops: {sum(r['bound_violations'] for r in rows)} bound violations, "
            f"{sum(r['mpc_failures'] for r in rows)} MPC failures, {sum(not r['finite'] for r in rows)} with a NaN.")


def markdown(results: Dict[str, List[dict]]) -> str:
    return "\n\n".join([prediction_markdown(results["prediction"]), loops_markdown(results["loops"]),
                        totals_line(results["loops"])])


def main(argv: Optional[Sequence[str]] = None) -> int:
    from analysis.salsa_corpus import TAKES, takes_problem

    parser = argparse.ArgumentParser(prog="python -m analysis.real_table", description=__doc__.split("\n")[0])
    parser.add_argument("--takes", nargs="+", default=list(TAKES), help=f"CMU takes ({' '.join(TAKES)})")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="processes")
    parser.add_argument("--json", default="", help="also write the rows here")
    args = parser.parse_args(argv)
    problem = takes_problem(args.takes)
    if problem:
        sys.stderr.write(f"real_table: {problem}\n")
        return 2
    results = run(takes=args.takes, jobs=max(1, args.jobs))
    print(markdown(results))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
