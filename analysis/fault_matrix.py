"""The fault matrix: every injected fault rerun in closed loop, one Markdown row each.

    .venv/bin/python -m analysis.fault_matrix [--duration 14] [--seed 0] [--only KIND ...] [--set K=V]
    .venv/bin/python -m analysis.fault_matrix --starts 3 4.5 6 7 8 9.5 11   # onset-time sweep
    .venv/bin/python -m analysis.fault_matrix --scenario experiment-velocity ...  # one scenario's faults

Measurement-level faults run on `sim-velocity` (mocap), scan-level ones on
`experiment-velocity` (lrf_scan); the fault sits in the middle of the run. Each faulted run
is paired with the same scenario and seed without the fault (the baseline). Columns:

- error: position / heading error (mean, max) against the truth tracked frame from the fault's
  start to the end of the run (the baseline's over the same window in brackets);
- recovery: time from the fault's end after which the error stays within the envelope
  max(1 cm, 1.5 x the baseline's max over that window) and max(2 deg, 1.5 x ...) to the end of
  the run (0: never left it; "never": still outside at the end);
- estimate back (`--starts`): the same for the estimator's current target against the truth
  (envelope max(1 cm, 1.5 x the baseline's estimate error)): what the controller can follow;
- bound violations: `metrics.bound_violations` (must be 0); mpc failures: fallback commands;
- NaN: any non-finite value in the estimator's, controller's or base's logged outputs.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import Dict, List, Optional

import numpy as np

from analysis.metrics import tracking_errors
from diagrams.scenario import FaultConfig, ScenarioConfig, load_scenario

# Signals that must stay finite whatever the sensor does.
CHECKED_SIGNALS = ("predicted_target", "current_target", "estimated_state", "estimated_phase",
                   "command", "solver_status", "robot_pose", "robot_velocity")
POS_FLOOR_M = 0.01
ANG_FLOOR_DEG = 2.0
ENVELOPE = 1.5


@dataclasses.dataclass
class FaultCase:
    scenario: str
    fault: FaultConfig
    label: str = ""

    @property
    def size_text(self) -> str:
        f = self.fault
        size = {
            "dropout": f"{f.duration_s:g} s",
            "spurious": f"{100 * f.size:g} % of beams, {f.duration_s:g} s",
            "occlusion": f"{f.leg} leg, {f.duration_s:g} s",
            "delay": f"{1000 * f.size:g} ms for {f.duration_s:g} s",
            "heading_flip": f"{f.size or 180:g} deg for {f.duration_s:g} s",
            "outlier": f"{100 * f.size:g} cm for {f.duration_s:g} s",
            "garbage": f"NaN for {f.duration_s:g} s",
            "solver_fail": f"{f.duration_s:g} s",
            "nan_target": f"{f.duration_s:g} s",
        }[f.kind]
        return size


def _f(kind, duration_s, size=0.0, leg="left"):
    return FaultConfig(kind=kind, start_s=0.0, duration_s=duration_s, size=size, leg=leg)


SIM, EXP = "sim-velocity", "experiment-velocity"
CASES: List[FaultCase] = [
    FaultCase(SIM, _f("dropout", 0.1)),
    FaultCase(SIM, _f("dropout", 0.3)),
    FaultCase(SIM, _f("outlier", 0.05, 0.2)),
    FaultCase(SIM, _f("garbage", 0.2)),
    FaultCase(SIM, _f("heading_flip", 1.0, 180.0)),
    FaultCase(SIM, _f("delay", 1.0, 0.05)),
    FaultCase(SIM, _f("delay", 1.0, 0.1)),
    FaultCase(SIM, _f("occlusion", 0.5)),
    FaultCase(SIM, _f("nan_target", 0.1)),
    FaultCase(SIM, _f("solver_fail", 0.1)),
    FaultCase(SIM, _f("solver_fail", 0.3)),
    FaultCase(EXP, _f("dropout", 0.3)),
    FaultCase(EXP, _f("spurious", 2.0, 0.05)),
    FaultCase(EXP, _f("spurious", 2.0, 0.2)),
    FaultCase(EXP, _f("occlusion", 1.0, leg="left")),
    FaultCase(EXP, _f("heading_flip", 1.0, 180.0)),
    FaultCase(EXP, _f("delay", 1.0, 0.1)),
]


def configure(scenario: str, duration_s: float, seed: int, faults=(), overrides=()) -> ScenarioConfig:
    config = load_scenario(scenario, [f"sim.duration_s={duration_s}", f"sim.seed={seed}", *overrides])
    config.sensor.faults = list(faults)
    return config


def run_log(config: ScenarioConfig):
    from analysis.runs import simulate

    log, metrics, _ = simulate(scenario=config)
    return log, metrics


def finite_log(log) -> bool:
    return all(np.isfinite(log[name]).all() for name in CHECKED_SIGNALS if name in log)


def recovery_time(t, pos_err, ang_err, t_end, pos_thr, ang_thr) -> Optional[float]:
    """Time from t_end after which both errors stay within their thresholds (None: never)."""
    after = t >= t_end - 1e-9
    bad = np.nonzero(after & ((pos_err > pos_thr) | (ang_err > ang_thr)))[0]
    if bad.size == 0:
        return 0.0
    last = bad[-1]
    if last + 1 >= t.size:
        return None
    return float(max(0.0, t[last + 1] - t_end))


def evaluate(log, metrics, config, fault: FaultConfig, baseline_log=None) -> Dict:
    """The matrix row's numbers for one faulted run (and its baseline, if given)."""
    t0 = config.sim.control_start_s
    t, pe, ae = tracking_errors(log, t0)
    ae = np.degrees(ae)
    window = t >= fault.start_s - 1e-9
    row = dict(
        kind=fault.kind,
        pos_mean_m=float(pe[window].mean()), pos_max_m=float(pe[window].max()),
        ang_mean_deg=float(ae[window].mean()), ang_max_deg=float(ae[window].max()),
        bound_violations=int(metrics["bound_violations"]), mpc_failures=int(metrics["mpc_failures"]),
        finite=finite_log(log),
    )
    pos_thr, ang_thr = POS_FLOOR_M, ANG_FLOOR_DEG
    if baseline_log is not None:
        tb, pb, ab = tracking_errors(baseline_log, t0)
        ab = np.degrees(ab)
        wb = tb >= fault.start_s - 1e-9
        row.update(base_pos_mean_m=float(pb[wb].mean()), base_pos_max_m=float(pb[wb].max()),
                   base_ang_mean_deg=float(ab[wb].mean()), base_ang_max_deg=float(ab[wb].max()))
        pos_thr = max(POS_FLOOR_M, ENVELOPE * row["base_pos_max_m"])
        ang_thr = max(ANG_FLOOR_DEG, ENVELOPE * row["base_ang_max_deg"])
    row["pos_envelope_m"], row["ang_envelope_deg"] = pos_thr, ang_thr
    row["recovery_s"] = recovery_time(t, pe, ae, fault.start_s + fault.duration_s, pos_thr, ang_thr)
    # The estimator's share: when its current target (what the controller follows) is back
    # within the same kind of envelope (max(1 cm, 1.5 x the baseline's estimate error)).
    est = estimate_errors(log, t0)
    est_thr = POS_FLOOR_M
    if baseline_log is not None:
        est_b = estimate_errors(baseline_log, t0)
        est_thr = max(POS_FLOOR_M, ENVELOPE * float(est_b[tb >= fault.start_s - 1e-9].max()))
    row["estimate_recovery_s"] = recovery_time(t, est, np.zeros_like(est), fault.start_s + fault.duration_s,
                                               est_thr, np.inf)
    return row


