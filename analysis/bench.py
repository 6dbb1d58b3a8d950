"""Speed of the MPC step and of the closed loop, against what users would pick instead.

    pbdr bench            (the lead wires the verb to `main`)
    .venv/bin/python benchmarks/bench_mpc.py [--quick] [--steps K] [--no-loop] [--settings]
    (about 10 min on 2 cores with the defaults; --quick about 1 min)

One table, every row measured in the same run, on the same recorded input sequence per
(controller kind, N): the inputs `FollowerMpc` saw in a closed loop of the scenario (predicted
targets of the moving leader from the estimator, robot pose and velocity, the last two
commands), replayed open loop to each method:

  - `FollowerMpc` (persistent): the LeafSystem's own periodic update
    (`EvalUniquePeriodicDiscreteUpdate` on a context with the inputs fixed), solver
    `osqp_persistent`;
  - `FollowerMpc` (Drake OSQP): the same, solver `osqp` (Drake's OsqpSolver on the program
    updated in place; a new OSQP workspace every Solve);
  - (a) rebuild: a new `MathematicalProgram` every step (h and bounds from `MpcQp.cost` /
    `constraint_bounds`) and `OsqpSolver`;
  - (b) cvxpy: the same QP as a parameterised (DPP) cvxpy problem, q, l, u parameters, OSQP
    with warm start;
  - (c) raw osqp: the `osqp` package on a persistent workspace, q, l, u updated through its
    public API, OSQP's own warm start (previous solution); h and bounds by three matrix
    products (`mpc_qp.AffineUpdate`), command = x[:3]: the floor for this solver;
  - `FollowerMpc` (DAQP): the same, solver `daqp` (a persistent `daqp.Model`, exact dual
    active set);
  - Clarabel: `FollowerMpc` with solver `clarabel` (interior point, the paper's kind of
    solver, at the controller's tolerance 1e-9).

All OSQP rows use the same settings (`systems.qp_backends.OSQP_SETTINGS`) on the same scaled
program (`systems.mpc.hessian_scale`). Each row's "max |du0|" is its largest first-command
difference from the reference solution of the same step (`analysis.qp_reference`: Clarabel
set for accuracy; per axis, in command units), "viol" its largest bound violation of the
full solution.

Then the closed loop (`analysis.runs.simulate`, sim-velocity): simulated seconds per
wall second, and wall time against duration and N. With `--settings`, the OSQP settings
evidence table (iterations and accuracy against Clarabel for variants of rho, eps,
adaptive rho, polishing, warm start).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time

import numpy as np

DEFAULT_NS = (4, 10, 20, 40)
KINDS = ("velocity", "acceleration")


# ---------------------------------------------------------------------------------------
# Machine.

def machine_info() -> dict:
    """Platform, CPU model, cores, Python and package versions, load average."""
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for mod in ("pydrake", "numpy", "scipy", "osqp", "cvxpy", "clarabel"):
        try:
            m = __import__(mod)
            versions[mod] = getattr(m, "__version__", "?")
        except Exception:  # noqa: BLE001
            versions[mod] = "missing"
    if versions.get("pydrake") == "?":
        try:
            from importlib.metadata import version

            versions["pydrake"] = version("drake")
        except Exception:  # noqa: BLE001
            pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"platform": platform.platform(), "cpu": cpu, "cores": os.cpu_count(),
            "python": platform.python_version(), "versions": versions,
            "loadavg": tuple(round(x, 2) for x in load)}


def machine_lines(info=None):
    info = info or machine_info()
    v = ", ".join(f"{k} {val}" for k, val in info["versions"].items())
    return [f"machine: {info['platform']}, {info['cpu']}, {info['cores']} cores, "
            f"Python {info['python']}", f"versions: {v}",
            f"load average at start: {info['loadavg']}"]


# ---------------------------------------------------------------------------------------
# Recorded inputs.

def scenario_for(kind: str, N: int, solver: str = "osqp_persistent", duration_s: float = 10.0,
                 base: str | None = None, seed: int = 0, profile: str = "paper"):
    """The benchmarked closed loop. The profile defaults to the paper's (not the scenarios'
    robust default): BENCHMARKS.md measures the solvers on the paper's QP, whose bounds are
    active on most steps, the hard case for an active-set or ADMM solver."""
    from diagrams.scenario import load_scenario

    name = base or ("sim-velocity" if kind == "velocity" else "sim-acceleration")
    return load_scenario(name, [f"controller.kind={kind}", f"controller.N={N}",
                                f"controller.solver={solver}", f"sim.duration_s={duration_s}",
                                f"sim.seed={seed}", f"controller.profile={profile}"])


def mpc_params(config, **changes):
    """The controller params of a scenario (`diagrams.params.controller_params`), changed."""
    from diagrams.params import controller_params

    return dataclasses.replace(controller_params(config), **changes)


def record_inputs(config):
    """The closed loop of `config`; returns the list of the inputs `FollowerMpc` saw at each
    active update: (target (3N), pose, velocity, u_{k-1}, u_{k-2})."""
    from pydrake.common import RandomGenerator
    from pydrake.systems.analysis import Simulator

    from diagrams.follow import build_follow_diagram

    diagram, handles = build_follow_diagram(config, log=False)
    handles.controller.input_trace = []
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(config.sim.seed))
    simulator.Initialize()
    simulator.AdvanceTo(config.sim.duration_s)
    return handles.controller.input_trace


# ---------------------------------------------------------------------------------------
# Methods: each is built once for a config and then called per step with the inputs;
# returns (u0 (3,), ubar or None, iterations or None).

def _reference_clarabel(config):
    """The reference solution of each step (`analysis.qp_reference`: Clarabel set for
    accuracy), for the accuracy columns."""
    from analysis.qp_reference import ReferenceQp
    from systems.mpc import FollowerMpc

    mpc = FollowerMpc(mpc_params(config, solver="clarabel"))
    clarabel = ReferenceQp.from_program(mpc.program)

    def ref(inputs):
        """The solution, or None where Clarabel does not reach the reference tolerances (a
        step whose feasible set is empty up to rounding: AlmostPrimalInfeasible)."""
        result = clarabel.solve(*mpc.qp_vectors(*inputs))
        return result.x if result.solved else None

    return ref, mpc


def method_leaf_update(config, solver):
    """`FollowerMpc`'s own periodic update through a Drake context (the simulator's path)."""
    from systems.mpc import FollowerMpc

    mpc = FollowerMpc(mpc_params(config, solver=solver))
    context = mpc.CreateDefaultContext()
    ports = [mpc.GetInputPort(n) for n in ("predicted_target", "current_target", "robot_pose", "robot_velocity")]
    t0 = config.sim.control_start_s + 1.0
    k = [0]

    def prepare(inputs):
        target, pose, velocity, u1, u2 = inputs
        ports[0].FixValue(context, target)
        ports[1].FixValue(context, target[:3])
        ports[2].FixValue(context, pose)
        ports[3].FixValue(context, velocity)
        # The recorded velocity is v_{r,k} as the controller saw it: at the acceleration level
        # its own integrated reference (memory state), replayed with the commands.
        mpc.set_history(context, u1, u2, velocity)
        k[0] += 1
        context.SetTime(t0 + k[0] * config.controller.dt)

    def run(_inputs):
        return mpc.EvalUniquePeriodicDiscreteUpdate(context)

    def result(values):
        # Discrete groups of FollowerMpc: 0 the command, 1 solver_status (iterations at 2).
        return np.array(values.get_vector(0).value()), None, float(values.get_vector(1).value()[2])

    return prepare, run, result


def method_rebuild(config):
    """(a) A new MathematicalProgram every step, Drake's OsqpSolver."""
    from pydrake.solvers import MathematicalProgram, OsqpSolver

    from systems.mpc import build_qp, hessian_scale
    from systems.mpc_qp import unwrap_headings
    from systems.qp_backends import osqp_options

    params = mpc_params(config)
    qp = build_qp(params)
    scale = hessian_scale(qp, params.cost_scale)
    solver = OsqpSolver()
    options = osqp_options(solver.id())
    n = 3 * params.N

    def run(inputs):
        target, pose, velocity, u1, u2 = inputs
        target = unwrap_headings(target, pose[2])
        H, h, _ = qp.cost(target, pose, velocity, u1)
        lo, up = qp.constraint_bounds(velocity, u1, u2)
        prog = MathematicalProgram()
        u = prog.NewContinuousVariables(n, "ubar")
        prog.AddQuadraticCost(scale * H, scale * h, 0.0, u, is_convex=True)
        prog.AddLinearConstraint(qp.A, lo, up, u)
        result = solver.Solve(prog, None, options)
        ubar = result.GetSolution(u)
        lo0, up0 = qp.first_command_interval(velocity, u1, u2)
        return np.clip(ubar[:3], lo0, up0), ubar, result.get_solver_details().iter

    return None, run, lambda r: r


