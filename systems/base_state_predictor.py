"""`BaseStatePredictor`: the base's state, measured before the command takes effect,
predicted to the moment it does.

Over a link the base's pose reaches the controller a little after it was measured, and the
command the controller computes from it reaches the base a little later still; in the
simulated loop both happen at the controller's event. Moving the measured pose on by the
measured velocity over that delay gives the MPC the pose it would have read there (exact
for the constant velocity of a velocity-commanded base between commands).
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


class BaseStatePredictor(LeafSystem):
    """Predicts the base's pose to the time its next command takes effect.

    Input port `base_state` (7): [x m, y m, theta rad, xdot m/s, ydot m/s, thetadot rad/s,
    measured at time s], W (PBDR_BASE_STATE decoded).
    Output ports `robot_pose` (3): the pose moved by the velocity over (now + delay_s -
    measured time); `robot_velocity` (3): the measured velocity. No state, no events; the
    outputs are evaluated at the controller's event.

    Args:
        delay_s: the time from the controller's event to the command's arrival at the base
            (its compute time and the link), measured: `pbdr hil` reports it.
    """

    def __init__(self, delay_s: float):
        super().__init__()
        self.set_name("BaseStatePredictor")
        self._delay_s = float(delay_s)
        self._state = self.DeclareVectorInputPort("base_state", 7)
        self.DeclareVectorOutputPort("robot_pose", 3, self._calc_pose,
                                     prerequisites_of_calc={self.time_ticket(), self._state.ticket()})
        self.DeclareVectorOutputPort("robot_velocity", 3, self._calc_velocity,
                                     prerequisites_of_calc={self._state.ticket()})

    def _calc_pose(self, context, output: BasicVector):
        s = self._state.Eval(context)
        ahead = context.get_time() + self._delay_s - s[6]
        if not (np.isfinite(ahead) and 0.0 <= ahead < 0.1):  # no state yet, or an old one
            ahead = 0.0
        output.SetFromVector(s[0:3] + s[3:6] * ahead)

    def _calc_velocity(self, context, output: BasicVector):
        output.SetFromVector(self._state.Eval(context)[3:6])
