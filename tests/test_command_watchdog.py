"""The base's watchdog (systems/command_watchdog.py): fresh commands pass unchanged; when they
stop, the base brakes to rest within every bound and stays there."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from systems.command_watchdog import CommandWatchdog, WatchdogParams
from systems.command_bounds import KinematicBounds
from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND, Omnibase

DT = 0.01
BOUNDS = KinematicBounds(np.array([1.5, 1.5, math.pi]), np.array([3.0, 3.0, 2 * math.pi]),
                         np.array([105.0, 105.0, math.radians(25200.0)]), True)  # Table IV
LAST_SENT_S = 1.0  # the last command was sent at 1 s, then nothing


class _Link(LeafSystem):
    """A follower that sends u every period, 2 ms after each k dt, until LAST_SENT_S."""

    def __init__(self, u):
        super().__init__()
        self._u = np.asarray(u, float)
        self.DeclareVectorOutputPort("message", 5, self._calc, prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output):
        sent = min(LAST_SENT_S, DT * math.floor((context.get_time() - 0.002) / DT + 1e-9) + 0.002)
        output.SetFromVector(np.r_[self._u, sent - 0.002, sent])


def _run(kind, u, duration=3.0, timeout_s=0.05):
    builder = DiagramBuilder()
    message = builder.AddSystem(_Link(u))
    # commands arrive at k dt + 2 ms, the watchdog ticks at k dt + 5 ms, the loggers sample at
    # k dt: each logged value is the one command applied over that period
    watchdog = builder.AddSystem(CommandWatchdog(WatchdogParams(kind, DT, 0.005, BOUNDS, timeout_s)))
    base = builder.AddSystem(Omnibase(kind, 0.0, [0.0, 0.0, 0.0]))
    builder.Connect(message.get_output_port(0), watchdog.GetInputPort("command_message"))
    builder.Connect(base.GetOutputPort("robot_velocity"), watchdog.GetInputPort("robot_velocity"))
    builder.Connect(watchdog.GetOutputPort("command"), base.GetInputPort("command"))
    command = LogVectorOutput(watchdog.GetOutputPort("command"), builder, DT)
    braking = LogVectorOutput(watchdog.GetOutputPort("braking"), builder, DT)
    velocity = LogVectorOutput(base.GetOutputPort("robot_velocity"), builder, DT)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    ctx = simulator.get_context()  # the root context
    logs = [logger.FindLog(ctx) for logger in (command, braking, velocity)]
    t = np.array(logs[0].sample_times())
    return t, np.array(logs[0].data()).T, np.array(logs[1].data()).T[:, 0], np.array(logs[2].data()).T


def test_a_fresh_command_passes_unchanged_and_a_stale_one_is_braked_at_the_timeout():
    u = np.array([1.0, -0.5, 0.5])
    t, command, braking, _ = _run(VELOCITY_COMMAND, u)
    fresh = (t > 0.02) & (t <= LAST_SENT_S + 0.05 - 1e-9)
    assert not braking[fresh].any() and np.allclose(command[fresh], u)
    # stale from 1.05 s: the first update after it (1.055 s) brakes
    assert braking[t >= LAST_SENT_S + 0.07].all()


@pytest.mark.parametrize("kind, u", [(VELOCITY_COMMAND, [1.0, -0.5, 0.5]), (ACCELERATION_COMMAND, [1.0, 0.5, -1.0])])
def test_the_brake_brings_the_base_to_rest_within_every_bound(kind, u):
    t, command, braking, velocity = _run(kind, np.array(u))
    after = t >= LAST_SENT_S + 0.05
    # rates of what the base is sent from the last fresh periods on (the step to u at the start
    # is the test's own command, not the brake's)
    rows = np.nonzero(after)[0][0] - 3
    c = command[rows:]
    if kind == VELOCITY_COMMAND:
        speed, accel, jerk = c, np.diff(c, axis=0) / DT, np.diff(c, n=2, axis=0) / DT**2
    else:
        speed, accel, jerk = velocity[rows:], c, np.diff(c, axis=0) / DT
    tol = 1.0 + 1e-6
    assert np.all(np.abs(speed) <= BOUNDS.v_max * tol + 1e-9)
    assert np.all(np.abs(accel) <= BOUNDS.a_max * tol + 1e-9)
    assert np.all(np.abs(jerk) <= BOUNDS.j_max * tol + 1e-9)
    # slows down: at most the speed gained while the acceleration is ramped to zero at the jerk bound
    k0 = np.nonzero(after)[0][0]
    a0 = np.abs(command[k0 - 1]) if kind == ACCELERATION_COMMAND else 0.0
    gain = a0 * a0 / (2.0 * BOUNDS.j_max) + a0 * DT
    assert np.all(np.abs(velocity[after]) <= np.abs(velocity[np.nonzero(after)[0][0]]) + gain + 1e-9)
    assert np.abs(velocity[-1]).max() < 1e-6  # at rest
    # no overshoot: each axis's velocity keeps its sign while it brakes
    v = velocity[after]
    assert np.all(v * np.sign(v[0]) >= -1e-9)
