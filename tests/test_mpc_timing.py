"""The MPC's per-step statistics (solver_status columns 4-6, metrics.json's timing keys,
timing.png): consistent with each other, with the QP solution they describe and with numpy's
percentiles of the logged arrays. No timed assertion: what is checked are relations that
hold whatever the machine's speed."""

import json

import numpy as np
import pytest

from analysis.bench import record_inputs
from analysis.metrics import TIMING_COLUMNS, mpc_timing_metrics
from analysis.runs import run, simulate
from diagrams.params import controller_params
from diagrams.scenario import load_scenario
from systems import follower_base as fb
from systems.mpc import ACTIVE_ROW_TOLERANCE, FollowerMpc

SOLVERS = ["osqp_persistent", "daqp"]


@pytest.fixture(scope="module", params=SOLVERS)
def loop(request):
    """A 4 s closed loop of sim-velocity with the solver and the paper's profile (its QPs ride
    their bounds, so the active-set and iteration columns are exercised): (config, log, metrics)."""
    config = load_scenario("sim-velocity", ["sim.duration_s=4.0", f"controller.solver={request.param}",
                                            "controller.profile=paper"])
    log, metrics, _ = simulate(scenario=config)
    return config, log, metrics


def test_the_timing_columns_are_consistent_on_every_step(loop):
    config, log, _ = loop
    status = log["solver_status"]
    assert status.shape[1] == fb.STATUS_SIZE
    active = status[:, fb.STATUS_ACTIVE] > 0.5
    assert active.sum() > 250 and not np.any(status[~active])  # all zero before the control start
    s = status[active]
    update, solve, overhead = s[:, fb.STATUS_UPDATE_MS], s[:, fb.STATUS_SOLVE_MS], s[:, fb.STATUS_OVERHEAD_MS]
    assert np.all(solve > 0.0) and np.all(solve <= update)
    assert np.array_equal(overhead, update - solve) and np.all(overhead >= 0.0)
    solved = s[:, fb.STATUS_CODE] < 0.5
    assert solved.all()  # a clean run: every step solved
    active_set = s[:, fb.STATUS_ACTIVE_SET]
    assert np.all(active_set >= 0) and np.array_equal(active_set, np.round(active_set))
    iterations = s[:, fb.STATUS_ITERATIONS]
    # a constrained optimum needs the solver (the unconstrained minimizer broke a row)
    assert np.all(iterations[active_set > 0] > 0)
    assert np.median(active_set) >= 5  # these QPs ride their bounds: the test sees active sets


def test_metrics_are_numpys_percentiles_of_the_logged_columns(loop):
    _, log, metrics = loop
    status = log["solver_status"]
    s = status[status[:, fb.STATUS_ACTIVE] > 0.5]
    for prefix, column in TIMING_COLUMNS.items():
        values = s[:, column]
        values = values[values >= 0.0]  # the active set's NO_ACTIVE_SET (-1) left out
        for suffix, q in (("p50", 50), ("p99", 99), ("p999", 99.9)):
            assert metrics[f"{prefix}_{suffix}"] == pytest.approx(np.percentile(values, q), rel=1e-12), prefix
        assert metrics[f"{prefix}_max"] == values.max()
    # the update's keys keep their meaning: percentiles of column 1, the whole update
    update = s[:, fb.STATUS_UPDATE_MS]
    assert metrics["mpc_solve_ms_p50"] == pytest.approx(np.percentile(update, 50), rel=1e-12)
    assert metrics["mpc_solve_ms_p999"] == pytest.approx(np.percentile(update, 99.9), rel=1e-12)
    assert metrics["mpc_solve_ms_max"] == update.max()
    assert metrics["mpc_qp_solve_ms_p50"] <= metrics["mpc_solve_ms_p50"]


