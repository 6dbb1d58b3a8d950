"""The laser scans' perception moved from the world into the follower without
changing a single number: short experiment-* runs compared with logs of the unsplit code.

tests/data/lrf_split_reference.npz was recorded on commit 6e553f4 (the world's LrfScanSensor
casting the scans AND running the perception) by `simulate_log` of the runs in `RUNS`, seed 4:
the signals in `SIGNALS` in full, and of the raw ranges (`lrf_scan`, 2728 a row) the shape,
the row sums and the SHA-256 of the float64 bytes. The third run switches on every fault the
perception path sees (the scanner's delay, occlusion, spurious returns; the perception's
dropout, heading flip, outlier). Bit-for-bit equality is asserted: the split keeps the
event times and the order in which every number is computed (systems/scan_perception.py).
"""

import hashlib
from pathlib import Path

import numpy as np
import pytest

from diagrams.scenario import load_scenario
from diagrams.simulate import simulate_log

REFERENCE = Path(__file__).parent / "data" / "lrf_split_reference.npz"
FAULTS = ("sensor.faults=[{kind: delay, start_s: 0.5, duration_s: 0.6, size: 0.1}, "
          "{kind: occlusion, start_s: 1.0, duration_s: 0.3, leg: right}, "
          "{kind: spurious, start_s: 1.4, duration_s: 0.3, size: 0.05}, "
          "{kind: dropout, start_s: 1.8, duration_s: 0.1}, "
          "{kind: heading_flip, start_s: 2.0, duration_s: 0.06}, "
          "{kind: outlier, start_s: 2.2, duration_s: 0.06, size: 0.3}]")
# The reference predates controller.profile and the waist smoother's still model: the paper's
# formulation and the one constant-velocity waist filter, which the experiment-* scenarios
# used then.
PAPER = ["controller.profile=paper", "sensor.lrf.waist_filter_still_speed_std=[0.0, 0.0, 0.0]"]
RUNS = {
    "velocity": ("experiment-velocity", ["sim.duration_s=3.0", "sim.seed=4", *PAPER]),
    "acceleration": ("experiment-acceleration", ["sim.duration_s=3.0", "sim.seed=4", *PAPER]),
    "velocity_faults": ("experiment-velocity", ["sim.duration_s=2.6", "sim.seed=4", FAULTS, *PAPER]),
}
SIGNALS = ("measured_waist_pose", "measured_feet", "measurement_status", "estimated_state",
           "predicted_target", "command", "robot_pose", "robot_velocity")


@pytest.mark.parametrize("run", list(RUNS))
def test_experiment_run_equals_the_unsplit_code_bit_for_bit(run):
    name, overrides = RUNS[run]
    log, _ = simulate_log(scenario=load_scenario(name, overrides))
    with np.load(REFERENCE) as ref:
        assert np.array_equal(log["t"], ref[f"{run}__t"])
        for signal in SIGNALS:
            assert np.array_equal(log[signal], ref[f"{run}__{signal}"]), signal
        scan = np.ascontiguousarray(log["lrf_scan"], dtype=np.float64)
        assert np.array_equal(scan.shape, ref[f"{run}__lrf_scan_shape"])
        assert np.array_equal(scan.sum(axis=1), ref[f"{run}__lrf_scan_row_sums"])
        assert hashlib.sha256(scan.tobytes()).hexdigest() == str(ref[f"{run}__lrf_scan_sha256"])
        # the reference is a run worth comparing: the robot moved, the perception measured
        status = ref[f"{run}__measurement_status"]
        assert np.ptp(ref[f"{run}__robot_pose"][:, 0]) > 0.02 and status[:, 0].mean() > 0.9


def test_the_fault_run_differs_from_the_clean_one():
    """The faults reached the perception's output (else the third run proves nothing)."""
    with np.load(REFERENCE) as ref:
        clean, faulty = ref["velocity__measured_waist_pose"], ref["velocity_faults__measured_waist_pose"]
        k = len(faulty)
        assert np.abs(clean[:k] - faulty).max() > 0.1
        valid = {run: ref[f"{run}__measurement_status"][:, 0].mean() for run in ("velocity", "velocity_faults")}
        assert valid["velocity_faults"] < valid["velocity"]
