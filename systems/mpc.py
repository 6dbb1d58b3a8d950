"""The follower MPC (paper Sect. IV) as a Drake LeafSystem; the QP math is in systems/mpc_qp.py.

One `MathematicalProgram` per controller, built once in the constructor (decision ubar in
R^{3N}, one quadratic cost, one linear constraint holding every bound row): the single
description of the QP. Each period only its linear cost term and bounds change; a solver
backend (systems/qp_backends.py, chosen by `ControllerParams.solver`) built from that
program solves it: by default one persistent OSQP workspace set up from the program's
matrices, updated and warm-started each period. Speed and the evidence behind the settings:
BENCHMARKS.md.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydrake.solvers import MathematicalProgram

from systems.faults import active
from systems.follower_base import NO_ACTIVE_SET, ControllerParams, FollowerBase
from systems.lipm import wrap_angle
from systems.mpc_qp import AffineUpdate, MpcQp, predict_to_effect
from systems.omnibase import command_kind_of_controller
from systems.qp_backends import FailingBackend, ProgramVectors, QpBackend, RowSlack, backend_for

# FollowerMpc's own entries in the memory group, after STATE_SIZE: the last QP solution ubar
# (3N) and how many of its commands have been applied since (1). On a failed solve the next
# command of that plan is applied (projected on the bounds of u_k) while the plan lasts
# (N - 1 periods), then `MpcQp.brake_command`; see `FollowerMpc.step`.
FALLBACK_PLAN_TAIL = True

# A solver answer is clipped onto the bounds of u_k; if it was outside by more than this
# (in command units, m/s or m/s^2 and rad/...: ten times OSQP's eps_abs), it is counted in
# the VIOLATIONS state.
BOUND_TOLERANCE = 1e-5

# The program's bounds are the true ones shrunk by (i + 1) times this fraction of each bound
# on the rows of horizon period i (N = 10: 1 to 10 ppm, e.g. 1.5e-6 to 1.5e-5 m/s of the 1.5
# m/s velocity bound), see FollowerMpc.
BOUND_BACKOFF = 1e-6

# A row of the program counts as active at a QP solution x (the `solver_status` active-set
# size) when A_i x is within this fraction of the row's bound b_i of its lower or upper
# bound, or beyond it: 1.5e-7 m/s on a velocity row, 1e-9 on a jerk row (N = 10, Table IV).
# That is below the back-off's steps between the horizon's periods (BOUND_BACKOFF b_i), above
# the rounding of an exact active-set answer (DAQP, OSQP's polish: ~1e-15).
ACTIVE_ROW_TOLERANCE = 1e-7


def build_qp(params: ControllerParams) -> MpcQp:
    """The `MpcQp` of a controller's params (its command kind, horizon, bounds, weights)."""
    return MpcQp(command_kind_of_controller(params.kind), params.N, params.dt, params.bounds,
                 weight_scale=params.weight_scale, accel_cost=params.accel_cost,
                 weight_decay=params.weight_decay, profile=params.profile,
                 bandwidth_rad_s=params.bandwidth_rad_s, braking_fraction=params.braking_fraction,
                 extra_cost=params.force_cost)


def hessian_scale(qp: MpcQp, cost_scale: float) -> float:
    """The positive factor the program's cost is the paper's times: the Hessian's largest
    diagonal entry brought to `cost_scale` (W~ is O(dt^2) at the velocity level, O(dt^4) at
    the acceleration level), which makes the absolute solver tolerances meaningful and OSQP
    converge in fewer iterations; the minimizer is unchanged."""
    return float(cost_scale) / max(float(np.max(np.diag(qp.hessian))), 1e-300)


class NanTargetFault:
    """The "nan_target" fault on the MPC's target input: NaN inside the windows.

    Args: windows, `FaultWindow`s (each over [start_s, start_s + duration_s)).
    """

    def __init__(self, windows):
        self.windows = list(windows)

    def __call__(self, target: np.ndarray, t: float) -> np.ndarray:
        if active(self.windows, t):
            return np.full_like(target, np.nan)
        return target


