"""systems/people_tracker.py through the leg-only perception (systems/perception.py), on
synthetic scans: the partner found in the start region, kept through a passer-by, looked for
only where he can be, and nothing confirmed on a room without people."""

import numpy as np

from systems.lrf_scan import LrfMountConfig
from systems.perception import LrfPerception, PerceptionConfig
from leg_scan_synth import GEOMETRY, cast, walker_legs

PERIOD_S = 1.0 / 7.5


def _perception():
    return LrfPerception(PerceptionConfig(mounts=LrfMountConfig(waist_mounts=(), leg_mounts=((0.0, 0.0, 0.0),))))


def _run(frames, perception=None):
    p = perception or _perception()
    outs = []
    for k, circles in enumerate(frames):
        outs.append(p.update({"legs_0": cast(circles, wall_x=4.0, noise_m=0.003, rng=np.random.default_rng(k))},
                             np.zeros(3), k * PERIOD_S, geometry={"legs_0": GEOMETRY}))
    return p, outs


CHAIR = np.array([[1.6, -0.9, 0.015], [1.6, -0.5, 0.015], [2.0, -0.9, 0.015], [2.0, -0.5, 0.015]])


def test_a_walker_in_front_is_the_partner_and_is_followed():
    frames = []
    truth = []
    for k in range(60):
        t = k * PERIOD_S
        legs = walker_legs(t, (1.0, 0.6), (0.0, -0.3))
        frames.append(np.vstack([legs, CHAIR]))
        truth.append(legs[:, :2].mean(0))
    p, outs = _run(frames)
    held = [k for k, o in enumerate(outs) if o.mode == "legs"]
    assert held and held[0] * PERIOD_S < 1.5  # found within 1.5 s of walking
    err = [np.hypot(*(outs[k].waist_pose[:2] - truth[k])) for k in held]
    assert max(err) < 0.2
    assert p.partner_counts == (0, 0)
    # the walker walks along -y: his heading turns to it
    assert abs(((outs[-1].waist_pose[2] + np.pi / 2 + np.pi) % (2 * np.pi)) - np.pi) < np.radians(30)


def test_a_still_room_confirms_nobody():
    _, outs = _run([CHAIR] * 60)
    assert all(len(o.people) == 0 and o.mode == "none" for o in outs)


def test_a_passer_by_crossing_does_not_take_the_partner():
    frames, truth = [], []
    for k in range(90):
        t = k * PERIOD_S
        partner = walker_legs(t, (1.2, 0.3), (0.0, -0.1), step_m=0.3)
        passer = walker_legs(max(t - 5.0, 0.0), (0.6, 3.0), (0.0, -1.2))
        frames.append(np.vstack([partner, passer]) if t > 5.0 else partner)
        truth.append(partner[:, :2].mean(0))
    _, outs = _run(frames)
    held = [k for k, o in enumerate(outs) if o.mode == "legs" and k * PERIOD_S > 5.0]
    assert len(held) > 40
    err = [np.hypot(*(outs[k].waist_pose[:2] - truth[k])) for k in held]
    assert max(err) < 0.3


def test_a_lost_partner_is_not_taken_from_a_walker_far_away():
    frames = []
    for k in range(80):
        t = k * PERIOD_S
        if t < 4.0:
            frames.append(walker_legs(t, (1.0, 0.5), (0.0, -0.25)))
        else:  # the partner is gone; someone walks far off to the side, farther than the
            # partner could have gone at 2 m/s before he counts as gone for good (2 s)
            frames.append(walker_legs(t - 4.0, (4.5, -3.2), (0.5, 0.0)))
    p, outs = _run(frames)
    assert any(o.mode == "legs" for o in outs[:30])
    assert p.partner_counts[0] >= 1
    late = outs[-20:]
    assert all(o.mode == "none" for o in late)
    assert p.partner_counts[1] == 0


def test_bad_returns_never_make_a_nan_leg():
    p = _perception()
    for k in range(20):
        r = cast(walker_legs(k * PERIOD_S, (1.0, 0.2), (0.0, -0.3)), noise_m=0.003)
        r[::7] = np.inf
        r[3::11] = np.nan
        r[5::13] = 0.0
        r[1::17] = 50.0
        o = p.update({"legs_0": r}, np.zeros(3), k * PERIOD_S, geometry={"legs_0": GEOMETRY})
        if o.valid:
            assert np.isfinite(o.feet).all() and np.isfinite(o.waist_pose).all()
        assert np.isfinite(o.candidates).all()


def test_percentile_linear_is_numpys_percentile_to_the_bit():
    from systems.track_tables import percentile_linear

    rng = np.random.default_rng(4)
    for n in range(1, 30):
        for _ in range(50):
            x = rng.uniform(0.0, 0.7, n)
            for q in (0.0, 10.0, 50.0, 90.0, 100.0):
                assert percentile_linear(sorted(x.tolist()), q) == np.percentile(x, q)


def _walker_candidates(t):
    from systems.leg_detection import LegCandidates

    legs = walker_legs(t, (1.5, 0.8), (0.0, -0.5))[:, :2]
    return LegCandidates(legs.copy(), legs * (1.0 + 0.03 / np.hypot(*legs.T))[:, None], np.full(2, 0.1),
                         np.full(2, 12), np.ones(2))


def test_a_walker_is_confirmed_only_once_the_floor_is_seen_where_he_started():
    """The people tracker alone: the same walker is confirmed when the scans see the floor
    where his legs stood when he was first seen, never while they still hit something there
    (the legs of a chair and a table a tracker hops between)."""
    from systems.people_tracker import PeopleTracker, PeopleTrackerConfig

    def run(seen_free):
        tracker = PeopleTracker(PeopleTrackerConfig(front_yaw_rad=0.0))
        confirmed = []
        for k in range(40):
            t = k * PERIOD_S
            out = tracker.update(_walker_candidates(t), np.zeros(2, bool), np.zeros(3), t, seen_free=seen_free)
            confirmed.append(bool((out.people[:, 3] > 0).any()))
        return confirmed

    assert any(run(lambda xy: np.ones(len(xy), bool)))
    assert not any(run(lambda xy: np.zeros(len(xy), bool)))
    assert any(run(None))  # no scenery to ask: the gait alone
