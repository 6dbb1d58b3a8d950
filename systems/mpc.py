"""The follower MPC (paper Sect. IV) as a Drake LeafSystem; the QP math is in systems/mpc_qp.py.

One `MathematicalProgram` per controller, built once in the constructor (decision ubar in
R^{3N}, one quadratic cost, one linear constraint holding every bound row); each period only
its linear cost term and bounds change. With `controller.solver: osqp_persistent` one OSQP
workspace is set up once from that program's matrices and each period updates its q, l, u
and warm-starts it; with `osqp` / `clarabel` the program is updated in place and solved by
Drake's solver. Speed and the evidence behind the settings: BENCHMARKS.md (issue 6).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import time

import numpy as np
from pydrake.solvers import (
    ClarabelSolver,
    MathematicalProgram,
    OsqpSolver,
    SolverOptions,
)
from pydrake.systems.framework import EventStatus, LeafSystem

from systems.mpc_qp import AffineUpdate, KinematicBounds, MpcQp, formulation_of_kind

# Discrete state of FollowerMpc and ReactiveFollower: three groups, the first two read out
# directly by state output ports (no Python callback per evaluation).
#   group "command" (3): u_{k-1}, the command being applied (the `command` output);
#   group "solver_status" (4): [status 0 solved / 1 fallback, update ms, iterations,
#       control active] (the `solver_status` output);
#   group "memory": the layout below.
U2 = slice(0, 3)        # u_{k-2}
VIOLATIONS = 3          # count of solver answers outside the bounds beyond tolerance (clipped)
VREF = slice(4, 7)      # acceleration level: the velocity reference, integral of the commands
STATE_SIZE = 7          # size of the memory group before the fallback plan
# FollowerMpc only, after STATE_SIZE in the memory group: the last QP solution ubar (3N) and
# how many of its
# commands have been applied since (1). On a failed solve the next command of that plan is
# applied (projected on the bounds of u_k) while the plan lasts (N - 1 periods), then
# `MpcQp.brake_command`; see `FollowerMpc.step`.
FALLBACK_PLAN_TAIL = True

# A solver answer is clipped onto the bounds of u_k; if it was outside by more than this
# (in command units, m/s or m/s^2 and rad/...: ten times OSQP's eps_abs), it is counted in
# the VIOLATIONS state.
BOUND_TOLERANCE = 1e-5

# The program's bounds are the true ones shrunk by (i + 1) times this fraction of each bound
# on the rows of horizon period i (N = 10: 1 to 10 ppm, e.g. 1.5e-6 to 1.5e-5 m/s of the 1.5
# m/s velocity bound), see FollowerMpc.
BOUND_BACKOFF = 1e-6


# OSQP (ADMM) converges slowly on these ill-conditioned, jerk-coupled QPs (typically 500-3000
# iterations, a few instances over 10^4); past this cap the program is re-solved with Clarabel
# (interior point, as the paper's solver) before the brake fallback.
OSQP_MAX_ITER = 5000

# Check the unconstrained minimizer first (exact, no solver call) and solve only when it
# breaks a bound. It also keeps OSQP from printing "Polishing not needed - no active set
# detected at optimal point" (an unconditional print in OSQP 1.x's polish.c, whatever
# `verbose` says): a constrained optimum with no active row is the unconstrained one.
UNCONSTRAINED_CHECK = True

# Size the program's Hessian is scaled to (see FollowerMpc). With the tolerance ladder, on
# 1900 steps of 20 s closed loops (mean OSQP iterations, velocity / acceleration level):
# 10: 197 / -, 100: 99 / 358, 1000: 83 / 204, 10^4: 84 / 173; first commands against
# Clarabel's: max 4e-5 / 1.3e-3 at 1000, 4e-5 / 5.9e-3 at 100, 4e-5 / 2.3e-3 at 10^4.
# (Session 1, one stage: 100 cut the iterations ~2x against 1.)
COST_SCALE = 1000.0


try:
    _LIBC = ctypes.CDLL(None)
except OSError:  # pragma: no cover - no C library to flush through
    _LIBC = None
_DEVNULL_FD = None  # opened once, on the first muted solve


def _mute_c_stdout():
    """Points fd 1 (C-level stdout) at /dev/null; returns what `_unmute_c_stdout` restores.

    OSQP 1.x prints "Polishing not needed - no active set detected at optimal point" from
    polish.c whatever `verbose` says; the unconstrained check removes most cases, this
    removes the rest, so a run's stdout carries only what the project prints. Two dup2
    calls and a flush per solve (~1 us), /dev/null opened once.
    """
    global _DEVNULL_FD
    if _LIBC is None:
        return None
    if _DEVNULL_FD is None:
        _DEVNULL_FD = os.open(os.devnull, os.O_WRONLY)
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(_DEVNULL_FD, 1)
    return saved


def _unmute_c_stdout(saved) -> None:
    if saved is None:
        return
    _LIBC.fflush(None)
    os.dup2(saved, 1)
    os.close(saved)


@contextlib.contextmanager
def _quiet_c_stdout():
    """`_mute_c_stdout` for the duration of a with block."""
    saved = _mute_c_stdout()
    try:
        yield
    finally:
        _unmute_c_stdout(saved)


def clarabel_options(solver_id) -> SolverOptions:
    options = SolverOptions()
    for name, value in (("tol_gap_abs", 1e-9), ("tol_gap_rel", 1e-9), ("tol_feas", 1e-9)):
        options.SetOption(solver_id, name, value)
    return options


# OSQP 1.x settings shared by both OSQP paths (Drake's option names are OSQP's own).
OSQP_SETTINGS = dict(
    eps_abs=1e-6,
    eps_rel=1e-6,
    rho=1.0,
    max_iter=OSQP_MAX_ITER,
    polishing=1,
    # Iterative refinement steps of the polish: 2 does as well as 5 here (same iterations and
    # first commands to 1.6e-6 of Clarabel's over 600 closed-loop steps) for 6% fewer
    # instructions a solve (valgrind: 1.63 vs 1.74 million); 0 doubles the iterations (the
    # polish then misses the final eps and the ladder goes on).
    polish_refine_iter=2,
    adaptive_rho=1,
    verbose=0,
)


# The persistent path's tolerance ladder (`_PersistentOsqp`): solve to 1e-3 and polish; if
# the polish does not land within OSQP_SETTINGS' eps (the active set was not identified yet),
# go on from that iterate to 1e-4 and polish again, then 1e-5, then the final eps. Every
# answer is either a polished active-set solution within the final eps or a final-eps ADMM
# solution, as a single solve at that eps would give. On 1900 closed-loop steps of
# sim-velocity (cost scale 100) this takes 99 iterations a step on average where one stage
# takes 177 and the session-1 two stages (1e-3, 1e-6) 139 (83 with COST_SCALE 1000), at the
# same first-command accuracy against Clarabel (BENCHMARKS.md).
OSQP_EPS_LADDER = (1e-3, 1e-4, 1e-5)
# A polish is accepted only if it satisfies every row to this (and the dual residual to the
# final eps): a right active set is met to rounding (median 6e-17 on closed-loop steps), so
# this turns away only wrong active sets, whose small violations would otherwise carry into
# the next period's rate bounds (an interval of u_k empty by 1e-8 after riding v_max).
POLISH_PRIMAL_TOLERANCE = 1e-9


def osqp_options(solver_id) -> SolverOptions:
    """`OSQP_SETTINGS` as Drake SolverOptions for OsqpSolver."""
    options = SolverOptions()
    for name, value in OSQP_SETTINGS.items():
        options.SetOption(solver_id, name, value)
    return options


class _CommandSystemBase(LeafSystem):
    """Ports, state and the periodic event common to the follower controllers."""

    def __init__(self, config, name: str, command_formulation: str):
        super().__init__()
        c = config.controller
        self.set_name(name)
        self._N = int(c.N)
        self._dt = float(c.dt)
        self._control_start_s = float(config.sim.control_start_s)
        self._formulation = command_formulation
        # Acceleration level: v_{r,k} of (19)/(25) is the integral of the applied commands
        # (the velocity reference the base's servo loops are sent, Sect. VI-B), or the
        # measured base velocity (controller.velocity_state "measured").
        self._use_reference = (command_formulation == "acceleration"
                               and getattr(c, "velocity_state", "command") == "command")
        self._v_now = np.zeros(3)
        self._zero3 = np.zeros(3)  # read-only use: the velocity level's unused velocity
        self._qp_bounds = MpcQp(command_formulation, self._N, self._dt,
                                KinematicBounds.from_config(c), weight_scale=c.weight_scale,
                                accel_cost=c.accel_cost, weight_decay=c.weight_decay)
        self._predicted = self.DeclareVectorInputPort("predicted_target", 3 * self._N)
        self._current = self.DeclareVectorInputPort("current_target", 3)
        self._pose = self.DeclareVectorInputPort("robot_pose", 3)
        self._velocity = self.DeclareVectorInputPort("robot_velocity", 3)
        self._command_index = self.DeclareDiscreteState(3)
        self._status_index = self.DeclareDiscreteState(4)
        self._memory_index = self.DeclareDiscreteState(STATE_SIZE + self._extra_state_size())
        self._status = np.zeros(4)
        self.DeclarePeriodicDiscreteUpdateEvent(self._dt, float(c.offset_s), self._update)
        self.DeclareStateOutputPort("command", self._command_index)
        self.DeclareStateOutputPort("solver_status", self._status_index)

    # -- state -------------------------------------------------------------------------

    def bound_violations(self, context) -> int:
        """How many solver answers were outside the bounds by more than BOUND_TOLERANCE."""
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

    # -- update ------------------------------------------------------------------------

    def _update(self, context, discrete_state):
        started = time.perf_counter()
        memory = context.get_discrete_state(self._memory_index).value().copy()
        status = self._status
        if context.get_time() < self._control_start_s - 1e-9:
            memory[U2] = 0.0
            status[:] = 0.0
            discrete_state.set_value(self._command_index, status[:3])
            discrete_state.set_value(self._status_index, status)
            discrete_state.set_value(self._memory_index, memory)
            return EventStatus.Succeeded()
        u1 = context.get_discrete_state(self._command_index).value().copy()
        u2 = memory[U2].copy()
        self._v_now[:] = memory[VREF]
        u, code, _, iterations, violated = self._compute(context, u1, u2, memory[STATE_SIZE:])
        memory[U2] = u1
        if self._formulation == "acceleration":
            memory[VREF] += u * self._dt
        if violated:
            memory[VIOLATIONS] += 1.0
        discrete_state.set_value(self._command_index, u)
        discrete_state.set_value(self._memory_index, memory)
        # The whole update's wall time (reads, h and bounds, solve, extraction), not the
        # solver's alone.
        status[0] = code
        status[1] = (time.perf_counter() - started) * 1e3
        status[2] = iterations
        status[3] = 1.0
        discrete_state.set_value(self._status_index, status)
        return EventStatus.Succeeded()

    def _robot_state(self, context):
        """(pose, velocity): the velocity is v_{r,k} of the acceleration level (the own
        reference or the measured one); the velocity level does not use it (zeros)."""
        pose = self._pose.Eval(context)
        if self._use_reference:
            return pose, self._v_now.copy()
        if self._formulation != "acceleration":
            return pose, self._zero3
        velocity = (np.asarray(self._velocity.Eval(context), float)
                    if self._velocity.HasValue(context) else np.zeros(3))
        return pose, velocity

    def _fallback(self, velocity, u1, u2, started):
        u = self._qp_bounds.brake_command(velocity, u1, u2)
        return u, 1, (time.perf_counter() - started) * 1e3, 0, False

    def _compute(self, context, u1, u2, extra=None):  # pragma: no cover - abstract
        raise NotImplementedError

    def _extra_state_size(self) -> int:
        return 0


class FollowerMpc(_CommandSystemBase):
    """The MPC follower of paper Sect. IV, velocity (IV-B) or acceleration (IV-C) level.

    `config.controller.kind`:
      - "velocity" / "acceleration": tracks `predicted_target` (the predictor's p_h over the
        horizon);
      - "velocity_held" / "acceleration_held": the same MPC fed `current_target` repeated N
        times (no prediction), for comparison.

    Input ports (all in the world frame W, headings continuous):
      - predicted_target (3N): p_h at t_k + dt .. t_k + N dt, [x1, y1, th1, x2, ...] (m, rad).
      - current_target (3): p_h at t_k (m, m, rad).
      - robot_pose (3): (x, y, theta) of the base (m, m, rad).
      - robot_velocity (3): (xdot, ydot, thetadot) (m/s, m/s, rad/s); the acceleration
        level's v_{r,k} of (19) when controller.velocity_state is "measured". By default
        ("command") v_{r,k} is the velocity reference the controller itself integrates from
        its commands (what the base's servo loops are sent, Sect. VI-B), so bounds (25) hold
        on what is commanded even when the servo lags.
    Output ports (from the discrete state: no direct feedthrough):
      - command (3): u_k, velocity (m/s, m/s, rad/s) or acceleration (m/s^2, m/s^2, rad/s^2)
        by kind; zero before `sim.control_start_s`.
      - solver_status (4): [status 0 solved / 1 fallback, update time ms (the whole periodic
        update: input reads, h and bounds, solve, command extraction; time.perf_counter),
        iterations, control active 0/1].

    Periodic discrete update at controller.dt, offset controller.offset_s. Discrete state,
    three groups: u_{k-1} (3, the `command` output), solver_status (4, its output), and the
    memory [u_{k-2} (3), bound-violation count (1), velocity reference (3, acceleration
    level), fallback plan (3N + 1)]; both outputs are state output ports. The first
    command of the QP solution is clipped onto the bounds of u_k (tiny solver violations);
    violations beyond `BOUND_TOLERANCE` are counted (`bound_violations(context)`). If the
    inputs hold NaN or the solver fails, the command is `MpcQp.brake_command` (every bound
    on u_k respected, braking at the allowed deceleration/jerk) and status is 1.

    Solver from controller.solver:
      - "osqp": Drake's OsqpSolver on the program, updated in place each period (Drake sets
        up a new OSQP workspace on every Solve: no warm start);
      - "osqp_persistent": one OSQP workspace (the `osqp` package) set up once from the same
        program's Hessian and constraint matrix; each period only q, l, u are updated and
        the solve is warm-started from the previous solution shifted one period (primal and
        dual). Falls back to Drake's OsqpSolver if the package is missing;
      - "clarabel": Drake's ClarabelSolver (interior point).
    Both OSQP paths use the same settings (`OSQP_SETTINGS`). When OSQP fails (e.g. its
    iteration cap `OSQP_MAX_ITER`), the same program is re-solved with Clarabel; only if
    that fails too does the brake fallback run. The reported iterations are then the sum of
    both solvers'. The program's cost is the paper's times a positive constant
    (`COST_SCALE`), which leaves the minimizer unchanged; its bounds are the paper's shrunk
    by 1-10 ppm along the horizon (`BOUND_BACKOFF`), so that solver rounding never carries a
    sent command outside the true bounds, onto which the command is clipped. The persistent
    workspace's warm start is the only memory outside the Context: it changes a solution
    only within the solver tolerance.

    The update's vectors come from precomputed affine maps (`mpc_qp.AffineUpdate`) into
    preallocated buffers; on the persistent path the program's coefficients are written only
    when it is asked for (`program`) or re-solved by Clarabel.
    """

    def __init__(self, config):
        kind = config.controller.kind
        if kind == "reactive":
            raise ValueError("controller.kind 'reactive' is ReactiveFollower, not FollowerMpc")
        formulation = formulation_of_kind(kind)
        super().__init__(config, "FollowerMpc", formulation)
        self._held = kind.endswith("_held")
        self._qp = self._qp_bounds
        n = 3 * self._N
        # Scale of the program's cost: a positive factor, so the minimizer is (15)/(24)'s.
        # The Hessian's largest diagonal entry is brought to COST_SCALE (W~ is O(dt^2) at the
        # velocity level, O(dt^4) at the acceleration level), which makes the absolute solver
        # tolerances meaningful and OSQP converge in fewer iterations.
        self._cost_scale = COST_SCALE / max(float(np.max(np.diag(self._qp.hessian))), 1e-300)
        self._hessian = self._cost_scale * self._qp.hessian
        self._prog = MathematicalProgram()
        self._u = self._prog.NewContinuousVariables(n, "ubar")
        lo, up = self._qp.constraint_bounds(np.zeros(3), np.zeros(3), np.zeros(3))
        self._cost = self._prog.AddQuadraticCost(self._hessian, np.zeros(n), 0.0, self._u,
                                                 is_convex=True)
        self._constraint = self._prog.AddLinearConstraint(self._qp.A, lo, up, self._u)

        # Affine maps of the update (h and the bounds from the inputs), cost scale folded in,
        # and the buffers they are evaluated into.
        maps = AffineUpdate.of(self._qp)
        self._H_target = np.ascontiguousarray(self._cost_scale * maps.H_target)
        self._H_state = np.ascontiguousarray(self._cost_scale * maps.H_state)
        self._B_state = np.ascontiguousarray(maps.B_state)
        # Bounds backed off along the horizon: the program's rows of period i are the true
        # bounds (symmetric, +-b) shrunk by (i + 1) BOUND_BACKOFF b. Optimal plans ride the
        # corners of the bounds exactly (full acceleration into v_max, braked at the jerk
        # bound to meet it): with the true bounds, a solution rounded 1e-9 past a corner
        # makes the next period's rate rows demand more than v_max (an empty set of u_k, a
        # sent command outside a bound by ~1e-6); with one uniform back-off the next
        # program is feasible only by the rounding (OSQP and Clarabel then fail). Shrinking
        # more with i leaves the previous plan, shifted, BOUND_BACKOFF b of slack in every
        # row (the standard constraint tightening for recursive feasibility). The command
        # is clipped onto the true bounds of u_k (`step`).
        half_width = 0.5 * (maps.upper0 - maps.lower0)
        period = (np.arange(len(half_width)) % (3 * self._N)) // 3  # row's horizon index
        self._backoff = (BOUND_BACKOFF * (period + 1.0)
                         * np.where(np.isfinite(half_width), half_width, 0.0))
        self._lower0 = maps.lower0 + self._backoff
        self._upper0 = maps.upper0 - self._backoff
        m = self._qp.A.shape[0]
        # One buffer (target (3N), then the state s = (p_r, v_r, u_{k-1}, u_{k-2})) and one
        # matrix, so that h is a single product; lower and upper are the halves of one buffer
        # written by a single product too (a period's update is a few numpy calls).
        self._ts = np.zeros(n + 12)
        self._target = self._ts[:n]
        self._s = self._ts[n:]
        self._H_ts = np.ascontiguousarray(np.hstack([self._H_target, self._H_state]))
        self._dth = np.zeros(self._N)
        self._h = np.zeros(n)
        self._bounds0 = np.concatenate([self._lower0, self._upper0])
        self._B2 = np.ascontiguousarray(np.vstack([self._B_state, self._B_state]))
        self._bounds = np.zeros(2 * m)
        self._lo = self._bounds[:m]
        self._up = self._bounds[m:]
        # Interval of u_k under the true bounds: the rows of A on u_k alone (one per type and
        # axis) divided by their coefficient, an affine map of s.
        self._first_rows, self._first_coef = _first_command_rows(self._qp.A)
        rows, coef = self._first_rows.reshape(-1), self._first_coef.reshape(-1)
        first_map = self._B_state[rows] / coef[:, None]
        self._first_F2 = np.ascontiguousarray(np.vstack([first_map, first_map]))
        self._first_c2 = np.concatenate([maps.lower0[rows] / coef, maps.upper0[rows] / coef])
        self._first_buf = np.zeros(2 * len(rows))
        self._first_view = self._first_buf.reshape(2, -1, 3)
        # The unconstrained minimizer -hessian^-1 h: the program's exact solution whenever it
        # satisfies every row (the QP is strictly convex), found without a solver.
        self._neg_inverse = -np.linalg.inv(self._hessian)
        self._neg_inverse = 0.5 * (self._neg_inverse + self._neg_inverse.T)
        self._A = np.ascontiguousarray(self._qp.A)
        self._x_free = np.zeros(n)
        self._Ax = np.zeros(m)
        self._program_stale = False
        self.input_trace = None  # a list to append (target, pose, velocity, u1, u2) to, or None
        # Injected controller faults (issue 8, systems/faults.py): "solver_fail" (every solver
        # answer discarded, as when OSQP hits its iteration cap and Clarabel fails too) and
        # "nan_target" (NaN in the predicted target).
        self._faults = [f for f in getattr(config.sensor, "faults", [])
                        if f.kind in ("solver_fail", "nan_target")]
        self.force_solver_failure = False  # tests: every solve reported as failed

        solver_name = config.controller.solver
        self._persistent = None
        self._retry = None
        if solver_name == "clarabel":
            self._solver = ClarabelSolver()
            self._options = clarabel_options(self._solver.id())
        else:
            self._retry = ClarabelSolver()
            self._retry_options = clarabel_options(self._retry.id())
            self._solver = OsqpSolver()
            self._options = osqp_options(self._solver.id())
            if solver_name == "osqp_persistent":
                self._persistent = _PersistentOsqp.from_program(self._prog, self._u, self._N,
                                                                first_eps=OSQP_EPS_LADDER)

    @property
    def qp(self) -> MpcQp:
        """The QP formulation (constant matrices) this controller solves."""
        return self._qp

    @property
    def program(self) -> MathematicalProgram:
        """The program built once in the constructor, with the last period's coefficients."""
        self._sync_program()
        return self._prog

    @property
    def solver_name(self) -> str:
        """"osqp_persistent" if the persistent workspace is in use, else the Drake solver's."""
        return "osqp_persistent" if self._persistent is not None else self._solver.solver_id().name()

    def _extra_state_size(self) -> int:
        return 3 * self._N + 1  # the plan of the fallback (FALLBACK_PLAN_TAIL)

    def _compute(self, context, u1, u2, extra=None):
        started = time.perf_counter()
        pose, velocity = self._robot_state(context)
        if self._held:
            target = np.tile(np.asarray(self._current.Eval(context), float), self._N)
        else:
            target = np.asarray(self._predicted.Eval(context), float)
        injected = self.force_solver_failure
        if self._faults:
            from systems.faults import active

            now = active(self._faults, context.get_time())
            if any(f.kind == "nan_target" for f in now):
                target = np.full_like(target, np.nan)
            injected = injected or any(f.kind == "solver_fail" for f in now)
        if self.input_trace is not None:
            self.input_trace.append((target.copy(), pose.copy(), velocity.copy(), u1.copy(), u2.copy()))
        forced, self.force_solver_failure = self.force_solver_failure, injected
        try:
            u, status, iterations, violated = self.step(target, pose, velocity, u1, u2, plan=extra)
        finally:
            self.force_solver_failure = forced
        return u, status, (time.perf_counter() - started) * 1e3, iterations, violated

    def step(self, target, pose, velocity, u1, u2, plan=None):
        """One period's command from its inputs: the update's code path after the port reads.

        Args: predicted targets pbar_h (3N, headings continuous or wrapped: unwrapped here
        next to the robot's), robot pose (3), robot velocity (3), u_{k-1}, u_{k-2} (3 each);
        plan: None, or the (3N + 1,) fallback plan (the memory group after STATE_SIZE),
        updated in place: a solved period stores its solution, a failed one applies the
        plan's next command (projected on the bounds of u_k: the plan was feasible from the
        commands applied since, so this is at most a clip) while it lasts, then brakes.
        Returns: (u_k (3,), status 0 solved / 1 fallback, iterations, violated) where
        violated tells whether the solver's u_k left the bounds by more than BOUND_TOLERANCE.
        The fallback (NaN or infinite inputs, solver failure or iteration cap, an empty set
        of u_k: an infeasible start) always satisfies the rate bounds on u_k, and the velocity
        bound too unless the velocity already exceeds it (then it brakes back at the allowed
        deceleration and jerk; `MpcQp.project_first_command`).
        """
        if not isinstance(velocity, np.ndarray):
            velocity = np.asarray(velocity, float)
        self._fill(target, pose, velocity, u1, u2)
        # One finite test for all inputs (side by side in one buffer): NaN and inf propagate
        # into the sum.
        if not math.isfinite(float(self._ts.sum())):
            velocity = np.where(np.isfinite(velocity), velocity, 0.0)
            return self._brake(velocity, u1, u2, plan)
        self._products()
        ubar, ok, iterations = self._solve(self._h, self._lo, self._up)
        if self.force_solver_failure:
            ok = False
        if not ok or not math.isfinite(float(ubar.sum())):
            return self._brake(velocity, u1, u2, plan)
        # Interval of u_k: the rows of A that involve u_k alone (one per type and axis).
        lo0, up0 = self._first_interval()
        gap = lo0 - up0
        widest = gap.max()
        if widest > BOUND_TOLERANCE:
            # A solver reporting success on an empty set of u_k: not to be trusted.
            return self._brake(velocity, u1, u2, plan)
        # Onto the interval, axis by axis; an interval empty by rounding (0 < gap <= the
        # tolerance): its midpoint, which misses each end by half the rounding.
        u0 = np.minimum(np.maximum(ubar[:3], lo0), up0)
        if widest > 0.0:
            u0 = np.where(gap > 0.0, 0.5 * (lo0 + up0), u0)
        outside = float(np.abs(u0 - ubar[:3]).max())
        if plan is not None:
            plan[:-1] = ubar
            plan[-1] = 1.0
        return u0, 0, iterations, outside > BOUND_TOLERANCE

    def _first_interval(self):
        """(lower, upper) of u_k under the true bounds, from this period's loaded rows (the
        rows of A that involve u_k alone, one per constraint type and axis)."""
        np.dot(self._first_F2, self._s, out=self._first_buf)
        self._first_buf += self._first_c2
        view = self._first_view
        return view[0].max(axis=0), view[1].min(axis=0)

    def _brake(self, velocity, u1, u2, plan=None):
        qp = self._qp_bounds
        if plan is not None:
            j = int(plan[-1])
            if FALLBACK_PLAN_TAIL and 1 <= j < self._N and np.isfinite(plan[3 * j:3 * j + 3]).all():
                plan[-1] = j + 1.0
                return qp.project_first_command(plan[3 * j:3 * j + 3], velocity, u1, u2)[0], 1, 0, False
            plan[-1] = float(self._N)  # used up (or none): brake from here on
        return qp.brake_command(velocity, u1, u2), 1, 0, False

    def _load(self, target, pose, velocity, u1, u2, unwrap=True):
        """h, lower and upper of this period into the buffers (headings unwrapped unless
        told otherwise)."""
        self._fill(target, pose, velocity, u1, u2, unwrap)
        self._products()

    def _fill(self, target, pose, velocity, u1, u2, unwrap=True):
        """The inputs into the target and state buffer (headings unwrapped unless told
        otherwise)."""
        t = self._target
        t[:] = target
        if unwrap:
            # `unwrap_headings`, vectorized: the first heading next to the robot's, each next
            # one next to its predecessor (nothing to do when they already are, the usual case).
            th = t[2::3]
            d = self._dth
            d[0] = th[0] - pose[2]
            np.subtract(th[1:], th[:-1], out=d[1:])
            if np.abs(d).max() >= np.pi:
                np.mod(np.pi - d, 2.0 * np.pi, out=d)           # wrap_angle(d) = pi - this
                np.subtract(np.pi, d, out=d)
                np.cumsum(d, out=th)
                th += pose[2]
        np.concatenate((pose, velocity, u1, u2), out=self._s)

    def _products(self):
        """h, lower and upper from the filled buffer."""
        np.dot(self._H_ts, self._ts, out=self._h)
        np.dot(self._B2, self._s, out=self._bounds)
        self._bounds += self._bounds0
        self._program_stale = True

    def _sync_program(self):
        """Writes the buffered h and bounds into the program's cost and constraint."""
        if self._program_stale:
            self._cost.evaluator().UpdateCoefficients(self._hessian, self._h, 0.0, is_convex=True)
            self._constraint.evaluator().set_bounds(self._lo, self._up)
            self._program_stale = False

    def solve_qp(self, p_h_bar, pose, velocity, u_prev1, u_prev2):
        """Updates the program's vectors for this state and solves it.

        Args: pbar_h (3N, headings as given: no unwrapping here), robot pose (3), robot
        velocity (3), last two applied commands u_{k-1}, u_{k-2} (3 each).
        Returns: (ubar (3N,), success, iterations), ubar unclipped.
        """
        self._load(np.asarray(p_h_bar, float), np.asarray(pose, float), np.asarray(velocity, float),
                   np.asarray(u_prev1, float), np.asarray(u_prev2, float), unwrap=False)
        return self._solve(self._h, self._lo, self._up)

    def _solve(self, h, lo, up):
        """(ubar, success, iterations) of the current program: the unconstrained minimizer if
        it is feasible (0 iterations), else OSQP, then Clarabel on failure."""
        if UNCONSTRAINED_CHECK:
            np.dot(self._neg_inverse, h, out=self._x_free)
            np.dot(self._A, self._x_free, out=self._Ax)
            if (self._Ax >= lo).all() and (self._Ax <= up).all():
                ubar = self._x_free.copy()
                if self._persistent is not None:
                    self._persistent.warm(ubar)
                return ubar, True, 0
        if self._persistent is not None:
            ubar, ok, iterations = self._persistent.solve(h, lo, up)
        else:
            self._sync_program()
            ubar, ok, iterations = self._run(self._solver, self._options)
        if not ok and self._retry is not None:
            self._sync_program()
            ubar, ok, more = self._run(self._retry, self._retry_options)
            iterations += more
            if ok and self._persistent is not None:
                self._persistent.reset()
        return ubar, ok, iterations

    def _run(self, solver, options):
        with _quiet_c_stdout():
            result = solver.Solve(self._prog, None, options)
        details = result.get_solver_details()
        iterations = getattr(details, "iter", getattr(details, "iterations", 0))
        return result.GetSolution(self._u), result.is_success(), int(iterations)


