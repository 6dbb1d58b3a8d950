"""Support-phase detection from measured feet: hysteresis, lift-offs, agreement with truth."""

import math

import numpy as np
import pytest

from diagrams.scenario import load_scenario
from systems.differentiators import FilteredDifferentiator
from systems.mocap_sensor import sample_motion
from systems.phase import DETECTOR_ORDER, RHYTHM_CONFIRM_S, PhaseDetector, PhaseState, agreement, detect_phases


class _Fed:
    """A PhaseDetector fed by its own FilteredDifferentiator (what `detect_phases` does)."""

    def __init__(self, det, cutoff_hz=12.0, order=DETECTOR_ORDER):
        self.det, self.diff = det, FilteredDifferentiator(4, cutoff_hz, order)

    def update(self, t, feet):
        self.det.update(t, feet, self.diff.update(t, feet).tolist())
        return self.det


def test_hysteresis_between_on_and_off_thresholds():
    det = _Fed(PhaseDetector(on_mps=0.25, off_mps=0.12), cutoff_hz=1000.0, order=1)  # ~no filtering
    x = 0.0
    t = 0.0
    det.update(t, np.array([x, 0.0, 0.0, 0.3]))
    phases = []
    # left foot speed profile: 0.2 (below on), 0.4 (swing), 0.18 (between: still swing), 0.05 (lands)
    for v in [0.2] * 5 + [0.4] * 5 + [0.18] * 5 + [0.05] * 5:
        t += 0.01
        x += v * 0.01
        det.update(t, np.array([x, 0.0, 0.0, 0.3]))
        phases.append((det.det.double_support, det.det.support, det.det.swing))
    assert all(p[0] for p in phases[:5])  # 0.2 < on: double support
    assert all(p == (False, 1, 0) for p in phases[5:15])  # swinging left, stance right, kept at 0.18
    assert all(p[0] and p[1] == 0 for p in phases[15:])  # landed: double support, weight on left


def test_still_feet_with_sensor_noise_never_swing():
    """The thresholds sit above the speed noise of a still foot (EstimatorConfig's comment:
    with 0.2 mm foot noise the 12 Hz speed stays below 0.022 m/s on 99.9 % of the samples, the
    swing threshold is 0.05 m/s): 60 s of two still feet with that noise, no swing detected,
    with the rhythm lift-off on too (it needs a learned rhythm: none without steps)."""
    e = load_scenario("sim-velocity").estimator
    t = np.arange(6000) * 0.01
    feet = np.array([0.0, 0.1, 0.0, -0.1]) + 0.0002 * np.random.default_rng(5).standard_normal((6000, 4))
    ds, sup = detect_phases(t, feet, e.swing_speed_on_mps, e.swing_speed_off_mps, e.phase_cutoff_hz,
                            rhythm_lift_off=True)
    assert np.all(ds) and np.all(sup == 0)
    # and the same feet with one foot stepping are seen (the test can fail both ways)
    feet[3000:3050, 0] += np.linspace(0.0, 0.25, 50)
    feet[3050:, 0] += 0.25
    ds, sup = detect_phases(t, feet, e.swing_speed_on_mps, e.swing_speed_off_mps, e.phase_cutoff_hz)
    assert not np.all(ds[3000:3060]) and np.all(sup[~ds] == 1)


def _leader_phases(seed, noise, overrides=()):
    from analysis.prediction import resample_motion
    from systems.leader import generate_leader_motion

    config = load_scenario("sim-velocity", list(overrides))
    full = generate_leader_motion(config.leader, seed, duration_s=20.0)
    m = resample_motion(full, 0.01)
    rng = np.random.default_rng(100 + seed) if noise else None
    meas = sample_motion(m.t, m.waist_pose, m.left_foot, m.right_foot, config.sensor, rng)
    e = config.estimator
    ds, sup = detect_phases(meas["t"], meas["feet"], e.swing_speed_on_mps, e.swing_speed_off_mps,
                            e.phase_cutoff_hz, lift_off_m=e.lift_off_displacement_m,
                            rhythm_lift_off=e.lift_off_from_rhythm)
    n = len(ds)
    dancing = full.step_index[np.round(m.t[:n] / full.dt).astype(int)] >= 0
    return ds, sup, m.double_support[:n], m.support[:n], dancing


@pytest.mark.parametrize("noise", [False, True])
def test_phase_detector_on_the_leader(noise):
    """What the causal detector of the defaults achieves on the leader (measured, see below)."""
    ds, sup, tds, tsup, dancing = _leader_phases(seed=1, noise=noise)
    # when it says single support, it is single support on the right foot
    assert np.mean(~tds[~ds]) > 0.95  # measured 0.958-0.971 on seeds 1-5, noise or not
    assert np.mean(sup[~ds & ~tds] == tsup[~ds & ~tds]) > 0.99
    # the foot receiving the weight is right nearly everywhere once the dance has started
    # (standing in hold before the first step no foot moves: nothing tells which one will
    # take the weight, the detector starts on the left)
    assert np.mean(sup[dancing] == tsup[dancing]) > 0.97
    # overall agreement (measured 0.962-0.973 on seeds 1-5, noise or not)
    assert agreement(ds, sup, tds, tsup) > 0.95


