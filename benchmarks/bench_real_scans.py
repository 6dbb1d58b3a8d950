"""Per-scan time of the leg-only perception on the real bags of ../shared/data/leg_scans.

    .venv/bin/python benchmarks/bench_real_scans.py

Prints the machine, its load, and a table of milliseconds (p50, p99, max) of
`LrfPerception.update` (leg candidates by shape, the scenery of the recent scans, the people
tracker; with the scans' own registration where the robot moved without odometry) per bag,
its beam count and scan rate beside it. The issue's budget: p99 <= 2 ms at 768 beams. The
times are wall-clock; the last column is the p99 of the process's own CPU time per scan
(`time.process_time`), which other processes' load on a shared machine does not inflate
(they preempt it: a scan's wall time then holds someone else's milliseconds).
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.leg_scan_eval import SHARED_SCANS, leg_only_perception  # noqa: E402
from analysis.scan_bags import read_scans  # noqa: E402
from systems.perception import PerceptionConfig  # noqa: E402

CASES = (
    ("demo_stationary_simple_environment.bag", "/scan", False),
    ("raw_positive_1.bag", "right_scan", False),
    ("positive_4_extracted.bag", "/training_scan", False),
    ("negative_2.bag", "/left_scan", False),
    ("negative_2.bag", "/left_scan", True),
)


def main() -> int:
    if not SHARED_SCANS.exists():
        print(f"no bags in {SHARED_SCANS}")
        return 2
    print(f"machine: {platform.processor() or platform.machine()}, nproc {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}")
    print("| bag, topic | beams | Hz | scan odometry | ms p50 | ms p99 | ms max | CPU ms p99 |")
    print("| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: |")
    for name, topic, odometry in CASES:
        scans = read_scans(SHARED_SCANS / name, [topic])[topic]
        perception = leg_only_perception(config=PerceptionConfig(scan_odometry=odometry))
        times, cpu = [], []
        for t, ranges in zip(scans.stamps_s, scans.ranges):
            t0, c0 = time.perf_counter(), time.process_time()
            perception.update({"legs_0": ranges}, np.zeros(3), float(t), geometry={"legs_0": scans.geometry})
            times.append(1e3 * (time.perf_counter() - t0))
            cpu.append(1e3 * (time.process_time() - c0))
        ms = np.array(times)
        print(f"| {name}, {topic} | {scans.geometry.n_beams} | {1.0 / scans.period_s:.1f} | "
              f"{'on' if odometry else 'off'} | {np.median(ms):.2f} | {np.percentile(ms, 99):.2f} | {ms.max():.2f} | "
              f"{np.percentile(cpu, 99):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