def _first_command_rows(A):
    """Rows of A that involve u_k (the first 3 columns) alone, one per constraint type and
    axis: (indices (types, 3), positive coefficients (types, 3)); the interval of u_k is the
    intersection of lower/coef .. upper/coef over the types (`MpcQp.first_command_interval`)."""
    n = A.shape[1]
    rows = [i for i in range(A.shape[0])
            if not A[i, 3:n].any() and np.count_nonzero(A[i, :3]) == 1]
    rows = np.array(rows).reshape(-1, 3)
    axes = np.argmax(A[rows, :3] != 0, axis=2)
    if not (axes == np.arange(3)).all():
        raise AssertionError("constraint rows on u_k not ordered by axis")
    coef = np.take_along_axis(A[rows, :3], axes[..., None], axis=2)[..., 0]
    if (coef <= 0).any():
        raise AssertionError("non-positive coefficient on u_k")
    return rows, coef


class _PersistentOsqp:
    """One OSQP workspace set up from a program's matrices; each solve updates q, l, u and
    warm-starts from the previous solution shifted one period (primal and dual).

    The program must hold exactly one quadratic cost and one linear constraint, both on all
    of its decision variables in order (what `FollowerMpc` builds). The decision vector is
    N blocks of 3 (one per period), and every constraint block of 3N rows is ordered by
    period, so "shifted one period" drops the first block and repeats the last.

    Tolerance ladder (`first_eps`: one eps or an increasing-accuracy sequence of them, e.g.
    `OSQP_EPS_LADDER`): each solve runs to the first eps and polishes; if the polish does
    not succeed with residuals within the settings' eps_abs (the active set was not
    identified), it continues from that iterate (OSQP warm-starts from it) to the next eps
    and polishes again, and finally to the settings' eps. So every answer is either
    polished (exact on its active set, within the final eps) or converged to the settings'
    eps, as a single solve at that eps would be, at fewer iterations (BENCHMARKS.md).
    """

    def __init__(self, solver, n, m, N, first_eps=None):
        self._solver = solver
        self._x_shift = _shift_index(n, 3)
        self._y_shift = np.concatenate([b * 3 * N + _shift_index(3 * N, 3) for b in range(m // (3 * N))])
        self._zero_x, self._zero_y = np.zeros(n), np.zeros(m)
        self._x = None
        self._y = None
        # "shifted" (default), "previous" (OSQP's own: the last solution as is) or "cold".
        self.shift = "shifted"
        # The extension object behind `osqp.OSQP`: its update/solve skip the Python wrapper's
        # per-call copies and info namespace (tens of us a step).
        ext = getattr(solver, "_solver", None)
        needed = ("update_data_vec", "solve", "solution", "info", "warm_start", "update_settings")
        self._ext = ext if all(hasattr(ext, a) for a in needed) else None
        final = solver.settings
        self._eps = float(final.eps_abs)
        self._stages = []  # settings objects, loosest first; the last one is the final eps
        if first_eps is not None and self._ext is not None:
            ladder = [first_eps] if np.isscalar(first_eps) else list(first_eps)
            for eps in ladder:
                if eps > final.eps_abs:
                    stage = _copy_settings(final)
                    stage.eps_abs = max(final.eps_abs, eps)
                    stage.eps_rel = max(final.eps_rel, eps)
                    self._stages.append(stage)
            self._stages.append(_copy_settings(final))
            self._ext.update_settings(self._stages[0])

    @staticmethod
    def from_program(prog, u, N, settings=None, first_eps=None):
        try:
            import osqp
            import scipy.sparse as sp
        except ImportError:  # pragma: no cover
            return None
        costs, constraints = prog.quadratic_costs(), prog.linear_constraints()
        if (len(costs) != 1 or len(constraints) != 1 or len(prog.GetAllConstraints()) != 1
                or len(prog.GetAllCosts()) != 1):
            raise ValueError("the persistent OSQP path needs one quadratic cost and one linear constraint")
        n = prog.num_vars()
        for binding in (costs[0], constraints[0]):
            if list(prog.FindDecisionVariableIndices(binding.variables())) != list(range(n)):
                raise ValueError("cost and constraint must be on all decision variables, in order")
        cost, constraint = costs[0].evaluator(), constraints[0].evaluator()
        P = sp.triu(sp.csc_matrix(cost.Q()), format="csc")
        A = sp.csc_matrix(constraint.get_sparse_A())
        m = A.shape[0]
        if m % (3 * N):
            raise ValueError("constraint rows are not blocks of 3N")
        solver = osqp.OSQP()
        solver.setup(P=P, q=np.asarray(cost.b(), float), A=A, l=np.asarray(constraint.lower_bound(), float),
                     u=np.asarray(constraint.upper_bound(), float), **(settings or OSQP_SETTINGS))
        return _PersistentOsqp(solver, n, m, N, first_eps)

    def reset(self):
        """Forget the warm start (after a solution from elsewhere)."""
        self._x = self._y = None

    def warm(self, x, y=None):
        """The next solve starts from (x, y) shifted (e.g. an exact solution found elsewhere)."""
        self._x = x
        self._y = self._zero_y if y is None else y

    def solve(self, q, lo, up):
        """(x, solved, iterations) for new q, l, u."""
        ext = self._ext
        if ext is None:  # pragma: no cover - other osqp versions: the public API
            self._solver.update(q=q, l=lo, u=up)
            if self._x is not None and self.shift == "shifted":
                self._solver.warm_start(x=self._x[self._x_shift], y=self._y[self._y_shift])
            with _quiet_c_stdout():
                result = self._solver.solve(raise_error=False)
            ok = result.info.status_val == 1
            self._x, self._y = (result.x, result.y) if ok else (None, None)
            return np.asarray(result.x, float), ok, int(result.info.iter)
        ext.update_data_vec(q, lo, up)
        if self.shift == "shifted":
            if self._x is not None:
                ext.warm_start(self._x[self._x_shift], self._y[self._y_shift])
        elif self.shift == "cold":
            ext.warm_start(self._zero_x, self._zero_y)
        stages = self._stages
        eps = self._eps
        iterations = 0
        saved = _mute_c_stdout()
        try:
            if not stages:
                ext.solve()
                info = ext.info
                iterations = int(info.iter)
            else:
                last = len(stages) - 1
                for i, stage in enumerate(stages):
                    if i:
                        ext.update_settings(stage)
                    ext.solve()
                    info = ext.info
                    iterations += int(info.iter)
                    # OSQP calls a polish successful when it lowers the residuals, which a
                    # wrong active set can do at a loose eps: accept it only within the
                    # final eps; else go on from this iterate at the next eps.
                    if i == last or info.status_val not in (1, 2) or (
                            info.status_polish == 1 and info.prim_res <= POLISH_PRIMAL_TOLERANCE
                            and info.dual_res <= eps):
                        break
                if i:
                    ext.update_settings(stages[0])
        finally:
            _unmute_c_stdout(saved)
        ok = info.status_val == 1  # OSQP_SOLVED (at the eps of the stage that ended it)
        x = ext.solution.x
        if ok:
            self._x, self._y = x, ext.solution.y
        else:
            self.reset()
        return x, ok, iterations


def _copy_settings(settings):
    """A copy of an OSQPSettings object."""
    out = type(settings)()
    for name in dir(settings):
        if not name.startswith("_"):
            try:
                setattr(out, name, getattr(settings, name))
            except (AttributeError, TypeError):
                pass
    return out


def _shift_index(length, block):
    """Indices that shift a vector of `length` (blocks of `block`) one block: drop the first
    block, repeat the last."""
    idx = np.arange(block, length + block)
    idx[-block:] -= block
    return idx


def add_controller(builder, config):
    """Adds the follower controller chosen by `config.controller.kind` and returns it.

    "velocity", "acceleration", "velocity_held", "acceleration_held": `FollowerMpc`;
    "reactive": `systems.reactive.ReactiveFollower`.
    """
    if config.controller.kind == "reactive":
        from systems.reactive import ReactiveFollower

        return builder.AddSystem(ReactiveFollower(config))
    return builder.AddSystem(FollowerMpc(config))
