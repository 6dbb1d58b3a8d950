"""The robust controller profile (docs/CONTROL.md) against independent math: the Riccati
terminal cost against scipy's DARE and a long-horizon least-squares problem, the MPC's
explicit linear gain against the LQR gain, the cost against a loop-built rollout, and the
braking constraint against the bounds the QP promises (never infeasible from a state
inside the bounds)."""

import numpy as np
import pytest
import scipy.linalg

from diagrams import params
from diagrams.scenario import ScenarioConfig
from systems.mpc import FollowerMpc
from systems.command_bounds import KinematicBounds
from systems.mpc_qp import (MpcQp, max_bandwidth_period_product, riccati_terminal_cost, robust_bandwidth, robust_input_weight, tracking_error_model)
from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND

DT, N = 0.01, 10
BOUNDS = KinematicBounds(np.array([1.5, 1.5, np.pi]), np.array([3.0, 3.0, 2 * np.pi]),
                         np.array([105.0, 105.0, 140 * np.pi]))
KINDS = [VELOCITY_COMMAND, ACCELERATION_COMMAND]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("omega", [2.0, 7.85, 30.0])
def test_terminal_cost_solves_the_dare(kind, omega):
    q = 20.0
    r = robust_input_weight(kind, q, omega)
    P, K = riccati_terminal_cost(kind, DT, q, r)
    A, B = tracking_error_model(kind, DT)
    Q = np.zeros_like(A)
    Q[0, 0] = q
    P_ref = scipy.linalg.solve_discrete_are(A, B, Q, np.array([[r]]))
    np.testing.assert_allclose(P, P_ref, rtol=1e-8)
    K_ref = np.linalg.solve(np.array([[r]]) + B.T @ P_ref @ B, B.T @ P_ref @ A)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8)


def test_velocity_level_closed_form_and_paper_cost_is_its_own_terminal_cost():
    # Scalar DARE, A = 1, B = dt: the closed-loop pole lam = R / (R + dt^2 P) and
    # P = R (1 - lam) / (lam dt^2), so q = R (1 - lam)^2 / (lam dt^2) (derived by hand).
    q, omega = 20.0, 7.85
    r = robust_input_weight(VELOCITY_COMMAND, q, omega)
    P, K = riccati_terminal_cost(VELOCITY_COMMAND, DT, q, r)
    lam = 1.0 - DT * K.item()
    assert q == pytest.approx(r * (1 - lam) ** 2 / (lam * DT**2), rel=1e-9)
    # Continuous-time gain sqrt(q / R) = omega, the discrete one close to it at omega dt << 1.
    assert K.item() == pytest.approx(omega, rel=0.05)
    # R = 0 (the paper's cost has no input weight): P = Q, i.e. even weights W_j = q are
    # already the infinite-horizon cost.
    P0, _ = riccati_terminal_cost(VELOCITY_COMMAND, DT, q, 0.0)
    assert P0.item() == pytest.approx(q)


def long_horizon_first_input(kind, x0, q, r, horizon=3000):
    """The first input of the unconstrained LQ problem over a long horizon without terminal
    cost, by least squares on a loop-built rollout (no Riccati involved)."""
    A, B = tracking_error_model(kind, DT)
    n = A.shape[0]
    # x_i = A^i x0 + sum_j A^(i-1-j) B w_j; cost sum_{i>=1} q e_i^2 + sum_j r w_j^2.
    # Solved backwards in blocks would be Riccati; instead: a dense least-squares problem on
    # a moderate horizon (the tail is negligible once the loop converges: |lam|^horizon).
    powers = [np.eye(n)]
    for _ in range(horizon):
        powers.append(A @ powers[-1])
    markov = np.array([(powers[k] @ B)[0, 0] for k in range(horizon)])
    Phi = np.tril(scipy.linalg.toeplitz(markov))            # e_i = ... + sum_j markov[i-1-j] w_j
    e_free = np.array([(powers[i] @ x0)[0] for i in range(1, horizon + 1)])
    # Normal equations of min q |Phi w + e_free|^2 + r |w|^2.
    w = np.linalg.solve(q * Phi.T @ Phi + r * np.eye(horizon), -q * Phi.T @ e_free)
    return w[0]


