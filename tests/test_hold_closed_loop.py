"""Closed loops in hold: the paper's follower (profile paper, as docs/HOLD.md
measured it) against the force-aware one on the same leader and seed; a hold without stiffness leaves the leader on his plan; a short run
of each shipped hold scenario writes the hold's figure and metrics."""

import numpy as np
import pytest

from analysis.runs import run, simulate
from diagrams import load_scenario


# docs/HOLD.md's follower: the paper's profile (the hold scenarios' default is robust)
PAPER = "controller.profile=paper"


def _metrics(scenario, *overrides):
    return simulate(scenario=load_scenario(scenario, [PAPER, *overrides]))[1]


def test_the_hold_figure_from_a_log(tmp_path):
    from analysis.figures import plot_hold

    t = np.arange(0.0, 3.0, 0.01)
    phase = np.column_stack([(np.sin(3 * t) > 0.5).astype(float), (np.cos(2 * t) > 0).astype(float)])
    wrench = np.column_stack([np.sin(t), np.cos(t), 0.1 * np.sin(5 * t)])
    pose = np.column_stack([0.3 * t, 0.0 * t, 0.0 * t])
    log = {"t": t, "hold_wrench_on_robot": wrench, "measured_wrench": wrench + 0.05, "leader_phase": phase,
           "leader_waist_pose": pose + 0.001, "leader_plan_waist_pose": pose}
    plot_hold(log, load_scenario("sim-hold"), tmp_path / "hold.png")
    assert (tmp_path / "hold.png").stat().st_size > 10_000


@pytest.mark.slow
def test_a_short_run_in_hold_writes_its_figure_and_metrics(tmp_path):
    config = load_scenario("sim-hold", ["sim.duration_s=2.5"])
    metrics = run(scenario=config, out_dir=tmp_path, quiet=True)
    assert (tmp_path / "hold.png").is_file()
    for key in ("hold_force_rms_n", "hold_force_max_n", "hold_torque_rms_nm", "leader_deviation_rms_m",
                "leader_deviation_max_m"):
        assert np.isfinite(metrics[key]), key
    # the robot follows within a few mm: the hold's force stays a few newtons
    assert 0.0 < metrics["hold_force_rms_n"] < 5.0


@pytest.mark.slow
def test_without_stiffness_and_damping_the_leader_dances_his_plan():
    m = _metrics("sim-hold", "hold.stiffness_n_per_m=0", "hold.damping_n_s_per_m=0",
                 "hold.torsional_stiffness_nm_per_rad=0", "hold.torsional_damping_nm_s_per_rad=0",
                 "sim.duration_s=10")
    assert m["hold_force_max_n"] == 0.0
    assert m["leader_deviation_max_m"] < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sim-hold", "sim-hold-acceleration"])
def test_the_predicted_force_cost_lowers_the_force_at_no_worse_tracking(scenario):
    none = _metrics(scenario)
    cost = _metrics(scenario, "controller.force=cost_predicted")
    assert cost["hold_force_rms_n"] < 0.75 * none["hold_force_rms_n"]
    assert cost["pos_err_rms_m"] <= none["pos_err_rms_m"] * 1.02
    assert cost["bound_violations"] == none["bound_violations"] == 0
    assert cost["leader_deviation_max_m"] < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sim-hold", "sim-hold-acceleration"])
def test_the_force_aware_follower_halves_the_force(scenario):
    """The issue's bar for controller.force cost (the cost on the observer's targets): at least
    halved at no worse tracking, no bound violation (one seed, 10 s here; docs/HOLD.md: seeds
    0-9, 20 s)."""
    none = _metrics(scenario, "sim.duration_s=10")
    both = _metrics(scenario, "controller.force=cost", "sim.duration_s=10")
    assert both["hold_force_rms_n"] <= 0.5 * none["hold_force_rms_n"]
    assert both["pos_err_rms_m"] <= none["pos_err_rms_m"]
    assert both["bound_violations"] == none["bound_violations"] == 0
