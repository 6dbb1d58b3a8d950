"""Solvers of the follower's QP behind one interface (`QpBackend`), built from one program.

The QP is a Drake `MathematicalProgram` holding exactly one quadratic cost and one linear
constraint, both on all of its decision variables in order (what `systems.mpc.FollowerMpc`
builds): minimize 1/2 x^T P x + h^T x subject to lo <= A x <= up. P and A are fixed when a
backend is built; each call `solve(h, lo, up)` gives the period's linear term and bounds and
returns a `QpResult`. Implementations:

  - `DrakeBackend`: writes h, lo, up into the program and solves it with a Drake solver
    (`DrakeBackend.osqp`: `OsqpSolver`, which sets up a new OSQP workspace on every Solve;
    `DrakeBackend.clarabel`: `ClarabelSolver`, interior point, as the paper's solver);
  - `PersistentOsqpBackend`: one OSQP workspace (the `osqp` package) set up once from the
    program's P and A; each solve updates q, l, u and warm-starts from the previous solution
    shifted one period, with a tolerance ladder (`OSQP_EPS_LADDER`);
  - `DaqpBackend`: DAQP (a dual active-set solver: exact on its active set) on one
    persistent workspace set up once from the program's P and A; each solve updates the
    linear term and the bounds, and starts from the previous period's active set;
  - `UnconstrainedCheck` (wrapper): the unconstrained minimizer -P^-1 h when it satisfies
    every row (exact, no solver call), else the inner backend;
  - `RetryBackend` (wrapper): a second backend when the first fails;
  - `FailingBackend` (wrapper): failure injection, every answer of the inner backend reported
    as failed inside given time windows (the scenario fault "solver_fail").

`backend_for(name, program, N)` composes the controller's standard chain for a
`controller.solver` name. Speed and the evidence behind the settings: BENCHMARKS.md.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import os
import signal
import sys
import time

import numpy as np
from pydrake.solvers import ClarabelSolver, OsqpSolver, SolverOptions

from systems.faults import active

# OSQP (ADMM) converges slowly on these ill-conditioned, jerk-coupled QPs (typically 500-3000
# iterations, a few instances over 10^4); past this cap the program is re-solved with Clarabel
# (interior point, as the paper's solver) before the controller's brake fallback.
OSQP_MAX_ITER = 5000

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

# The persistent path's tolerance ladder (`PersistentOsqpBackend`): solve to 1e-3 and polish;
# if the polish does not land within OSQP_SETTINGS' eps (the active set was not identified
# yet), go on from that iterate to 1e-4 and polish again, then 1e-5, then the final eps. Every
# answer is either a polished active-set solution within the final eps or a final-eps ADMM
# solution, as a single solve at that eps would give. On 1900 closed-loop steps of
# sim-velocity (cost scale 100) this takes 99 iterations a step on average where one stage
# takes 177 and two stages (1e-3, 1e-6) 139 (83 with cost scale 1000), at the same
# first-command accuracy against Clarabel (BENCHMARKS.md).
OSQP_EPS_LADDER = (1e-3, 1e-4, 1e-5)
# A polish is accepted only if it satisfies every row to this (and the dual residual to the
# final eps): a right active set is met to rounding (median 6e-17 on closed-loop steps), so
# this turns away only wrong active sets, whose small violations would otherwise carry into
# the next period's rate bounds (an interval of u_k empty by 1e-8 after riding v_max).
POLISH_PRIMAL_TOLERANCE = 1e-9
# The `osqp` package's C library takes SIGINT while it solves (its interrupt listener: the
# process's handler is replaced for the solve) and ends the solve with this status
# (OSQP_SIGINT, `osqp.SolverStatus`); measured: 88 of 100 SIGINTs sent to a loop of solves
# were taken so, and Python's own handler saw 2. The backend solves on (the answer is
# still due) and raises the signal again once done, so Ctrl-C reaches the process as if
# OSQP had not been there (`PersistentOsqpBackend`).
OSQP_SIGINT = 10
# How often one solve is taken up again after a SIGINT before it is reported failed.
OSQP_SIGINT_RETRIES = 3

# Clarabel's tolerances in the controller (gap and feasibility).
CLARABEL_TOLERANCE = 1e-9

SOLVED = "solved"
FAILED = "failed"


# ---------------------------------------------------------------------------------------
# C-level stdout: OSQP 1.x prints "Polishing not needed - no active set detected at optimal
# point" from polish.c whatever `verbose` says. `UnconstrainedCheck` removes most cases (a
# constrained optimum with no active row is the unconstrained one); muting fd 1 around a
# solve removes the rest, so a run's stdout carries only what the project prints.

try:
    _LIBC = ctypes.CDLL(None)
except OSError:  # pragma: no cover - no C library to flush through
    _LIBC = None
_DEVNULL_FD = None  # opened once, on the first muted solve


def _mute_c_stdout():
    """Points fd 1 (C-level stdout) at /dev/null; returns what `_unmute_c_stdout` restores.
    Two dup2 calls and a flush per solve (~1 us), /dev/null opened once."""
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
def quiet_c_stdout():
    """C-level stdout muted for the duration of a with block."""
    saved = _mute_c_stdout()
    try:
        yield
    finally:
        _unmute_c_stdout(saved)


# ---------------------------------------------------------------------------------------
# The interface.

@dataclasses.dataclass
class QpResult:
    """One solve: the solution x (unclipped), whether the solver reports it solved, its
    iterations (0: no solver call) and the wall time of the call [ms]; `slack`, when the
    backend computed it to check x, the rows' slack at x (`RowSlack.at`: a buffer of the
    backend's that its next solve overwrites), else None."""

    x: np.ndarray
    solved: bool
    iterations: int
    solve_ms: float
    slack: np.ndarray | None = None

    @property
    def status(self) -> str:
        """`SOLVED` or `FAILED`."""
        return SOLVED if self.solved else FAILED