@pytest.mark.parametrize("kind", KINDS)
def test_riccati_gain_equals_long_horizon_lq_problem(kind):
    q = 20.0
    omega = 7.85
    r = robust_input_weight(kind, q, omega)
    _, K = riccati_terminal_cost(kind, DT, q, r)
    x0 = np.array([0.2]) if kind == VELOCITY_COMMAND else np.array([0.2, -0.3])
    horizon = 500 if kind == VELOCITY_COMMAND else 800  # |lam|^horizon < 1e-17
    w0 = long_horizon_first_input(kind, x0, q, r, horizon)
    assert w0 == pytest.approx(-(K @ x0).item(), rel=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_explicit_linear_gain_of_the_mpc_is_the_lqr_gain(kind):
    """Unconstrained, the short-horizon MPC with the Riccati terminal cost gives the first
    command of the infinite-horizon LQR: u_0 = ff - K x, x the tracking error (and its rate),
    for targets moving at constant velocity."""
    qp = MpcQp(kind, N, DT, BOUNDS, profile="robust", bandwidth_rad_s=7.85)
    K = qp.robust.K
    rng = np.random.default_rng(3)
    H_inv = np.linalg.inv(qp.hessian)
    for _ in range(5):
        p0 = rng.uniform(-1, 1, 3)
        t0 = rng.uniform(-1, 1, 3)
        vh = rng.uniform(-1, 1, 3)
        target = np.concatenate([t0 + vh * DT * i for i in range(1, N + 1)])
        v = rng.uniform(-1, 1, 3)
        _, h, _ = qp.cost(target, p0, v, np.zeros(3))
        u = -H_inv @ h
        e = p0 - t0  # error at t_k (t0 is the target at t_k)
        if kind == VELOCITY_COMMAND:
            expected = vh - K.item() * e
        else:
            expected = -(K[0, 0] * e + K[0, 1] * (v - vh))
        np.testing.assert_allclose(u[:3], expected, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_robust_cost_equals_a_loop_built_rollout(kind):
    q, omega = 20.0, 7.85
    qp = MpcQp(kind, N, DT, BOUNDS, weight_scale=q, profile="robust", bandwidth_rad_s=omega)
    P, R = qp.robust.P, qp.robust.R
    rng = np.random.default_rng(4)
    target = rng.uniform(-1, 1, 3 * N)
    p0, v0 = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    T = target.reshape(N, 3)

    def cost(ubar):
        U = ubar.reshape(N, 3)
        p, v, total = p0.copy(), v0.copy(), 0.0
        for i in range(N):
            if kind == VELOCITY_COMMAND:
                vel = lambda j: (T[j] - T[j - 1]) / DT
                ff = vel(i) if i >= 1 else 2 * vel(1) - vel(2)
                p = p + U[i] * DT
            else:
                # Mean of the second differences centred on t_i and t_{i+1} (1-based), the
                # ends extrapolated linearly (t_j is T[j - 1]).
                sd = lambda j: (T[j] - 2 * T[j - 1] + T[j - 2]) / DT**2
                c = i + 0.5
                lo = int(min(max(np.floor(c), 2), N - 2))
                ff = (1 - (c - lo)) * sd(lo) + (c - lo) * sd(lo + 1)
                p = p + v * DT + 0.5 * U[i] * DT**2
                v = v + U[i] * DT
            total += R * np.sum((U[i] - ff) ** 2)
            e = p - T[i]
            if i < N - 1:
                total += q * np.sum(e**2)
            elif kind == VELOCITY_COMMAND:
                total += P.item() * np.sum(e**2)
            else:
                ev = v - (T[N - 1] - T[N - 2]) / DT
                total += np.sum(P[0, 0] * e**2 + 2 * P[0, 1] * e * ev + P[1, 1] * ev**2)
        return 0.5 * total

    H, h, c = qp.cost(target, p0, v0, np.zeros(3))
    for _ in range(4):
        u = rng.uniform(-2, 2, 3 * N)
        assert 0.5 * u @ H @ u + h @ u + c == pytest.approx(cost(u), rel=1e-9)


def controller(kind, profile="robust", solver="clarabel"):
    config = ScenarioConfig()
    config.controller.kind = kind
    config.controller.profile = profile
    config.controller.solver = solver
    return FollowerMpc(params.controller_params(config))


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_braking_constraint_never_makes_the_qp_infeasible(kind):
    """From random states inside the bounds (moving fast at the target, accelerating) from
    which the paper's QP (the same bound rows, no braking rows) is feasible, the QP with the
    braking rows is solved too and its first command keeps every bound of u_k."""
    mpc = controller(kind)
    paper = controller(kind, "paper")
    checked = 0
    qp = mpc.qp
    b = qp.bounds
    rng = np.random.default_rng(7)
    for i in range(60):
        p0 = rng.uniform(-1, 1, 3)
        # Half the instances: a target running at up to twice v_max (a spinning salsa
        # leader's), the robot near its velocity bound.
        fast = i % 2 == 1
        vh = rng.uniform(-2, 2, 3) * b.v_max if fast else np.zeros(3)
        t0 = p0 + rng.uniform(-0.3, 0.3, 3)
        target = np.concatenate([t0 + vh * DT * j for j in range(1, N + 1)])
        reach = 0.999 if fast else 0.95
        if kind == "velocity":
            u2 = rng.uniform(-1, 1, 3) * b.v_max * reach
            u1 = np.clip(u2 + rng.uniform(-1, 1, 3) * b.a_max * DT, -b.v_max, b.v_max)
            v0 = u1
        else:
            v0 = rng.uniform(-1, 1, 3) * b.v_max * (reach if fast else 0.8)
            u1 = rng.uniform(-1, 1, 3) * b.a_max
            u2 = np.zeros(3)
        if paper.step(target, p0, v0, u1, u2)[1] != 0:
            continue  # no feasible plan from this state at all
        checked += 1
        u, status, _, violated = mpc.step(target, p0, v0, u1, u2)
        assert status == 0 and not violated
        lo, up = qp.first_command_interval(v0, u1, u2)
        assert np.all(u >= lo - 1e-9) and np.all(u <= up + 1e-9)
    assert checked >= 40


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
@pytest.mark.parametrize("offset_m", [0.4, 1.0])
def test_robust_mpc_recovers_from_far_without_overshoot(kind, offset_m):
    """The MPC in a loop with an ideal base (p += u dt, or the double integrator; no Drake),
    a resting target offset_m ahead: it brakes in time (passes the target by at most 2 mm,
    against the paper profile's limit cycle), is within 1 cm in time, and stays there."""
    config = ScenarioConfig()
    config.controller.kind = kind
    config.controller.profile = "robust"
    mpc = FollowerMpc(params.controller_params(config))
    qp = mpc.qp
    target = np.tile([offset_m, 0.0, 0.0], N)
    p, v, u1, u2 = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    errors = []
    for _ in range(300):
        u, status, _, violated = mpc.step(target, p, v, u1, u2)
        lo, up = qp.first_command_interval(v, u1, u2)
        assert status == 0 and not violated
        assert np.all(u >= lo - 1e-9) and np.all(u <= up + 1e-9)
        if kind == "velocity":
            p = p + u * DT
            v = u
        else:
            p = p + v * DT + 0.5 * u * DT**2
            v = v + u * DT
        u2, u1 = u1, u
        assert p[0] <= offset_m + 2e-3
        errors.append(abs(offset_m - p[0]))
    errors = np.array(errors)
    settle = 1.5 if offset_m < 0.5 else 2.5  # the robust profile's recovery criteria (docs/CONTROL.md)
    assert np.all(errors[int(settle / DT):] < 0.01)


@pytest.mark.parametrize("kind,scenario", [("velocity", "sim-velocity"), ("acceleration", "sim-acceleration")])
def test_closed_loop_eigenvalues_of_the_explicit_gain(kind, scenario):
    """The report's eigenvalues (analysis.control_report, from the QP's explicit linear gain)
    against closed forms: the paper profile hits the first predicted target exactly
    (unconstrained C ubar = r), so at the velocity level u = (t_1 - p) / dt, a deadbeat loop
    (eigenvalues 0), and at the acceleration level p_{k+1} = t_1 forces
    v_{k+1} = 2 (t_1 - p_k) / dt - v_k: with the target reached, v alternates in sign
    (an eigenvalue -1, undamped ringing). The robust profile's are those of A - B K from
    scipy's DARE (and 0 for the unused u_{k-1})."""
    from analysis.control_report import closed_loop_matrix, params_of

    paper = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(params_of(scenario, "paper"))))
    expected = [0.0, 0.0] if kind == "velocity" else [-1.0, 0.0, 0.0]
    np.testing.assert_allclose(paper, expected, atol=1e-6)
    robust_params = params_of(scenario, "robust")
    command_kind = VELOCITY_COMMAND if kind == "velocity" else ACCELERATION_COMMAND
    q = robust_params.weight_scale
    r = robust_input_weight(command_kind, q, robust_params.bandwidth_rad_s)
    A, B = tracking_error_model(command_kind, robust_params.dt)
    Q = np.zeros_like(A)
    Q[0, 0] = q
    P = scipy.linalg.solve_discrete_are(A, B, Q, np.array([[r]]))
    K = np.linalg.solve(np.array([[r]]) + B.T @ P @ B, B.T @ P @ A)
    lqr = np.linalg.eigvals(A - B @ K)
    robust = np.linalg.eigvals(closed_loop_matrix(robust_params))
    np.testing.assert_allclose(np.sort_complex(robust), np.sort_complex(np.append(lqr, 0.0)), atol=1e-7)