def test_phase_detector_agrees_95_percent_with_the_leader():
    """The detector's target: 95 % agreement with the truth. Speed thresholds alone reach
    0.925-0.933 (lift-off seen ~4 samples late: the swing foot starts from rest on a
    minimum-jerk profile); the lift-off from the
    learned rhythm of the double supports brings it to 0.962-0.968 with sensor noise (seeds
    1-5; `pbdr predict --scenario sim-velocity`: 0.967 on seed 0, 0.966 on seed 7)."""
    ds, sup, tds, tsup, _ = _leader_phases(seed=1, noise=True)
    assert agreement(ds, sup, tds, tsup) >= 0.95
    # the speed thresholds alone see every lift-off late: the rhythm's earlier lift-off is
    # what brings the agreement up
    rhythm = agreement(ds, sup, tds, tsup)
    ds, sup, tds, tsup, _ = _leader_phases(seed=1, noise=True, overrides=["estimator.lift_off_from_rhythm=false"])
    assert agreement(ds, sup, tds, tsup) < rhythm - 0.01


def _steps(n_steps=6, t_stand=1.0, t_ds=0.17, t_ss=0.52, length=0.5, noise=0.0, seed=0):
    """Feet of a synthetic walk: stand, then alternate minimum-jerk swings of `length` m (left
    first) separated by double supports of t_ds. Returns t, feet (M, 4), truth ds, support."""
    h = 0.01
    t = np.arange(0.0, t_stand + n_steps * (t_ss + t_ds) + 0.5, h)
    feet = np.zeros((len(t), 4))
    feet[:, 3] = 0.3
    ds = np.ones(len(t), dtype=bool)
    sup = np.zeros(len(t), dtype=int)
    pos = [0.0, 0.0]
    t0 = t_stand
    for k in range(n_steps):
        foot = k % 2
        in_ss = (t >= t0) & (t < t0 + t_ss)
        tau = np.clip((t - t0) / t_ss, 0.0, 1.0)
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        feet[t >= t0, 2 * foot] = pos[foot] + length * s[t >= t0]
        ds[in_ss] = False
        sup[in_ss] = 1 - foot
        sup[t >= t0 + t_ss] = foot
        pos[foot] += length
        t0 += t_ss + t_ds
    rng = np.random.default_rng(seed)
    return t, feet + noise * rng.standard_normal(feet.shape), ds, sup


def test_rhythm_lift_off_is_early_and_speed_confirms_it():
    t, feet, tds, tsup = _steps(n_steps=10, noise=0.0002)
    plain = detect_phases(t, feet, 0.05, 0.035, 12.0)
    rhythm = detect_phases(t, feet, 0.05, 0.035, 12.0, rhythm_lift_off=True)
    assert agreement(*rhythm, tds, tsup) > agreement(*plain, tds, tsup) + 0.01
    lift = lambda ds: np.flatnonzero(np.diff(ds.astype(int)) == -1)
    land = lambda ds: np.flatnonzero(np.diff(ds.astype(int)) == 1)
    truth = lift(tds)
    # speed alone is late: a minimum-jerk swing of length L over T, speed 30 L / T tau^2 (1 - tau)^2,
    # reaches the 0.05 m/s threshold only at tau_on (solved below); the filtered speed lags more
    tau = np.linspace(0.0, 0.5, 500001)
    tau_on = tau[np.argmax(30.0 * 0.5 / 0.52 * tau**2 * (1.0 - tau)**2 > 0.05)]
    assert np.all(lift(plain[0]) - truth >= math.floor(tau_on * 0.52 / 0.01))
    # the first two lift-offs teach the rhythm; from then on within a sample of the truth
    # (and an 11th, after the last step, withdrawn at the end)
    early = lift(rhythm[0])
    assert len(early) == 11 and np.array_equal(early[:2], lift(plain[0])[:2])
    assert np.all(np.abs(early[2:10] - truth[2:]) <= 1)
    # landings are the speed thresholds' in both
    assert np.array_equal(land(plain[0]), land(rhythm[0])[:10])
    # swing_confirmed is the speed detector's single support
    det = _Fed(PhaseDetector(0.05, 0.035, rhythm_lift_off=True))
    confirmed = []
    for k in range(len(t)):
        confirmed.append(det.update(t[k], feet[k]).swing_confirmed)
    assert np.array_equal(np.array(confirmed), ~plain[0])


def test_rhythm_lift_off_is_withdrawn_when_the_dancer_waits():
    t, feet, tds, tsup = _steps(n_steps=4)
    # after the fourth step the dancer stands: the rhythm's lift-off comes, nothing moves
    det = _Fed(PhaseDetector(0.05, 0.035, rhythm_lift_off=True))
    ss = []
    for k in range(len(t)):
        ss.append(not det.update(t[k], feet[k]).double_support)
    ss = np.array(ss)
    last_landing = np.flatnonzero(np.diff(tds.astype(int)) == 1)[-1]
    tail = ss[last_landing + 5:]
    assert tail.any()  # the expected lift-off was reported...
    # ...and withdrawn RHYTHM_CONFIRM_S after it was reported (the reporting sample and the
    # samples up to that time)
    assert np.sum(tail) <= round(RHYTHM_CONFIRM_S / 0.01) + 1 and not tail[-10:].any()


