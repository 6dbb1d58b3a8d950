"""The LRF scan model against independent geometry and the datasheet numbers."""


import numpy as np
import pytest

from systems.lrf_scan import (
    CODE_LOW_INTENSITY,
    CODE_NO_RETURN,
    CODE_NON_MEASURABLE,
    N_BEAMS,
    LeaderBody,
    LrfMountConfig,
    ScannerParams,
    cast_scan,
    compose_pose,
    leader_bodies,
    simulate_scans,
    valid_mask,
)

P = ScannerParams()


def test_beam_grid_matches_scip_and_datasheet():
    # SCIP 2.0 PP: ARES 1024, AMIN 44, AMAX 725, AFRT 384.
    assert P.n_beams == N_BEAMS == 725 - 44 + 1 == 682
    a = P.beam_angles()
    assert a.shape == (682,)
    assert np.allclose(np.diff(a), 2 * np.pi / 1024)
    assert np.degrees(P.step_rad) == pytest.approx(0.36, abs=0.01)  # datasheet rounding
    assert np.degrees(a[0]) == pytest.approx(-119.53125)
    assert np.degrees(a[-1]) == pytest.approx(119.8828125)
    assert np.degrees(P.field_of_view_rad) == pytest.approx(240.0, abs=1.0)
    # Datasheet "683 steps": 240 deg over the true step, 682.7 -> 682 intervals + 1;
    # the 0.36 deg of the datasheet is that step rounded (240/0.36 + 1 = 667.7 is not it).
    assert int(240.0 / np.degrees(P.step_rad)) + 1 == 683
    assert int(240.0 / 0.36) + 1 == 667
    assert a[384 - 44] == 0.0  # the front step AFRT points along the scanner's x axis
    assert (P.dmin_m, P.dmax_m, P.scan_period_s) == (0.020, 5.600, 0.028)


def test_accuracy_bound_from_datasheet():
    assert P.accuracy_bound(0.5) == pytest.approx(0.010)
    assert P.accuracy_bound(1.0) == pytest.approx(0.010)
    assert P.accuracy_bound(3.0) == pytest.approx(0.030)


def _front(ranges):
    return ranges[384 - 44]


@pytest.mark.parametrize("D, r", [(1.0, 0.1), (0.3, 0.04), (4.0, 0.5)])
def test_circle_straight_ahead_is_D_minus_r(D, r):
    rg = cast_scan([0.0, 0.0, 0.0], circles=[[D, 0.0, r]])
    assert _front(rg) == pytest.approx(D - r, abs=1e-12)
    # Any rotated / translated scanner pose gives the same.
    th = 0.7
    pose = [1.0, -2.0, th]
    c = [1.0 + D * np.cos(th), -2.0 + D * np.sin(th), r]
    assert _front(cast_scan(pose, circles=[c])) == pytest.approx(D - r, abs=1e-12)


def test_ellipse_axes_straight_ahead():
    # Ellipse with axis ax along x, seen along x and along y.
    rg = cast_scan([0.0, 0.0, 0.0], ellipses=[[1.0, 0.0, 0.0, 0.125, 0.16]])
    assert _front(rg) == pytest.approx(1.0 - 0.125, abs=1e-12)
    rg = cast_scan([1.0, -1.0, np.pi / 2], ellipses=[[1.0, 0.0, 0.0, 0.125, 0.16]])
    assert _front(rg) == pytest.approx(1.0 - 0.16, abs=1e-12)


