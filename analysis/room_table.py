"""The follower in a room: `experiment-velocity-room` against `experiment-velocity`.

    python -m analysis.room_table --seeds 0 5 --duration 30

Runs both scenarios for each seed (same leader, same seeds, the same follower: the plain run
takes the room scenario's one-model waist filter, `ROOM_FOLLOWER`; the room adds walls, a
table and a passer-by who crosses between robot and leader,
`diagrams/scenarios/experiment-velocity-room.yaml`)
and prints, per seed: the mean and max position error of each, their ratio, and the farthest
the perception's valid measurement of the leader's waist was from the truth after the
control start (more than 0.5 m: the partner swapped for something else), with the share of
scans the measurement was invalid (the passer-by hiding him).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from analysis.runs import run
from diagrams.scenario import Override, load_scenario

SWAP_M = 0.5  # the threshold: an estimate this far from the leader is someone else


# experiment-velocity-room's follower differs from experiment-velocity's by this setting
ROOM_FOLLOWER = "sensor.lrf.waist_filter_still_speed_std=[0.0, 0.0, 0.0]"


def room_row(seed: int, duration_s: float, out_dir: Path) -> dict:
    """Both scenarios for one seed: their metrics and the room run's measurement check."""
    row = {"seed": seed}
    for name in ("experiment-velocity", "experiment-velocity-room"):
        # the same follower with and without the room: the room scenario's one-model waist filter
        same = [Override(ROOM_FOLLOWER)] if name == "experiment-velocity" else []
        scenario = load_scenario(name, [Override(f"sim.seed={seed}"), Override(f"sim.duration_s={duration_s}"), *same])
        folder = out_dir / f"{name}-{seed}"
        folder.mkdir(parents=True)
        metrics = run(scenario=scenario, out_dir=folder, quiet=True, figures=False)
        row[name] = metrics
        log = np.load(folder / "log.npz")
        after = log["t"] >= scenario.sim.control_start_s
        valid = log["measurement_status"][:, 0] > 0.5
        dist = np.hypot(*(log["measured_waist_pose"][:, :2] - log["leader_waist_pose"][:, :2]).T)
        row[f"{name}/max_estimate_off_m"] = float(dist[after & valid].max()) if (after & valid).any() else float("nan")
        row[f"{name}/invalid_share"] = float(1.0 - valid[after].mean())
    return row


def markdown(rows) -> str:
    lines = ["| seed | mean pos err, plain [cm] | mean pos err, room [cm] | room / plain | max pos err, room [cm] "
             "| valid estimate farthest from the leader, room [m] | invalid scans, room | bound violations, room |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        a, b = r["experiment-velocity"], r["experiment-velocity-room"]
        lines.append(f"| {r['seed']} | {100 * a['pos_err_mean_m']:.2f} | {100 * b['pos_err_mean_m']:.2f} | "
                     f"{b['pos_err_mean_m'] / a['pos_err_mean_m']:.2f} | {100 * b['pos_err_max_m']:.2f} | "
                     f"{r['experiment-velocity-room/max_estimate_off_m']:.3f} | "
                     f"{r['experiment-velocity-room/invalid_share']:.1%} | {b['bound_violations']} |")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.room_table", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 5])
    p.add_argument("--duration", type=float, default=30.0)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [room_row(seed, args.duration, Path(tmp)) for seed in args.seeds]
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
