"""The reference QP answer (`analysis.qp_reference`) against the exact optimum found by brute
force: every choice of active rows (each row free, at its lower or at its upper end), the
equality-constrained minimiser of each by one linear solve, the feasible one of least cost."""

import itertools

import numpy as np
import pytest
from pydrake.solvers import MathematicalProgram

pytest.importorskip("clarabel")

from analysis.qp_reference import REFERENCE_SOLVED, ReferenceQp, solve_reference  # noqa: E402


def brute_force_optimum(P, h, A, lo, up, tol=1e-10):
    """The minimiser of 0.5 x'Px + h'x over lo <= A x <= up (P positive definite), by
    enumerating the active sets."""
    n, m = P.shape[0], A.shape[0]
    best, best_cost = None, np.inf
    for choice in itertools.product((0, -1, 1), repeat=m):
        rows = [i for i in range(m) if choice[i] != 0]
        ends = np.array([lo[i] if choice[i] < 0 else up[i] for i in rows])
        if not np.all(np.isfinite(ends)):
            continue
        Aa = A[rows]
        if rows and np.linalg.matrix_rank(Aa) < len(rows):
            continue
        kkt = np.block([[P, Aa.T], [Aa, np.zeros((len(rows), len(rows)))]])
        x = np.linalg.solve(kkt, np.concatenate([-h, ends]))[:n]
        ax = A @ x
        if np.all(ax >= lo - tol) and np.all(ax <= up + tol):
            cost = 0.5 * x @ P @ x + h @ x
            if cost < best_cost:
                best, best_cost = x, cost
    return best


def random_qp(rng, n=3, m=4):
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    A = rng.normal(size=(m, n))
    centre = A @ rng.normal(scale=0.3, size=n)  # a feasible point inside every row
    lo = centre - rng.uniform(0.1, 1.0, size=m)
    up = centre + rng.uniform(0.1, 1.0, size=m)
    lo[rng.uniform(size=m) < 0.25] = -np.inf
    up[rng.uniform(size=m) < 0.25] = np.inf
    h = rng.normal(scale=3.0, size=n)
    return P, h, A, lo, up


def test_the_reference_is_the_brute_force_optimum_on_random_qps():
    rng = np.random.default_rng(7)
    active = 0
    for _ in range(40):
        P, h, A, lo, up = random_qp(rng)
        exact = brute_force_optimum(P, h, A, lo, up)
        status, x = solve_reference(P, h, A, lo, up)
        assert status in REFERENCE_SOLVED, status
        np.testing.assert_allclose(x, exact, atol=1e-9)
        ax = A @ exact
        active += np.count_nonzero(np.isclose(ax, lo) | np.isclose(ax, up)) > 0
    assert active >= 20, "the problems should have active rows, not only free minima"


def test_an_ill_conditioned_qp_is_solved_to_the_brute_force_optimum():
    # condition number 1e6 (as the acceleration level's 6.6e5), two rows active at the optimum
    P = np.diag([1e6, 1.0, 1.0])
    h = np.array([-3e6, -5.0, 0.5])
    A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [1.0, -1.0, 0.0]])
    lo, up = np.array([-2.0, -1.0, -np.inf]), np.array([2.0, 1.0, 10.0])
    exact = brute_force_optimum(P, h, A, lo, up)
    assert exact[0] == pytest.approx(2.0)  # the unconstrained 3.0 is cut by the first row
    status, x = solve_reference(P, h, A, lo, up)
    assert status in REFERENCE_SOLVED
    np.testing.assert_allclose(x, exact, atol=1e-9)


def test_the_program_form_reads_the_program_and_reports_infeasibility():
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(2)
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    A = np.array([[1.0, 1.0], [1.0, -1.0]])
    prog.AddQuadraticCost(P, np.zeros(2), 0.0, x, is_convex=True)
    prog.AddLinearConstraint(A, -np.ones(2), np.ones(2), x)
    reference = ReferenceQp.from_program(prog)
    np.testing.assert_array_equal(reference.P, P)
    np.testing.assert_array_equal(reference.A, A)
    h, lo, up = np.array([-4.0, 1.0]), np.array([-1.0, -0.5]), np.array([0.5, 1.0])
    result = reference.solve(h, lo, up)
    assert result.solved and result.solve_ms > 0.0
    np.testing.assert_allclose(result.x, brute_force_optimum(P, h, A, lo, up), atol=1e-9)
    # x0 + x1 >= 2 and x0 + x1 <= 1 at once: no point
    A2 = np.array([[1.0, 1.0], [1.0, 1.0]])
    infeasible = ReferenceQp(P, A2).solve(h, np.array([2.0, -np.inf]), np.array([np.inf, 1.0]))
    assert not infeasible.solved