class FollowerMpc(FollowerBase):
    """The MPC follower of paper Sect. IV, velocity (IV-B) or acceleration (IV-C) level.

    `params.kind`:
      - "velocity" / "acceleration": tracks `predicted_target` (the predictor's p_h over the
        horizon);
      - "velocity_held" / "acceleration_held": the same MPC fed `current_target` repeated N
        times (no prediction), for comparison.

    Input ports (all in the world frame W, headings continuous):
      - predicted_target (3N): p_h at t_k + dt .. t_k + N dt, [x1, y1, th1, x2, ...] (m, rad).
      - current_target (3): p_h at t_k (m, m, rad).
      - robot_pose (3): (x, y, theta) of the base (m, m, rad).
      - robot_velocity (3): (xdot, ydot, thetadot) (m/s, m/s, rad/s); the acceleration
        level's v_{r,k} of (19) when params.velocity_state is "measured". By default
        ("command") v_{r,k} is the velocity reference the controller itself integrates from
        its commands (what the base's servo loops are sent, Sect. VI-B), so bounds (25) hold
        on what is commanded even when the servo lags.
    Output ports (from the discrete state: no direct feedthrough):
      - command (3): u_k, velocity (m/s, m/s, rad/s) or acceleration (m/s^2, m/s^2, rad/s^2)
        by command kind; zero before `params.control_start_s`.
      - solver_status (7, `systems.follower_base.STATUS_*`), per update, the statistics an
        MPC user asks for (acados' get_stats, OSQP's info):
        [0] status 0 solved / 1 fallback;
        [1] update time ms: the whole periodic update (input reads, h and bounds, the solve,
            command extraction, state writes; time.perf_counter);
        [2] iterations of the solver (summed over a retry; 0: no solver call, the
            unconstrained minimizer was feasible);
        [3] control active 0/1 (0 before params.control_start_s, every entry 0 then);
        [4] QP solve time ms: the backend's call alone (`QpBackend.solve`: the
            unconstrained check, the solver, a retry), 0 without a call (NaN inputs);
        [5] overhead ms: [1] - [4], exactly that difference (the update's Python and Drake
            around the solver);
        [6] active-set size: the rows of the program's constraint with A_i ubar within
            `ACTIVE_ROW_TOLERANCE` |b_i| of a bound (or beyond) at the QP solution ubar,
            `follower_base.NO_ACTIVE_SET` (-1) on a fallback step (no solution used).

    Periodic discrete update at params.dt, offset params.offset_s. Discrete state, three
    groups: u_{k-1} (3, the `command` output), solver_status (4, its output), and the
    memory [u_{k-2} (3), bound-violation count (1), velocity reference (3, acceleration
    level), fallback plan (3N + 1)]; both outputs are state output ports. The first
    command of the QP solution is clipped onto the bounds of u_k (tiny solver violations);
    violations beyond `BOUND_TOLERANCE` are counted (`bound_violations(context)`). If the
    inputs hold NaN or the solver fails, the command is `MpcQp.brake_command` (every bound
    on u_k respected, braking at the allowed deceleration/jerk) and status is 1.

    Solver (`backend`): `qp_backends.backend_for(params.solver, program, N)` unless
    `make_backend` is given (a callable (program, N) -> QpBackend):
      - "osqp_persistent" (default): one OSQP workspace set up once from the program's
        Hessian and constraint matrix, warm-started from the previous solution shifted one
        period; each period only q, l, u are updated;
      - "osqp": Drake's OsqpSolver on the program (a new OSQP workspace on every Solve);
      - "clarabel": Drake's ClarabelSolver (interior point).
    The unconstrained minimizer is taken without a solver call when it breaks no row (not
    with DAQP, which returns it exactly after one scan: `backend_for`); when
    OSQP fails (e.g. its iteration cap), the program is re-solved with Clarabel, and only if
    that fails too does the brake fallback run. Faults of `params.faults`: "solver_fail"
    wraps the backend in `qp_backends.FailingBackend`, "nan_target" applies
    `NanTargetFault` to the target input.

    The program's cost is the paper's times a positive constant (`hessian_scale`, from
    `params.cost_scale`), which leaves the minimizer unchanged; its bounds are the paper's
    shrunk by 1-10 ppm along the horizon (`BOUND_BACKOFF`), so that solver rounding never
    carries a sent command outside the true bounds, onto which the command is clipped. The
    persistent workspace's warm start is the only memory outside the Context: it changes a
    solution only within the solver tolerance.

    The update's vectors come from precomputed affine maps (`mpc_qp.AffineUpdate`) into
    preallocated buffers; the program's coefficients are written only by the Drake
    backends or when the program is asked for (`program`).
    """

    def __init__(self, params: ControllerParams, make_backend=None):
        if params.kind == "reactive":
            raise ValueError("controller kind 'reactive' is ReactiveFollower, not FollowerMpc")
        qp = build_qp(params)
        N = int(params.N)
        super().__init__(params, "FollowerMpc", qp.command_kind, qp, extra_state_size=3 * N + 1)
        self._held = params.kind.endswith("_held")
        self._qp = qp
        self._robust = qp.robust is not None
        self._effect_delay_s = float(params.effect_delay_s) if self._robust else 0.0
        n = 3 * N
        self._cost_scale = hessian_scale(qp, params.cost_scale)
        self._prog = MathematicalProgram()
        u = self._prog.NewContinuousVariables(n, "ubar")
        lo, up = qp.constraint_bounds(np.zeros(3), np.zeros(3), np.zeros(3))
        self._prog.AddQuadraticCost(self._cost_scale * qp.hessian, np.zeros(n), 0.0, u, is_convex=True)
        self._prog.AddLinearConstraint(qp.A, lo, up, u)
        self._vectors = ProgramVectors(self._prog)

        # Affine maps of the update (h and the bounds from the inputs), cost scale folded in,
        # and the buffers they are evaluated into.
        maps = AffineUpdate.of(qp)
        H_target = self._cost_scale * maps.H_target
        H_state = self._cost_scale * maps.H_state
        B_state = np.ascontiguousarray(maps.B_state)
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
        period = (np.arange(len(half_width)) % n) // 3  # row's horizon index
        backoff = BOUND_BACKOFF * (period + 1.0) * np.where(np.isfinite(half_width), half_width, 0.0)
        m = qp.A.shape[0]
        # One buffer (target (3N), then the state s = (p_r, v_r, u_{k-1}, u_{k-2})) and one
        # matrix, so that h is a single product; lower and upper are the halves of one buffer
        # written by a single product too (a period's update is a few numpy calls).
        self._ts = np.zeros(n + 12)
        self._ones_ts = np.ones(n + 12)  # a sum as a dot product (the finite test of `step`)
        self._ones_u = np.ones(n)
        self._target = self._ts[:n]
        self._s = self._ts[n:]
        # views of the target's headings and their differences (`_fill`)
        self._th = self._target[2::3]
        self._th_next, self._th_prev = self._th[1:], self._th[:-1]
        self._H_ts = np.ascontiguousarray(np.hstack([H_target, H_state]))
        self._dth = np.zeros(N)
        self._dth_next = self._dth[1:]
        self._h = np.zeros(n)
        self._bounds0 = np.concatenate([maps.lower0 + backoff, maps.upper0 - backoff])
        self._B2 = np.ascontiguousarray(np.vstack([B_state, B_state]))
        self._bounds = np.zeros(2 * m)
        self._lo = self._bounds[:m]
        self._up = self._bounds[m:]
        # Interval of u_k under the true bounds: the rows of A on u_k alone (one per type and
        # axis) divided by their coefficient, an affine map of s.
        rows, coef = first_command_rows(qp.A)
        rows, coef = rows.reshape(-1), coef.reshape(-1)
        first_map = B_state[rows] / coef[:, None]
        self._first_F2 = np.ascontiguousarray(np.vstack([first_map, first_map]))
        self._first_c2 = np.concatenate([maps.lower0[rows] / coef, maps.upper0[rows] / coef])
        self._first_buf = np.zeros(2 * len(rows))
        self._first_half = len(rows)  # lower ends first, then upper ends, each (types, 3 axes)
        # The active-set count (`count_active`): the rows' tolerance, and the rows' slack
        # (when the backend has not computed it).
        self._active_tol = ACTIVE_ROW_TOLERANCE * np.where(np.isfinite(half_width), np.abs(half_width), 0.0)
        self._rows = RowSlack(qp.A)
        self._solve_ms = 0.0  # the last step's solver call [ms] and active-set size
        self._active_set = NO_ACTIVE_SET
        self._program_stale = False
        self.input_trace = None  # a list to append (target, pose, velocity, u1, u2) to, or None

        # The solver, and the controller-side faults (`systems.faults`, scenario
        # sensor.faults): "solver_fail" as a failing backend around it (every answer
        # discarded inside its windows, as when OSQP hits its iteration cap and the Clarabel
        # retry fails too), "nan_target" on the target input.
        self._now = -math.inf  # time of the period being computed (the fault windows' clock)
        solver = (make_backend(self._prog, N) if make_backend is not None
                  else backend_for(params.solver, self._prog, N))
        failing = [f for f in params.faults if f.kind == "solver_fail"]
        if failing:
            solver = FailingBackend(solver, failing, self.period_time)
        self._backend = solver
        nan_windows = [f for f in params.faults if f.kind == "nan_target"]
        self._nan_target = NanTargetFault(nan_windows) if nan_windows else None

    @property
    def qp(self) -> MpcQp:
        """The QP (constant matrices) this controller solves."""
        return self._qp

    @property
    def program(self) -> MathematicalProgram:
        """The program built once in the constructor, with the last period's vectors."""
        self._sync_program()
        return self._prog

    @property
    def backend(self) -> QpBackend:
        """The solver backend (`systems.qp_backends`)."""
        return self._backend

    @property
    def solver_name(self) -> str:
        """The backend's name: "osqp_persistent", or the Drake solver's ("OSQP", "Clarabel")."""
        return self._backend.name

    @property
    def cost_scale(self) -> float:
        """The factor the program's cost is the paper's times (`hessian_scale`)."""
        return self._cost_scale

    def period_time(self) -> float:
        """The time of the period being computed (-inf before the first)."""
        return self._now

    def compute(self, context, u1, u2, extra):
        self._now = context.get_time()
        pose, velocity = self.robot_state(context)
        if self._held:
            target = np.tile(np.asarray(self._current.Eval(context), float), self._N)
        else:
            target = np.asarray(self._predicted.Eval(context), float)
        if self._nan_target is not None:
            target = self._nan_target(target, self._now)
        if self._effect_delay_s > 0.0:
            target, pose = predict_to_effect(target, pose, self.measured_velocity(context),
                                             self._effect_delay_s, self._dt)
        if self.input_trace is not None:
            self.input_trace.append((target.copy(), pose.copy(), velocity.copy(), u1.copy(), u2.copy()))
        u, status, iterations, violated = self.step(target, pose, velocity, u1, u2, plan=extra)
        return u, status, self._solve_ms, iterations, violated, self._active_set

    @property
    def last_step_stats(self) -> tuple:
        """(solve ms, active-set size) of the last `step`: the backend call's wall time (0
        without one) and the active rows at its QP solution (`count_active`; NO_ACTIVE_SET when the
        step fell back)."""
        return self._solve_ms, self._active_set

    def count_active(self, ubar, slack=None) -> int:
        """How many rows of the loaded program (`step`, `qp_vectors`) are active at ubar: A_i
        ubar within `ACTIVE_ROW_TOLERANCE` |b_i| of the lower or the upper bound, or beyond.
        `slack`: the rows' slack at ubar if already computed (`QpResult.slack`)."""
        if slack is None:
            slack = self._rows.at(ubar, self._lo, self._up)
        return int(np.count_nonzero(slack <= self._active_tol))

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
        self._solve_ms = 0.0
        self._active_set = NO_ACTIVE_SET
        self._fill(target, pose, velocity, u1, u2)
        # One finite test for all inputs (side by side in one buffer): NaN and inf propagate
        # into the sum (a dot product with ones: fewer instructions than a reduction).
        if not math.isfinite(self._ts @ self._ones_ts):
            velocity = np.where(np.isfinite(velocity), velocity, 0.0)
            return self._brake(velocity, u1, u2, plan)
        self._products()
        if self._robust:
            self._brake_rows(velocity, u1, u2)
        started = time.perf_counter()
        result = self._backend.solve(self._h, self._lo, self._up)
        self._solve_ms = (time.perf_counter() - started) * 1e3
        ubar = result.x
        if not result.solved or not math.isfinite(ubar @ self._ones_u):
            return self._brake(velocity, u1, u2, plan)
        # Interval of u_k: the rows of A that involve u_k alone (one per type and axis); the
        # three axes on Python floats (numpy calls cost more than the arithmetic here).
        # (Written out per axis: comprehensions cost a frame each; and conditional
        # expressions where builtin max/min would go, each builtin call costing ~1k
        # instructions in Python 3.11. They pick as max(a, b) and min(a, b) do: a unless b
        # is greater, resp. smaller.)
        (l0, l1, l2), (p0, p1, p2) = lo0, up0 = self._first_interval()
        g0, g1, g2 = gap = (l0 - p0, l1 - p1, l2 - p2)
        widest = g0 if not g1 > g0 else g1
        widest = widest if not g2 > widest else g2
        if widest > BOUND_TOLERANCE:
            # A solver reporting success on an empty set of u_k: not to be trusted.
            return self._brake(velocity, u1, u2, plan)
        # Onto the interval, axis by axis (min(max(f, l), p)); an interval empty by rounding
        # (0 < gap <= the tolerance): its midpoint, which misses each end by half the rounding.
        f0, f1, f2 = ubar[:3].tolist()
        c0 = f0 if not l0 > f0 else l0
        c1 = f1 if not l1 > f1 else l1
        c2 = f2 if not l2 > f2 else l2
        u0 = [c0 if not p0 < c0 else p0, c1 if not p1 < c1 else p1, c2 if not p2 < c2 else p2]
        if widest > 0.0:
            u0 = [0.5 * (a + b) if g > 0.0 else u for u, a, b, g in zip(u0, lo0, up0, gap)]
        d0, d1, d2 = abs(u0[0] - f0), abs(u0[1] - f1), abs(u0[2] - f2)
        outside = d0 if not d1 > d0 else d1
        outside = outside if not d2 > outside else d2
        self._active_set = self.count_active(ubar, result.slack)
        if plan is not None:
            plan[:-1] = ubar
            plan[-1] = 1.0
        return np.array(u0), 0, result.iterations, outside > BOUND_TOLERANCE

    def _brake_rows(self, velocity, u1, u2):
        """The robust profile's braking constraint on the velocity rows (`MpcQp.braking_limits`),
        intersected with their (backed-off) bounds, in the loaded buffers."""
        n = 3 * self._N
        lower, upper = self._qp.braking_limits(self._target, self._s[:3], velocity, u1, u2)
        lo, up = self._lo[:n], self._up[:n]
        np.maximum(lo, np.minimum(lower, up), out=lo)
        np.minimum(up, np.maximum(upper, lo), out=up)

    def loaded_first_interval(self):
        """(lower, upper) of u_k under the true bounds for the inputs last loaded (`step`,
        `qp_vectors`): the rows of A that involve u_k alone, one per type and axis (the fast
        path of `MpcQp.first_command_interval`)."""
        lo0, up0 = self._first_interval()
        return np.array(lo0), np.array(up0)

    def _first_interval(self):
        """(lower, upper) of u_k, lists of 3 floats (`loaded_first_interval`)."""
        buf = self._first_buf
        np.dot(self._first_F2, self._s, out=buf)
        buf += self._first_c2
        e = buf.tolist()
        h = self._first_half
        # the largest lower end and the smallest upper end over the types, per axis (as
        # builtin max/min over each axis' entries pick them, without their calls: `step`)
        l0, l1, l2 = e[0:3]
        p0, p1, p2 = e[h:h + 3]
        for i in range(3, h, 3):
            a, b, c = e[i:i + 3]
            if a > l0:
                l0 = a
            if b > l1:
                l1 = b
            if c > l2:
                l2 = c
            a, b, c = e[h + i:h + i + 3]
            if a < p0:
                p0 = a
            if b < p1:
                p1 = b
            if c < p2:
                p2 = c
        return [l0, l1, l2], [p0, p1, p2]

    def _brake(self, velocity, u1, u2, plan=None):
        qp = self._qp
        if plan is not None:
            j = int(plan[-1])
            if FALLBACK_PLAN_TAIL and 1 <= j < self._N and np.isfinite(plan[3 * j:3 * j + 3]).all():
                plan[-1] = j + 1.0
                return qp.project_first_command(plan[3 * j:3 * j + 3], velocity, u1, u2)[0], 1, 0, False
            plan[-1] = float(self._N)  # used up (or none): brake from here on
        return qp.brake_command(velocity, u1, u2), 1, 0, False

    def qp_vectors(self, target, pose, velocity, u1, u2, unwrap=True):
        """(h, lower, upper) of the program for these inputs (headings unwrapped next to the
        robot's unless told otherwise), as `step` loads them; views of buffers that the next
        call overwrites."""
        velocity = np.asarray(velocity, float)
        self._fill(np.asarray(target, float), np.asarray(pose, float), velocity,
                   np.asarray(u1, float), np.asarray(u2, float), unwrap)
        self._products()
        if self._robust:
            self._brake_rows(velocity, np.asarray(u1, float), np.asarray(u2, float))
        return self._h, self._lo, self._up

    def _fill(self, target, pose, velocity, u1, u2, unwrap=True):
        """The inputs into the target and state buffer (headings unwrapped unless told
        otherwise)."""
        t = self._target
        t[:] = target
        if unwrap:
            # `mpc_qp.unwrap_headings` vectorized: the first heading next to the robot's, each
            # next one next to its predecessor (nothing to do when they already are, the
            # usual case).
            th = self._th
            d = self._dth
            np.subtract(self._th_next, self._th_prev, out=self._dth_next)
            d[0] = t[2] - pose[2]
            if max(map(abs, d.tolist())) >= math.pi:
                np.cumsum(wrap_angle(d), out=th)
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
            self._vectors.write(self._h, self._lo, self._up)
            self._program_stale = False

    def solve_qp(self, p_h_bar, pose, velocity, u_prev1, u_prev2):
        """Updates the program's vectors for this state and solves it.

        Args: pbar_h (3N, headings as given: no unwrapping here), robot pose (3), robot
        velocity (3), last two applied commands u_{k-1}, u_{k-2} (3 each).
        Returns: (ubar (3N,), success, iterations), ubar unclipped.
        """
        h, lo, up = self.qp_vectors(p_h_bar, pose, velocity, u_prev1, u_prev2, unwrap=False)
        result = self._backend.solve(h, lo, up)
        return result.x, result.solved, result.iterations


def first_command_rows(A):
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


def add_controller(builder, params: ControllerParams):
    """Adds the follower controller chosen by `params.kind` and returns it.

    "velocity", "acceleration", "velocity_held", "acceleration_held": `FollowerMpc`;
    "reactive": `systems.reactive.ReactiveFollower`.
    """
    if params.kind == "reactive":
        from systems.reactive import ReactiveFollower

        return builder.AddSystem(ReactiveFollower(params))
    return builder.AddSystem(FollowerMpc(params))
