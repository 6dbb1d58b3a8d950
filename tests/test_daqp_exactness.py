"""The DAQP path's commands over whole 60 s closed loops, against an independent certificate
of optimality and against a second solver.

The QP of each step is strictly convex (the Hessian is positive definite), so a point that is
feasible and satisfies the KKT conditions with multipliers of the right signs is its unique
minimiser. The certificate is computed here without DAQP: the rows active at DAQP's point,
then the multipliers fitted by bounded least squares (scipy's BVLS; lower-bound rows <= 0,
upper-bound rows >= 0), and the stationarity residual that remains.

Clarabel (interior point) is the second solver, set for accuracy (`analysis.qp_reference`:
tolerances 1e-14, reduced tolerances 1e-12, steps at 0.8 of the way to the boundary,
equilibration off). Measured: the two agree to 1.8e-10 (velocity) and 1.5e-9 (acceleration)
on every step; the test asks 1e-8 on every step.
"""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from analysis.bench import record_inputs, scenario_for
from analysis.qp_reference import REFERENCE_SOLVED, solve_reference
from diagrams import params
from systems.mpc import FollowerMpc
from systems.qp_backends import DaqpBackend, ProgramVectors

ACTIVE_TOL = 1e-9  # a row within this (relative) of a bound is active


def kkt_certificate(H, h, A, lo, up, x):
    """(primal violation, stationarity residual relative to max|h|) of x for
    min 0.5 x'Hx + h'x s.t. lo <= A x <= up, with the multipliers of the rows active at x
    fitted under their sign constraints."""
    ax = A @ x
    at_lo = np.isfinite(lo) & (np.abs(ax - lo) <= ACTIVE_TOL * np.maximum(1.0, np.abs(lo)))
    at_up = np.isfinite(up) & (np.abs(ax - up) <= ACTIVE_TOL * np.maximum(1.0, np.abs(up)))
    violation = max(float(np.max(lo - ax)), float(np.max(ax - up)), 0.0)
    gradient = H @ x + h
    active = np.flatnonzero(at_lo | at_up)
    if active.size == 0:
        return violation, float(np.max(np.abs(gradient))) / max(1.0, float(np.max(np.abs(h))))
    # stationarity H x + h + A_a' lam = 0: a row at its lower bound has lam <= 0, one at its
    # upper bound lam >= 0, an equality row (both) either sign
    both = at_lo[active] & at_up[active]
    lower = np.where(at_lo[active] | both, -np.inf, 0.0)
    upper = np.where(at_up[active] | both, np.inf, 0.0)
    fit = lsq_linear(A[active].T, -gradient, bounds=(lower, upper), method="bvls", tol=1e-15)
    residual = float(np.max(np.abs(gradient + A[active].T @ fit.x)))
    return violation, residual / max(1.0, float(np.max(np.abs(h))))


def test_the_certificate_rejects_a_point_off_the_optimum():
    # min 0.5 |x|^2 - x_0 s.t. x_0 <= 0.5: the optimum is (0.5, 0); (0.4, 0) is feasible but
    # not optimal (no active row, the gradient is not zero)
    H, h, A = np.eye(2), np.array([-1.0, 0.0]), np.array([[1.0, 0.0]])
    lo, up = np.array([-np.inf]), np.array([0.5])
    assert kkt_certificate(H, h, A, lo, up, np.array([0.5, 0.0])) == (0.0, 0.0)
    assert kkt_certificate(H, h, A, lo, up, np.array([0.4, 0.0]))[1] > 0.5
    # the same point against a lower bound x_0 >= 0.5 (optimum x_0 = 1): the row is active but
    # its multiplier would have the wrong sign
    assert kkt_certificate(H, h, A, np.array([0.5]), np.array([np.inf]), np.array([0.5, 0.0]))[1] > 0.4


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_daqp_is_the_exact_optimum_on_every_step_of_a_60_s_closed_loop(kind):
    pytest.importorskip("clarabel")
    config = scenario_for(kind, 10, "daqp", 60.0)
    inputs = record_inputs(config)
    assert len(inputs) >= 5800
    p = params.controller_params(config)
    loader = FollowerMpc(p)
    vectors = ProgramVectors(loader.program)
    H, A = vectors.P, vectors.A
    daqp = DaqpBackend.from_program(FollowerMpc(p).program)
    worst_violation = worst_residual = 0.0
    apart = []
    widest = 0.0
    for step in inputs:
        h, lo, up = (np.array(v) for v in loader.qp_vectors(*step))
        got = daqp.solve(h, lo, up)
        assert got.solved
        violation, residual = kkt_certificate(H, h, A, lo, up, got.x)
        worst_violation, worst_residual = max(worst_violation, violation), max(worst_residual, residual)
        status, x = solve_reference(H, h, A, lo, up)
        assert status in REFERENCE_SOLVED, status  # 1e-14, or at least 1e-12
        gap = float(np.max(np.abs(x[:3] - got.x[:3])))
        widest = max(widest, gap)
        if gap > 1e-8:
            apart.append(gap)
    # the figures the README quotes (`pytest -m slow -s tests/test_daqp_exactness.py`)
    print(f"\n{kind}: {len(inputs)} steps, DAQP feasible to {worst_violation:.1e}, KKT residual "
          f"{worst_residual:.1e}, Clarabel's first command at most {widest:.1e} apart")
    assert worst_violation <= 1e-9 and worst_residual <= 1e-9, (worst_violation, worst_residual)
    # Clarabel: the first command equal to DAQP's to 1e-8 on every step
    assert not apart, (len(apart), max(apart))
