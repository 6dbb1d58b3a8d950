"""What the follower controllers share: their params, ports, discrete state and periodic event.

`FollowerBase` is the LeafSystem base of `systems.mpc.FollowerMpc` and
`systems.reactive.ReactiveFollower`; a subclass implements `compute` (one period's command
from the inputs). `ControllerParams` are the controllers' own settings in SI units
(`diagrams.params.controller_params` makes them from a scenario).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Tuple

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from systems.command_bounds import CommandBounds, KinematicBounds
from systems.mpc_qp import PROFILES
from systems.omnibase import ACCELERATION_COMMAND

# Discrete state of the follower controllers: three groups, the first two read out directly
# by state output ports (no Python callback per evaluation).
#   group "command" (3): u_{k-1}, the command being applied (the `command` output);
#   group "solver_status" (STATUS_SIZE = 7, the `solver_status` output), indices below:
#       [status 0 solved / 1 fallback, update ms, iterations, control active, QP solve ms,
#       overhead ms (update - solve), active-set size];
#   group "memory": the layout below, then the subclass's own entries (`extra_state_size`).
U2 = slice(0, 3)        # u_{k-2}
VIOLATIONS = 3          # count of solver answers outside the bounds beyond tolerance (clipped)
VREF = slice(4, 7)      # acceleration level: the velocity reference, integral of the commands
STATE_SIZE = 7          # size of the memory group before the subclass's entries

# The solver_status group, what an MPC user asks of each step (acados' get_stats, OSQP's
# info): whether it solved, the update's wall time, the solver's iterations, whether the
# control was on, the solver call's wall time, the rest of the update (port reads, the QP's
# vectors, command extraction, state writes) and the number of active inequality rows.
STATUS_CODE = 0         # 0 solved, 1 fallback (brake or the plan's tail)
STATUS_UPDATE_MS = 1    # the whole periodic update [ms] (time.perf_counter)
STATUS_ITERATIONS = 2   # the solver's iterations (0: no solver call, e.g. unconstrained optimum)
STATUS_ACTIVE = 3       # 1 once the control has started
STATUS_SOLVE_MS = 4     # the QP backend's call [ms] (0: no call); <= STATUS_UPDATE_MS
STATUS_OVERHEAD_MS = 5  # STATUS_UPDATE_MS - STATUS_SOLVE_MS [ms], exactly that difference
STATUS_ACTIVE_SET = 6   # active inequality rows at the QP solution (NO_ACTIVE_SET: none used)
STATUS_SIZE = 7
# The active-set entry of a step without a QP solution (fallback, reactive follower): finite,
# as every logged output of the controller stays (analysis/fault_matrix.py checks it).
NO_ACTIVE_SET = -1.0

CONTROLLER_KINDS = ("velocity", "acceleration", "reactive", "velocity_held", "acceleration_held")
VELOCITY_STATES = ("command", "measured")
CONTROLLER_FAULTS = ("solver_fail", "nan_target")


@dataclasses.dataclass(frozen=True)
class FaultWindow:
    """A controller-side fault, active over [start_s, start_s + duration_s) of simulated time
    (`systems.faults.active`): "solver_fail" (every QP answer reported failed) or
    "nan_target" (NaN in the MPC's predicted target)."""

    kind: str
    start_s: float
    duration_s: float


@dataclasses.dataclass
class ControllerParams:
    """The follower controller's settings, SI units (angles in rad).

    kind: velocity | acceleration | reactive | velocity_held | acceleration_held (the
        "_held" kinds feed the MPC the current target repeated over the horizon);
    N, dt: horizon and control period [s]; bounds: per axis, SI;
    weight_scale, weight_decay: W_j = weight_scale / weight_decay^j I_3 (Sect. V);
    accel_cost: Sect. VII smoothing weight; solver: osqp_persistent | osqp | clarabel;
    velocity_state: the acceleration level's v_{r,k}: "command" (the integral of the
        commands) or "measured" (the base's `robot_velocity`);
    offset_s: the periodic event's offset [s]; control_start_s: commands are zero before;
    cost_scale: the program's Hessian is scaled so its largest diagonal entry is this;
    faults: controller-side `FaultWindow`s.
    """

    kind: str
    N: int
    dt: float
    bounds: KinematicBounds
    weight_scale: float = 20.0
    weight_decay: float = 2.0
    accel_cost: float = 0.0
    solver: str = "osqp_persistent"
    velocity_state: str = "command"
    offset_s: float = 0.0
    control_start_s: float = 0.0
    # Size the program's Hessian is scaled to (`systems.mpc.FollowerMpc`). With the tolerance
    # ladder, on 1900 steps of 20 s closed loops (mean OSQP iterations, velocity /
    # acceleration level): 10: 197 / -, 100: 99 / 358, 1000: 83 / 204, 10^4: 84 / 173; first
    # commands against Clarabel's: max 4e-5 / 1.3e-3 at 1000, 4e-5 / 5.9e-3 at 100,
    # 4e-5 / 2.3e-3 at 10^4 (BENCHMARKS.md).
    cost_scale: float = 1000.0
    faults: Tuple[FaultWindow, ...] = ()
    # profile: "paper" (Sect. IV-V) or "robust" (docs/CONTROL.md: even weights, Riccati
    # terminal cost, input weight from bandwidth_rad_s [rad/s], braking constraint at
    # braking_fraction of a_max).
    profile: str = "paper"
    bandwidth_rad_s: float = 7.85
    braking_fraction: float = 0.5
    # Robust profile: targets and pose predicted this far ahead, to when the command takes
    # effect (`mpc_qp.predict_to_effect`): the servo lag plus uncompensated latency [s].
    effect_delay_s: float = 0.0
    # The hold's predicted wrench in the cost (`systems.hold_cost.ForceCost`, controller.force
    # "cost"): None, or an object with hessian() and linear(pbar_h, p_r, v_r).
    force_cost: object = None

    def __post_init__(self):
        if self.kind not in CONTROLLER_KINDS:
            raise ValueError(f"unknown controller kind {self.kind!r}")
        if self.velocity_state not in VELOCITY_STATES:
            raise ValueError(f"velocity_state must be command or measured, got {self.velocity_state!r}")
        if self.profile not in PROFILES:
            raise ValueError(f"unknown controller profile {self.profile!r}")
        if not self.cost_scale > 0.0:
            raise ValueError(f"cost_scale must be > 0, got {self.cost_scale!r}")
        for fault in self.faults:
            if fault.kind not in CONTROLLER_FAULTS:
                raise ValueError(f"not a controller fault: {fault.kind!r}")


class FollowerBase(LeafSystem):
    """Ports, state and the periodic event common to the follower controllers.

    Input ports: predicted_target (3N), current_target (3), robot_pose (3), robot_velocity
    (3); output ports: command (3), solver_status (STATUS_SIZE), both state output ports (see
    `systems.mpc.FollowerMpc` for their meaning). Periodic discrete update at params.dt,
    offset params.offset_s; before params.control_start_s the command is zero.

    A subclass implements `compute(context, u1, u2, extra)` -> (u_k, status 0 / 1, solve ms
    (the solver call's wall time, 0 without one), iterations, violated, active-set size
    (NO_ACTIVE_SET without a QP solution)); `extra` is its own slice of the memory group (writable).

    Args:
        params: `ControllerParams`.
        name: the system's name.
        command_kind: what the base is sent (`systems.omnibase.VELOCITY_COMMAND` /
            `ACCELERATION_COMMAND`).
        bounds: the `CommandBounds` of that command kind (the brake fallback's).
        extra_state_size: size of the subclass's slice of the memory group.
    """

    def __init__(self, params: ControllerParams, name: str, command_kind: str,
                 bounds: CommandBounds, extra_state_size: int = 0):
        super().__init__()
        self.set_name(name)
        self._N = int(params.N)
        self._dt = float(params.dt)
        self._control_start_s = float(params.control_start_s)
        self._command_kind = command_kind
        self._command_bounds = bounds
        # Acceleration level: v_{r,k} of (19)/(25) is the integral of the applied commands
        # (the velocity reference the base's servo loops are sent, Sect. VI-B), or the
        # measured base velocity (velocity_state "measured").
        self._acceleration = command_kind == ACCELERATION_COMMAND
        self._use_reference = self._acceleration and params.velocity_state == "command"
        self._v_now = np.zeros(3)
        self._zero3 = np.zeros(3)  # read-only use: the velocity level's unused velocity
        self._predicted = self.DeclareVectorInputPort("predicted_target", 3 * self._N)
        self._current = self.DeclareVectorInputPort("current_target", 3)
        self._pose = self.DeclareVectorInputPort("robot_pose", 3)
        self._velocity = self.DeclareVectorInputPort("robot_velocity", 3)
        self._command_index = self.DeclareDiscreteState(3)
        self._status_index = self.DeclareDiscreteState(STATUS_SIZE)
        self._memory_index = self.DeclareDiscreteState(STATE_SIZE + int(extra_state_size))
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, float(params.offset_s), self._update)
        self.DeclareStateOutputPort("command", self._command_index)
        self.DeclareStateOutputPort("solver_status", self._status_index)

    @property
    def command_kind(self) -> str:
        """What the base is sent: "velocity" or "acceleration"."""
        return self._command_kind

    # -- state -------------------------------------------------------------------------

    def bound_violations(self, context) -> int:
        """How many solver answers were outside the bounds by more than the tolerance."""
        return int(context.get_discrete_state(self._memory_index).value()[VIOLATIONS])

    def set_history(self, context, u_prev1, u_prev2, velocity_reference=None) -> None:
        """Sets the last two applied commands u_{k-1} (the `command` output), u_{k-2} and,
        if given, the acceleration level's integrated velocity reference v_{r,k}."""
        context.SetDiscreteState(self._command_index, np.asarray(u_prev1, float))
        memory = context.get_discrete_state(self._memory_index).value().copy()
        memory[U2] = u_prev2
        if velocity_reference is not None:
            memory[VREF] = velocity_reference
        context.SetDiscreteState(self._memory_index, memory)

    def velocity_reference(self, context) -> np.ndarray:
        """The acceleration level's integrated velocity reference (the integral of the
        applied commands since the control start)."""
        return context.get_discrete_state(self._memory_index).value()[VREF].copy()

    # -- update ------------------------------------------------------------------------

    def _update(self, context, discrete_state):
        started = time.perf_counter()
        # Drake hands the update `discrete_state` initialised to the context's discrete state
        # (LeafSystem's dispatch copies it in before calling): the groups are read and
        # written in place through views of it, with no copy of the context's groups and no
        # set_value call.
        memory = discrete_state.get_mutable_value(self._memory_index)
        command = discrete_state.get_mutable_value(self._command_index)
        status = discrete_state.get_mutable_value(self._status_index)
        if context.get_time() < self._control_start_s - 1e-9:
            memory[U2] = 0.0
            command[:] = 0.0
            status[:] = 0.0
            return EventStatus.Succeeded()
        u1 = command.copy()
        u2 = memory[U2].copy()
        if self._use_reference:
            self._v_now[:] = memory[VREF]
        u, code, solve_ms, iterations, violated, active_set = self.compute(context, u1, u2, memory[STATE_SIZE:])
        memory[U2] = u1
        if self._acceleration:
            memory[VREF] += u * self._dt
        if violated:
            memory[VIOLATIONS] += 1.0
        command[:] = u
        # The whole update's wall time (reads, h and bounds, solve, extraction), the solver
        # call's within it, and their difference.
        update_ms = (time.perf_counter() - started) * 1e3
        status[STATUS_CODE] = code
        status[STATUS_UPDATE_MS] = update_ms
        status[STATUS_ITERATIONS] = iterations
        status[STATUS_ACTIVE] = 1.0
        status[STATUS_SOLVE_MS] = solve_ms
        status[STATUS_OVERHEAD_MS] = update_ms - solve_ms
        status[STATUS_ACTIVE_SET] = active_set
        return EventStatus.Succeeded()

    def robot_state(self, context):
        """(pose, velocity): the velocity is v_{r,k} of the acceleration level (the own
        reference or the measured one); the velocity level does not use it (zeros)."""
        pose = self._pose.Eval(context)
        if self._use_reference:
            return pose, self._v_now.copy()
        if not self._acceleration:
            return pose, self._zero3
        velocity = (np.asarray(self._velocity.Eval(context), float)
                    if self._velocity.HasValue(context) else np.zeros(3))
        return pose, velocity

    def measured_velocity(self, context) -> np.ndarray:
        """The base's measured velocity (`robot_velocity`; zeros if unconnected)."""
        if self._velocity.HasValue(context):
            return np.asarray(self._velocity.Eval(context), float)
        return np.zeros(3)

    def fallback(self, velocity, u1, u2):
        """The brake command (`CommandBounds.brake_command`) as a `compute` answer (no solver
        call, no QP solution)."""
        u = self._command_bounds.brake_command(velocity, u1, u2)
        return u, 1, 0.0, 0, False, NO_ACTIVE_SET

    def compute(self, context, u1, u2, extra):  # pragma: no cover - abstract
        raise NotImplementedError
