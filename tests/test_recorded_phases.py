"""Truth phases of recordings from their feet (systems/recorded_phases.py), on feet whose
phases are known by construction."""

import numpy as np

from systems.recorded_phases import median3, phases_from_contacts, recorded_phases

DT = 0.01


def _alternating_feet(n_steps=6, ss_s=0.4, ds_s=0.2):
    """Feet stepping alternately along x: the swing foot lifts 5 cm and moves 0.4 m at
    1 m/s in single support; both rest in double support. Returns t, left, right, truth
    support and double support."""
    t, left, right, support, ds = [], [], [], [], []
    lf, rf = np.array([0.0, 0.1, 0.0]), np.array([0.0, -0.1, 0.0])
    k = 0
    for step in range(n_steps):
        for _ in range(int(round(ds_s / DT))):
            t.append(k * DT); left.append(lf.copy()); right.append(rf.copy())
            support.append(0 if step % 2 == 0 else 1); ds.append(True); k += 1
        swing = rf if step % 2 == 0 else lf  # the left stands on even steps
        start = swing.copy()
        n = int(round(ss_s / DT))
        for j in range(n):
            s = (j + 1) / n
            swing[:] = start + [0.4 * s, 0.0, 0.05 * np.sin(np.pi * s)]
            t.append(k * DT); left.append(lf.copy()); right.append(rf.copy())
            support.append(0 if step % 2 == 0 else 1); ds.append(False); k += 1
        swing[2] = 0.0
    return (np.array(t), np.array(left), np.array(right), np.array(support), np.array(ds))


def test_alternating_steps_are_labelled_as_built():
    t, left, right, support, ds = _alternating_feet()
    got_support, got_ds = recorded_phases(t, left, right)
    # the moving foot's first and last few samples are slow and low: the label may lag there
    agree = (got_ds == ds) & (got_ds | (got_support == support))
    assert agree.mean() > 0.85
    single = ~ds
    assert np.all(got_support[single & ~got_ds] == support[single & ~got_ds])


def test_a_phase_shorter_than_the_minimum_is_merged_into_the_one_before():
    t = np.arange(100) * DT
    left = np.ones(100, bool)
    right = np.zeros(100, bool)
    right[50:52] = True  # 20 ms of double support inside a single support on the left
    support, ds = phases_from_contacts(t, left, right, min_phase_s=0.03)
    assert not ds.any() and np.all(support == 0)
    right[50:60] = True  # 100 ms: kept
    support, ds = phases_from_contacts(t, left, right, min_phase_s=0.03)
    assert ds[50:60].all() and not ds[:50].any() and not ds[60:].any()


def test_median3_removes_a_one_frame_spike_and_keeps_a_ramp():
    ramp = np.arange(10.0)
    assert np.array_equal(median3(ramp), ramp)
    spiked = ramp.copy()
    spiked[4] = 100.0
    out = median3(spiked)
    assert out.max() == 9.0 and 3.0 <= out[4] <= 5.0  # the spike is gone, bounded by its neighbours