def test_predict_to_effect_shifts_a_constant_velocity_motion_exactly():
    from systems.mpc_qp import predict_to_effect

    v = np.array([0.5, -0.2, 0.3])
    t0 = np.array([1.0, 2.0, 0.1])
    target = np.concatenate([t0 + v * DT * i for i in range(1, N + 1)])
    pose, velocity = np.array([0.9, 2.1, 0.0]), np.array([0.4, -0.1, 0.2])
    for delay in (0.004, 0.01, 0.04):
        shifted, p = predict_to_effect(target, pose, velocity, delay, DT)
        expected = np.concatenate([t0 + v * (DT * i + delay) for i in range(1, N + 1)])
        np.testing.assert_allclose(shifted, expected, atol=1e-12)
        np.testing.assert_allclose(p, pose + velocity * delay)


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_persistent_osqp_matches_clarabel_on_the_robust_qp(kind):
    """The default backend on the robust QP (braking rows loaded) against Clarabel."""
    osqp = controller(kind, solver="osqp_persistent")
    reference = controller(kind)
    b = osqp.qp.bounds
    rng = np.random.default_rng(11)
    for _ in range(20):
        p0 = rng.uniform(-1, 1, 3)
        vh = rng.uniform(-1, 1, 3)
        t0 = p0 + rng.uniform(-0.5, 0.5, 3)
        target = np.concatenate([t0 + vh * DT * j for j in range(1, N + 1)])
        v0 = rng.uniform(-0.5, 0.5, 3) * b.v_max
        u1 = v0 if kind == "velocity" else rng.uniform(-0.5, 0.5, 3) * b.a_max
        u2 = u1.copy()
        u_a, s_a, _, _ = osqp.step(target, p0, v0, u1, u2)
        u_b, s_b, _, _ = reference.step(target, p0, v0, u1, u2)
        assert s_a == 0 and s_b == 0
        scale = b.v_max if kind == "velocity" else b.a_max
        np.testing.assert_allclose(u_a / scale, u_b / scale, atol=1e-4)