def method_cvxpy(config):
    """(b) The same QP as a parameterised cvxpy problem (DPP), OSQP, warm start."""
    import cvxpy as cp
    import scipy.sparse as sp

    from systems.mpc import build_qp, hessian_scale
    from systems.mpc_qp import unwrap_headings
    from systems.qp_backends import OSQP_SETTINGS

    params = mpc_params(config)
    qp = build_qp(params)
    scale = hessian_scale(qp, params.cost_scale)
    n, m = 3 * params.N, qp.A.shape[0]
    x = cp.Variable(n)
    q = cp.Parameter(n)
    lo_p, up_p = cp.Parameter(m), cp.Parameter(m)
    P = cp.psd_wrap(scale * qp.hessian)
    A = sp.csc_matrix(qp.A)
    problem = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, P) + q @ x), [A @ x >= lo_p, A @ x <= up_p])
    assert problem.is_dpp()
    settings = {k: v for k, v in OSQP_SETTINGS.items()}
    settings["polish"] = bool(settings.pop("polishing"))
    settings["adaptive_rho"] = bool(settings["adaptive_rho"])
    settings["verbose"] = False

    def run(inputs):
        target, pose, velocity, u1, u2 = inputs
        target = unwrap_headings(target, pose[2])
        _, h, _ = qp.cost(target, pose, velocity, u1)
        lo, up = qp.constraint_bounds(velocity, u1, u2)
        q.value = scale * h
        lo_p.value, up_p.value = lo, up
        problem.solve(solver=cp.OSQP, warm_start=True, **settings)
        ubar = np.asarray(x.value)
        lo0, up0 = qp.first_command_interval(velocity, u1, u2)
        iters = problem.solver_stats.num_iters
        return np.clip(ubar[:3], lo0, up0), ubar, iters

    return None, run, lambda r: r