def test_fallback_steps_have_no_active_set_and_are_left_out_of_its_percentiles():
    """A fallback step (no QP solution used) logs NO_ACTIVE_SET as its active set; the metrics
    skip it."""
    status = np.zeros((4, fb.STATUS_SIZE))
    status[:, fb.STATUS_ACTIVE_SET] = [3.0, fb.NO_ACTIVE_SET, 5.0, 7.0]
    status[:, fb.STATUS_UPDATE_MS] = [0.1, 0.2, 0.3, 0.4]
    metrics = mpc_timing_metrics(status)
    assert metrics["mpc_active_set_max"] == 7.0 and metrics["mpc_active_set_p50"] == 5.0
    assert metrics["mpc_solve_ms_max"] == 0.4
    # the older 4-column status: the update's max alone
    assert mpc_timing_metrics(status[:, :4]) == {"mpc_solve_ms_max": 0.4}


def _count_active(A, x, lo, up, tolerance):
    """Independent count: row by row, is A_i x within tolerance_i of lo_i or up_i (or beyond)?"""
    count = 0
    for i in range(A.shape[0]):
        value = float(A[i] @ x)
        if value - lo[i] <= tolerance[i] or up[i] - value <= tolerance[i]:
            count += 1
    return count


@pytest.mark.parametrize("solver", SOLVERS)
def test_active_set_size_equals_a_count_from_the_solution_and_its_bounds(solver):
    """On steps recorded from a closed loop, replayed through a FollowerMpc: its active-set
    size equals a row-by-row count of A ubar against the program's bounds (from another
    block's `qp_vectors`), ubar the QP solution the step stored in its plan."""
    config = load_scenario("sim-velocity", ["sim.duration_s=3.0", f"controller.solver={solver}"])
    trace = record_inputs(config)
    params = controller_params(config)
    mpc, recorder = FollowerMpc(params), FollowerMpc(params)
    bound = np.concatenate([np.asarray(params.bounds.v_max), np.asarray(params.bounds.a_max) * params.dt,
                            np.asarray(params.bounds.j_max) * params.dt ** 2])
    counts = []
    plan = np.zeros(3 * params.N + 1)
    for inputs in trace[::5]:
        u, status, iterations, _ = mpc.step(*inputs, plan=plan)
        assert status == 0
        solve_ms, active_set = mpc.last_step_stats
        _, lo, up = recorder.qp_vectors(*inputs)  # the same program's bounds, another block
        # each row's tolerance from its bound (velocity, acceleration, jerk rows per axis)
        rows = np.arange(lo.size)
        tolerance = ACTIVE_ROW_TOLERANCE * bound[3 * (rows // (3 * params.N)) + rows % 3]
        expected = _count_active(recorder.qp.A, plan[:-1], lo, up, tolerance)
        assert active_set == expected
        assert solve_ms > 0.0 and (iterations > 0 or expected == 0)
        counts.append(expected)
    assert len(counts) > 30 and max(counts) >= 10  # steps with many active rows were checked


def test_pbdr_simulate_writes_the_timing_figure(tmp_path):
    config = load_scenario("sim-velocity", ["sim.duration_s=2.0"])
    run(scenario=config, out_dir=tmp_path, quiet=True)
    png = (tmp_path / "timing.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert {f"{p}_{s}" for p in TIMING_COLUMNS for s in ("p50", "p99", "p999", "max")} <= set(metrics)


def test_a_fallback_step_reports_no_solver_call_and_no_active_set():
    """NaN inputs: the brake fallback, no solver call (solve 0 ms) and NO_ACTIVE_SET; the next
    solved step reports its solve time and a count again."""
    config = load_scenario("sim-velocity")
    mpc = FollowerMpc(controller_params(config))
    n = 3 * config.controller.N
    target = np.tile([0.5, 0.0, 0.0], n // 3)
    u, status, iterations, _ = mpc.step(np.full(n, np.nan), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    assert status == 1 and iterations == 0 and mpc.last_step_stats == (0.0, fb.NO_ACTIVE_SET)
    u, status, iterations, _ = mpc.step(target, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    solve_ms, active_set = mpc.last_step_stats
    assert status == 0 and solve_ms > 0.0 and active_set >= 1 and iterations > 0  # the jerk bound holds u_k
