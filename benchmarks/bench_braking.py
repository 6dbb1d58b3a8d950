"""Microseconds per call of the brake (systems/mpc_qp.py) against the bisections it replaced.

    .venv/bin/python benchmarks/bench_braking.py [--calls 2000]

Times `CommandBounds.brake_command`, `braking_acceleration` and
`CommandBounds.project_first_command` (Table IV bounds, dt 10 ms, both command kinds) and
the reference implementations they replaced (the `ref_` functions of
tests/test_braking_speed.py), in alternating blocks of calls so that both saw the same load. The
inputs cycle through the states of a brake from full speed (the watchdog's case); the desired
command of `project_first_command` asks for 3 more m/s^2 (near full speed, the braking-safe
interval clips it).
Prints the median and p99 [us] per row, with the machine and its load. A script, never a
timed test.
"""

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from systems.command_bounds import CommandBounds, KinematicBounds, braking_acceleration  # noqa: E402
from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND  # noqa: E402
from test_braking_speed import (ref_brake_command, ref_braking_acceleration,  # noqa: E402
                                ref_project_first_command)

DT = 0.01
BOUNDS = KinematicBounds(np.array([1.5, 1.5, math.pi]), np.array([3.0, 3.0, 2 * math.pi]),
                         np.array([105.0, 105.0, math.radians(25200.0)]), True)  # Table IV


def braking_states(kind, steps=60):
    """(v_r, u_prev1, u_prev2) along a brake from full speed, still accelerating on x."""
    cb = CommandBounds(kind, DT, BOUNDS)
    if kind == VELOCITY_COMMAND:
        v = u1 = np.array([1.45, -1.5, 3.0])
        u2 = u1 - np.array([0.02, 0.0, -0.01])
    else:
        v, u1, u2 = np.array([1.45, -1.5, 3.0]), np.array([1.0, 0.0, -0.5]), np.array([0.5, 0.0, -0.4])
    states = []
    for _ in range(steps):
        states.append((v.copy(), u1.copy(), u2.copy()))
        u = cb.brake_command(v, u1, u2)
        v = u if kind == VELOCITY_COMMAND else v + u * DT
        u2, u1 = u1, u
    return states


def calls(kind):
    """(row name, new callable, reference callable) per timed function, each taking a state."""
    cb = CommandBounds(kind, DT, BOUNDS)

    def accel_args(v, u1, u2):
        return (u1, (u1 - u2) / DT) if kind == VELOCITY_COMMAND else (v, u1)

    def desired(v, u1, u2):
        return u1 + 3.0 * DT if kind == VELOCITY_COMMAND else u1 + 3.0

    return [
        ("brake_command", lambda s: cb.brake_command(*s), lambda s: ref_brake_command(cb, *s)),
        ("braking_acceleration",
         lambda s: braking_acceleration(*accel_args(*s), DT, BOUNDS.a_max, BOUNDS.j_max),
         lambda s: ref_braking_acceleration(*accel_args(*s), DT, BOUNDS.a_max, BOUNDS.j_max)),
        ("project_first_command", lambda s: cb.project_first_command(desired(*s), *s),
         lambda s: ref_project_first_command(cb, desired(*s), *s)),
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=2000, help="calls per row and implementation")
    parser.add_argument("--block", type=int, default=50,
                        help="calls in a row of one implementation (alternating call by call, each "
                             "runs in the caches the other left: the new code then looks ~2x slower)")
    args = parser.parse_args(argv)
    rows = []
    for kind in (VELOCITY_COMMAND, ACCELERATION_COMMAND):
        states = braking_states(kind)
        for name, new, ref in calls(kind):
            spent = {"new": [], "ref": []}
            for block in range(0, args.calls, args.block):
                for which, f in (("new", new), ("ref", ref)):  # alternating blocks: same load
                    for k in range(block, min(block + args.block, args.calls)):
                        state = states[k % len(states)]
                        started = time.perf_counter()
                        f(state)
                        spent[which].append(1e6 * (time.perf_counter() - started))
            rows.append((kind, name, {w: np.array(t[args.calls // 10:]) for w, t in spent.items()}))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {', '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min), "
          f"python {platform.python_version()}, numpy {np.__version__}; {args.calls} calls per cell "
          f"in blocks of {args.block} (first tenth dropped as warm-up)")
    print(f"{'kind':<14}{'function':<24}{'new p50':>10}{'new p99':>10}{'ref p50':>10}{'ref p99':>10}{'ref/new':>9}")
    for kind, name, t in rows:
        new50, ref50 = np.median(t["new"]), np.median(t["ref"])
        print(f"{kind:<14}{name:<24}{new50:>10.1f}{np.percentile(t['new'], 99):>10.1f}"
              f"{ref50:>10.1f}{np.percentile(t['ref'], 99):>10.1f}{ref50 / new50:>8.0f}x")
    print("(us per call; new: systems/mpc_qp.py, ref: the bisections, tests/test_braking_speed.py)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
