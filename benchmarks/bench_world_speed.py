"""How much faster than real time the world side of `pbdr hil` can run: its headroom.

    .venv/bin/python benchmarks/bench_world_speed.py [--scenarios ...] [--polls 0.0002 0.001 0] [--seconds 3] [--braking]

`pbdr hil` runs the world (leader, sensor, base with its watchdog) paced at real time. With
hil.poll_period_s > 0 it ticks that often, so that Drake's LcmInterfaceSystem takes a
command in within that long of its arrival; with 0 it steps at its own events and at each
command's arrival only, waiting on the link in between (`diagrams.world_clock`). A world
that can barely run at real time falls behind at the first hiccup (another process, a slow
scan) and stays behind: its samples go out late, and every command with them. This builds
the world of each scenario on an in-process `memq://` LCM and simulates it unpaced, after
one second of warm-up, with a command arriving 3 ms after each control period's sample (a
follower's answer; `--braking`: none, the watchdog brakes every period, as after a
follower's death); prints simulated seconds per wall second and simulator steps per
simulated second, with the machine and its load. A script, never a timed test.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from diagrams.hil import build_world, over_lcm  # noqa: E402
from diagrams.scenario import load_scenario  # noqa: E402
from diagrams.simulate import simulator_config  # noqa: E402
from systems.lcm_signal import encode  # noqa: E402


def world_speed(scenario: str, poll_s: float, seconds: float, braking: bool) -> tuple:
    """(simulated seconds per wall second, steps per simulated second) of the scenario's world."""
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    config = load_scenario(scenario, [f"sim.duration_s={seconds + 2.0}", f"hil.poll_period_s={poll_s}"])
    link = DrakeLcm("memq://")
    world = build_world(config, link)
    simulator = Simulator(world.diagram)
    ApplySimulatorConfig(simulator_config(config), simulator)
    simulator.Initialize()
    dt, sample_s = config.controller.dt, over_lcm(config).sensor.offset_s

    def run_to(t_end):
        """Periods up to t_end, a command 3 ms after each period's sample (unless braking)."""
        k = int(round((simulator.get_context().get_time() - sample_s) / dt)) + 1
        while sample_s + k * dt + 0.003 <= t_end:
            t = sample_s + k * dt + 0.003
            simulator.AdvanceTo(t)
            if not braking:
                data = encode("PBDR_COMMAND", [0.0, 0.0, 0.0, t - 0.003, t], t).encode()
                if world.intake is None:  # taken in at the next tick
                    link.Publish("PBDR_COMMAND", data)
                else:  # as the link loop hands it on at its arrival
                    world.intake.inner.Publish("PBDR_COMMAND", data)
                    world.intake.inner.HandleSubscriptions(0)
                    simulator.AdvanceTo(t)
                    simulator.AdvancePendingEvents()
            k += 1
        simulator.AdvanceTo(t_end)

    run_to(1.0)
    steps = simulator.get_num_steps_taken()
    started = time.perf_counter()
    run_to(1.0 + seconds)
    wall = time.perf_counter() - started
    return seconds / wall, (simulator.get_num_steps_taken() - steps) / seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="+", default=["sim-velocity", "experiment-velocity",
                                                            "experiment-acceleration"])
    parser.add_argument("--polls", type=float, nargs="+", default=[0.0002, 0.001, 0.0], help="hil.poll_period_s values [s] (0: the world waits on the link, no ticks)")
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated seconds timed per row")
    parser.add_argument("--braking", action="store_true", help="no commands: the watchdog brakes every period")
    args = parser.parse_args(argv)
    rows = []
    for scenario in args.scenarios:
        for poll in args.polls:
            rows.append((scenario, poll, *world_speed(scenario, poll, args.seconds, args.braking)))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f} (1 min), python {platform.python_version()}; "
          + ("no commands: the watchdog brakes" if args.braking else "a command 3 ms after each sample"))
    print(f"{'scenario':<26}{'poll [ms]':>10}{'x real time':>13}{'steps / s':>11}")
    for scenario, poll, speed, steps in rows:
        print(f"{scenario:<26}{1000.0 * poll:>10g}{speed:>13.2f}{steps:>11.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