def estimate_errors(log, control_start_s: float):
    """Position error [m] of the estimator's current target against the truth tracked frame,
    from the control start on (the samples of `tracking_errors`)."""
    keep = log["t"] >= control_start_s - 1e-9
    truth = log["leader_tracked_frame"][keep]
    estimate = log["current_target"][keep]
    return np.hypot(estimate[:, 0] - truth[:, 0], estimate[:, 1] - truth[:, 1])


def run_case(case: FaultCase, duration_s: float = 14.0, seed: int = 0, baseline=None, overrides=()) -> Dict:
    """Runs one fault in the middle of a run (and its baseline unless given as (log, metrics))."""
    fault = dataclasses.replace(case.fault, start_s=0.5 * duration_s)
    if baseline is None:
        baseline = run_log(configure(case.scenario, duration_s, seed, overrides=overrides))
    config = configure(case.scenario, duration_s, seed, [fault], overrides)
    log, metrics = run_log(config)
    row = evaluate(log, metrics, config, fault, baseline[0])
    row.update(scenario=case.scenario, size=case.size_text)
    return row


def _cm(x):
    return f"{100 * x:.1f}"


def markdown(rows: List[Dict]) -> str:
    lines = [
        "| scenario | fault | size | pos err mean / max [cm] (no fault) | heading err mean / max [deg] (no fault) "
        "| recovery [s] | bound violations | mpc failures | NaN |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        rec = "never" if r["recovery_s"] is None else f"{r['recovery_s']:.2f}"
        lines.append(
            f"| {r['scenario']} | {r['kind']} | {r['size']} | {_cm(r['pos_mean_m'])} / {_cm(r['pos_max_m'])} "
            f"({_cm(r['base_pos_mean_m'])} / {_cm(r['base_pos_max_m'])}) | {r['ang_mean_deg']:.1f} / "
            f"{r['ang_max_deg']:.1f} ({r['base_ang_mean_deg']:.1f} / {r['base_ang_max_deg']:.1f}) | {rec} "
            f"| {r['bound_violations']} | {r['mpc_failures']} | {'none' if r['finite'] else 'NaN'} |")
    return "\n".join(lines)


def fault_matrix(duration_s: float = 14.0, seed: int = 0, only=None, cases=None, overrides=()) -> List[Dict]:
    rows = []
    baselines = {}
    for case in cases or CASES:
        if only and case.fault.kind not in only:
            continue
        if case.scenario not in baselines:
            baselines[case.scenario] = run_log(configure(case.scenario, duration_s, seed, overrides=overrides))
        rows.append(run_case(case, duration_s, seed, baselines[case.scenario], overrides))
    return rows


def start_sweep(cases, starts, duration_s: float = 16.0, seed: int = 0, overrides=()) -> List[Dict]:
    """Each case at several start times (fault onsets at different moments of the dance):
    per case the worst max position error and the worst recovery over the starts."""
    rows = []
    baselines = {}
    for case in cases:
        if case.scenario not in baselines:
            baselines[case.scenario] = run_log(configure(case.scenario, duration_s, seed, overrides=overrides))
        per = []
        for start in starts:
            fault = dataclasses.replace(case.fault, start_s=float(start))
            config = configure(case.scenario, duration_s, seed, [fault], overrides)
            log, metrics = run_log(config)
            per.append(evaluate(log, metrics, config, fault, baselines[case.scenario][0]))
        recoveries = [r["recovery_s"] for r in per]
        rows.append(dict(scenario=case.scenario, kind=case.fault.kind, size=case.size_text,
                         starts=list(starts), pos_max_m=[r["pos_max_m"] for r in per],
                         recovery_s=recoveries,
                         estimate_recovery_s=[r["estimate_recovery_s"] for r in per],
                         worst_recovery_s=None if None in recoveries else max(recoveries),
                         bound_violations=sum(r["bound_violations"] for r in per),
                         finite=all(r["finite"] for r in per)))
    return rows


def markdown_starts(rows: List[Dict]) -> str:
    lines = ["| scenario | fault | size | max pos err [cm] per start | recovery [s] per start "
             "| estimate back [s] per start | bound violations | NaN |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    fmt = lambda xs: " ".join("never" if x is None else f"{x:.1f}" for x in xs)
    for r in rows:
        errs = " ".join(f"{100 * e:.1f}" for e in r["pos_max_m"])
        lines.append(f"| {r['scenario']} | {r['kind']} | {r['size']} | {errs} | {fmt(r['recovery_s'])} "
                     f"| {fmt(r['estimate_recovery_s'])} | {r['bound_violations']} "
                     f"| {'none' if r['finite'] else 'NaN'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.fault_matrix", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=14.0, help="seconds per run (fault in the middle)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", nargs="+", default=None, help="fault kinds to run")
    p.add_argument("--scenario", nargs="+", default=None, choices=(SIM, EXP),
                   help="only the faults of these scenarios (default: both)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="scenario override for every run (e.g. controller.weight_decay=1.0)")
    p.add_argument("--starts", type=float, nargs="+", default=None,
                   help="instead: each fault at these onset times [s] of a --duration run (16 s if not given)")
    args = p.parse_args(argv)
    started = time.perf_counter()
    duration = args.duration if args.duration != 14.0 else 16.0
    if args.starts:
        cases = [c for c in CASES if (not args.only or c.fault.kind in args.only)
                 and (not args.scenario or c.scenario in args.scenario)]
        rows = start_sweep(cases, args.starts, duration, args.seed, args.overrides)
        print(markdown_starts(rows))
    else:
        cases = [c for c in CASES if not args.scenario or c.scenario in args.scenario]
        rows = fault_matrix(args.duration, args.seed, args.only, cases=cases, overrides=args.overrides)
        print(markdown(rows))
    runs = duration if args.starts else args.duration
    print(f"\n{len(rows)} faults, {runs:g} s runs, seed {args.seed}, "
          f"{time.perf_counter() - started:.0f} s wall", file=sys.stderr)
    bad = [r for r in rows if r["bound_violations"] or not r["finite"]]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
