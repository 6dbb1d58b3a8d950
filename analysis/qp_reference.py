"""The reference answer the controller's QP solvers are checked against: Clarabel (interior
point, the paper's kind of solver) set for accuracy rather than speed.

Clarabel's defaults stop short of what a check of an active-set solver needs on these
programs (condition number about 6.6e5 at the acceleration level): with equilibration on it
stops "AlmostSolved" up to 1e-3 m/s^2 off on acceleration steps, and Drake's
`ClarabelSolver` reports that as success; with its default step fraction 0.99 it stalls
short of 1e-14. The settings here (measured on every step of 60 s closed loops at both
levels, `tests/test_daqp_exactness.py`): gap and feasibility tolerances 1e-14, the reduced
tolerances ("AlmostSolved") 1e-12, interior-point steps at 0.8 of the way to the boundary,
equilibration and presolve off. So set, it agrees with DAQP's exact active-set answer to
1.8e-10 (velocity) and 1.5e-9 (acceleration) in the first command on every step.

Needs the `clarabel` package (the test and bench extras).
"""

from __future__ import annotations

import time

import numpy as np

from systems.qp_backends import ProgramVectors, QpResult

# Clarabel's gap and feasibility tolerances, and the reduced ones it may stop at.
REFERENCE_TOLERANCE = 1e-14
REFERENCE_REDUCED_TOLERANCE = 1e-12
# Fraction of the way to the cone's boundary of each interior-point step (Clarabel's
# default 0.99 stalls short of REFERENCE_TOLERANCE on these programs).
REFERENCE_STEP_FRACTION = 0.8
REFERENCE_MAX_ITER = 2000
# The statuses that meet REFERENCE_TOLERANCE, or at least REFERENCE_REDUCED_TOLERANCE.
REFERENCE_SOLVED = ("Solved", "AlmostSolved")


def reference_settings():
    """Clarabel's settings for the reference answer (module docstring)."""
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = REFERENCE_TOLERANCE
    settings.tol_ktratio = 100.0 * REFERENCE_TOLERANCE
    settings.reduced_tol_gap_abs = settings.reduced_tol_gap_rel = REFERENCE_REDUCED_TOLERANCE
    settings.reduced_tol_feas = REFERENCE_REDUCED_TOLERANCE
    settings.reduced_tol_ktratio = 100.0 * REFERENCE_REDUCED_TOLERANCE
    settings.max_step_fraction = REFERENCE_STEP_FRACTION
    settings.max_iter = REFERENCE_MAX_ITER
    settings.equilibrate_enable = False
    settings.presolve_enable = False
    return settings


def solve_reference(P, h, A, lo, up):
    """min 0.5 x'Px + h'x subject to lo <= A x <= up (infinite ends: no row), by Clarabel at
    the reference settings.

    Returns:
        (Clarabel's status as text, x); x is what Clarabel ended at whatever the status.
    """
    import clarabel
    import scipy.sparse as sp

    P, A = np.asarray(P, float), np.asarray(A, float)
    lo, up = np.asarray(lo, float), np.asarray(up, float)
    upper, lower = np.isfinite(up), np.isfinite(lo)
    rows = sp.csc_matrix(np.vstack([A[upper], -A[lower]]))
    b = np.concatenate([up[upper], -lo[lower]])
    solution = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), np.array(h, float), rows, b,
                                      [clarabel.NonnegativeConeT(len(b))], reference_settings()).solve()
    return str(solution.status), np.array(solution.x)


class ReferenceQp:
    """`solve_reference` on one program's P and A, with the backends' `solve(h, lo, up)`.

    Args:
        P, A: the program's Hessian and constraint matrix.
    """

    name = "clarabel_reference"

    def __init__(self, P, A):
        self.P = np.array(P, float)
        self.A = np.array(A, float)

    @staticmethod
    def from_program(program) -> "ReferenceQp":
        """The reference for a program of one quadratic cost and one linear constraint (as
        `systems.qp_backends.program_parts` requires)."""
        vectors = ProgramVectors(program)
        return ReferenceQp(vectors.P, vectors.A)

    def solve(self, h, lo, up) -> QpResult:
        """The reference answer; solved means a status of `REFERENCE_SOLVED`."""
        started = time.perf_counter()
        status, x = solve_reference(self.P, h, self.A, lo, up)
        return QpResult(x, status in REFERENCE_SOLVED, 0, (time.perf_counter() - started) * 1e3)