def _march(origin, u, shapes, t_max=6.0, dt=2e-4):
    """Brute force: first point along the ray inside any ellipse (implicit test), refined
    by bisection. Independent of the closed form."""

    def inside(p):
        res = np.zeros(p.shape[:-1], bool)
        for cx, cy, phi, ax, ay in shapes:
            c, s = np.cos(phi), np.sin(phi)
            dx, dy = p[..., 0] - cx, p[..., 1] - cy
            qx, qy = c * dx + s * dy, -s * dx + c * dy
            res |= (qx / ax) ** 2 + (qy / ay) ** 2 <= 1.0
        return res

    ts = np.arange(0.0, t_max, dt)
    pts = origin[None, :] + ts[:, None] * u[None, :]
    ins = inside(pts)
    if not ins.any():
        return np.inf
    k = int(np.argmax(ins))
    lo, hi = ts[max(k - 1, 0)], ts[k]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if inside((origin + mid * u)[None, :])[0]:
            hi = mid
        else:
            lo = mid
    return hi


def test_random_scenes_against_brute_force_march():
    rng = np.random.default_rng(7)
    for _ in range(6):
        pose = np.r_[rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)]
        ells = np.array([[*(pose[:2] + rng.uniform(-1.5, 1.5, 2)), rng.uniform(-3, 3),
                          rng.uniform(0.08, 0.3), rng.uniform(0.08, 0.3)]])
        circ = np.array([[*(pose[:2] + rng.uniform(-1.5, 1.5, 2)), rng.uniform(0.03, 0.2)]
                         for _ in range(2)])
        shapes = np.vstack([ells, np.column_stack([circ[:, :2], np.zeros(2), circ[:, 2],
                                                   circ[:, 2]])])
        if any(np.hypot(*(pose[:2] - s[:2])) < max(s[3], s[4]) + 0.05 for s in shapes):
            continue  # keep the scanner outside every body here
        rg, hit = cast_scan(pose, ellipses=ells, circles=circ, return_hits=True)
        ang = pose[2] + P.beam_angles()
        beams = rng.choice(P.n_beams, 60, replace=False)
        beams = np.union1d(beams, np.flatnonzero(hit >= 0)[::7])
        for b in beams:
            u = np.array([np.cos(ang[b]), np.sin(ang[b])])
            t = _march(pose[:2], u, shapes)
            if np.isfinite(t):
                assert valid_mask(rg[b : b + 1])[0]
                assert rg[b] == pytest.approx(t, abs=1e-6)
            else:
                assert rg[b] == CODE_NO_RETURN * 1e-3


def test_occlusion_nearest_hit_wins():
    # Two legs on the front axis: the far one is hidden in the middle, seen at its edges.
    near, far = [0.5, 0.0, 0.04], [0.8, 0.0, 0.10]
    rg, hit = cast_scan([0, 0, 0], circles=[near, far], return_hits=True)
    assert _front(rg) == pytest.approx(0.46, abs=1e-12)
    assert hit[384 - 44] == 0
    assert np.any(hit == 1)  # the larger far leg peeks out on both sides
    ang = P.beam_angles()
    # No beam that hits the far leg passes within the near leg's angular shadow.
    half_shadow = np.arcsin(0.04 / 0.5)
    assert np.all(np.abs(ang[hit == 1]) > half_shadow)
    # Remove the near leg: the front beam now reaches the far one.
    assert _front(cast_scan([0, 0, 0], circles=[far])) == pytest.approx(0.70, abs=1e-12)


def test_error_codes():
    rg = cast_scan([0, 0, 0], circles=[[6.0, 0.0, 0.2]])  # beyond DMAX: 5.8 m
    assert _front(rg) == CODE_NO_RETURN * 1e-3
    rg = cast_scan([0, 0, 0])  # nothing at all
    assert np.all(rg == CODE_NO_RETURN * 1e-3) and not valid_mask(rg).any()
    rg = cast_scan([0, 0, 0], circles=[[0.05, 0.0, 0.04]])  # 10 mm away: below DMIN
    assert _front(rg) == CODE_NON_MEASURABLE * 1e-3
    rg = cast_scan([0, 0, 0], circles=[[0.01, 0.0, 0.04]])  # scanner inside a body
    assert np.all(rg == CODE_NON_MEASURABLE * 1e-3)
    rg = cast_scan([0, 0, 0], circles=[[1.0, 0.0, 0.1]],
                   params=ScannerParams(p_dropout=1.0), rng=np.random.default_rng(0))
    assert _front(rg) == CODE_LOW_INTENSITY * 1e-3
    assert not valid_mask(rg).any()