def test_loaded_velocity_rows_are_the_bounds_intersected_with_the_braking_limits():
    mpc = controller("velocity")
    qp = mpc.qp
    rng = np.random.default_rng(2)
    n = 3 * N
    for _ in range(10):
        p0 = rng.uniform(-1, 1, 3)
        target = np.tile(p0 + rng.uniform(-0.5, 0.5, 3), N)
        u1 = rng.uniform(-0.5, 0.5, 3)
        u2 = u1.copy()
        _, lo, up = mpc.qp_vectors(target, p0, np.zeros(3), u1, u2)
        b_lo, b_up = qp.braking_limits(target, p0, None, u1, u2)
        r_lo, r_up = qp.constraint_bounds(None, u1, u2)
        tol = 1e-4  # the rows' back-off (ppm of the bounds)
        np.testing.assert_allclose(up[:n], np.minimum(r_up[:n], np.maximum(b_up, r_lo[:n])), atol=tol)
        np.testing.assert_allclose(lo[:n], np.maximum(r_lo[:n], np.minimum(b_lo, r_up[:n])), atol=tol)
        assert np.any(up[:n] < r_up[:n] - 1e-3) or np.any(lo[:n] > r_lo[:n] + 1e-3)


def _scipy_delayed_radius(kind, dt, omega, delay_periods, q=20.0):
    """Spectral radius of one axis of the LQR loop (scipy's DARE at the real period dt) whose
    command acts on the tracking-error state `delay_periods` periods old."""
    r = robust_input_weight(kind, q, omega)
    A, B = tracking_error_model(kind, dt)
    Q = np.zeros_like(A)
    Q[0, 0] = q
    P = scipy.linalg.solve_discrete_are(A, B, Q, np.array([[r]]))
    K = np.linalg.solve(np.array([[r]]) + B.T @ P @ B, B.T @ P @ A)
    n, d = A.shape[0], delay_periods
    M = np.zeros((n * (d + 1), n * (d + 1)))
    M[:n, :n] = A
    M[:n, n * d:] -= B @ K
    for j in range(1, d + 1):
        M[n * j:n * (j + 1), n * (j - 1):n * j] = np.eye(n)
    return np.abs(np.linalg.eigvals(M)).max()


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("dt", [0.01, 0.028])
def test_bandwidth_cap_is_where_two_periods_of_delay_destabilise(kind, dt):
    """The per-period cap omega dt <= c: with scipy's LQR gain at the real period, the loop with
    two periods of delay on its whole state is stable just below c / dt and unstable just
    above (the criterion, independent of the dt-free bisection that found c)."""
    c = max_bandwidth_period_product(kind)
    assert _scipy_delayed_radius(kind, dt, 0.999 * c / dt, 2) < 1.0
    assert _scipy_delayed_radius(kind, dt, 1.01 * c / dt, 2) > 1.0


