"""A purely reactive follower (no preview): the baseline the paper contrasts MPC with (Sect. IV)."""

from __future__ import annotations

import numpy as np

from systems.follower_base import NO_ACTIVE_SET, ControllerParams, FollowerBase
from systems.lipm import wrap_angle
from systems.command_bounds import CommandBounds
from systems.omnibase import VELOCITY_COMMAND


class ReactiveFollower(FollowerBase):
    """Saturated proportional control on the current tracked frame (controller kind "reactive").

    u_k = proj( K (p_h,k - p_r,k) ), the heading error wrapped to (-pi, pi], K = `gain` [1/s]
    (default 1 / (N dt): the error time constant equals the MPC's preview window), projected
    per axis on the same velocity (16), acceleration (17) and jerk (18) bounds as the
    velocity-level MPC (`CommandBounds.project_first_command`). The command is a velocity.

    Ports, state and timing are those of `FollowerMpc` (see there): inputs `predicted_target`
    (3N, unused), `current_target` (3), `robot_pose` (3), `robot_velocity` (3, unused);
    outputs `command` (3, m/s, m/s, rad/s; zero before params.control_start_s) and
    `solver_status` (`follower_base.STATUS_SIZE` = [0 ok / 1 fallback (NaN input: brake),
    update ms, 0 iterations, active, 0 solve ms (no solver), overhead ms = update ms,
    `follower_base.NO_ACTIVE_SET` (-1: no QP)]).
    """

    def __init__(self, params: ControllerParams, gain: float | None = None):
        bounds = CommandBounds(VELOCITY_COMMAND, params.dt, params.bounds)
        super().__init__(params, "ReactiveFollower", VELOCITY_COMMAND, bounds)
        self._projection = bounds
        self._gain = float(gain) if gain is not None else 1.0 / (self._N * self._dt)

    @property
    def gain(self) -> float:
        return self._gain

    def compute(self, context, u1, u2, extra):
        pose = np.asarray(self._pose.Eval(context), float)
        target = np.asarray(self._current.Eval(context), float)
        if not (np.all(np.isfinite(target)) and np.all(np.isfinite(pose))):
            return self.fallback(np.zeros(3), u1, u2)
        error = target - pose
        error[2] = wrap_angle(error[2])
        u, _ = self._projection.project_first_command(self._gain * error, None, u1, u2)
        return u, 0, 0.0, 0, False, NO_ACTIVE_SET
