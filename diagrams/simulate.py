"""Simulate a scenario's follow diagram: the log of every signal and the simulator's statistics.

    from diagrams import load_scenario
    from diagrams.simulate import simulate_log
    log, stats = simulate_log(scenario=load_scenario("sim-velocity"))

Metrics, figures and run folders are the analysis layer's (`analysis.runs`).
"""

import sys
import time

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import EventStatus

from diagrams.follow import build_follow_diagram
from diagrams.scenario import ScenarioConfig, SimConfig
from systems.omnibase import ACCELERATION_COMMAND, VELOCITY_COMMAND, command_kind_of_controller

# Fixed-step schemes that integrate an ideal base (robot.servo_lag_s 0) exactly, to rounding,
# by its command kind. Every step ends at an event and the command changes only at the
# controller's events, so within a step the command u is constant: pose' = u is integrated
# exactly by any of these, pose'' = u (v' = u) by a scheme exact on quadratics in t (RK2,
# Heun: pose += h v + h^2 u / 2, v += h u). A lagged base (v' = (u - v) / tau) has no exact
# fixed-step scheme. tests/test_integration_exactness.py checks both.
EXACT_FIXED_STEP_SCHEMES = {
    VELOCITY_COMMAND: ("explicit_euler", "runge_kutta2", "runge_kutta3", "runge_kutta5"),
    ACCELERATION_COMMAND: ("runge_kutta2", "runge_kutta3", "runge_kutta5"),
}


def _progress_monitor(duration_s: float):
    """A simulator monitor drawing a progress bar on stderr (tqdm)."""
    from tqdm import tqdm

    bar = tqdm(total=round(duration_s, 3), unit="sim s", file=sys.stderr, leave=False, dynamic_ncols=True,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}, {rate_fmt}]")
    last = [0.0]

    def monitor(context):
        now = context.get_time()
        if now - last[0] >= 0.1 or now >= duration_s:
            bar.update(round(now - last[0], 3))
            last[0] = now
        return EventStatus.Succeeded()

    return monitor, bar


def simulator_config(scenario: ScenarioConfig) -> SimulatorConfig:
    """The integrator settings a run of `scenario` applies.

    sim.simulator if it is error-controlled, or a fixed-step scheme that is exact for the
    scenario's base (EXACT_FIXED_STEP_SCHEMES: ideal base only). Otherwise (the file's
    fixed-step choice does not fit the base an override made) the exact fixed-step RK2 for
    an ideal base, the error-controlled default of `SimConfig` for a lagged one.
    """
    chosen = scenario.sim.simulator
    if chosen.use_error_control:
        return chosen
    kind = command_kind_of_controller(scenario.controller.kind)
    if scenario.robot.servo_lag_s > 0.0:
        return SimConfig().simulator
    if chosen.integration_scheme in EXACT_FIXED_STEP_SCHEMES[kind]:
        return chosen
    return SimulatorConfig(integration_scheme="runge_kutta2", max_step_size=chosen.max_step_size,
                           accuracy=chosen.accuracy, use_error_control=False,
                           target_realtime_rate=chosen.target_realtime_rate,
                           publish_every_time_step=chosen.publish_every_time_step)


def collect_log(handles, context) -> dict:
    """The loggers' data as a dict of (K, n) arrays plus "t" (K,)."""
    log = {}
    times = None
    data_of = {}  # one FindLog per sink (the signals share one, rows in handles.log_slices)
    slices = handles.log_slices
    for name, logger in handles.loggers.items():
        key = id(logger)
        if key not in data_of:
            data = logger.FindLog(context)
            data_of[key] = np.array(data.data())
            if times is None:
                times = np.array(data.sample_times())
        rows = data_of[key][slices[name]] if name in slices else data_of[key]
        log[name] = np.array(rows.T)
    n = min(len(times), *(v.shape[0] for v in log.values()))
    log = {k: v[:n] for k, v in log.items()}
    log["t"] = times[:n]
    return log


def simulate_log(*, scenario: ScenarioConfig, quiet: bool = True):
    """Runs the closed loop of `scenario` for sim.duration_s.

    Args:
        scenario: the resolved scenario.
        quiet: no progress bar (one is drawn only on a terminal anyway).

    Returns:
        (log, stats): the log dict (`collect_log`) and the simulator's statistics, with the
        wall time of the simulation alone (`wall_time_s`).
    """
    diagram, handles = build_follow_diagram(scenario)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(scenario.sim.seed))
    config = simulator_config(scenario)
    ApplySimulatorConfig(config, simulator)
    duration = scenario.sim.duration_s
    bar = None
    if not quiet and sys.stderr.isatty() and duration > 3.0:
        monitor, bar = _progress_monitor(duration)
        simulator.set_monitor(monitor)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    if bar is not None:
        bar.close()
    log = collect_log(handles, simulator.get_context())
    stats = {
        "num_steps_taken": int(simulator.get_num_steps_taken()),
        "num_discrete_updates": int(simulator.get_num_discrete_updates()),
        "num_publishes": int(simulator.get_num_publishes()),
        "wall_time_s": wall,
        "integration_scheme": config.integration_scheme,
        "use_error_control": bool(config.use_error_control),
    }
    return log, stats