def test_bandwidth_cap_per_period():
    """At 10 ms neither level's designed bandwidth is capped (the sim-* designs unchanged);
    at the experiments' 28 ms the acceleration level's 29.4 rad/s is, and without the cap
    its loop is unstable with a single period of delay (the sampled loop's own), while the
    capped loop decays with it. With one period of delay the loop decays fastest near the
    cap (within 15 %): a faster design only makes the real loop slower."""
    acc, vel = ACCELERATION_COMMAND, VELOCITY_COMMAND
    assert robust_bandwidth(acc, 0.01, 29.4) == 29.4
    assert robust_bandwidth(vel, 0.01, 7.85) == robust_bandwidth(vel, 0.028, 7.85) == 7.85
    capped = robust_bandwidth(acc, 0.028, 29.4)
    assert capped < 29.4
    assert _scipy_delayed_radius(acc, 0.028, 29.4, 1) > 1.0
    assert _scipy_delayed_radius(acc, 0.028, capped, 1) < 0.8
    grid = np.linspace(0.05, 0.8, 151)
    best = grid[np.argmin([_scipy_delayed_radius(acc, 0.028, w / 0.028, 1) for w in grid])]
    c = max_bandwidth_period_product(acc)
    assert 0.85 * c <= best <= c


def test_mpc_uses_the_capped_bandwidth_in_its_explicit_gain():
    """The MPC's own explicit gain (analysis.control_report) at 28 ms, acceleration level
    (experiment-acceleration): its unconstrained loop with two periods of whole-state delay is
    (at most marginally) stable, that of the uncapped design is not even with one."""
    from analysis.control_report import explicit_gain, params_of, uncapped_qp
    from systems.mpc import build_qp

    p = params_of("experiment-acceleration", "robust")

    def radius(qp, d):
        # state (x_k, .., x_{k-d}, u_{k-1}), x = (p, v); u_k = g (x_{k-d}) + g_u1 u_{k-1}
        g_p, g_v, g_u1 = explicit_gain(p, qp)
        A, B = tracking_error_model(ACCELERATION_COMMAND, p.dt)
        n = 2 * (d + 1) + 1
        k = np.zeros(n)
        k[2 * d:2 * d + 2] = g_p, g_v
        k[-1] = g_u1
        M = np.zeros((n, n))
        M[:2, :2] = A
        M[:2] += B @ k[None, :]
        for j in range(1, d + 1):
            M[2 * j:2 * j + 2, 2 * j - 2:2 * j] = np.eye(2)
        M[-1] = k
        return np.abs(np.linalg.eigvals(M)).max()

    assert radius(build_qp(p), 2) < 1.0 + 1e-6
    assert radius(uncapped_qp(p), 1) > 1.0