def method_raw_osqp(config, settings=None, shifted=False):
    """(c) The osqp package, one workspace, public API, h and bounds by affine maps."""
    import osqp
    import scipy.sparse as sp

    from systems.lipm import wrap_angle
    from systems.mpc import build_qp, hessian_scale
    from systems.mpc_qp import AffineUpdate
    from systems.qp_backends import OSQP_SETTINGS

    params = mpc_params(config)
    qp = build_qp(params)
    scale = hessian_scale(qp, params.cost_scale)
    maps = AffineUpdate.of(qp)
    Ht, Hs, B = scale * maps.H_target, scale * maps.H_state, maps.B_state
    lo0, up0 = maps.lower0, maps.upper0
    solver = osqp.OSQP()
    solver.setup(P=sp.triu(sp.csc_matrix(scale * qp.hessian), format="csc"), q=np.zeros(3 * params.N),
                 A=sp.csc_matrix(qp.A), l=lo0, u=up0, **(settings or OSQP_SETTINGS))

    def run(inputs):
        target, pose, velocity, u1, u2 = inputs
        t = target.copy()
        t[2::3] = pose[2] + np.cumsum(wrap_angle(np.diff(t[2::3], prepend=pose[2])))
        s = np.concatenate([pose, velocity, u1, u2])
        b = B @ s
        solver.update(q=Ht @ t + Hs @ s, l=lo0 + b, u=up0 + b)
        result = solver.solve(raise_error=False)
        return result.x[:3], result.x, result.info.iter

    return None, run, lambda r: r


# ---------------------------------------------------------------------------------------
# Timing.

def _violation(qp, ubar, inputs):
    _, _, velocity, u1, u2 = inputs
    return qp.violation(ubar, velocity, u1, u2)


