"""What one period of the follower costs over LCM: back to back, and after the idle wait a
real-time follower has between its samples.

    .venv/bin/python benchmarks/bench_follower_period.py [--periods 1500] [--gaps 0 0.5 2 8]
        [--spin 1 [8 ...]] [--twin 1] [--compare-idle] [--solver ...]

Records the inputs of a `pbdr simulate` run of the scenario (the measured waist and feet,
their status, the base's pose and velocity), then feeds them to the follower side of
`pbdr hil` (`diagrams.hil.build_follower_side` on an in-process `memq://` LCM) as the
PBDR_MEASUREMENT and PBDR_BASE_STATE messages, one period at a time: publish, take in,
`AdvanceTo` the sample's command time (the estimator, the MPC, the command's encoding and
publication; what `run_sample_clocked` does as each sample arrives), timed; after each
answer the clock goes on, untimed, to `idle_lead_s` past the sample (the period's other
events, the logger's among them, done while it waits, as `run_sample_clocked` does).

Between periods the process waits `gap` ms (an 8 ms gap is a 10 ms period's idle time) in
one of three ways, each a row of its own:
  - asleep (`time.sleep`) for all of it;
  - asleep for `gap - spin` ms, then polling the link without sleeping for the last `spin`
    ms (`--spin`, as `diagrams.hil.LinkWait` does: the CPU awake at the sample); a spin
    equal to the gap polls through all of it, so the CPU never idles;
  - asleep, except that `--twin` ms before the sample a twin follower (built the same way,
    with its own objects, state and LCM: nothing shared with the timed one) answers the
    previous period's messages: the code paths the answer runs through, run just before it.
The rows are interleaved period by period, so every row saw the same machine load. With
`--compare-idle` (not with `--twin`) a second follower, fed side by side, leaves the period's other events to
the next sample's `AdvanceTo` instead. Prints p50 / p99 of the timed `AdvanceTo` per row,
and the machine with its load and this process's CPU affinity (run it under `taskset -c 1`
for one CPU). A script, never a timed test.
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


def _make_follower(config):
    """A follower side on an in-process LCM, initialised: (lcm, simulator)."""
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator

    lcm = DrakeLcm("memq://")
    side = build_follower_side(config, lcm)
    simulator = Simulator(side.diagram)
    simulator.Initialize()
    return lcm, simulator


def _answer(lcm, simulator, message, until_s):
    """Feeds one period's messages and advances to until_s (the sample's command time)."""
    measurement, base, _ = message
    lcm.Publish("PBDR_MEASUREMENT", measurement)
    lcm.Publish("PBDR_BASE_STATE", base)
    lcm.HandleSubscriptions(0)
    simulator.AdvanceTo(until_s)


def _poll_until(lcm, deadline: float) -> None:
    """Polls the link without sleeping until the perf_counter deadline, as `LinkWait` does:
    the clock for LINK_POLL_S, then the link once."""
    while time.perf_counter() < deadline:
        poll_at = time.perf_counter() + LINK_POLL_S
        while time.perf_counter() < poll_at:
            pass
        lcm.HandleSubscriptions(0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="sim-velocity")
    parser.add_argument("--periods", type=int, default=1500, help="control periods fed (after 1 s of warm-up)")
    parser.add_argument("--gaps", type=float, nargs="+", default=[0.0, 0.5, 2.0, 8.0], help="idle ms between periods")
    parser.add_argument("--spin", type=float, nargs="+", default=[1.0],
                        help="ms of polling at the end of each gap at least this long, in extra rows "
                             "(a value equal to a gap: polling through all of it; 0: none)")
    parser.add_argument("--twin", type=float, default=0.0,
                        help="ms before each sample at which a twin follower answers the previous "
                             "sample, in extra rows for the gaps longer than this (0: none)")
    parser.add_argument("--compare-idle", action="store_true",
                        help="also a second follower that leaves the period's other events to the next answer")
    parser.add_argument("--solver", default=None, help="controller.solver (default: the scenario's)")
    args = parser.parse_args(argv)
    if args.twin > 0 and args.compare_idle:
        parser.error("--twin and --compare-idle: one at a time (the twin answers once a period)")
    overrides = [f"sim.duration_s={(args.periods + 200) * 0.01 + 1.0}"]
    if args.solver:
        overrides.append(f"controller.solver={args.solver}")
    config = load_scenario(args.scenario, overrides)
    messages = recorded_messages(config, args.periods + 100)
    followers = {True: _make_follower(config)}
    if args.compare_idle:
        followers[False] = _make_follower(config)
    twin = _make_follower(config) if args.twin > 0 else None
    lead = config.hil.publish_delay_s + answer_lead_s(config)  # from the sample time
    idle_s = idle_lead_s(config)
    waits = [(gap, 0.0, False) for gap in args.gaps]
    waits += [(gap, spin, False) for spin in args.spin for gap in args.gaps if 0 < spin <= gap]
    waits += [(gap, 0.0, True) for gap in args.gaps if 0 < args.twin < gap]
    spent = {(gap, spin, rehearsed, idle): [] for gap, spin, rehearsed in waits for idle in followers}
    for k, message in enumerate(messages):
        gap, spin, rehearsed = waits[k % len(waits)]
        t_sample = message[2]
        for idle, (lcm, simulator) in (followers.items() if k % 2 else reversed(followers.items())):
            deadline = time.perf_counter() + gap / 1000.0
            if rehearsed and k > 0:
                time.sleep(max(0.0, deadline - args.twin / 1000.0 - time.perf_counter()))
                before = messages[k - 1]
                _answer(twin[0], twin[1], before, before[2] + lead)
                twin[1].AdvanceTo(before[2] + idle_s)
            if spin < gap:
                time.sleep(max(0.0, deadline - spin / 1000.0 - time.perf_counter()))
            _poll_until(lcm, deadline)
            started = time.perf_counter()
            _answer(lcm, simulator, message, t_sample + lead)
            if k >= 100:  # the first second: warm-up
                spent[gap, spin, rehearsed, idle].append(1000.0 * (time.perf_counter() - started))
            if idle:
                simulator.AdvanceTo(t_sample + idle_s)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f} (1 min), python {platform.python_version()}; "
          f"{args.scenario}, solver {config.controller.solver}; affinity {sorted(os.sched_getaffinity(0))}")
    print(f"{'idle before the sample [ms]':>28}{'of it polling [ms]':>20}{'twin':>6}{'periods':>9}  "
          f"{'follower':<36}{'p50 [ms]':>10}{'p99 [ms]':>10}")
    for (gap, spin, rehearsed, idle), values in spent.items():
        v = np.array(values)
        what = "period's other events while idle" if idle else "other events before the next answer"
        print(f"{gap:>28g}{spin:>20g}{'yes' if rehearsed else '-':>6}{len(v):>9}  {what:<36}"
              f"{np.percentile(v, 50):>10.3f}{np.percentile(v, 99):>10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