class QpBackend:
    """solve(h, lo, up) -> QpResult for the fixed P and A of one program.

    `warm(x)` tells the backend that x solved the current vectors (found elsewhere), so a
    warm-started solver starts its next solve from it; `reset()` forgets any warm start.
    Both are no-ops for solvers without memory.
    """

    name = "backend"

    def solve(self, h, lo, up) -> QpResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def warm(self, x) -> None:
        pass

    def reset(self) -> None:
        pass


def program_parts(program):
    """(cost binding, constraint binding) of a program with exactly one quadratic cost and
    one linear constraint, both on all decision variables in order; else ValueError."""
    costs, constraints = program.quadratic_costs(), program.linear_constraints()
    if (len(costs) != 1 or len(constraints) != 1 or len(program.GetAllConstraints()) != 1
            or len(program.GetAllCosts()) != 1):
        raise ValueError("the QP backends need one quadratic cost and one linear constraint")
    n = program.num_vars()
    for binding in (costs[0], constraints[0]):
        if list(program.FindDecisionVariableIndices(binding.variables())) != list(range(n)):
            raise ValueError("cost and constraint must be on all decision variables, in order")
    return costs[0], constraints[0]


class ProgramVectors:
    """Writes h, lo, up into a program's one cost and one constraint (P kept)."""

    def __init__(self, program):
        self.program = program
        self._cost, self._constraint = program_parts(program)
        self._P = np.array(self._cost.evaluator().Q())

    @property
    def P(self) -> np.ndarray:
        return self._P

    @property
    def A(self) -> np.ndarray:
        return self._constraint.evaluator().GetDenseA()

    def write(self, h, lo, up) -> None:
        self._cost.evaluator().UpdateCoefficients(self._P, h, 0.0, is_convex=True)
        self._constraint.evaluator().set_bounds(lo, up)


_MIN = np.minimum.reduce  # an array's minimum without ndarray.min's Python wrapper