def time_method(prepare, run, result, sequence, refs=None, qp=None, warmup=20):
    """Per-step wall times [ms] of `run` over the sequence, and accuracy figures."""
    times = np.empty(len(sequence))
    du = np.zeros(len(sequence))
    viol = np.zeros(len(sequence))
    iters = []
    for i, inputs in enumerate(sequence):
        if prepare is not None:
            prepare(inputs)
        t = time.perf_counter()
        out = run(inputs)
        times[i] = time.perf_counter() - t
        u0, ubar, it = result(out)
        if it is not None:
            iters.append(it)
        if refs is not None and refs[i] is not None:
            du[i] = np.max(np.abs(u0 - refs[i][:3]))
        if ubar is not None and qp is not None:
            viol[i] = _violation(qp, ubar, inputs)
    t_ms = 1e3 * times[min(warmup, len(times) // 10):]
    return {"p50": float(np.median(t_ms)), "p99": float(np.percentile(t_ms, 99)),
            "mean": float(np.mean(t_ms)), "du_max": float(np.max(du)),
            "viol_max": float(np.max(viol)),
            "iter_p50": float(np.median(iters)) if iters else None,
            "iter_p99": float(np.percentile(iters, 99)) if iters else None}


def step_table(Ns=DEFAULT_NS, kinds=KINDS, steps=800, with_cvxpy=True, out=print):
    """The per-step table; returns its rows (dicts)."""
    rows = []
    header = (f"{'kind':<13}{'N':>3}  {'method':<34}{'p50 ms':>8}{'p99 ms':>8}"
              f"{'iter p50':>9}{'iter p99':>9}{'max|du0|':>10}{'viol':>9}")
    out(header)
    out("-" * len(header))
    for kind in kinds:
        for N in Ns:
            control_start = 1.0
            n_steps = steps if N <= 10 else max(100, steps // 2)  # the slow rows: fewer steps
            duration = control_start + n_steps * 0.01 + 0.005
            config = scenario_for(kind, N, "osqp_persistent", duration)
            sequence = record_inputs(config)
            ref, ref_mpc = _reference_clarabel(config)
            refs = [ref(x) for x in sequence]
            qp = ref_mpc.qp
            methods = [
                ("FollowerMpc update, osqp_persistent", method_leaf_update(config, "osqp_persistent")),
                ("FollowerMpc update, daqp", method_leaf_update(config, "daqp")),
                ("FollowerMpc update, osqp (Drake)", method_leaf_update(config, "osqp")),
                ("(a) rebuild program + OsqpSolver", method_rebuild(config)),
            ]
            if with_cvxpy:
                methods.append(("(b) cvxpy parameterised, OSQP", method_cvxpy(config)))
            methods += [
                ("(c) raw osqp, persistent, warm", method_raw_osqp(config)),
                ("FollowerMpc update, clarabel", method_leaf_update(config, "clarabel")),
            ]
            for name, (prepare, run, result) in methods:
                r = time_method(prepare, run, result, sequence, refs, qp)
                r.update(kind=kind, N=N, method=name, steps=len(sequence))
                rows.append(r)
                it50 = "-" if r["iter_p50"] is None else f"{r['iter_p50']:.0f}"
                it99 = "-" if r["iter_p99"] is None else f"{r['iter_p99']:.0f}"
                viol = "-" if name.startswith("FollowerMpc") else f"{r['viol_max']:.1e}"
                out(f"{kind:<13}{N:>3}  {name:<34}{r['p50']:>8.3f}{r['p99']:>8.3f}{it50:>9}{it99:>9}"
                    f"{r['du_max']:>10.1e}{viol:>9}")
            out("")
    return rows


def closed_loop_table(durations=(30.0, 60.0, 120.0), Ns=DEFAULT_NS, solvers=("osqp_persistent", "osqp"),
                      n_duration=30.0, n_solvers=("osqp_persistent",), out=print):
    """Simulated seconds per wall second of sim-velocity; wall time against duration and N."""
    from diagrams.scenario import load_scenario
    from analysis.runs import simulate

    rows = []
    header = f"{'solver':<17}{'N':>3}{'sim s':>7}{'wall s':>8}{'sim s / wall s':>16}{'step p50 ms':>13}{'step p99 ms':>13}"
    out(header)
    out("-" * len(header))
    cases = [(s, 10, d) for s in solvers for d in durations]
    cases += [(s, N, n_duration) for s in n_solvers for N in Ns if N != 10 or n_duration not in durations]
    for solver, N, duration in cases:
        config = load_scenario("sim-velocity", [f"controller.solver={solver}", f"controller.N={N}",
                                                f"sim.duration_s={duration}"])
        _, metrics, stats = simulate(scenario=config)
        wall = stats["wall_time_s"]
        rows.append(dict(solver=solver, N=N, duration=duration, wall=wall, rtf=duration / wall,
                         p50=metrics["mpc_solve_ms_p50"], p99=metrics["mpc_solve_ms_p99"]))
        out(f"{solver:<17}{N:>3}{duration:>7.0f}{wall:>8.2f}{duration / wall:>16.2f}"
            f"{metrics['mpc_solve_ms_p50']:>13.3f}{metrics['mpc_solve_ms_p99']:>13.3f}")
    return rows


# ---------------------------------------------------------------------------------------
# OSQP settings evidence.

# Variants of the persistent path: "settings" override OSQP_SETTINGS, "first_eps" the
# tolerance ladder (None: one stage; one eps: two stages; a sequence: the ladder), "warm" the
# warm start, "free_check" the controller's chain (`qp_backends.backend_for`: the
# unconstrained check before OSQP, Clarabel where OSQP fails) instead of the workspace alone,
# "cost_scale" the program's `ControllerParams.cost_scale` (default: the scenario's).
_CHOSEN = {"first_eps": (1e-3, 1e-4, 1e-5), "free_check": True}
SETTINGS_VARIANTS = {
    "one stage eps 1e-6, OSQP's warm start": {"warm": "previous"},
    "one stage eps 1e-6, cold": {"warm": "cold"},
    "one stage eps 1e-6, shifted": {},
    "one stage eps 1e-6, shifted, rho 0.1": {"settings": {"rho": 0.1}},
    "one stage eps 1e-6, shifted, rho 10": {"settings": {"rho": 10.0}},
    "one stage eps 1e-6, adaptive_rho off": {"settings": {"adaptive_rho": 0}},
    "one stage eps 1e-6, polishing off": {"settings": {"polishing": 0}},
    "one stage eps 1e-4 (polish)": {"settings": {"eps_abs": 1e-4, "eps_rel": 1e-4}},
    "one stage eps 1e-3 (polish)": {"settings": {"eps_abs": 1e-3, "eps_rel": 1e-3}},
    "two stage 1e-3 -> 1e-6": {"first_eps": 1e-3, "free_check": True},
    "ladder 1e-3,1e-4,1e-5 -> 1e-6 (chosen)": dict(_CHOSEN),
    "ladder, half decades": dict(_CHOSEN, first_eps=(1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6)),
    "  chosen, cost scale 100": dict(_CHOSEN, cost_scale=100.0),
    "  chosen, cost scale 1e4": dict(_CHOSEN, cost_scale=1e4),
    "  chosen, rho 0.1": dict(_CHOSEN, settings={"rho": 0.1}),
    "  chosen, rho 10": dict(_CHOSEN, settings={"rho": 10.0}),
    "  chosen, alpha 1.8": dict(_CHOSEN, settings={"alpha": 1.8}),
    "  chosen, scaling 0 (no Ruiz)": dict(_CHOSEN, settings={"scaling": 0}),
    "  chosen, check_termination 10": dict(_CHOSEN, settings={"check_termination": 10}),
    "  chosen, adaptive_rho_interval 25": dict(_CHOSEN, settings={"adaptive_rho_interval": 25}),
    "  chosen, check_dualgap off": dict(_CHOSEN, settings={"check_dualgap": 0}),
    "ladder -> 1e-8": dict(_CHOSEN, settings={"eps_abs": 1e-8, "eps_rel": 1e-8}),
}


def settings_table(kinds=KINDS, N=10, steps=800, variants=None, out=print):
    """Iterations, accuracy against Clarabel and time of OSQP settings variants, persistent
    workspace (`qp_backends.PersistentOsqpBackend`, shifted warm start unless said otherwise)."""
    from systems.mpc import FollowerMpc
    from systems.qp_backends import OSQP_SETTINGS, PersistentOsqpBackend, backend_for

    variants = variants or SETTINGS_VARIANTS
    header = (f"{'kind':<13}{'variant':<40}{'p50 ms':>8}{'p99 ms':>8}{'it p50':>7}{'it p99':>7}"
              f"{'it max':>7}{'fail':>5}{'max|du0|':>10}{'p99|du0|':>10}{'viol':>9}")
    out(header)
    out("-" * len(header))
    rows = []
    for kind in kinds:
        config = scenario_for(kind, N, "osqp_persistent", 1.0 + steps * 0.01 + 0.005)
        sequence = record_inputs(config)
        ref, ref_mpc = _reference_clarabel(config)
        refs = [ref(x) for x in sequence]
        qp = ref_mpc.qp
        for name, spec in variants.items():
            settings = dict(OSQP_SETTINGS)
            settings.update(spec.get("settings", {}))
            params = mpc_params(config)
            if "cost_scale" in spec:
                params = dataclasses.replace(params, cost_scale=float(spec["cost_scale"]))
            mpc = FollowerMpc(params)
            warm = spec.get("warm", "shifted")
            if spec.get("free_check", False):
                backend = backend_for("osqp_persistent", mpc.program, N, settings, spec.get("first_eps"), warm)
            else:
                backend = PersistentOsqpBackend.from_program(mpc.program, N, settings, spec.get("first_eps"), warm)
            times, its, du, viol, fails = [], [], [], [], 0
            for inputs, r in zip(sequence, refs):
                target, pose, velocity, u1, u2 = inputs
                t = time.perf_counter()
                result = backend.solve(*mpc.qp_vectors(target, pose, velocity, u1, u2))
                ubar, ok, it = result.x, result.solved, result.iterations
                times.append(time.perf_counter() - t)
                its.append(it)
                fails += not ok
                du.append(0.0 if r is None else np.max(np.abs(ubar[:3] - r[:3])))
                viol.append(qp.violation(ubar, velocity, u1, u2))
            t_ms = 1e3 * np.array(times[20:])
            row = dict(kind=kind, variant=name, p50=np.median(t_ms), p99=np.percentile(t_ms, 99),
                       it50=np.median(its), it99=np.percentile(its, 99), itmax=np.max(its), fails=fails,
                       du=np.max(du), du99=np.percentile(du, 99), viol=np.max(viol))
            rows.append(row)
            out(f"{kind:<13}{name:<40}{row['p50']:>8.3f}{row['p99']:>8.3f}{row['it50']:>7.0f}{row['it99']:>7.0f}"
                f"{row['itmax']:>7.0f}{fails:>5}{row['du']:>10.1e}{row['du99']:>10.1e}{row['viol']:>9.1e}")
        out("")
    return rows


# ---------------------------------------------------------------------------------------
# Where a closed-loop period goes.

# (module, class, method) of the Python callbacks the simulator runs each period.
LOOP_CALLBACKS = (
    ("systems.mpc", "FollowerMpc", "compute"),
    ("systems.qp_backends", "PersistentOsqpBackend", "solve"),
    ("systems.estimator", "DancerEstimator", "_update"),
    ("systems.mocap_sensor", "MocapSensor", "_sample_discrete"),
    ("systems.omnibase", "Omnibase", "DoCalcTimeDerivatives"),
    ("systems.omnibase", "Omnibase", "_calc_pose"),
    ("systems.omnibase", "Omnibase", "_calc_velocity"),
)


def loop_block_table(duration_s: float = 60.0, scenario: str = "sim-velocity", repeats: int = 2,
                     out=print):
    """Wall time per control period of each block's Python callback in a closed loop, and the
    rest (Drake's stepping, integrator, port evaluation, logging, the leader's outputs).

    Each callback is timed with `time.perf_counter` around it (a wrapper installed on the
    class for the run, ~0.3 us each); "whole period" is the run's wall time over its periods,
    the best of `repeats` runs. PersistentOsqpBackend.solve is part of FollowerMpc.compute (the
    MPC's share of its periodic update: the port reads, the QP's vectors, the solve).
    """
    import functools
    import importlib

    from diagrams.scenario import load_scenario
    from analysis.runs import simulate

    config = load_scenario(scenario, [f"sim.duration_s={duration_s}"])
    periods = duration_s / config.controller.dt
    best = None
    for _ in range(repeats):
        spent = {}
        calls = {}
        saved = []
        for module, cls_name, method in LOOP_CALLBACKS:
            cls = getattr(importlib.import_module(module), cls_name, None)
            if cls is None or not hasattr(cls, method):
                continue
            original = getattr(cls, method)
            key = f"{cls_name}.{method}"

            def timed(*a, _f=original, _k=key, **k):
                t0 = time.perf_counter()
                try:
                    return _f(*a, **k)
                finally:
                    spent[_k] = spent.get(_k, 0.0) + time.perf_counter() - t0
                    calls[_k] = calls.get(_k, 0) + 1

            setattr(cls, method, functools.wraps(original)(timed))
            saved.append((cls, method, original))
        try:
            _, metrics, stats = simulate(scenario=config)
        finally:
            for cls, method, original in saved:
                setattr(cls, method, original)
        if best is None or stats["wall_time_s"] < best[0]:
            best = (stats["wall_time_s"], spent, calls, metrics)
    wall, spent, calls, metrics = best
    header = f"{'block callback':<36}{'us / period':>12}{'calls / period':>16}{'share':>8}"
    out(f"{scenario}, {duration_s:.0f} s, {periods:.0f} control periods; best of {repeats} runs")
    out(header)
    out("-" * len(header))
    per = 1e6 / periods
    outside = wall
    for key in sorted(spent, key=lambda k: -spent[k]):
        if key != "PersistentOsqpBackend.solve":
            outside -= spent[key]
        name = ("  of which OSQP solve" if key == "PersistentOsqpBackend.solve" else key)
        out(f"{name:<36}{spent[key] * per:>12.1f}{calls[key] / periods:>16.2f}{spent[key] / wall:>8.0%}")
    out(f"{'rest (Drake, leader, logger)':<36}{outside * per:>12.1f}{'':>16}{outside / wall:>8.0%}")
    out(f"{'whole period':<36}{wall * per:>12.1f}{'':>16}{1:>8.0%}")
    out(f"realtime_factor {duration_s / wall:.2f} (with the timers; metrics.json's own: "
        f"{metrics['realtime_factor']:.2f})")
    return dict(wall=wall, spent=spent, calls=calls, periods=periods)


# ---------------------------------------------------------------------------------------

def main(argv=None) -> int:
    """Entry point of `pbdr bench` / benchmarks/bench_mpc.py: prints the machine and the tables."""
    ap = argparse.ArgumentParser(prog="pbdr bench", description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600,
                    help="recorded control steps per (controller kind, N <= 10; half that for larger N)")
    ap.add_argument("--loop-N-solvers", nargs="+", default=["osqp_persistent"],
                    help="solvers of the closed-loop rows over N (osqp at N = 40 takes minutes)")
    ap.add_argument("--N", type=int, nargs="+", default=list(DEFAULT_NS),
                    help=f"horizons of the per-step table (default {' '.join(map(str, DEFAULT_NS))})")
    ap.add_argument("--quick", action="store_true", help="N = 10 only, 300 steps, short closed loop")
    ap.add_argument("--no-cvxpy", action="store_true", help="leave cvxpy out of the per-step table (slow to build)")
    ap.add_argument("--no-loop", action="store_true", help="skip the closed-loop table")
    ap.add_argument("--no-step", action="store_true", help="skip the per-step table")
    ap.add_argument("--settings", action="store_true", help="also the OSQP settings evidence table")
    ap.add_argument("--blocks", action="store_true",
                    help="also where a closed-loop period goes: each block's callback, 60 s sim-velocity")
    args = ap.parse_args(argv)
    Ns, steps = (args.N, args.steps) if not args.quick else ([10], 300)
    with_cvxpy = not args.no_cvxpy
    if with_cvxpy:
        try:
            import cvxpy  # noqa: F401
        except ImportError:
            print("cvxpy missing (pip install -e '.[bench]'): row (b) skipped", file=sys.stderr)
            with_cvxpy = False
    for line in machine_lines():
        print(line)
    print()
    if not args.no_step:
        print(f"Per-step time of the MPC update ({steps} recorded closed-loop steps per row for N <= 10, "
              f"half that above; jerk bounds on)")
        step_table(Ns, KINDS, steps, with_cvxpy)
    if args.settings:
        print("OSQP settings (persistent workspace, N = 10)")
        settings_table(steps=steps)
    if args.blocks:
        print("Cost of a control period by block")
        loop_block_table(duration_s=10.0 if args.quick else 60.0)
        print()
    if not args.no_loop:
        print("Closed loop, sim-velocity (analysis.runs.simulate)")
        if args.quick:
            closed_loop_table(durations=(10.0,), Ns=(10,), n_duration=10.0)
        else:
            closed_loop_table(Ns=Ns, n_solvers=tuple(args.loop_N_solvers))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
