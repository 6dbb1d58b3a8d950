"""The coasting limit (systems/gating.py, `estimator.coast_limit_s`): with no accepted sample
for longer than the limit the estimate holds, at rest where it had got to, and the track is
re-acquired when samples return; in closed loop the robust profile then brings the robot to
rest within its bounds, without MPC failures, and back to the leader after the loss."""

import math

import numpy as np
import pytest

from diagrams.params import estimator_params
from diagrams.scenario import FaultConfig, load_scenario
from systems.estimator import run_core

DT = 0.01


def _stream(limit):
    config = load_scenario("sim-velocity", ["controller.profile=robust", f"estimator.coast_limit_s={limit}"])
    t = np.arange(400) * DT
    v = np.array([0.4, -0.2, 0.3])
    waist = t[:, None] * v
    feet = np.tile([0.0, 0.05, 0.0, -0.05], (t.size, 1))  # standing: double support throughout
    valid = ~((t >= 1.5 - 1e-9) & (t < 3.0 - 1e-9))  # a 1.5 s loss
    out = run_core(estimator_params(config), t, waist, feet, valid=valid, keep_baseline=False)
    return config, t, v, waist, out


def test_the_paper_profile_coasts_without_a_limit():
    """The limit belongs to the robust follower: the paper profile's estimator has none."""
    for profile, limit in (("paper", math.inf), ("robust", 0.45)):
        config = load_scenario("sim-velocity", [f"controller.profile={profile}", "estimator.coast_limit_s=0.45"])
        assert estimator_params(config).settings.coast_limit_s == limit


def test_estimate_holds_at_rest_past_the_limit_and_reacquires():
    config, t, v, waist, out = _stream(".inf")
    last = 1.49  # the last sample before the loss
    # no limit: the constant-velocity extrapolation goes on (exact for this motion)
    end = np.searchsorted(t, 2.99)
    # (the tick is estimator.offset_s after the sample: a millisecond more of motion)
    np.testing.assert_allclose(out["predicted_states"][end, 0, [0, 2, 4]], waist[end] + v * DT, atol=1e-3)

    config, t, v, waist, out = _stream(0.45)
    limit = config.estimator.coast_limit_s
    holding = (t > last + limit + 1e-9) & (t < 3.0 - 1e-9)
    assert holding.sum() >= 100
    st = out["predicted_states"][holding]
    # at rest: zero velocity, every predicted row at the same pose, the same pose all along
    assert np.all(out["estimated_state"][holding][:, [1, 3, 5]] == 0.0)
    assert np.all(st[:, :, [1, 3, 5]] == 0.0)
    assert np.all(st[:, :, [0, 2, 4]] == st[:1, :1, [0, 2, 4]])
    # where the extrapolation had got to at the limit (within two periods of motion)
    held = st[0, 0, [0, 2, 4]]
    expected = waist[np.searchsorted(t, last)] + v * limit
    assert np.all(np.abs(held - expected) <= 2 * DT * np.abs(v) + 1e-9), (held, expected)
    # the track is back 0.3 s after the samples return: pose within 5 mm, velocity within 5 cm/s
    back = t >= 3.3 - 1e-9
    est = out["estimated_state"][back]
    assert np.all(np.abs(est[:, [0, 2, 4]] - waist[back]) < 0.005)
    assert np.all(np.abs(est[:, [1, 3, 5]] - v) < 0.05)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sim-velocity", "experiment-velocity"])
def test_robust_rests_during_a_long_loss_and_recovers(scenario):
    """A 2 s dropout (the leader lost for 4 x the limit), robust profile: no MPC failure (no
    runaway estimate), 0 bound violations, finite; the robot at rest (below 1 cm/s, 1 deg/s)
    before the samples return; after they return the estimate is back within 0.2 s and the
    robot within the fault matrix's envelope within 2.5 s (the robust profile's time from 1 m off, docs/CONTROL.md: the
    leader walked on meanwhile)."""
    from analysis.fault_matrix import configure, evaluate, run_log

    over = ["controller.profile=robust"]
    fault = FaultConfig(kind="dropout", start_s=6.0, duration_s=2.0)
    base = run_log(configure(scenario, 14.0, 0, overrides=over))
    config = configure(scenario, 14.0, 0, [fault], over)
    log, metrics = run_log(config)
    row = evaluate(log, metrics, config, fault, base[0])
    assert metrics["mpc_failures"] == 0 and row["bound_violations"] == 0 and row["finite"]
    t = log["t"]
    resting = (t > 7.7) & (t < 8.0 - 1e-9)
    speed = log["robot_velocity"][resting]
    assert np.all(np.hypot(speed[:, 0], speed[:, 1]) < 0.01) and np.all(np.abs(speed[:, 2]) < math.radians(1.0))
    assert row["estimate_recovery_s"] is not None and row["estimate_recovery_s"] <= 0.2, row
    assert row["recovery_s"] is not None and row["recovery_s"] <= 2.5, row
