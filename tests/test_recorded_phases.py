"""Truth phases of recordings from their feet (systems/recorded_phases.py), on feet whose
phases are known by construction; the recorded world's use of a trajectory CSV's toes
(diagrams/recorded.py)."""

import numpy as np
import pytest

from diagrams.recorded import ext_path_for, load_recorded_leader
from diagrams.trajectory_csv import write_trajectory_csv
from systems.recorded_phases import (CONTACT_HEIGHT_M, CONTACT_SPEED_MPS, foot_contact, median3,
                                     no_foot_planted_share, phases_from_contacts, recorded_phases)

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


# ---------------------------------------------------------------------------------------
# Ankle, toe and heel


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


RISE = (0.45, 0.75)  # the left foot's rise [s]: heel and ankle up, the toe planted, 0.3 s


def _step_with_a_rise(T=1.4):
    """The left foot stands at the origin while the right steps 0.5 m forward (off the floor
    from 0.3 to 0.9 s); during the step the left rises onto its toes for 0.3 s (`RISE`): its
    heel lifts 8 cm and its ankle 5 cm, its toe stays down. Points at their height above the
    floor when flat: ankle 8 cm, heel 3 cm, toe 2 cm. Returns t and a dict of the six points
    (K, 3) with the keys of `recorded_phases` (left, right, ltoe, ...)."""
    t = np.arange(0.0, T, DT)
    K = len(t)

    def flat(x, y, z):
        return np.tile([x, y, z], (K, 1)).astype(float)

    lift = _smoothstep((t - RISE[0]) / 0.05) * (1.0 - _smoothstep((t - RISE[1] + 0.05) / 0.05))
    left, lheel, ltoe = flat(0.0, 0.1, 0.08), flat(-0.05, 0.1, 0.03), flat(0.15, 0.1, 0.02)
    left[:, 2] += 0.05 * lift
    lheel[:, 2] += 0.08 * lift
    # the right foot: 0.5 m forward from 0.3 to 0.9 s, 10 cm up in between
    s = (t - 0.3) / 0.6
    up = np.minimum(_smoothstep(s / 0.2), _smoothstep((1.0 - s) / 0.2))
    fwd = 0.5 * _smoothstep(s)
    right, rheel, rtoe = flat(0.0, -0.1, 0.08), flat(-0.05, -0.1, 0.03), flat(0.15, -0.1, 0.02)
    for p in (right, rheel, rtoe):
        p[:, 0] += fwd
        p[:, 2] += 0.10 * up
    return t, dict(left=left, right=right, ltoe=ltoe, rtoe=rtoe, lheel=lheel, rheel=rheel)


def test_a_rise_on_the_toes_is_single_support_throughout_the_step():
    t, feet = _step_with_a_rise()
    # the right foot is off the floor (above 3 cm) in this window, by construction
    swing = feet["right"][:, 2] - 0.08 > CONTACT_HEIGHT_M
    rise = (t >= RISE[0]) & (t < RISE[1])
    assert rise.sum() == 30 and np.all(swing[rise])
    support, ds = recorded_phases(t, **feet)
    assert not ds[swing].any() and np.all(support[swing] == 0)
    # the toes alone do it (no heels: the heel is up too)
    support, ds = recorded_phases(t, feet["left"], feet["right"], ltoe=feet["ltoe"], rtoe=feet["rtoe"])
    assert not ds[swing].any() and np.all(support[swing] == 0)
    # the ankle rule loses the left foot in the rise: nobody planted, double support
    ankle_support, ankle_ds = recorded_phases(t, feet["left"], feet["right"])
    assert ankle_ds[rise].mean() > 0.6
    assert not ankle_ds[swing & ~rise & (np.abs(t - np.mean(RISE)) > 0.25)].any()
    assert no_foot_planted_share(t, feet["left"], feet["right"]) > 0.15
    assert no_foot_planted_share(t, **feet) == 0.0


def test_the_ankle_rule_without_toes_or_heels_against_a_hand_computation():
    """An ankle at rest, raised 2 cm (below the 3 cm), raised 5 cm (above), then sliding at
    0.2 m/s (below the 0.35 m/s) and at 1 m/s (above), each for 0.3 s; the mask by hand
    from those, away from the 50 ms speed smoothing at the segment edges."""
    n = 30
    z = np.r_[np.zeros(n), np.full(n, 0.02), np.full(n, 0.05), np.zeros(3 * n)] + 0.08
    v = np.r_[np.zeros(3 * n), np.full(n, 0.2), np.zeros(n), np.full(n, 1.0)]
    K = len(z)
    t = np.arange(K) * DT
    x = np.r_[0.0, np.cumsum(v[1:] * DT)]
    ankle = np.column_stack([x, np.full(K, 0.1), z])
    by_hand = np.r_[np.ones(n), np.ones(n), np.zeros(n), np.ones(n), np.ones(n), np.zeros(n)].astype(bool)
    edges = np.zeros(K, dtype=bool)
    for k in range(n, K, n):
        edges[k - 4:k + 4] = True
    got = foot_contact(t, ankle)
    assert np.array_equal(got[~edges], by_hand[~edges])
    assert by_hand.mean() == pytest.approx(4 / 6) and (~edges).sum() > 0.7 * K
    # a second foot always planted: single support on it where the first is off the floor
    other = np.column_stack([np.zeros(K), np.full(K, -0.1), np.full(K, 0.08)])
    support, ds = recorded_phases(t, ankle, other, min_phase_s=0.0)
    assert np.array_equal(ds[~edges], by_hand[~edges])
    assert np.all(support[~by_hand & ~edges] == 1)


