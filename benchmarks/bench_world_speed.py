"""How much faster than real time the world side of `pbdr hil` can run: its headroom.

    .venv/bin/python benchmarks/bench_world_speed.py [--scenarios ...] [--polls 0.0002 0.001] [--seconds 3]

`pbdr hil` runs the world (leader, sensor, base with its watchdog) paced at real time, ticking
every hil.poll_period_s so that it takes in a command within that long of its arrival. A
world that can barely run at real time falls behind at the first hiccup (another process, a
slow scan) and stays behind: its samples go out late, and every command with them. This
builds the world of each scenario on an in-process `memq://` LCM (nothing arrives, so no
command is taken in: the ticks, the sensor and the base's integration are what it costs) and
simulates it unpaced, after one second of warm-up; prints simulated seconds per wall second
and simulator steps per simulated second, with the machine and its load. A script, never a
timed test.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from diagrams.hil import build_world  # noqa: E402
from diagrams.scenario import load_scenario  # noqa: E402
from diagrams.simulate import simulator_config  # noqa: E402


def world_speed(scenario: str, poll_s: float, seconds: float) -> tuple:
    """(simulated seconds per wall second, steps per simulated second) of the scenario's world."""
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    config = load_scenario(scenario, [f"sim.duration_s={seconds + 1.0}", f"hil.poll_period_s={poll_s}"])
    world = build_world(config, DrakeLcm("memq://"))
    simulator = Simulator(world.diagram)
    ApplySimulatorConfig(simulator_config(config), simulator)
    simulator.Initialize()
    simulator.AdvanceTo(1.0)
    steps = simulator.get_num_steps_taken()
    started = time.perf_counter()
    simulator.AdvanceTo(1.0 + seconds)
    wall = time.perf_counter() - started
    return seconds / wall, (simulator.get_num_steps_taken() - steps) / seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="+", default=["sim-velocity", "experiment-velocity",
                                                            "experiment-acceleration"])
    parser.add_argument("--polls", type=float, nargs="+", default=[0.0002, 0.001], help="hil.poll_period_s values [s]")
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated seconds timed per row")
    args = parser.parse_args(argv)
    rows = []
    for scenario in args.scenarios:
        for poll in args.polls:
            rows.append((scenario, poll, *world_speed(scenario, poll, args.seconds)))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f} (1 min), python {platform.python_version()}")
    print(f"{'scenario':<26}{'poll [ms]':>10}{'x real time':>13}{'steps / s':>11}")
    for scenario, poll, speed, steps in rows:
        print(f"{scenario:<26}{1000.0 * poll:>10g}{speed:>13.2f}{steps:>11.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
