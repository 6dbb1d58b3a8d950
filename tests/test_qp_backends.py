"""The QP backends' interface and wrappers (systems/qp_backends.py) on small programs; the
controller's backends against Clarabel on closed-loop steps are in tests/test_mpc_solvers.py."""

import numpy as np
import pytest
from pydrake.solvers import MathematicalProgram

from systems.follower_base import FaultWindow
from systems.qp_backends import (FAILED, SOLVED, FailingBackend, PersistentOsqpBackend,
                                 QpBackend, QpResult, RetryBackend, RowSlack, UnconstrainedCheck,
                                 backend_for, program_parts)

N = 2  # two periods of 3: n = 6, rows in blocks of 6


def box_program(n=3 * N):
    """min 1/2 x^T P x + h^T x, -1 <= x <= 1 and -1 <= D x <= 1 (two blocks of 3N rows)."""
    rng = np.random.default_rng(0)
    M = rng.normal(size=(n, n))
    P = M @ M.T + n * np.eye(n)
    A = np.vstack([np.eye(n), np.eye(n) - np.eye(n, k=-3)])
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(n, "x")
    prog.AddQuadraticCost(P, np.zeros(n), 0.0, x, is_convex=True)
    prog.AddLinearConstraint(A, -np.ones(2 * n), np.ones(2 * n), x)
    return prog, P, A


class Recorder(QpBackend):
    """A fake backend: answers `solved` with x = -h, counts calls, warm and reset."""

    name = "recorder"

    def __init__(self, solved=True, iterations=7):
        self.solved, self.iterations = solved, iterations
        self.calls, self.warmed, self.resets = 0, [], 0

    def solve(self, h, lo, up):
        self.calls += 1
        return QpResult(-np.asarray(h, float), self.solved, self.iterations, 0.1)

    def warm(self, x):
        self.warmed.append(np.array(x))

    def reset(self):
        self.resets += 1


def test_result_status_names():
    assert QpResult(np.zeros(1), True, 0, 0.0).status == SOLVED
    assert QpResult(np.zeros(1), False, 0, 0.0).status == FAILED


def test_failing_backend_reports_failure_exactly_inside_its_windows_and_still_solves():
    inner = Recorder()
    now = [0.0]
    backend = FailingBackend(inner, [FaultWindow("solver_fail", 1.0, 0.5), FaultWindow("solver_fail", 3.0, 0.01)],
                             lambda: now[0])
    h = np.arange(6.0)
    for t, failing in ((0.99, False), (1.0, True), (1.25, True), (1.49, True), (1.5, False),
                       (2.99, False), (3.0, True), (3.01, False)):
        now[0] = t
        result = backend.solve(h, None, None)
        assert result.solved is (not failing), t
        np.testing.assert_array_equal(result.x, -h)  # the inner answer, reported failed
    assert inner.calls == 8
    backend.warm(h)
    backend.reset()
    assert len(inner.warmed) == 1 and inner.resets == 1 and backend.name == "recorder"


def test_retry_backend_takes_the_retry_where_the_primary_fails():
    primary, retry = Recorder(solved=False, iterations=5000), Recorder(iterations=12)
    result = RetryBackend(primary, retry).solve(np.ones(6), None, None)
    assert result.solved and result.iterations == 5012 and primary.resets == 1 and retry.calls == 1
    primary = Recorder()
    result = RetryBackend(primary, retry).solve(np.ones(6), None, None)
    assert result.iterations == 7 and retry.calls == 1  # not asked
    alone = RetryBackend(Recorder(solved=False), None).solve(np.ones(6), None, None)
    assert not alone.solved


def test_unconstrained_check_answers_exactly_when_no_row_is_active():
    prog, P, A = box_program()
    inner = Recorder()
    backend = UnconstrainedCheck(inner, P, A)
    lo, up = -np.ones(12), np.ones(12)
    h = 1e-3 * np.arange(1.0, 7.0)
    result = backend.solve(h, lo, up)
    assert result.solved and result.iterations == 0 and inner.calls == 0
    np.testing.assert_allclose(result.x, np.linalg.solve(P, -h), rtol=1e-12)
    np.testing.assert_array_equal(inner.warmed[-1], result.x)
    np.testing.assert_array_equal(result.slack, np.minimum(A @ result.x - lo, up - A @ result.x))
    result = backend.solve(100.0 * np.ones(6), lo, up)  # far outside the box: the inner solver
    assert inner.calls == 1 and result.iterations == 7


def test_row_slack_is_the_distance_to_the_nearer_bound_negative_outside():
    A = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
    rows = RowSlack(A)
    x = np.array([0.5, 1.0])
    lo, up = np.array([0.0, -np.inf, 0.0]), np.array([1.0, 1.0, np.inf])
    np.testing.assert_array_equal(rows.at(x, lo, up), [0.5, -0.5, 2.0])  # row 1 broken by 0.5