class RowSlack:
    """The slack of each row of lo <= A x <= up at x, min(A_i x - lo_i, up_i - A_i x)
    (negative: the row is broken by that much), into preallocated buffers: a few numpy calls
    that both a backend's check of its answer and the controller's active-set count read."""

    def __init__(self, A):
        self.A = np.ascontiguousarray(A, dtype=float)
        m = self.A.shape[0]
        self._Ax = np.zeros(m)
        self._upper = np.zeros(m)
        self._slack = np.zeros(m)

    def at(self, x, lo, up) -> np.ndarray:
        """The slack at x (a buffer that the next call overwrites)."""
        Ax, slack = self._Ax, self._slack
        np.dot(self.A, x, out=Ax)
        np.subtract(Ax, lo, out=slack)
        np.subtract(up, Ax, out=self._upper)
        np.minimum(slack, self._upper, out=slack)
        return slack


# ---------------------------------------------------------------------------------------
# Implementations.

def clarabel_options(solver_id, tolerance: float = CLARABEL_TOLERANCE) -> SolverOptions:
    options = SolverOptions()
    for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(solver_id, name, tolerance)
    return options


def osqp_options(solver_id, settings=None) -> SolverOptions:
    """OSQP settings (default `OSQP_SETTINGS`) as Drake SolverOptions for OsqpSolver."""
    options = SolverOptions()
    for name, value in (settings or OSQP_SETTINGS).items():
        options.SetOption(solver_id, name, value)
    return options


class DrakeBackend(QpBackend):
    """A Drake solver on the program itself, its vectors written in place each solve.

    Attributes `solver` and `options` (Drake `SolverOptions`) may be replaced.
    """

    def __init__(self, program, solver, options=None):
        self.vectors = ProgramVectors(program)
        self.program = program
        self.solver = solver
        self.options = options
        self.name = solver.solver_id().name()
        self._x = program.decision_variables()

    @staticmethod
    def osqp(program, settings=None) -> "DrakeBackend":
        solver = OsqpSolver()
        return DrakeBackend(program, solver, osqp_options(solver.id(), settings))

    @staticmethod
    def clarabel(program, tolerance: float = CLARABEL_TOLERANCE) -> "DrakeBackend":
        solver = ClarabelSolver()
        return DrakeBackend(program, solver, clarabel_options(solver.id(), tolerance))

    def solve(self, h, lo, up) -> QpResult:
        started = time.perf_counter()
        self.vectors.write(h, lo, up)
        with quiet_c_stdout():
            result = self.solver.Solve(self.program, None, self.options)
        details = result.get_solver_details()
        iterations = getattr(details, "iter", getattr(details, "iterations", 0))
        return QpResult(result.GetSolution(self._x), result.is_success(), int(iterations),
                        (time.perf_counter() - started) * 1e3)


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