def test_a_foot_sliding_fast_on_its_toe_is_not_planted():
    """Heel and ankle up 6 cm, the toe on the floor: planted while the toe stays, not while
    it slides at 1 m/s (a foot dragged, not stood on); at 0.2 m/s (a pivot) planted."""
    K = 60
    t = np.arange(K) * DT
    mid = (np.arange(K) >= 20) & (np.arange(K) < 40)
    ankle = np.column_stack([np.zeros(K), np.zeros(K), np.where(mid, 0.14, 0.08)])
    for speed, planted in ((1.0, False), (0.2, True)):
        assert (speed < CONTACT_SPEED_MPS) == planted
        x = 0.15 + np.r_[0.0, np.cumsum(np.where(mid, speed, 0.0)[1:] * DT)]
        toe = np.column_stack([x, np.zeros(K), np.full(K, 0.02)])
        ankle_moving = ankle.copy()
        ankle_moving[:, 0] = x - 0.15  # the ankle goes along, up
        got = foot_contact(t, ankle_moving, toe=toe)
        core = mid & (np.arange(K) >= 25) & (np.arange(K) < 35)
        assert np.all(got[core] == planted), speed
        assert got[:15].all() and got[45:].all()


def test_a_foot_on_its_heel_is_planted():
    """Toe up 6 cm and ankle up 4 cm for 0.3 s, the heel down (a heel lead): planted by its
    heel, not by the ankle and toe."""
    K = 60
    t = np.arange(K) * DT
    up = (np.arange(K) >= 15) & (np.arange(K) < 45)
    ankle = np.column_stack([np.zeros(K), np.zeros(K), 0.08 + np.where(up, 0.04, 0.0)])
    toe = np.column_stack([np.full(K, 0.15), np.zeros(K), 0.02 + np.where(up, 0.06, 0.0)])
    heel = np.column_stack([np.full(K, -0.05), np.zeros(K), np.full(K, 0.03)])
    assert foot_contact(t, ankle, toe=toe, heel=heel).all()
    without = foot_contact(t, ankle, toe=toe)
    assert not without[up].any() and without[~up].all()


def test_every_point_is_low_against_its_own_low_height():
    """The same rise with the toe 5 cm higher throughout (another marker placement, another
    floor offset): the same phases."""
    t, feet = _step_with_a_rise()
    shifted = {k: v + [0.0, 0.0, 0.05] if k.endswith("toe") else v for k, v in feet.items()}
    a = recorded_phases(t, **feet)
    b = recorded_phases(t, **shifted)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


# ---------------------------------------------------------------------------------------
# The recorded world's toes and heels (diagrams/recorded.py)


def _write(path, t, feet, **points):
    K = len(t)
    pelvis = np.column_stack([0.25 * t, np.zeros(K), np.full(K, 0.9)])
    write_trajectory_csv(path, t, pelvis, np.zeros(K), feet["left"], feet["right"], **points)


def test_the_recorded_world_takes_the_csv_toes_and_heels(tmp_path):
    t, feet = _step_with_a_rise()
    rise = (t >= RISE[0]) & (t < RISE[1])
    swing = feet["right"][:, 2] - 0.08 > CONTACT_HEIGHT_M
    _write(tmp_path / "ankles.csv", t, feet)
    _write(tmp_path / "toes.csv", t, feet, ltoe=feet["ltoe"], rtoe=feet["rtoe"])
    _write(tmp_path / "all.csv", t, feet, **{k: feet[k] for k in ("ltoe", "rtoe", "lheel", "rheel")})
    ankles = load_recorded_leader(tmp_path / "ankles.csv", 0.9)
    # without toes: the ankle rule, double support in the rise
    expected = recorded_phases(t, feet["left"], feet["right"])
    assert np.array_equal(ankles.double_support, expected[1]) and ankles.double_support[rise].mean() > 0.6
    for name in ("toes.csv", "all.csv"):
        motion = load_recorded_leader(tmp_path / name, 0.9)
        assert not motion.double_support[swing].any() and np.all(motion.support[swing] == 0), name
        # elsewhere as the ankle rule (the toes touch where the ankles do here)
        assert np.array_equal(motion.double_support[~rise], ankles.double_support[~rise]), name


def test_a_csv_without_toes_takes_those_of_its_ext_file(tmp_path):
    """`NAME_100hz.csv` beside `NAME_ext.csv` (the CMU salsa folder): the toes of the `_ext`
    file, at its own 120 Hz, interpolated."""
    t, feet = _step_with_a_rise()
    _write(tmp_path / "take_100hz.csv", t, feet)
    t120 = np.arange(0.0, t[-1] + 1e-9, 1.0 / 120.0)
    feet120 = {k: np.column_stack([np.interp(t120, t, v[:, j]) for j in range(3)]) for k, v in feet.items()}
    assert ext_path_for(tmp_path / "take_100hz.csv") is None
    ankles = load_recorded_leader(tmp_path / "take_100hz.csv", 0.9)
    _write(tmp_path / "take_ext.csv", t120, feet120, ltoe=feet120["ltoe"], rtoe=feet120["rtoe"])
    assert ext_path_for(tmp_path / "take_100hz.csv") == tmp_path / "take_ext.csv"
    assert ext_path_for(tmp_path / "take.csv") == tmp_path / "take_ext.csv"
    assert ext_path_for(tmp_path / "take_ext.csv") is None  # it has its own columns
    motion = load_recorded_leader(tmp_path / "take_100hz.csv", 0.9)
    swing = feet["right"][:, 2] - 0.08 > CONTACT_HEIGHT_M
    rise = (t >= RISE[0]) & (t < RISE[1])
    assert ankles.double_support[rise].mean() > 0.6
    assert not motion.double_support[swing].any()
