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

from systems.mpc_qp import CommandBounds, KinematicBounds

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
      - `command` (3): to the base: the received u while fresh (direct feedthrough, no
        added delay), else the brake's command.
      - `braking` (1): 1 while braking.
    Periodic discrete update every `period_s` at `offset_s`: a command is fresh when its
    sent time is at most `timeout_s` before now and it is finite; the state keeps the last
    two applied commands (the brake's rate bounds start from them). The brake is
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
        # state: [u_{k-1} (3), u_{k-2} (3), braking]
        self._state = self.DeclareDiscreteState(np.array([0.0] * 6 + [1.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, params.offset_s, self._update)
        self.DeclareVectorOutputPort("command", 3, self._calc_command,
                                     prerequisites_of_calc={self.time_ticket(), self.xd_ticket(),
                                                            self._message.ticket()})
        self.DeclareVectorOutputPort("braking", 1, self._calc_braking, prerequisites_of_calc={self.xd_ticket()})

    def _fresh(self, context, message) -> bool:
        return bool(np.all(np.isfinite(message[:3])) and math.isfinite(message[4])
                    and context.get_time() - message[4] <= self._params.timeout_s)

    def _update(self, context, discrete_state):
        s = context.get_discrete_state(self._state).value()
        message = self._message.Eval(context)
        u1, u2 = s[0:3], s[3:6]
        if self._fresh(context, message):
            u, braking = message[:3], 0.0
        else:
            u = self._brake.brake_command(self._velocity.Eval(context), u1, u2)
            braking = 1.0
        discrete_state.set_value(self._state, np.concatenate([u, u1, [braking]]))

    def _calc_command(self, context, output: BasicVector):
        s = context.get_discrete_state(self._state).value()
        message = self._message.Eval(context)
        if s[6] < 0.5 and self._fresh(context, message):
            output.SetFromVector(message[:3])
        else:
            output.SetFromVector(s[0:3])

    def _calc_braking(self, context, output: BasicVector):
        output.SetAtIndex(0, context.get_discrete_state(self._state).value()[6])
