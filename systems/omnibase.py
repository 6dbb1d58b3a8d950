"""The omnidirectional mobile base of the PBDR: a planar frame with a first-order velocity servo."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, ContinuousStateIndex, LeafSystem

VELOCITY_COMMAND = "velocity"
ACCELERATION_COMMAND = "acceleration"


class Omnibase(LeafSystem):
    """Planar omnidirectional base driven by velocity or acceleration commands (paper Sect. IV, VI).

    The real base's 1 kHz low-level loops follow the commanded velocity imperfectly (Sect. VI);
    this is modelled as a first-order velocity servo with time constant tau = servo_lag_s:

      - command_kind "velocity": v' = (u - v) / tau, pose' = v. tau = 0: ideal, v = u exactly
        (pose' = u; `robot_velocity` is then the command itself, a direct feedthrough).
      - command_kind "acceleration": the command is integrated into a velocity reference
        v_ref' = u (extra state) that the servo follows, v' = (v_ref - v) / tau, pose' = v.
        tau = 0: ideal, v' = u (no extra state).

    Continuous state: (x, y, theta, xdot, ydot, thetadot) in W (m, m, rad, m/s, m/s, rad/s),
    followed by v_ref (3, m/s, m/s, rad/s) for the lagged acceleration kind; the ideal
    velocity base (tau = 0) has the pose (x, y, theta) alone. Starts at `initial_pose` at
    rest. theta is never wrapped.

    Input port:
      - command (3): (m/s, m/s, rad/s) for "velocity", (m/s^2, m/s^2, rad/s^2) for
        "acceleration"; in W (the x, y components are world-frame, not body-frame).
    Output ports:
      - robot_pose (3): (x, y, theta) in W (m, m, rad), theta continuous.
      - robot_velocity (3): (xdot, ydot, thetadot) in W (m/s, m/s, rad/s).

    Args:
        command_kind: "velocity" or "acceleration".
        servo_lag_s: tau >= 0 [s].
        initial_pose: (x m, y m, theta rad).
    """

    def __init__(self, command_kind: str, servo_lag_s: float, initial_pose):
        super().__init__()
        if command_kind not in (VELOCITY_COMMAND, ACCELERATION_COMMAND):
            raise ValueError(f"command_kind must be 'velocity' or 'acceleration', got {command_kind!r}")
        tau = float(servo_lag_s)
        if not (math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"servo_lag_s must be >= 0, got {servo_lag_s!r}")
        pose0 = np.asarray(initial_pose, dtype=float).reshape(3)
        self.set_name("Omnibase")
        self._kind = command_kind
        self._tau = tau
        self._has_reference = command_kind == ACCELERATION_COMMAND and tau > 0.0
        self._ideal_velocity = command_kind == VELOCITY_COMMAND and tau == 0.0
        # The ideal velocity base has the pose alone as its state (its velocity is the command)
        # and `robot_pose` is then a state output port (no Python callback per evaluation).
        size = 9 if self._has_reference else (3 if self._ideal_velocity else 6)
        x0 = np.zeros(size)
        x0[:3] = pose0
        self.DeclareContinuousState(BasicVector(x0))  # all "misc" (z): pose' need not equal v
        self._xdot = np.zeros(size)
        self._command = self.DeclareVectorInputPort("command", 3)
        state = {self.all_state_ticket()}
        if self._ideal_velocity:
            self.DeclareStateOutputPort("robot_pose", ContinuousStateIndex(0))
        else:
            self.DeclareVectorOutputPort("robot_pose", 3, self._calc_pose, prerequisites_of_calc=state)
        velocity_deps = ({self.all_state_ticket(), self._command.ticket()} if self._ideal_velocity
                         else state)
        self.DeclareVectorOutputPort("robot_velocity", 3, self._calc_velocity,
                                     prerequisites_of_calc=velocity_deps)

    @property
    def command_kind(self) -> str:
        return self._kind

    @property
    def servo_lag_s(self) -> float:
        return self._tau

    @property
    def velocity_is_command(self) -> bool:
        """True for the ideal velocity base (tau = 0): `robot_velocity` is a copy of the
        `command` input at every time (a reader may take the command's source instead)."""
        return self._ideal_velocity

    def DoCalcTimeDerivatives(self, context, derivatives):
        # Called once to a few times per simulator step by the integrator (explicit Euler for
        # the ideal velocity base: once): no per-call arrays beyond the input's (the ideal
        # velocity base does not even read its state), as few Python-to-Drake calls as can be.
        xdot = self._xdot
        u = self._command.Eval(context)
        if self._ideal_velocity:
            derivatives.SetFromVector(u)  # pose' = u (the state is the pose alone)
            return
        elif self._kind == VELOCITY_COMMAND:
            x = context.get_continuous_state_vector().CopyToVector()
            xdot[0:3] = x[3:6]
            xdot[3:6] = (u - x[3:6]) / self._tau
        else:
            x = context.get_continuous_state_vector().CopyToVector()
            xdot[0:3] = x[3:6]
            if self._tau == 0.0:
                xdot[3:6] = u
            else:
                xdot[6:9] = u
                xdot[3:6] = (x[6:9] - x[3:6]) / self._tau
        derivatives.SetFromVector(xdot)

    def _calc_pose(self, context, output):
        output.SetFromVector(context.get_continuous_state_vector().CopyToVector()[0:3])

    def _calc_velocity(self, context, output):
        if self._ideal_velocity:
            output.SetFromVector(self._command.Eval(context))
        else:
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector()[3:6])


def command_kind_of_controller(kind: str) -> str:
    """The base's command kind for a `controller.kind`."""
    if kind in ("velocity", "velocity_held", "reactive"):
        return VELOCITY_COMMAND
    if kind in ("acceleration", "acceleration_held"):
        return ACCELERATION_COMMAND
    raise ValueError(f"unknown controller kind {kind!r}")


def add_omnibase(builder, *, command_kind: str, servo_lag_s: float, initial_pose) -> Omnibase:
    """Adds an Omnibase to a DiagramBuilder.

    Args:
        builder: the DiagramBuilder.
        command_kind: "velocity" or "acceleration".
        servo_lag_s: the velocity servo's time constant [s] (0: ideal).
        initial_pose: (x m, y m, theta rad) in W.

    Returns:
        The Omnibase block.
    """
    return builder.AddSystem(Omnibase(command_kind, servo_lag_s, initial_pose))
