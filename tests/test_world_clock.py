"""The world that waits on the link between its moments (diagrams/world_clock.py)."""

import math
import threading
import time

import numpy as np
import pytest

from diagrams import load_scenario
from diagrams.hil import build_world, command_arrivals, lcm_interface, run_realtime
from diagrams.world_clock import next_moment
from systems.lcm_signal import encode


def test_the_next_moment_is_the_first_after_now_of_any_series():
    rng = np.random.default_rng(3)
    for _ in range(300):
        moments = [(float(rng.choice([0.01, 0.028, 0.005])), float(rng.uniform(0.0, 0.02)))
                   for _ in range(int(rng.integers(1, 4)))]
        t = float(rng.uniform(0.0, 1.0))
        # brute force: every moment of every series up to 2 s, the first after t
        times = [o + k * p for p, o in moments for k in range(int(2.0 / p) + 2)]
        expected = min(x for x in times if x > t + 1e-9)
        assert next_moment(t, moments) == pytest.approx(expected, abs=1e-12)
    # at a moment: the next one, not the same
    assert next_moment(0.013, [(0.01, 0.003)]) == pytest.approx(0.023)
    assert next_moment(0.0, [(0.01, 0.003)]) == pytest.approx(0.003)
    assert next_moment(0.5, []) == math.inf


def test_the_world_takes_each_command_in_when_it_arrives_and_never_before():
    """A world with hil.poll_period_s 0 against a follower's commands (one a period, each at a
    random time in its period) from a second LCM instance: each is taken in at a simulated
    time no earlier than it was sent (causal) and no later than the world's wall clock when
    it saw it; and the world steps at its events and the commands' arrivals only, no ticks."""
    url = "udpm://239.255.76.67:7697?ttl=0"
    duration_s = 1.2
    config = load_scenario("sim-velocity", ["hil.poll_period_s=0", f"sim.duration_s={duration_s}"])
    world = build_world(config, lcm_interface(url))
    assert world.intake is not None and world.moments
    monitor, arrivals = command_arrivals(world)
    sender = lcm_interface(url)
    start_at = time.time() + 0.3
    rng = np.random.default_rng(0)
    offsets = np.arange(0.1, 1.1, 0.01) + rng.uniform(0.0, 0.009, 100)
    sent = []

    def send():
        for k, offset in enumerate(offsets):
            time.sleep(max(0.0, start_at + offset - time.time()))
            wall = time.time()
            sent.append(wall)
            sender.Publish("PBDR_COMMAND", encode("PBDR_COMMAND", [0.0, 0.0, 0.0, float(k), wall - start_at],
                                                  wall - start_at).encode())

    # each hand-over: the arrivals it delivers, and the world's clock then (simulated)
    handed = []
    deliver = world.intake.deliver

    def recording_deliver(arrived_by_wall_s):
        arrived = [w for w in world.intake.pending_arrivals() if w <= arrived_by_wall_s]
        handed.append((arrived, simulator_time[0]))
        return deliver(arrived_by_wall_s)

    world.intake.deliver = recording_deliver
    simulator_time = [0.0]

    def monitor_and_clock(context):
        simulator_time[0] = context.get_time()
        monitor(context)

    thread = threading.Thread(target=send)
    thread.start()
    log = run_realtime(world, duration_s, start_at=start_at, monitor=monitor_and_clock)
    thread.join()
    wall_start = float(log["wall_start"][0])
    # the commands taken in, in order, up to the last; several handed over at once only when
    # they had all arrived before the world's clock got there (it was behind), and then the
    # newest counts. (DrakeLcm keeps one message a subscription between two looks at the
    # link: of two sent back to back by this test's thread under load the first can go.)
    taken = [int(k) for k, _, _ in arrivals]
    assert taken == sorted(set(taken)) and taken[-1] == len(offsets) - 1
    for arrived, clock_s in handed:
        assert all(w - wall_start <= clock_s + 1e-6 for w in arrived[:-1])
    assert len(taken) == sum(1 for arrived, _ in handed if arrived)
    for k, taken_at_s, seen_wall in arrivals:
        assert taken_at_s >= sent[int(k)] - wall_start - 1e-6  # not applied before it was sent
        assert taken_at_s <= seen_wall - wall_start + 1e-6  # nor after the world saw it
    # a tick every 0.2 ms (hil.poll_period_s of sim-velocity) alone would be 6000 steps
    assert log["steps"][0] < 2000
