"""What one period of the follower costs over LCM: back to back, and after the idle wait a
real-time follower has between its samples.

    .venv/bin/python benchmarks/bench_follower_period.py [--periods 1500] [--gaps 0 0.5 2 8] [--spin 1] [--solver ...]

Records the inputs of a `pbdr simulate` run of the scenario (the measured waist and feet,
their status, the base's pose and velocity), then feeds them to the follower side of
`pbdr hil` (`diagrams.hil.build_follower_side` on an in-process `memq://` LCM) as the
PBDR_MEASUREMENT and PBDR_BASE_STATE messages, one period at a time: publish, take in,
`AdvanceTo` the sample's command time (the estimator, the MPC, the command's encoding and
publication; what `run_sample_clocked` does as each sample arrives). Between periods the
process either goes straight on or sleeps `gap` ms (an 8 ms gap is a 10 ms period's idle
time); or, in the spinning rows (`--spin` ms, hil.spin_before_sample_s), sleeps `gap - spin`
ms and then polls the link without sleeping for the last `spin` ms (`diagrams.hil.LinkWait`:
the CPU awake at the sample). The gaps are interleaved period by period, so every column saw
the same machine load. Two followers are fed side by side, period by period: one as `run_sample_clocked` runs
it (after each answer its clock goes on, untimed, to `idle_lead_s` past the sample: the
period's other events, the logger's among them, done while it waits), one that leaves those
events to the next sample's `AdvanceTo`. Prints p50 / p99 of the timed `AdvanceTo` per gap
and follower, and the machine with its load. A script, never a timed test.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.runs import simulate  # noqa: E402
from diagrams.hil import LINK_POLL_S, answer_lead_s, build_follower_side, idle_lead_s, over_lcm  # noqa: E402
from diagrams.scenario import load_scenario  # noqa: E402
from systems.lcm_signal import encode  # noqa: E402


def recorded_messages(config, periods: int):
    """(PBDR_MEASUREMENT bytes, PBDR_BASE_STATE bytes, sample time) per control period of a
    simulated run, stamped as the world of `pbdr hil` would stamp them."""
    log, _, _ = simulate(scenario=config)
    lcm_config = over_lcm(config)
    delay = config.hil.publish_delay_s
    out = []
    for k in range(min(periods, len(log["t"]) - 1)):
        t_sample = k * config.controller.dt + lcm_config.sensor.offset_s
        status = log["measurement_status"][k + 1]
        values = np.concatenate([log["measured_waist_pose"][k + 1], log["measured_feet"][k + 1],
                                 [status[0], t_sample]])
        base = np.concatenate([log["robot_pose"][k + 1], log["robot_velocity"][k + 1]])
        out.append((encode("PBDR_MEASUREMENT", values, t_sample + delay).encode(),
                    encode("PBDR_BASE_STATE", list(base) + [t_sample + delay], t_sample + delay).encode(),
                    t_sample))
    return out


def main(argv=None) -> int:
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="sim-velocity")
    parser.add_argument("--periods", type=int, default=1500, help="control periods fed (after 1 s of warm-up)")
    parser.add_argument("--gaps", type=float, nargs="+", default=[0.0, 0.5, 2.0, 8.0], help="idle ms between periods")
    parser.add_argument("--spin", type=float, default=1.0,
                        help="ms of polling at the end of each gap longer than this, in extra rows (0: none)")
    parser.add_argument("--solver", default=None, help="controller.solver (default: the scenario's)")
    args = parser.parse_args(argv)
    overrides = [f"sim.duration_s={(args.periods + 200) * 0.01 + 1.0}"]
    if args.solver:
        overrides.append(f"controller.solver={args.solver}")
    config = load_scenario(args.scenario, overrides)
    messages = recorded_messages(config, args.periods + 100)
    followers = {}
    for idle in (True, False):
        lcm = DrakeLcm("memq://")
        side = build_follower_side(config, lcm)
        simulator = Simulator(side.diagram)
        simulator.Initialize()
        followers[idle] = (lcm, simulator)
    lead = config.hil.publish_delay_s + answer_lead_s(config)  # from the sample time
    idle_s = idle_lead_s(config)
    waits = [(gap, 0.0) for gap in args.gaps] + [(gap, args.spin) for gap in args.gaps if 0 < args.spin < gap]
    spent = {(gap, spin, idle): [] for gap, spin in waits for idle in followers}
    for k, (measurement, base, t_sample) in enumerate(messages):
        gap, spin = waits[k % len(waits)]
        for idle, (lcm, simulator) in (followers.items() if k % 2 else reversed(followers.items())):
            if gap > spin:
                time.sleep((gap - spin) / 1000.0)
            if spin > 0:  # the last part of the wait polling the link, as LinkWait does
                spin_until = time.time() + spin / 1000.0
                while time.time() < spin_until:
                    poll_at = time.time() + LINK_POLL_S
                    while time.time() < poll_at:
                        pass
                    lcm.HandleSubscriptions(0)
            lcm.Publish("PBDR_MEASUREMENT", measurement)
            lcm.Publish("PBDR_BASE_STATE", base)
            lcm.HandleSubscriptions(0)
            started = time.perf_counter()
            simulator.AdvanceTo(t_sample + lead)
            if k >= 100:  # the first second: warm-up
                spent[gap, spin, idle].append(1000.0 * (time.perf_counter() - started))
            if idle:
                simulator.AdvanceTo(t_sample + idle_s)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f} (1 min), python {platform.python_version()}; "
          f"{args.scenario}, solver {config.controller.solver}")
    print(f"{'idle before the sample [ms]':>28}{'of it polling [ms]':>20}{'periods':>9}  {'follower':<36}"
          f"{'p50 [ms]':>10}{'p99 [ms]':>10}")
    for (gap, spin, idle), values in spent.items():
        v = np.array(values)
        what = "period's other events while idle" if idle else "other events before the next answer"
        print(f"{gap:>28g}{spin:>20g}{len(v):>9}  {what:<36}{np.percentile(v, 50):>10.3f}"
              f"{np.percentile(v, 99):>10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