def test_daqp_answer_carries_its_row_slack():
    pytest.importorskip("daqp")
    prog, P, A = box_program()
    backend = backend_for("daqp", prog, N, unconstrained_check=False)
    h = 20.0 * np.arange(1.0, 7.0)
    lo, up = -np.ones(12), np.ones(12)
    result = backend.solve(h, lo, up)
    assert result.solved and result.iterations > 0
    np.testing.assert_allclose(result.slack, np.minimum(A @ result.x - lo, up - A @ result.x), atol=1e-15)
    assert result.slack.min() >= -1e-9 and np.count_nonzero(result.slack <= 1e-9) > 0  # some row active


@pytest.mark.parametrize("name", ["osqp_persistent", "osqp", "clarabel"])
def test_each_named_chain_solves_a_constrained_program_like_clarabel(name):
    pytest.importorskip("clarabel")
    from analysis.qp_reference import ReferenceQp

    prog, P, A = box_program()
    reference = ReferenceQp.from_program(prog)
    backend = backend_for(name, prog, N)
    assert backend.name == {"osqp_persistent": "osqp_persistent", "osqp": "OSQP", "clarabel": "Clarabel"}[name]
    rng = np.random.default_rng(1)
    for _ in range(5):
        h = rng.normal(scale=20.0, size=6)
        lo, up = -np.ones(12) * rng.uniform(0.5, 1.0), np.ones(12) * rng.uniform(0.5, 1.0)
        ref = reference.solve(h, lo, up)
        result = backend.solve(h, lo, up)
        assert ref.solved and result.solved and result.iterations > 0
        np.testing.assert_allclose(result.x, ref.x, atol=1e-5)
        assert np.all(A @ result.x >= lo - 1e-5) and np.all(A @ result.x <= up + 1e-5)


def test_persistent_workspace_checks_the_program_and_its_warm_start_modes():
    prog, P, A = box_program()
    with pytest.raises(ValueError):
        PersistentOsqpBackend.from_program(prog, N, warm_start="hot")
    two = MathematicalProgram()
    x = two.NewContinuousVariables(2)
    two.AddQuadraticCost(np.eye(2), np.zeros(2), x)
    two.AddQuadraticCost(np.eye(2), np.zeros(2), x)
    with pytest.raises(ValueError):
        program_parts(two)
    with pytest.raises(ValueError):
        backend_for("gurobi", prog, N)


def test_unconstrained_check_decides_by_the_exact_rows_at_the_bound():
    # the screen (one product) only lets the exact test decide: a minimizer on a bound is taken,
    # one outside it by 1e-12 is not
    prog, P, A = box_program()
    inner = Recorder()
    backend = UnconstrainedCheck(inner, P, A)
    h = 1e-3 * np.arange(1.0, 7.0)
    rows = A @ (backend.solve(h, -np.ones(12), np.ones(12)).x)
    lo, up = -np.ones(12), np.ones(12)
    up[4] = rows[4]  # row 4 exactly at its upper bound
    result = backend.solve(h, lo, up)
    assert result.iterations == 0 and inner.calls == 0 and result.slack[4] == 0.0
    up[4] = rows[4] - 1e-12
    assert backend.solve(h, lo, up).iterations == 7 and inner.calls == 1


def test_a_sigint_during_an_osqp_solve_reaches_the_process_and_the_solve_still_ends_solved():
    """The `osqp` package's C library takes SIGINT while it solves and ends the solve
    interrupted: a follower then missed its Ctrl-C and failed that period's solve. Signals
    sent from another process at random moments of a loop of long solves must each reach
    Python's handler, and every solve end solved."""
    import os
    import signal
    import subprocess

    prog, _, _ = box_program(n=240)  # dense: a solve takes milliseconds, the signals land in them
    backend = PersistentOsqpBackend.from_program(prog, N, eps_ladder=None)
    h = np.linspace(-50.0, 50.0, 240)
    lo, up = np.full(480, -1.0), np.full(480, 1.0)
    seen = []
    previous = signal.signal(signal.SIGINT, lambda *args: seen.append(1))
    count = 20
    try:
        sender = subprocess.Popen(["bash", "-c", f"for i in $(seq {count}); do sleep 0.02; kill -INT {os.getpid()}; done"])
        results = []
        while sender.poll() is None:
            backend.reset()  # cold: every solve the same long one
            results.append(backend.solve(h, lo, up))
        for _ in range(5):  # a signal of the last moment
            results.append(backend.solve(h, lo, up))
    finally:
        signal.signal(signal.SIGINT, previous)
    assert all(r.solved for r in results)
    # each signal 20 ms after the last reaches the handler (two only merge if this process
    # sleeps through both); without handing them on, about 1 in 10 did
    assert len(seen) >= 0.8 * count
