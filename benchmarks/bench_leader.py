"""Cost of generating the synthetic leader's motion (the truth of every simulated run).

    .venv/bin/python benchmarks/bench_leader.py [--duration 60] [--repeats 5]

Prints the machine and the wall time of `systems.leader.generate_leader_motion` on the
1 ms grid (median and best of the repeats). A script, never a timed test.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from systems.leader import LeaderConfig, generate_leader_motion  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of motion")
    parser.add_argument("--repeats", type=int, default=5, help="generations timed")
    args = parser.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}, python {platform.python_version()}")
    times = []
    for seed in range(args.repeats):
        start = time.perf_counter()
        generate_leader_motion(LeaderConfig(), seed=seed, dt_s=0.001, duration_s=args.duration)
        times.append(time.perf_counter() - start)
    print(f"| leader motion, {args.duration:g} s at 1 ms | median {np.median(times):.3f} s | best {min(times):.3f} s |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