def test_range_noise_follows_datasheet_accuracy():
    rng = np.random.default_rng(1)
    for D, sigma in [(0.5, 0.005), (2.0, 0.010)]:
        samples = np.array([_front(cast_scan([0, 0, 0], circles=[[D + 0.1, 0.0, 0.1]],
                                             rng=rng)) for _ in range(1500)])
        samples = samples[samples >= P.dmin_m]
        assert np.allclose(samples * 1000, np.round(samples * 1000))  # 1 mm quantum
        assert samples.mean() == pytest.approx(D, abs=4 * sigma / np.sqrt(len(samples)) + 1e-4)
        assert samples.std() == pytest.approx(sigma, rel=0.1)
        # Within the datasheet bound in ~95 % of the scans (bound = 2 sigma).
        assert np.mean(np.abs(samples - D) <= P.accuracy_bound(D) + 0.0005) > 0.93


def test_grazing_beams_drop_out():
    # Incidence on a circle (D, r) for a beam at angle a: sin(inc) = D sin(a) / r.
    D, r = 1.0, 0.3
    params = ScannerParams(p_dropout=0.0)
    rng = np.random.default_rng(2)
    ideal, hit = cast_scan([0, 0, 0], circles=[[D, 0.0, r]], return_hits=True)
    noisy = cast_scan([0, 0, 0], circles=[[D, 0.0, r]], params=params, rng=rng)
    inc = np.degrees(np.arcsin(np.clip(D * np.abs(np.sin(P.beam_angles())) / r, 0, 1)))
    on = hit == 0
    assert np.all(valid_mask(noisy[on & (inc < params.grazing_start_deg)]))
    assert not np.any(valid_mask(noisy[on & (inc > params.grazing_full_deg)]))
    assert np.all(valid_mask(ideal[on]))


def test_default_mounts_see_leader_at_tracking_distances():
    body = LeaderBody()
    for d in (0.3, 0.45):
        th = 0.4
        waist = np.array([1.0, 2.0, th])
        robot = np.array([1.0 + d * np.cos(th), 2.0 + d * np.sin(th), th])
        c, s = np.cos(th), np.sin(th)
        lf = waist[:2] + np.array([[c, -s], [s, c]]) @ [0.15, 0.09]
        rf = waist[:2] + np.array([[c, -s], [s, c]]) @ [-0.1, -0.09]
        scans = simulate_scans(robot, waist, lf, rf, rng=None, body=body)
        assert set(scans) == {"waist_0", "waist_1", "legs_0", "legs_1"}
        for name, rg in scans.items():
            assert rg.shape == (N_BEAMS,)
            n = valid_mask(rg).sum()
            assert n >= (60 if name.startswith("waist") else 15), (d, name, n)
        # Every waist return lies on the waist ellipse, every leg return on a leg.
        ell, circ = leader_bodies(waist, lf, rf, body)
        for name, (kind, m) in LrfMountConfig().named_mounts().items():
            pose = compose_pose(robot, m)
            rg = scans[name]
            ok = valid_mask(rg)
            a = pose[2] + P.beam_angles()[ok]
            pts = pose[:2] + rg[ok][:, None] * np.column_stack([np.cos(a), np.sin(a)])
            if kind == "waist":
                q = pts - waist[:2]
                qx, qy = c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1]
                ax, ay = body.waist_semi_axes
                assert np.allclose((qx / ax) ** 2 + (qy / ay) ** 2, 1.0, atol=1e-9)
            else:
                dl = np.abs(np.hypot(*(pts - lf).T) - body.leg_radius_m)
                dr = np.abs(np.hypot(*(pts - rf).T) - body.leg_radius_m)
                assert np.all(np.minimum(dl, dr) < 1e-9)
