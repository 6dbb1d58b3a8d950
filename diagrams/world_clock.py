"""The world's real-time loop that waits on the link between its own moments.

A world over LCM has two kinds of things to do on the wall clock: its publications (the
sensor's samples, the base state), at known moments `offset + k period`, and the commands
that arrive whenever the follower sends them. Drake's `LcmInterfaceSystem` takes messages in
only between simulator steps, so a world paced by the simulator alone must step every
`hil.poll_period_s` to see a command soon after it arrives: 1000-5000 steps a second, each
integrating the base, which leaves a Python world little headroom over real time. This loop
instead sleeps on the link until the next moment or the next command, whichever is first:

    t_next = the next moment after the world's time
    wait on the link until wall_start + t_next, or until a command arrives at wall w
    advance the simulator to t_next, or to w - wall_start (the command's arrival), and run
    the updates due there (a sample is computed at its time, before its publication's)
    hand the command to the world's subscriber: it is applied from its arrival on
    (commands that arrived while the world was behind its wall clock: the newest, from now)

The commands reach the world's `LcmSubscriberSystem` through an in-memory LCM (`memq://`,
`CommandIntake.inner`), and only once the world's clock has reached their arrival: a
subscriber that saw a command before the simulator's step to its arrival would apply it
from the start of that step, before it arrived. Events other than the publications (the
sensor's sample, the watchdog, the loggers) run inside `AdvanceTo` in their simulated-time
order, whatever the wall time: only what leaves the process has to be on time. (DrakeLcm
keeps one message a subscription between two looks at the link, as it does for
`LcmInterfaceSystem`: the loop looks at every wait, and a follower sends one a period.)
"""

import math
import time
from typing import Iterable, List, Optional, Tuple

from pydrake.lcm import DrakeLcm

# The link's wait (`HandleSubscriptions`) is in whole milliseconds and on this 2-core VM
# overshoots by 0.1-0.8 ms (p50-p90; an idle vCPU wakes late), so it ends COARSE_MARGIN_S
# before the moment; the rest is slept in steps of at most FINE_WAIT_S (a sleep that short
# overshoots by about 0.08 ms), looking at the link after each.
COARSE_MARGIN_S = 0.002
FINE_WAIT_S = 0.00025


def next_moment(t: float, moments: Iterable[Tuple[float, float]], eps_s: float = 1e-9) -> float:
    """The first of the moments offset + k period (k = 0, 1, ...) after simulated time t by
    more than eps_s; inf without moments.

    Args:
        t: the time now [s].
        moments: (period_s, offset_s) pairs, period_s > 0, 0 <= offset_s.
    """
    best = math.inf
    for period_s, offset_s in moments:
        k = max(0, math.floor((t + eps_s - offset_s) / period_s) + 1)
        best = min(best, offset_s + k * period_s)
    return best


class CommandIntake:
    """The world's side of one subscribed channel: takes its messages off the link as they
    arrive (noting the wall time) and hands them on to `inner`, the in-memory LCM the
    world's `LcmSubscriberSystem` listens on, when `deliver()` is called.

    Args:
        link: the DrakeLcm of the link (udpm://).
        channel: the channel to take in (PBDR_COMMAND).
    """

    def __init__(self, link: DrakeLcm, channel: str):
        self.link = link
        self.channel = channel
        self.inner = DrakeLcm("memq://")
        self._pending: List[Tuple[float, bytes]] = []
        link.Subscribe(channel, self._take)

    def _take(self, data: bytes) -> None:
        self._pending.append((time.time(), bytes(data)))

    def first_arrival(self) -> Optional[float]:
        """The wall time the oldest message not yet delivered arrived at; None if none."""
        return self._pending[0][0] if self._pending else None

    def pending_arrivals(self) -> List[float]:
        """The wall times the messages not yet delivered arrived at, oldest first."""
        return [wall for wall, _ in self._pending]

    def wait(self, until_wall_s: float, spin_s: float = 0.0) -> Optional[float]:
        """Waits on the link until wall time until_wall_s or a message, whichever is first.

        Args:
            until_wall_s: when to stop waiting (time.time()).
            spin_s: the last spin_s of the wait polls the link without sleeping (a CPU kept
                awake for the moment; 0: asleep throughout).

        Returns:
            the wall time the first undelivered message arrived at; None if none came.
        """
        self.link.HandleSubscriptions(0)  # what has arrived, also when the moment is past
        while not self._pending:
            remaining = until_wall_s - time.time()
            if remaining <= 0.0:
                break
            if remaining <= spin_s:
                self.link.HandleSubscriptions(0)
            elif remaining - spin_s >= COARSE_MARGIN_S + 0.001:
                self.link.HandleSubscriptions(int(1000.0 * (remaining - spin_s - COARSE_MARGIN_S)))
            else:
                time.sleep(min(FINE_WAIT_S, remaining - spin_s))
                self.link.HandleSubscriptions(0)
        return self.first_arrival()

    def deliver(self, arrived_by_wall_s: float = math.inf) -> int:
        """Hands the messages that arrived by wall time arrived_by_wall_s on to `inner`'s
        subscribers (which keep the newest); returns how many."""
        count = 0
        while count < len(self._pending) and self._pending[count][0] <= arrived_by_wall_s:
            self.inner.Publish(self.channel, self._pending[count][1])
            count += 1
        del self._pending[:count]
        if count:
            self.inner.HandleSubscriptions(0)
        return count


def advance_on_the_link(simulator, intake: CommandIntake, moments, duration_s: float, wall_start: float,
                        spin_s: float = 0.0, stopped=lambda: False) -> None:
    """Runs `simulator` (its target real-time rate 0: this loop paces it) from its time to
    duration_s, each step to the next moment (`next_moment`) or to a command's arrival,
    waiting on the link in between (the module's docstring).

    Args:
        simulator: the world's Simulator, initialised.
        intake: the `CommandIntake` its command subscriber listens through.
        moments: (period_s, offset_s) of the world's publications.
        duration_s: where it stops.
        wall_start: the wall time (time.time()) of simulated time 0.
        spin_s: `CommandIntake.wait`'s busy part before each moment.
        stopped: polled after each advance; True ends the run (a monitor's termination).
    """
    context = simulator.get_context()
    while context.get_time() < duration_s and not stopped():
        t = context.get_time()
        t_next = min(next_moment(t, moments), duration_s)
        arrived = intake.wait(wall_start + t_next, spin_s)
        target = t_next if arrived is None else min(t_next, max(t, arrived - wall_start))
        # to the moment, and its updates (the sample) run now, not at the next advance's
        # start after the next wait
        simulator.AdvanceTo(target)
        simulator.AdvancePendingEvents()
        # what arrived by then (several only when the world was behind: the newest counts)
        if intake.deliver(wall_start + target):
            # the subscriber's update is due at `target`: AdvanceTo schedules it,
            # AdvancePendingEvents runs it (and the monitor sees the command at its arrival)
            simulator.AdvanceTo(target)
            simulator.AdvancePendingEvents()