class PersistentOsqpBackend(QpBackend):
    """One OSQP workspace set up from a program's matrices; each solve updates q, l, u and
    warm-starts from the previous solution shifted one period (primal and dual).

    The decision vector is N blocks of 3 (one per period), and every constraint block of 3N
    rows is ordered by period, so "shifted one period" drops the first block and repeats the
    last. `warm_start`: "shifted" (default), "previous" (OSQP's own: the last solution as is)
    or "cold".

    Tolerance ladder (`eps_ladder`: None, one eps or an increasing-accuracy sequence of them,
    e.g. `OSQP_EPS_LADDER`): each solve runs to the first eps and polishes; if the polish does
    not succeed with residuals within the settings' eps_abs (the active set was not
    identified), it continues from that iterate (OSQP warm-starts from it) to the next eps
    and polishes again, and finally to the settings' eps. So every answer is either
    polished (exact on its active set, within the final eps) or converged to the settings'
    eps, as a single solve at that eps would be, at fewer iterations (BENCHMARKS.md).
    """

    name = "osqp_persistent"

    def __init__(self, solver, n, m, N, eps_ladder=None, warm_start="shifted"):
        if warm_start not in ("shifted", "previous", "cold"):
            raise ValueError(f"warm_start must be shifted, previous or cold, got {warm_start!r}")
        self._solver = solver
        self._x_shift = _shift_index(n, 3)
        self._y_shift = np.concatenate([b * 3 * N + _shift_index(3 * N, 3) for b in range(m // (3 * N))])
        self._zero_x, self._zero_y = np.zeros(n), np.zeros(m)
        self._x = None
        self._y = None
        self.warm_start = warm_start
        # The extension object behind `osqp.OSQP`: its update/solve skip the Python wrapper's
        # per-call copies and info namespace (tens of us a step).
        ext = getattr(solver, "_solver", None)
        needed = ("update_data_vec", "solve", "solution", "info", "warm_start", "update_settings")
        self._ext = ext if all(hasattr(ext, a) for a in needed) else None
        final = solver.settings
        self._eps = float(final.eps_abs)
        self._stages = []  # settings objects, loosest first; the last one is the final eps
        if eps_ladder is not None and self._ext is not None:
            ladder = [eps_ladder] if np.isscalar(eps_ladder) else list(eps_ladder)
            for eps in ladder:
                if eps > final.eps_abs:
                    stage = _copy_settings(final)
                    stage.eps_abs = max(final.eps_abs, eps)
                    stage.eps_rel = max(final.eps_rel, eps)
                    self._stages.append(stage)
            self._stages.append(_copy_settings(final))
            self._ext.update_settings(self._stages[0])

    @staticmethod
    def from_program(program, N, settings=None, eps_ladder=OSQP_EPS_LADDER, warm_start="shifted"):
        """The workspace for a program (None if the `osqp` package is missing)."""
        try:
            import osqp
            import scipy.sparse as sp
        except ImportError:  # pragma: no cover
            return None
        cost_binding, constraint_binding = program_parts(program)
        cost, constraint = cost_binding.evaluator(), constraint_binding.evaluator()
        P = sp.triu(sp.csc_matrix(cost.Q()), format="csc")
        A = sp.csc_matrix(constraint.get_sparse_A())
        m = A.shape[0]
        if m % (3 * N):
            raise ValueError("constraint rows are not blocks of 3N")
        solver = osqp.OSQP()
        solver.setup(P=P, q=np.asarray(cost.b(), float), A=A, l=np.asarray(constraint.lower_bound(), float),
                     u=np.asarray(constraint.upper_bound(), float), **(settings or OSQP_SETTINGS))
        return PersistentOsqpBackend(solver, program.num_vars(), m, N, eps_ladder, warm_start)

    def reset(self):
        self._x = self._y = None

    def warm(self, x, y=None):
        self._x = x
        self._y = self._zero_y if y is None else y

    def solve(self, h, lo, up) -> QpResult:
        started = time.perf_counter()
        x, ok, iterations = self._solve(h, lo, up)
        return QpResult(x, ok, iterations, (time.perf_counter() - started) * 1e3)

    def _solve(self, q, lo, up):
        ext = self._ext
        interrupted = False
        if ext is None:  # pragma: no cover - other osqp versions: the public API
            self._solver.update(q=q, l=lo, u=up)
            if self._x is not None and self.warm_start == "shifted":
                self._solver.warm_start(x=self._x[self._x_shift], y=self._y[self._y_shift])
            with quiet_c_stdout():
                result = self._solver.solve(raise_error=False)
                for _ in range(OSQP_SIGINT_RETRIES):
                    if result.info.status_val != OSQP_SIGINT:
                        break
                    result = self._solver.solve(raise_error=False)
                    interrupted = True
            if interrupted:
                signal.raise_signal(signal.SIGINT)
            ok = result.info.status_val == 1
            self._x, self._y = (result.x, result.y) if ok else (None, None)
            return np.asarray(result.x, float), ok, int(result.info.iter)
        ext.update_data_vec(q, lo, up)
        if self.warm_start == "shifted":
            if self._x is not None:
                ext.warm_start(self._x[self._x_shift], self._y[self._y_shift])
        elif self.warm_start == "cold":
            ext.warm_start(self._zero_x, self._zero_y)
        stages = self._stages
        eps = self._eps
        iterations = 0
        saved = _mute_c_stdout()
        interrupted = False
        try:
            if not stages:
                info, iterations, interrupted = _solve_through_sigint(ext)
            else:
                last = len(stages) - 1
                for i, stage in enumerate(stages):
                    if i:
                        ext.update_settings(stage)
                    info, stage_iterations, stage_interrupted = _solve_through_sigint(ext)
                    iterations += stage_iterations
                    interrupted = interrupted or stage_interrupted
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
            if interrupted:  # the Ctrl-C OSQP took, handed on to the process's handler
                signal.raise_signal(signal.SIGINT)
        ok = info.status_val == 1  # OSQP_SOLVED (at the eps of the stage that ended it)
        x = ext.solution.x
        if ok:
            self._x, self._y = x, ext.solution.y
        else:
            self.reset()
        return x, ok, iterations


def _solve_through_sigint(ext):
    """`ext.solve()`, taken up again (from its iterate: OSQP warm-starts from its last
    solution) while a SIGINT ended it (OSQP_SIGINT), at most OSQP_SIGINT_RETRIES times.

    Returns:
        (info, iterations over the attempts, whether a SIGINT was taken).
    """
    ext.solve()
    info = ext.info
    iterations = int(info.iter)
    interrupted = False
    for _ in range(OSQP_SIGINT_RETRIES):
        if info.status_val != OSQP_SIGINT:
            break
        interrupted = True
        ext.solve()
        info = ext.info
        iterations += int(info.iter)
    return info, iterations, interrupted


# DAQP's settings in the controller: primal feasibility 1e-9 (its default 1e-6 would let a
# row's bound be missed by a micrometre per second; the active set is then exact to rounding).
DAQP_SETTINGS = dict(primal_tol=1e-9)
DAQP_OPTIMAL = 1  # exitflag of an optimal solution (daqp's documentation, "exitflags")
# An answer is accepted only if every row holds to this: DAQP does not check that each row's
# lower bound is below its upper one (an empty row is "optimal" there), so the backend does.
DAQP_ROW_TOLERANCE = 1e-7


class DaqpBackend(QpBackend):
    """DAQP on one workspace (`daqp.Model`) set up once from a program's P and A.

    Each solve updates f, the lower and upper bounds in place and solves; the workspace keeps
    its working set from the previous period, so a period whose active set is the last one's
    (or close to it) takes a few iterations. A failed solve (any exitflag but optimal, or an
    answer off a row by more than `DAQP_ROW_TOLERANCE`) reports failure, and the next solve
    starts from an empty working set.
    """

    name = "daqp"

    def __init__(self, model, P, A, settings, h, lo, up):
        self._model = model
        self._P, self._A = P, A
        self._rows = RowSlack(A)
        self._settings = settings
        self._setup(h, lo, up)

    @staticmethod
    def from_program(program, settings=None) -> "DaqpBackend":
        """The workspace for a program (None if the `daqp` package is missing)."""
        try:
            import daqp
        except ImportError:  # pragma: no cover
            return None
        cost_binding, constraint_binding = program_parts(program)
        cost, constraint = cost_binding.evaluator(), constraint_binding.evaluator()
        P = np.ascontiguousarray(cost.Q(), dtype=float)
        A = np.ascontiguousarray(constraint.GetDenseA(), dtype=float)
        return DaqpBackend(daqp.Model(), P, A, dict(DAQP_SETTINGS, **(settings or {})),
                           np.asarray(cost.b(), float), np.asarray(constraint.lower_bound(), float),
                           np.asarray(constraint.upper_bound(), float))

    def _setup(self, h, lo, up):
        self._model.setup(self._P, np.array(h, float), self._A, np.array(up, float), np.array(lo, float),
                          np.zeros(len(lo), dtype=np.intc))
        settings = self._model.settings
        settings.update(self._settings)
        self._model.settings = settings
        self._cold = False

    def reset(self):
        self._cold = True

    def solve(self, h, lo, up) -> QpResult:
        # h, lo, up go to DAQP as they are (float arrays: the model keeps views of them and
        # reads them in `update`, which every solve calls first); a cold start copies them.
        started = time.perf_counter()
        if self._cold:
            self._setup(h, lo, up)
        else:
            self._model.update(f=h, bupper=up, blower=lo)
        x, _, exitflag, info = self._model.solve()
        ok = exitflag == DAQP_OPTIMAL
        slack = None
        if ok:
            slack = self._rows.at(x, lo, up)
            ok = bool(_MIN(slack) >= -DAQP_ROW_TOLERANCE)
        if not ok:
            self.reset()
        return QpResult(x, ok, info["iterations"], (time.perf_counter() - started) * 1e3, slack)


# ---------------------------------------------------------------------------------------
# Wrappers.

# How far outside a bound the screen of `UnconstrainedCheck` may put a row and the exact test
# still be made: far above the screen's rounding, so it never turns away a feasible minimizer.
# A feasible minimizer x has |h| = |P x| bounded through the bounds on x, and the screen's
# rounding with it: at most 2e-12 on the closed-loop steps of sim-velocity, 5e-10 with random
# h of size 1e3 at the acceleration level (Hessian scaled to 1000).
UNCONSTRAINED_SCREEN_MARGIN = 1e-6


class UnconstrainedCheck(QpBackend):
    """The unconstrained minimizer -P^-1 h when it satisfies every row (the QP is strictly
    convex, so it is then the exact solution: 0 iterations, no solver call; the inner
    backend is told with `warm`), else the inner backend's answer."""

    def __init__(self, inner: QpBackend, P, A):
        self.inner = inner
        self.name = inner.name
        neg_inverse = -np.linalg.inv(np.asarray(P, float))
        self._neg_inverse = 0.5 * (neg_inverse + neg_inverse.T)
        self._rows = RowSlack(A)
        # the rows at the unconstrained minimizer in one product, (A (-P^-1)) h: a screen
        self._screen = RowSlack(self._rows.A @ self._neg_inverse)
        self._x_free = np.zeros(self._rows.A.shape[1])

    def solve(self, h, lo, up) -> QpResult:
        started = time.perf_counter()
        # The screen's rows differ from A (-P^-1 h) by rounding alone; only where it comes
        # within UNCONSTRAINED_SCREEN_MARGIN of every bound is the exact test made, so the
        # answer is the exact test's, and most periods (a constrained optimum) cost one
        # product instead of two.
        if _MIN(self._screen.at(h, lo, up)) >= -UNCONSTRAINED_SCREEN_MARGIN:
            np.dot(self._neg_inverse, h, out=self._x_free)
            slack = self._rows.at(self._x_free, lo, up)
            # every row within its bounds (A x - lo >= 0 exactly when A x >= lo; NaN fails)
            if _MIN(slack) >= 0.0:
                x = self._x_free.copy()
                self.inner.warm(x)
                return QpResult(x, True, 0, (time.perf_counter() - started) * 1e3, slack)
        return self.inner.solve(h, lo, up)

    def warm(self, x) -> None:
        self.inner.warm(x)

    def reset(self) -> None:
        self.inner.reset()


class RetryBackend(QpBackend):
    """`primary`'s answer, or where it fails `retry`'s (iterations summed; the primary's warm
    start is forgotten after a solution from the retry). `retry` None: the primary alone."""

    def __init__(self, primary: QpBackend, retry: QpBackend | None):
        self.primary = primary
        self.retry = retry
        self.name = primary.name

    def solve(self, h, lo, up) -> QpResult:
        first = self.primary.solve(h, lo, up)
        if first.solved or self.retry is None:
            return first
        second = self.retry.solve(h, lo, up)
        if second.solved:
            self.primary.reset()
        return QpResult(second.x, second.solved, first.iterations + second.iterations,
                        first.solve_ms + second.solve_ms)

    def warm(self, x) -> None:
        self.primary.warm(x)

    def reset(self) -> None:
        self.primary.reset()


class FailingBackend(QpBackend):
    """Failure injection: inside the windows the inner backend still solves (its warm start
    evolves as in a real failure after a capped solve) but every answer is reported failed.

    Args:
        inner: the backend.
        windows: objects with `start_s`, `duration_s` (e.g. `systems.mpc.FaultWindow`), each
            active over [start_s, start_s + duration_s) (`systems.faults.active`).
        clock: callable returning the time [s] of the solve being made.
    """

    def __init__(self, inner: QpBackend, windows, clock):
        self.inner = inner
        self.windows = list(windows)
        self.clock = clock
        self.name = inner.name

    def failing(self, t: float) -> bool:
        return bool(active(self.windows, t))

    def solve(self, h, lo, up) -> QpResult:
        result = self.inner.solve(h, lo, up)
        if result.solved and self.failing(self.clock()):
            return QpResult(result.x, False, result.iterations, result.solve_ms, result.slack)
        return result

    def warm(self, x) -> None:
        self.inner.warm(x)

    def reset(self) -> None:
        self.inner.reset()


# ---------------------------------------------------------------------------------------

SOLVER_NAMES = ("osqp_persistent", "osqp", "clarabel", "daqp")


def backend_for(name: str, program, N: int, settings=None, eps_ladder=OSQP_EPS_LADDER,
                warm_start: str = "shifted", unconstrained_check: bool | None = None) -> QpBackend:
    """The controller's chain for a `controller.solver` name, on `program` (N periods):

      - "osqp_persistent": `PersistentOsqpBackend` (Drake's OSQP if the `osqp` package is
        missing), Clarabel where it fails;
      - "osqp": `DrakeBackend.osqp`, Clarabel where it fails;
      - "clarabel": `DrakeBackend.clarabel`;
      - "daqp": `DaqpBackend` (ValueError if the `daqp` package is missing), Clarabel where
        it fails;
    behind `UnconstrainedCheck` where `unconstrained_check` says so; None (default): for
    every solver but DAQP. The check makes an unconstrained step exact and free for the
    iterative solvers (OSQP stops at its tolerance, Clarabel's interior point never lands
    on the minimizer exactly); DAQP's dual active-set method starts from the unconstrained
    minimizer itself (empty working set) and returns it after its first feasibility scan,
    exact, so for DAQP the check would only add its product to every constrained step (in
    the closed loop nearly all: sim-velocity has none unconstrained). `settings` (OSQP's,
    default `OSQP_SETTINGS`), `eps_ladder` and `warm_start` are the persistent workspace's.
    """
    if name not in SOLVER_NAMES:
        raise ValueError(f"unknown solver {name!r} (one of {', '.join(SOLVER_NAMES)})")
    if name == "clarabel":
        backend = DrakeBackend.clarabel(program)
    elif name == "daqp":
        primary = DaqpBackend.from_program(program)
        if primary is None:
            raise ValueError("controller.solver daqp needs the daqp package (pip install daqp)")
        backend = RetryBackend(primary, DrakeBackend.clarabel(program))
    else:
        primary = None
        if name == "osqp_persistent":
            primary = PersistentOsqpBackend.from_program(program, N, settings, eps_ladder, warm_start)
        if primary is None:
            primary = DrakeBackend.osqp(program, settings)
        backend = RetryBackend(primary, DrakeBackend.clarabel(program))
    if unconstrained_check is None:
        unconstrained_check = name != "daqp"
    if not unconstrained_check:
        return backend
    vectors = ProgramVectors(program)
    return UnconstrainedCheck(backend, vectors.P, vectors.A)