def test_displacement_lift_off_with_hysteresis_and_state_round_trip():
    t, feet, tds, tsup = _steps(noise=0.0002)
    plain = detect_phases(t, feet, 0.05, 0.035, 12.0)
    disp = detect_phases(t, feet, 0.05, 0.035, 12.0, lift_off_m=0.001)
    lift = lambda ds: np.flatnonzero(np.diff(ds.astype(int)) == -1)
    assert len(lift(plain[0])) == len(lift(disp[0])) == 6
    assert np.all(lift(disp[0]) <= lift(plain[0])) and np.any(lift(disp[0]) < lift(plain[0]))  # earlier
    # a still foot with 0.2 mm noise never lifts off on 1 mm of displacement
    still = np.zeros((2000, 4)) + 0.0002 * np.random.default_rng(1).standard_normal((2000, 4))
    ds, _ = detect_phases(0.01 * np.arange(2000), still, 0.05, 0.035, 12.0, lift_off_m=0.001)
    assert np.all(ds)
    # the state round-trips mid-swing (the differentiator's too)
    fa = _Fed(PhaseDetector(0.05, 0.035, lift_off_m=0.001, rhythm_lift_off=True))
    fb = _Fed(PhaseDetector(0.05, 0.035, lift_off_m=0.001, rhythm_lift_off=True))
    a, b = fa.det, fb.det
    k_mid = lift(disp[0])[3] + 2
    for k in range(k_mid):
        fa.update(t[k], feet[k])
    saved = np.zeros(a.state_size)
    a.save(saved)
    b.load(saved)
    fb.diff.load(fa.diff.state_values())
    for k in range(k_mid, len(t)):
        fa.update(t[k], feet[k])
        fb.update(t[k], feet[k])
        assert (a.double_support, a.support, a.swing, a.swing_confirmed) == (
            b.double_support, b.support, b.swing, b.swing_confirmed)
        np.testing.assert_array_equal(a.state_values(), b.state_values())


def test_state_layout_names_every_value_it_saves():
    """PhaseState (a namedview) names the saved state: each field read through the view equals
    the detector attribute it stands for, and save / load / save is the identity."""
    t, feet, _, _ = _steps(noise=0.0002)
    fed = _Fed(PhaseDetector(0.05, 0.035, lift_off_m=0.001, rhythm_lift_off=True))
    for k in range(260):  # mid-swing, rhythm learned
        det = fed.update(t[k], feet[k])
    assert not det.double_support and not math.isnan(det.ds_duration)
    saved = np.array(det.state_values())
    view = PhaseState(saved)
    assert len(saved) == det.state_size == len(PhaseState.get_fields())
    assert bool(view.double_support) == det.double_support and view.support == det.support
    assert view.swing == det.swing and [view.swinging_left, view.swinging_right] == list(det.swinging)
    assert [view.speed_left, view.speed_right] == list(det.speed)
    assert [view.anchor_lx, view.anchor_ly, view.anchor_rx, view.anchor_ry] == list(det.anchor)
    assert [view.displacement_left, view.displacement_right] == list(det.displacement)
    assert view.ds_duration == det.ds_duration and view.ss_duration == det.ss_duration
    assert view.phase_start_t == det.phase_start_t
    other = PhaseDetector(0.05, 0.035, lift_off_m=0.001, rhythm_lift_off=True)
    other.load(saved)
    np.testing.assert_array_equal(np.array(other.state_values()), saved)


def test_a_foot_that_jumps_and_stops_does_not_break_the_onset_fit():
    """A recorded foot can jump several mm in one frame and then stand still (retargeting,
    a marker swap): two equal displacements above both fit levels once made the onset fit
    divide by zero (CMU salsa takes 04 and 14 through experiment-velocity)."""
    from systems.phase import PhaseDetector

    det = PhaseDetector(0.05, 0.035, rhythm_lift_off=True)
    dt = 0.01
    left, right = [0.0, 0.1], [0.0, -0.1]
    t = 0.0
    still = [0.0, 0.0, 0.0, 0.0]
    for _ in range(20):  # both feet down
        det.update(t, left + right, still); t += dt
    for k in range(20):  # the right foot steps 0.2 m forward and lands
        right = [0.01 * (k + 1), -0.1]
        det.update(t, left + right, [0.0, 0.0, 1.0, 0.0]); t += dt
    for _ in range(20):
        det.update(t, left + right, still); t += dt
    left = [0.006, 0.1]  # the left foot jumps 6 mm in one frame and stops there
    for _ in range(5):
        det.update(t, left + right, [0.6, 0.0, 0.0, 0.0]); t += dt
    assert all(math.isfinite(v) or math.isnan(v) for v in det.state_values())
