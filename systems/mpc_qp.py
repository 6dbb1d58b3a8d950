"""The MPC of the paper (Sect. IV) as a quadratic program: numpy math, no Drake context.

Decision variable: ubar = (u_k, ..., u_{k+N-1}) in R^{3N}, flattened [ux0, uy0, uth0, ux1, ...].
Cost (paper (15)/(24)):

    J(ubar) = 1/2 ubar^T W~ ubar + h^T ubar + c,   W~ = C^T W C,  h = -C^T W r,  c = 1/2 r^T W r

which is 1/2 (r - C ubar)^T W (r - C ubar) expanded (paper (14)), plus the optional Sect. VII
smoothing term (see `accel_cost` below). Constraints are rows `lower <= A ubar <= upper`
(paper "A ubar <= b", written two-sided); A is constant for a given command kind, only the
bounds move with the state, so a solver program can be built once and updated in place.

The command kind is what the base is sent (`systems.omnibase.VELOCITY_COMMAND` or
`ACCELERATION_COMMAND`): it selects the paper's velocity-level or acceleration-level MPC.

Velocity level (Sect. IV-B), command u = robot velocity (m/s, m/s, rad/s):
    model (9):   p_{k+1} = p_k + u_k dt
    poses (10):  p_{k+i} = p_k + sum_{j=0}^{i-1} u_{k+j} dt      (1 <= i <= N)
                 The paper prints sum_{j=1}^{i-1} u_{r,k+j}: a typo. It contradicts (9) (it
                 would give p_{k+1} = p_k) and the printed C (12), which has the diagonal.
    C (12):      dt * block lower-triangular ones (diagonal included)
    r (13):      pbar_h - (p_k, ..., p_k)
    rows (16):   |u_{k+i}| <= v_max                                   i = 0..N-1
    rows (17):   |u_{k+i} - u_{k+i-1}| <= a_max dt                    (u_{k-1}: last applied)
    rows (18):   |u_{k+i} - 2 u_{k+i-1} + u_{k+i-2}| <= j_max dt^2    (u_{k-1}, u_{k-2} applied)

Acceleration level (Sect. IV-C), command u = robot acceleration (m/s^2, m/s^2, rad/s^2):
    model (19):  p_{k+1} = p_k + v_k dt + 1/2 u_k dt^2,  v_{k+1} = v_k + u_k dt
    poses (20):  p_{k+i} = p_k + i v_k dt + sum_{j=0}^{i-1} (i - j - 1/2) u_{k+j} dt^2
    C (22):      C_ij = (i - j + 1/2) dt^2 I for j <= i (1-based block indices; j is the
                 block of u_{k+j-1}, so this is (20) re-indexed: both are right as printed)
    r (23):      pbar_h - (p_k, ..., p_k) - (v_k, 2 v_k, ..., N v_k) dt
    rows (25):   |v_k + sum_{j=0}^{i-1} u_{k+j} dt| <= v_max          i = 1..N
    rows (26):   |u_{k+i}| <= a_max                                   i = 0..N-1
    rows (27):   |u_{k+i} - u_{k+i-1}| <= j_max dt                    (u_{k-1}: last applied)

Both C are square and invertible (lower triangular, non-zero diagonal), so W~ is positive
definite and the QP strictly convex (paper, end of IV-B); unconstrained, the optimum makes
C ubar = r, i.e. the predicted poses hit the predicted targets exactly.

Sect. VII term `accel_cost` (>= 0), added to J as accel_cost * sum_i ||a_{k+i}||^2 with
    acceleration level: a_{k+i} = u_{k+i}, the commanded acceleration;
    velocity level:     a_{k+i} = (u_{k+i} - u_{k+i-1}) / dt, the finite-difference
                        acceleration of the velocity commands (u_{k-1} the last applied one).
The axes are summed unweighted (theta in rad/s^2). At the velocity level the 1/dt^2 makes
the same accel_cost much stronger than at the acceleration level.

Bounds are per axis in SI units (x, y in m/s^k, theta in rad/s^k); the scenario files give
theta in degrees and `diagrams.params.controller_params` converts them. Nothing here uses
degrees.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from systems.command_bounds import CommandBounds, KinematicBounds
from systems.lipm import unwrap_near
from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND



def default_weights(N: int, weight_scale: float = 20.0, weight_decay: float = 2.0) -> np.ndarray:
    """W = blockdiag(W_1..W_N), W_j = (weight_scale / weight_decay^j) I_3.

    The paper (Sect. V) uses weight_scale 20, weight_decay 2: the weights halve along the
    horizon, so the cost looks only 2-3 steps ahead. weight_decay 1 weights the horizon
    evenly, which brakes earlier and removes most of the overshoot from a distant start
    (an option of this implementation, not the paper's).
    """
    return np.diag(np.repeat([weight_scale / weight_decay**j for j in range(1, N + 1)], 3))


def prediction_matrix(command_kind: str, N: int, dt: float) -> np.ndarray:
    """C of (12) (velocity) or (22) (acceleration), shape (3N, 3N)."""
    i = np.arange(1, N + 1)[:, None]
    j = np.arange(1, N + 1)[None, :]
    if command_kind == VELOCITY_COMMAND:
        blocks = np.where(j <= i, dt, 0.0)
    elif command_kind == ACCELERATION_COMMAND:
        blocks = np.where(j <= i, (i - j + 0.5) * dt * dt, 0.0)
    else:
        raise ValueError(command_kind)
    return np.kron(blocks, np.eye(3))


def free_response(command_kind: str, N: int, dt: float, p_r, v_r=None) -> np.ndarray:
    """The constant (ubar-independent) part of pbar_r: (11) or (21), shape (3N,)."""
    p_r = np.asarray(p_r, dtype=float)
    out = np.tile(p_r, N)
    if command_kind == ACCELERATION_COMMAND:
        v_r = np.asarray(v_r, dtype=float)
        out = out + np.kron(np.arange(1, N + 1, dtype=float), v_r) * dt
    return out


def difference_matrix(N: int) -> np.ndarray:
    """D (3N x 3N) with (D ubar)_i = u_i - u_{i-1} (u_{-1} excluded: block 0 is u_0)."""
    return np.kron(np.eye(N) - np.eye(N, k=-1), np.eye(3))


def second_difference_matrix(N: int) -> np.ndarray:
    """D2 with (D2 ubar)_i = u_i - 2 u_{i-1} + u_{i-2} (terms before u_0 excluded)."""
    return np.kron(np.eye(N) - 2.0 * np.eye(N, k=-1) + np.eye(N, k=-2), np.eye(3))


def cumulative_matrix(N: int, dt: float) -> np.ndarray:
    """S with (S ubar)_i = sum_{j<=i} u_j dt (rows of (25) without v_k)."""
    return np.kron(np.tril(np.ones((N, N))), np.eye(3)) * dt



PROFILES = ("paper", "robust")


def tracking_error_model(command_kind: str, dt: float):
    """(A_e, B_e) of one axis of the tracking-error dynamics, error e = robot - target.

    Velocity level: e_{k+1} = e_k + dt w_k, w = u - v_h (the command relative to the
    target's velocity). Acceleration level: x = (e, e_v), e_v = v_r - v_h,
    x_{k+1} = [[1, dt], [0, 1]] x_k + [dt^2/2, dt] w_k, w = u - a_h. Both are the paper's
    models (9) and (19) written relative to the target.
    """
    if command_kind == VELOCITY_COMMAND:
        return np.array([[1.0]]), np.array([[dt]])
    if command_kind == ACCELERATION_COMMAND:
        return np.array([[1.0, dt], [0.0, 1.0]]), np.array([[0.5 * dt * dt], [dt]])
    raise ValueError(command_kind)


def robust_input_weight(command_kind: str, q: float, bandwidth_rad_s: float) -> float:
    """R of the robust profile's stage cost q e^2 + R w^2 (per axis) from the closed-loop
    bandwidth omega: the continuous-time LQR of the integrator (velocity level) has the gain
    sqrt(q / R) = omega, that of the double integrator (acceleration level) the natural
    frequency (q / R)^(1/4) = omega (damping 1/sqrt(2)); the discrete gain follows from
    `riccati_terminal_cost`."""
    order = 1 if command_kind == VELOCITY_COMMAND else 2
    return float(q) / float(bandwidth_rad_s) ** (2 * order)


# The robust profile's loop must stay stable with this many periods of delay on its whole state
# (`max_bandwidth_period_product`).
ROBUST_DELAY_MARGIN_PERIODS = 2


def delayed_loop_spectral_radius(command_kind: str, omega_dt: float, delay_periods: int) -> float:
    """Spectral radius of one axis of the robust profile's unconstrained loop (the LQR of
    `riccati_terminal_cost` for the bandwidth omega) when its command acts on the tracking-error
    state of `delay_periods` periods before: x_{k+1} = A_e x_k - B_e K x_{k-d}.

    Time is measured in periods (dt = 1): the error model, scaled by dt (position, velocity
    dt, input dt^order), has the same gain for the same omega dt, so the result depends on
    omega dt alone."""
    order = 1 if command_kind == VELOCITY_COMMAND else 2
    A, B = tracking_error_model(command_kind, 1.0)
    _, K = riccati_terminal_cost(command_kind, 1.0, 1.0, 1.0 / float(omega_dt) ** (2 * order))
    n, d = A.shape[0], int(delay_periods)
    M = np.zeros((n * (d + 1), n * (d + 1)))
    M[:n, :n] = A
    M[:n, n * d:n * (d + 1)] -= B @ K
    for j in range(1, d + 1):  # the delay line x_{k-1}, .., x_{k-d}
        M[n * j:n * (j + 1), n * (j - 1):n * j] = np.eye(n)
    return float(np.abs(np.linalg.eigvals(M)).max())


@functools.lru_cache(maxsize=None)
def max_bandwidth_period_product(command_kind: str,
                                 delay_periods: int = ROBUST_DELAY_MARGIN_PERIODS) -> float:
    """The largest omega dt whose robust loop is still stable with `delay_periods` periods of
    unmodelled delay on its whole state (`delayed_loop_spectral_radius` = 1, by bisection).

    Why a cap per period (docs/CONTROL.md, section 2): a sampled loop has a delay of its own
    of about one period (the sample its estimate starts from is up to a period old when the
    command is computed, and the command is held for a period), which the LQR design does
    not see; a bandwidth chosen in rad/s for one period is too fast for a longer one. Keeping
    the loop stable with twice that delay (the delay margin's analogue of a gain margin of 2)
    leaves as much again for what the model leaves out (servo lag, latency). Acceleration
    level: omega dt <= 0.332 (a slower loop would not decay faster: with one period of delay
    the decay is fastest at omega dt = 0.29, tests/test_robust_profile.py); velocity level:
    omega dt <= 1.0.
    """
    lo, hi = 1e-3, 4.0
    if delayed_loop_spectral_radius(command_kind, hi, delay_periods) < 1.0:
        return hi
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if delayed_loop_spectral_radius(command_kind, mid, delay_periods) < 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def robust_bandwidth(command_kind: str, dt: float, bandwidth_rad_s: float) -> float:
    """The robust profile's bandwidth at the period dt: the configured one (designed for the
    10 ms period, docs/CONTROL.md), capped at `max_bandwidth_period_product` / dt. At 10 ms
    neither level's cap binds (33 rad/s against 29.4 at the acceleration level); at the
    experiments' 28 ms the acceleration level's 29.4 rad/s (omega dt 0.82, unstable with a
    single period of delay) becomes 11.9 rad/s."""
    return min(float(bandwidth_rad_s), max_bandwidth_period_product(command_kind) / float(dt))


def riccati_terminal_cost(command_kind: str, dt: float, q: float, r: float,
                          tol: float = 1e-13, max_iter: int = 200000):
    """(P, K): the stabilizing solution of the discrete algebraic Riccati equation of one
    axis of the tracking-error dynamics (`tracking_error_model`) with the stage cost
    x^T Q x + R w^2, Q = q on the position error only, and the LQR gain (w = -K x).

    Found by iterating the Riccati recursion P <- Q + A^T P A - A^T P B (R + B^T P B)^-1
    B^T P A from P = Q to convergence (tests check it against scipy's
    solve_discrete_are and a long-horizon QP). With R = 0 at the velocity level P = Q: the
    paper's unweighted-input cost is its own infinite-horizon cost (deadbeat).
    """
    A, B = tracking_error_model(command_kind, dt)
    n = A.shape[0]
    Q = np.zeros((n, n))
    Q[0, 0] = float(q)
    P = Q.copy()
    for _ in range(max_iter):
        S = float(r) + (B.T @ P @ B).item()
        K = (B.T @ P @ A) / S
        P_next = Q + A.T @ P @ A - A.T @ P @ B @ K
        P_next = 0.5 * (P_next + P_next.T)
        if np.max(np.abs(P_next - P)) <= tol * max(1.0, np.max(np.abs(P_next))):
            P = P_next
            break
        P = P_next
    K = (B.T @ P @ A) / (float(r) + (B.T @ P @ B).item())
    return P, K


def feedforward_matrix(command_kind: str, N: int, dt: float) -> np.ndarray:
    """F (N x N, one axis): the target's velocity (velocity level) or acceleration
    (acceleration level) over each horizon period from the predicted targets t_1..t_N,
    ff_i = (F t)_i for the command u_{k+i}, i = 0..N-1.

    Velocity: ff_i = (t_{i+1} - t_i) / dt for i >= 1, ff_0 = 2 ff_1 - ff_2 (t_0 is not an
    input: the velocity extrapolated linearly; N = 2: ff_0 = ff_1).
    Acceleration: the acceleration half a period after t_i from the second differences of the
    targets (below); N < 3: zero.
    """
    F = np.zeros((N, N))
    if N < 2:
        return F
    if command_kind == VELOCITY_COMMAND:
        for i in range(1, N):
            F[i, i - 1] -= 1.0 / dt  # t_i is the target at 0-based index i - 1
            F[i, i] += 1.0 / dt
        F[0] = 2.0 * F[1] - F[2] if N >= 3 else F[1]
        return F
    if N < 3:
        return F
    # SD_j: the second difference centred on t_j (1-based j = 2..N-1). The constant
    # accelerations u that pass through the samples obey SD_j = (u_{j-1} + u_j) / 2, so u_i is
    # the mean of SD_i and SD_{i+1}, i.e. the acceleration half a period after t_i; where one of
    # them is missing, the nearest two SD are extrapolated linearly.
    SD = np.zeros((N + 1, N))  # row j: SD_j (rows 2..N-1 filled)
    for j in range(2, N):
        SD[j, j - 2] += 1.0 / dt**2
        SD[j, j - 1] -= 2.0 / dt**2
        SD[j, j] += 1.0 / dt**2
    if N == 3:
        return np.tile(SD[2], (N, 1))
    for i in range(N):
        centre = i + 0.5  # u_i ~ SD at "j = i + 1/2"
        lo = int(min(max(np.floor(centre), 2), N - 2))
        w = centre - lo
        F[i] = (1.0 - w) * SD[lo] + w * SD[lo + 1]
    return F


def predict_to_effect(p_h_bar, pose, velocity, delay_s: float, dt: float):
    """(targets, pose) predicted to the time a command takes effect, `delay_s` after the
    controller's event (the servo lag and any latency the estimator has not compensated).

    The horizon's targets t_i (at t_k + i dt) become t(t_k + i dt + delay_s), linearly
    interpolated between the predicted samples and extrapolated past t_N with the last
    difference; the pose becomes pose + velocity * delay_s (velocity: the base's measured
    one). With a first-order servo lag tau the base's position lags the commanded motion by
    about tau (velocity * tau when tracking at constant velocity): aiming tau ahead from
    where the base will be by then removes that lag from the tracking error.
    """
    t = np.asarray(p_h_bar, float).reshape(-1, 3)
    n = t.shape[0]
    delay = float(delay_s)
    if delay <= 0.0:
        return t.reshape(-1).copy(), np.asarray(pose, float).copy()
    times = np.arange(1, n + 1, dtype=float) * dt
    query = times + delay
    last = (t[-1] - t[-2]) / dt if n >= 2 else np.zeros(3)
    out = np.empty_like(t)
    for axis in range(3):
        inside = np.interp(query, times, t[:, axis])
        beyond = t[-1, axis] + last[axis] * (query - times[-1])
        out[:, axis] = np.where(query > times[-1], beyond, inside)
    return out.reshape(-1), np.asarray(pose, float) + np.asarray(velocity, float) * delay


@dataclasses.dataclass
class RobustCost:
    """The robust profile's cost J = 1/2 y^T M y over the outputs
    y = G ubar + T pbar_h + S_p p_r + S_v v_r (all axes, ubar's layout):

        y = (e_1..e_N, [e_v,N], w_0..w_{N-1}),  e_i = p_{k+i} - p_h,i,  w_i = u_{k+i} - ff_i,
        M = blockdiag(q .. q, P (terminal, e_N [and e_v,N]), R .. R),

    i.e. sum_{i<N} q |e_i|^2 + x_N^T P x_N + sum_i R |w_i|^2, the finite-horizon LQR cost of
    the tracking error with the Riccati terminal cost. Unconstrained and with a target of
    constant velocity (acceleration), its first command is the LQR's.
    """

    G: np.ndarray
    M: np.ndarray
    T: np.ndarray
    S_p: np.ndarray
    S_v: np.ndarray
    P: np.ndarray       # terminal cost of one axis
    K: np.ndarray       # LQR gain of one axis (w = -K x)
    R: float
    q: float

    @staticmethod
    def of(command_kind: str, N: int, dt: float, q: float, bandwidth_rad_s: float) -> "RobustCost":
        """The cost for the bandwidth as given (`MpcQp` passes `robust_bandwidth`'s)."""
        R = robust_input_weight(command_kind, q, bandwidth_rad_s)
        P, K = riccati_terminal_cost(command_kind, dt, q, R)
        C1 = prediction_matrix(command_kind, N, dt)[::3, ::3]
        I = np.eye(N)
        F = feedforward_matrix(command_kind, N, dt)
        rows_G, rows_T, rows_p, rows_v = [C1], [-I], [np.ones((N, 1))], []
        acc = command_kind == ACCELERATION_COMMAND
        rows_v.append(dt * np.arange(1, N + 1, dtype=float)[:, None] if acc else np.zeros((N, 1)))
        if acc:
            back = np.zeros((1, N))
            back[0, N - 1] = 1.0 / dt
            if N >= 2:
                back[0, N - 2] = -1.0 / dt
            rows_G.append(dt * np.ones((1, N)))
            rows_T.append(-back)
            rows_p.append(np.zeros((1, 1)))
            rows_v.append(np.ones((1, 1)))
        rows_G.append(I)
        rows_T.append(-F)
        rows_p.append(np.zeros((N, 1)))
        rows_v.append(np.zeros((N, 1)))
        G1, T1 = np.vstack(rows_G), np.vstack(rows_T)
        Sp1, Sv1 = np.vstack(rows_p), np.vstack(rows_v)
        m = N + (1 if acc else 0)
        M1 = np.zeros((m + N, m + N))
        M1[np.arange(N), np.arange(N)] = q
        k = P.shape[0]
        M1[N - 1:N - 1 + k, N - 1:N - 1 + k] = P
        M1[np.arange(m, m + N), np.arange(m, m + N)] = R
        I3 = np.eye(3)
        return RobustCost(G=np.kron(G1, I3), M=np.kron(M1, I3), T=np.kron(T1, I3),
                          S_p=np.kron(Sp1, I3), S_v=np.kron(Sv1, I3), P=P, K=K, R=R, q=float(q))

    def hessian(self) -> np.ndarray:
        return self.G.T @ self.M @ self.G

    def offset(self, p_h_bar, p_r, v_r) -> np.ndarray:
        """y at ubar = 0."""
        return self.T @ p_h_bar + self.S_p @ p_r + self.S_v @ v_r


def braking_velocity_limits(command_kind: str, N: int, dt: float, bounds: KinematicBounds,
                            distance, target_velocity, v_r=None, u_prev1=None, u_prev2=None,
                            fraction: float = 0.5):
    """(lower, upper), each (N, 3): the braking constraint on the robot's velocity over the
    horizon (velocity level: u_{k+i}; acceleration level: v_{k+i+1}, the quantity of the
    rows (25)), per axis.

    Towards the target, the velocity relative to the target's may not exceed
    sqrt(2 a_b |d|), a_b = fraction * a_max, d = target - robot now (signed): from there the
    robot can still stop relative to the target at a_b (the rest of a_max is left to the
    target's own acceleration and to the linear law near the target, whose deceleration at
    the crossing of the two, 2 a_b, is a_max for fraction 1/2). Away from the target it is
    only bounded by v_max. So that the constraint never makes the QP infeasible, each limit
    is widened to the fastest braking the rate bounds allow from the last commands (the
    velocity sequence of maximal deceleration at the jerk bound), which obeys every row.
    """
    b = bounds
    d = np.asarray(distance, float)
    vh = np.asarray(target_velocity, float).reshape(N, 3)
    a_b = float(fraction) * b.a_max
    reach = np.sqrt(2.0 * a_b * np.abs(d))
    up_curve = np.where(d > 0.0, vh + reach, np.inf)
    lo_curve = np.where(d < 0.0, vh - reach, -np.inf)
    u1 = np.zeros(3) if u_prev1 is None else np.asarray(u_prev1, float)
    u2 = np.zeros(3) if u_prev2 is None else np.asarray(u_prev2, float)
    jerk_step = b.j_max * dt if b.use_jerk else np.full(3, np.inf)
    # Fastest feasible braking, downwards (floor of the upper limit) and upwards.
    if command_kind == VELOCITY_COMMAND:
        w_dn, w_up = u1.copy(), u1.copy()
        a_dn = a_up = (u1 - u2) / dt
    else:
        v = np.zeros(3) if v_r is None else np.asarray(v_r, float)
        w_dn, w_up = v.copy(), v.copy()
        a_dn = a_up = u1
    floor_up = np.zeros((N, 3))
    ceil_lo = np.zeros((N, 3))
    for i in range(N):
        a_dn = np.maximum(a_dn - jerk_step, -b.a_max)
        a_up = np.minimum(a_up + jerk_step, b.a_max)
        w_dn = w_dn + a_dn * dt
        w_up = w_up + a_up * dt
        floor_up[i], ceil_lo[i] = w_dn, w_up
    margin = 1e-4 * b.v_max
    # Where that braking would itself leave the velocity bound within the horizon, it is not
    # a feasible plan: the axis' limit is dropped this period (the rows' own bounds and the
    # fallback keep the robot safe; the constraint is a performance one).
    feasible_up = np.all(floor_up + margin >= -b.v_max * (1.0 - 1e-3), axis=0)
    feasible_lo = np.all(ceil_lo - margin <= b.v_max * (1.0 - 1e-3), axis=0)
    upper = np.where(feasible_up, np.maximum(up_curve, floor_up + margin), np.inf)
    lower = np.where(feasible_lo, np.minimum(lo_curve, ceil_lo - margin), -np.inf)
    return lower, upper


class MpcQp(CommandBounds):
    """The QP of one command kind: constant matrices, and the state-dependent vectors; the
    bounds on u_k alone and their projections are `CommandBounds`'.

    Args:
        command_kind: `VELOCITY_COMMAND` (Sect. IV-B) or `ACCELERATION_COMMAND` (Sect. IV-C).
        N: horizon length; dt: control period [s].
        bounds: `KinematicBounds` in SI units.
        weights: W (3N x 3N), default `default_weights(N, weight_scale)`.
        accel_cost: Sect. VII weight (module docstring).
        profile: "paper" or "robust"; bandwidth_rad_s, braking_fraction: the robust profile's
            (the bandwidth capped per period unless per_period_bandwidth is False).

    Attributes (constant): bandwidth_rad_s (the robust profile's, after the cap; None for
    paper), C, W, W_tilde (= C^T W C), hessian (W_tilde plus the accel_cost part), A (rows x
    3N), row_names (one tag per row: "vel", "acc" or "jerk").
    """

    def __init__(self, command_kind: str, N: int, dt: float, bounds: KinematicBounds,
                 weights=None, weight_scale: float = 20.0, accel_cost: float = 0.0,
                 weight_decay: float = 2.0, profile: str = "paper",
                 bandwidth_rad_s: float = 7.85, braking_fraction: float = 0.5, extra_cost=None,
                 per_period_bandwidth: bool = True):
        super().__init__(command_kind, dt, bounds)
        # An extra quadratic term of constant Hessian (e.g. `systems.hold_cost.ForceCost`):
        # extra_cost.hessian() added to the Hessian, extra_cost.linear(pbar_h, p_r, v_r) to h.
        self.extra_cost = extra_cost
        if profile not in PROFILES:
            raise ValueError(f"unknown controller profile {profile!r}")
        self.N = int(N)
        self.accel_cost = float(accel_cost)
        self.profile = profile
        self.braking_fraction = float(braking_fraction)
        self.C = prediction_matrix(command_kind, self.N, self.dt)
        # The robust profile (docs/CONTROL.md): the finite-horizon LQR cost of the tracking
        # error (even weights q = weight_scale, the Riccati terminal cost, an input weight
        # from the bandwidth), and the braking constraint (`braking_velocity_limits`).
        # The bandwidth is capped per period (`robust_bandwidth`): `bandwidth_rad_s` is the
        # one actually designed for (per_period_bandwidth False: the configured one as it is,
        # for the analysis of what the cap changes).
        self.bandwidth_rad_s = None
        if profile == "robust":
            self.bandwidth_rad_s = (robust_bandwidth(command_kind, self.dt, bandwidth_rad_s)
                                    if per_period_bandwidth else float(bandwidth_rad_s))
        self.robust = (RobustCost.of(command_kind, self.N, self.dt, weight_scale, self.bandwidth_rad_s)
                       if profile == "robust" else None)
        if self.robust is not None:
            self.W = np.diag(np.repeat(np.full(self.N, float(weight_scale)), 3))
            self.W_tilde = self.robust.hessian()
        else:
            self.W = (default_weights(self.N, weight_scale, weight_decay) if weights is None
                      else np.asarray(weights, float))
            self.W_tilde = self.C.T @ self.W @ self.C
        self.hessian = self.W_tilde.copy()
        n = 3 * self.N
        I = np.eye(n)
        D1 = difference_matrix(self.N)
        if command_kind == VELOCITY_COMMAND:
            blocks = [("vel", I), ("acc", D1)]
            if bounds.use_jerk:
                blocks.append(("jerk", second_difference_matrix(self.N)))
            if self.accel_cost > 0:
                self.hessian = self.hessian + 2.0 * self.accel_cost / self.dt**2 * D1.T @ D1
        else:
            blocks = [("vel", cumulative_matrix(self.N, self.dt)), ("acc", I)]
            if bounds.use_jerk:
                blocks.append(("jerk", D1))
            if self.accel_cost > 0:
                self.hessian = self.hessian + 2.0 * self.accel_cost * I
        if extra_cost is not None:
            self.hessian = self.hessian + extra_cost.hessian()
        self.hessian = 0.5 * (self.hessian + self.hessian.T)
        self.A = np.vstack([m for _, m in blocks])
        self.row_names = [name for name, m in blocks for _ in range(m.shape[0])]

    # -- cost ------------------------------------------------------------------------

    def residual(self, p_h_bar, p_r, v_r=None) -> np.ndarray:
        """r of (13) or (23)."""
        return np.asarray(p_h_bar, float).reshape(-1) - free_response(
            self.command_kind, self.N, self.dt, p_r, v_r)

    def cost(self, p_h_bar, p_r, v_r=None, u_prev1=None):
        """(hessian, h, c): J(ubar) = 1/2 ubar^T hessian ubar + h^T ubar + c."""
        if self.robust is not None:
            rc = self.robust
            y0 = rc.offset(np.asarray(p_h_bar, float).reshape(-1), np.asarray(p_r, float),
                           np.zeros(3) if v_r is None else np.asarray(v_r, float))
            My0 = rc.M @ y0
            h = rc.G.T @ My0
            c = 0.5 * y0 @ My0
        else:
            r = self.residual(p_h_bar, p_r, v_r)
            h = -self.C.T @ self.W @ r
            c = 0.5 * r @ self.W @ r
        if self.accel_cost > 0 and self.command_kind == VELOCITY_COMMAND:
            u1 = np.zeros(3) if u_prev1 is None else np.asarray(u_prev1, float)
            d0 = np.zeros(3 * self.N)
            d0[:3] = u1
            k = self.accel_cost / self.dt**2
            h = h - 2.0 * k * difference_matrix(self.N).T @ d0
            c = c + k * u1 @ u1
        if self.extra_cost is not None:
            h = h + self.extra_cost.linear(np.asarray(p_h_bar, float).reshape(-1), p_r, v_r)
        return self.hessian, h, c

    def braking_limits(self, p_h_bar, p_r, v_r=None, u_prev1=None, u_prev2=None):
        """(lower, upper) (3N,) of the velocity rows (the first 3N rows of A: u_{k+i} at the
        velocity level, v_{k+i+1} - v_k at the acceleration level) under the robust
        profile's braking constraint (`braking_velocity_limits`); the rows' own bounds
        (`constraint_bounds`) still apply on top."""
        t = np.asarray(p_h_bar, float).reshape(self.N, 3)
        p = np.asarray(p_r, float)
        F = feedforward_matrix(VELOCITY_COMMAND, self.N, self.dt)
        vh = F @ t
        lower, upper = braking_velocity_limits(self.command_kind, self.N, self.dt, self.bounds,
                                               t[0] - p, vh, v_r, u_prev1, u_prev2,
                                               self.braking_fraction)
        if self.command_kind == ACCELERATION_COMMAND:
            v = np.zeros(3) if v_r is None else np.asarray(v_r, float)
            lower, upper = lower - v, upper - v
        return lower.reshape(-1), upper.reshape(-1)

    def predicted_poses(self, ubar, p_r, v_r=None) -> np.ndarray:
        """pbar_r (3N,) of (11)/(21) for a command sequence."""
        return free_response(self.command_kind, self.N, self.dt, p_r, v_r) + self.C @ np.asarray(ubar, float)

    # -- constraints -----------------------------------------------------------------

    def constraint_bounds(self, v_r=None, u_prev1=None, u_prev2=None):
        """(lower, upper) of the rows A ubar, for the current state.

        Velocity level: u_prev1 = u_{k-1}, u_prev2 = u_{k-2} (last applied velocity commands).
        Acceleration level: v_r = robot velocity v_{r,k}, u_prev1 = u_{k-1} (last applied
        acceleration command).
        """
        N, dt, b = self.N, self.dt, self.bounds
        u1 = np.zeros(3) if u_prev1 is None else np.asarray(u_prev1, float)
        u2 = np.zeros(3) if u_prev2 is None else np.asarray(u_prev2, float)
        lows, ups = [], []
        if self.command_kind == VELOCITY_COMMAND:
            vel = np.tile(b.v_max, N)
            lows.append(-vel); ups.append(vel)
            acc = np.tile(b.a_max * dt, N)
            shift = np.zeros(3 * N); shift[:3] = u1                       # (17), i = 0
            lows.append(shift - acc); ups.append(shift + acc)
            if b.use_jerk:
                jerk = np.tile(b.j_max * dt * dt, N)
                shift = np.zeros(3 * N)
                shift[:3] = 2.0 * u1 - u2                                  # (18), i = 0
                if N > 1:
                    shift[3:6] = -u1                                       # (18), i = 1
                lows.append(shift - jerk); ups.append(shift + jerk)
        else:
            v = np.zeros(3) if v_r is None else np.asarray(v_r, float)
            vel = np.tile(b.v_max, N)
            vk = np.tile(v, N)
            lows.append(-vel - vk); ups.append(vel - vk)                   # (25)
            acc = np.tile(b.a_max, N)
            lows.append(-acc); ups.append(acc)                             # (26)
            if b.use_jerk:
                jerk = np.tile(b.j_max * dt, N)
                shift = np.zeros(3 * N); shift[:3] = u1                   # (27), i = 0
                lows.append(shift - jerk); ups.append(shift + jerk)
        return np.concatenate(lows), np.concatenate(ups)

    def violation(self, ubar, v_r=None, u_prev1=None, u_prev2=None) -> float:
        """Largest amount by which ubar leaves a row's bounds (0 if feasible)."""
        lo, up = self.constraint_bounds(v_r, u_prev1, u_prev2)
        a = self.A @ np.asarray(ubar, float)
        return float(max(0.0, np.max(lo - a), np.max(a - up)))


def unwrap_headings(p_h_bar, reference_heading: float) -> np.ndarray:
    """pbar_h (3N,) with headings made continuous, the first next to `reference_heading`."""
    p = np.array(p_h_bar, dtype=float).reshape(-1, 3)
    prev = float(reference_heading)
    for i in range(p.shape[0]):
        p[i, 2] = float(unwrap_near(p[i, 2], prev))
        prev = p[i, 2]
    return p.reshape(-1)


@dataclasses.dataclass
class AffineUpdate:
    """The state-dependent vectors of an `MpcQp` as affine maps, for a fast periodic update.

    With the stacked state s = (p_r, v_r, u_{k-1}, u_{k-2}) (12,):

        h     = H_target @ pbar_h + H_state @ s          (the h of `MpcQp.cost`)
        lower = lower0 + B_state @ s,  upper = upper0 + B_state @ s   (`constraint_bounds`)

    The matrices are found by probing `MpcQp.cost` / `MpcQp.constraint_bounds` with unit
    inputs (both are affine in their inputs), so they encode exactly the same formulas; a
    test checks them against the direct calls on random inputs.
    """

    H_target: np.ndarray   # (3N, 3N)
    H_state: np.ndarray    # (3N, 12)
    lower0: np.ndarray     # (rows,)
    upper0: np.ndarray     # (rows,)
    B_state: np.ndarray    # (rows, 12)

    @staticmethod
    def of(qp: "MpcQp") -> "AffineUpdate":
        n = 3 * qp.N

        def h_of(target, s):
            return qp.cost(target, s[0:3], s[3:6], s[6:9])[1]

        def bounds_of(s):
            return qp.constraint_bounds(s[3:6], s[6:9], s[9:12])

        s0 = np.zeros(12)
        t0 = np.zeros(n)
        h0 = h_of(t0, s0)
        lo0, up0 = bounds_of(s0)
        H_target = np.column_stack([h_of(e, s0) - h0 for e in np.eye(n)])
        H_state = np.column_stack([h_of(t0, e) - h0 for e in np.eye(12)])
        lows, ups = zip(*(bounds_of(e) for e in np.eye(12)))
        B_lo = np.column_stack([lo - lo0 for lo in lows])
        B_up = np.column_stack([up - up0 for up in ups])
        if not np.allclose(B_lo, B_up, rtol=0.0, atol=1e-12) or np.any(h0 != 0.0):
            raise AssertionError("constraint bounds or h not of the expected affine form")
        return AffineUpdate(H_target, H_state, lo0, up0, B_lo)
