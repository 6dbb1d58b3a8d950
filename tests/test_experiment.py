"""The experiment scenarios (paper Sect. VI): short closed loops by default, the issue's
Done-when as `slow` tests (30 s runs, seeds 0 and 5; the scenarios were tuned on other seeds)."""

import math

import numpy as np
import pytest

from analysis.experiment_table import PAPER
from diagrams.scenario import load_scenario
from analysis.runs import simulate

def _run(name, duration, seed):
    config = load_scenario(name, [f"sim.duration_s={duration}", f"sim.seed={seed}"])
    return config, *simulate(scenario=config)[:2]


def test_scenarios_are_sect_vi():
    for name in ("experiment-velocity", "experiment-acceleration"):
        c = load_scenario(name)
        assert (c.controller.dt, c.controller.N, c.controller.d) == (0.028, 4, 0.45)
        assert c.sensor.kind == "lrf_scan" and c.sensor.period_s == 0.028
        assert 0.03 <= c.robot.servo_lag_s <= 0.06
        target = np.array([c.leader.start_pose[0] + c.controller.d, c.leader.start_pose[1]])
        assert np.hypot(*(np.array(c.robot.initial_pose[:2]) - target)) < 0.06
        assert 0 < abs(c.robot.initial_pose[2] - c.leader.start_pose[2]) < 6.0
    a = load_scenario("experiment-acceleration").controller
    assert (a.v_max, a.a_max, a.j_max) == ([0.2, 0.2, 23.0], [0.7, 0.7, 46.0], [35.0, 35.0, 2005.0])
    v = load_scenario("experiment-velocity").controller
    sim = load_scenario("sim-velocity").controller
    for name in ("v_max", "a_max", "j_max"):
        assert all(x < y for x, y in zip(getattr(v, name), getattr(sim, name)))  # tighter than Table IV
        assert all(x > y for x, y in zip(getattr(v, name), getattr(a, name)))  # looser than VI-B


# The acceleration experiment's leader stands in hold for one bar (10.9 s at 5.5 bars/min)
# before the first step; its short loop runs a little past that (~2 s of wall time), which
# the leader also needs: it builds no motion shorter than its preparation.
SHORT_S = {"experiment-velocity": 4.0, "experiment-acceleration": 12.0}


@pytest.mark.parametrize("name", ["experiment-velocity", "experiment-acceleration"])
def test_short_closed_loop_finite_and_close(name):
    config, log, metrics = _run(name, SHORT_S[name], 2)
    for key, value in log.items():
        assert np.all(np.isfinite(value)), key
    assert metrics["mpc_failures"] == 0
    assert metrics["pos_err_max_m"] < 0.15 and metrics["ang_err_max_deg"] < 12.0
    assert log["lrf_scan"].shape[1] == 4 * 682


def test_short_velocity_loop_no_bound_broken():
    _, _, metrics = _run("experiment-velocity", 4.0, 2)
    assert metrics["bound_violations"] == 0


def test_short_acceleration_loop_no_bound_broken():
    _, _, metrics = _run("experiment-acceleration", SHORT_S["experiment-acceleration"], 2)
    assert metrics["bound_violations"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 5])
def test_velocity_experiment_within_the_papers_errors(seed):
    _, _, m = _run("experiment-velocity", 30.0, seed)
    p = PAPER["experiment-velocity"]
    print(f"seed {seed}: pos mean {100 * m['pos_err_mean_m']:.2f} cm, max {100 * m['pos_err_max_m']:.2f} cm; "
          f"ang mean {m['ang_err_mean_deg']:.2f} deg, max {m['ang_err_max_deg']:.2f} deg")
    assert m["bound_violations"] == 0 and m["mpc_failures"] == 0
    assert 100 * m["pos_err_mean_m"] <= p["pos_mean_cm"]
    assert 100 * m["pos_err_max_m"] <= p["pos_max_cm"]
    assert m["ang_err_mean_deg"] <= p["ang_mean_deg"]
    assert m["ang_err_max_deg"] <= p["ang_max_deg"]


@pytest.mark.slow
def test_acceleration_experiment_error():
    _, _, m = _run("experiment-acceleration", 30.0, 0)
    assert m["mpc_failures"] == 0
    assert m["pos_err_max_m"] < 0.25
    assert math.isfinite(m["ang_err_max_deg"])


@pytest.mark.slow
def test_acceleration_experiment_no_bound_broken():
    _, _, m = _run("experiment-acceleration", 30.0, 0)
    assert m["bound_violations"] == 0
