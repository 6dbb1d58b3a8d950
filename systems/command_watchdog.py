"""`CommandWatchdog`: the base's own safety at the boundary to its controller.

Between the command link (LCM from the follower's computer) and the base's servo loops:
a fresh command passes straight through; when none has arrived for `timeout_s` (the
follower stopped, crashed, or the link is down) the base brakes to rest within its bounds,
on its own, and stays there until commands come again.
"""

import dataclasses
import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.command_bounds import CommandBounds, KinematicBounds

@dataclasses.dataclass
class WatchdogParams:
    """Settings of the watchdog (SI units).

    Attributes:
        command_kind: "velocity" or "acceleration" (what the base is sent).
        period_s: the control period: the brake's commands change this often.
        offset_s: its event offset within the period (after the follower's command is due).
        timeout_s: a command older than this is stale (default 50 ms: five 10 ms periods).
        bounds: the robot's kinematic bounds (the controller's).
    """

    command_kind: str
    period_s: float
    offset_s: float
    bounds: KinematicBounds
    timeout_s: float = 0.05


class CommandWatchdog(LeafSystem):
    """Passes fresh commands to the base, brakes it to rest when they stop.

    Input ports:
      - `command_message` (5): [u_x, u_y, u_theta, measurement_time_s, sent_time_s] as
        decoded from PBDR_COMMAND (u in the base's command units, W); NaN-free zeros with
        sent_time_s = -inf before the first message.
      - `robot_velocity` (3): the base's velocity (m/s, m/s, rad/s), W.
    Output ports:
      - `command` (3): to the base: a new command as soon as it arrives (direct
        feedthrough, no added delay; the follower keeps its commands within the bounds), the
        last one held while none is newer, the brake's command once stale.
      - `braking` (1): 1 while braking.
    Periodic discrete update every `period_s` at `offset_s`: a command is fresh when its
    sent time is at most `timeout_s` before now and it is finite (checked there, so a link
    that stops is braked at most a period after the timeout); the state keeps the last two
    applied commands (the rate bounds start from them). The brake is
    `CommandBounds.brake_command`: per axis the jerk-limited stopping profile, projected on every
    bound of the next command. The sent time is the follower's clock: the two share one
    time base (a common start in `pbdr hil`; on hardware, synchronised clocks).
    """

    def __init__(self, params: WatchdogParams):
        super().__init__()
        self.set_name("CommandWatchdog")
        self._params = params
        self._brake = CommandBounds(params.command_kind, params.period_s, params.bounds)
        self._message = self.DeclareVectorInputPort("command_message", 5)
        self._velocity = self.DeclareVectorInputPort("robot_velocity", 3)
        # state: [applied u (3), the one before (3), braking 0/1, sent time of the applied
        # command (-inf: none)]
        self._state = self.DeclareDiscreteState(np.array([0.0] * 6 + [1.0, -math.inf]))
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, params.offset_s, self._update)
        self.DeclareVectorOutputPort("command", 3, self._calc_command,
                                     prerequisites_of_calc={self.xd_ticket(), self._message.ticket()})
        self.DeclareVectorOutputPort("braking", 1, self._calc_braking, prerequisites_of_calc={self.xd_ticket()})

    def _fresh(self, context, message) -> bool:
        return bool(np.all(np.isfinite(message[:3])) and math.isfinite(message[4])
                    and context.get_time() - message[4] <= self._params.timeout_s)

    def _update(self, context, discrete_state):
        s = context.get_discrete_state(self._state).value()
        message = self._message.Eval(context)
        applied, previous = s[0:3], s[3:6]
        if not self._fresh(context, message):
            u = self._brake.brake_command(self._velocity.Eval(context), applied, previous)
            record = np.concatenate([u, applied, [1.0, -math.inf]])
        elif message[4] != s[7]:  # a new command since the last record: applied from now on
            record = np.concatenate([message[:3], applied, [0.0, message[4]]])
        else:  # no new command this period: the last one is held
            record = np.concatenate([applied, applied, [0.0, s[7]]])
        discrete_state.set_value(self._state, record)

    def _calc_command(self, context, output: BasicVector):
        s = context.get_discrete_state(self._state).value()
        message = self._message.Eval(context)
        if s[6] > 0.5 or message[4] == s[7] or not np.all(np.isfinite(message[:3])):
            output.SetFromVector(s[0:3])  # braking, or nothing new since the last record
            return
        output.SetFromVector(message[:3])  # a command newer than the last record: passed at once

    def _calc_braking(self, context, output: BasicVector):
        output.SetAtIndex(0, context.get_discrete_state(self._state).value()[6])
