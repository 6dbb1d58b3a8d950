"""From raw LRF scans to the mocap-like measurement of the leader (paper, Sect. VI).

Pure numpy; no Drake. Input: the scans of `systems/lrf_scan.py` (two waist scanners, two
leg scanners) and the robot's own pose. Output, as the mocap sensor gives it (all W):
waist pose (x, y, theta; theta continuous), feet (lx, ly, rx, ry), a valid flag.

Geometry (how the robot faces the leader). The controller tracks p_h = waist +
d (cos th, sin th) with the leader's heading th (paper Sect. IV, d = 0.3 m in simulation,
0.45 m in the experiments). The robot frame is that controlled frame, so when tracking is
good the leader's waist is at about (-d, 0) in the robot frame and the leader faces +x_r,
towards the robot: the robot's physical front, and all four scanners, look along -x_r and
see the leader's *front*: the front arc of the waist and the front of the shins. (Waltz in
closed hold: the partners face each other; the follower walks backwards as the leader walks
forwards.) This fixes the 180 deg ambiguity of the first fit: the leader's heading points
from the waist towards the scanners. Afterwards the heading is kept continuous with the
previous estimate. The leader's left is +y_r.

Waist: the visible part is the near arc only, on which a free five-parameter conic fit
is ill-posed. The fit here is Levenberg-Marquardt on the pose (cx, cy, phi) and the two
semi-axes, with a Gaussian prior on the semi-axes (nominal anthropometry, `LeaderBody`),
robust (Huber) weights, and Sampson distances as residuals. The ellipse's first axis is
along the heading (depth), the second across it (breadth); the symmetry phi ~ phi + pi is
resolved as above. A weak heading prior (12 deg: the robot's heading at the first fit, the
previous estimate after) decides only when the section is nearly round, where the arc
says nothing about the heading.

Feet: leg-scanner returns from both leg scanners are moved to W and explained by two
fixed-radius circles, one per leg, initialised from the constant-velocity prediction of
each leg track; points go to the nearer circle surface (a k-circles / EM step, three
passes), each circle is refitted by Gauss-Newton on its own points. Identity therefore
follows the prediction, also while the legs pass each other; a leg hidden behind the other
(too few points) coasts on its prediction for up to `leg_max_coast_s`, and is
re-acquired from the returns no track explains. Fits respect visibility (the centre lies
beyond the returns, away from the scanners). Each leg's radius starts at the nominal
anthropometry and is learnt slowly from free-radius fits of well-seen scans. The first
detection (and a re-detection after a loss) clusters the points (single linkage), fits a
circle per cluster (splitting a cluster too wide for one leg), and names left/right by the
side of the leader's heading each lies on.

Keeping him in a room (walls, furniture, other people). A lost waist is looked for over his
tracked feet, or within his top speed of where he was, never near the robot; a fit is not
taken when it jumps faster than he walks, sits off his feet, or turns away from the scanners
(partners in hold face each other); legs farther from the waist are someone else's. A waist
scanner whose view someone blocks (returns just in front of his outline) is left out of the
fit while the others still see him, and with every view blocked he coasts (`occluder_*`).

Leg-only mode (no waist mounts: recorded bags of leg-height scanners, `pbdr perceive`): leg
candidates by shape along each scan (`systems/leg_detection.py`), the scenery of the recent
scans (`systems/scan_background.py`), people and the partner (`systems/people_tracker.py`);
the partner's pose is his legs' midpoint and walking direction. Every scan may carry its own
beam geometry (`geometry`, `systems/scan_geometry.py`: REP 117 returns).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Dict, Optional, Tuple

import numpy as np

from systems.leg_detection import LegDetectionConfig
from systems.leg_fit import detect_legs, fit_circle_radius_prior, fit_leg
from systems.leg_only_perception import LegOnlyPerception
from systems.lipm import wrap_angle_float
from systems.lrf_scan import LeaderBody, LrfMountConfig
from systems.people_tracker import PeopleTrackerConfig
from systems.pose_smoother import PoseSmoother, PoseSmootherSettings
from systems.scan_background import BackgroundConfig
from systems.scan_geometry import ScanGeometry
from systems.scan_matching import ScanMatchingConfig
from systems.scan_points import drop_isolated_returns, scans_to_world
from systems.waist_fit import fit_ellipse_prior, initial_waist_guess, resolve_heading, sampson_distances

LEFT, RIGHT = 0, 1


@dataclasses.dataclass
class PerceptionConfig:
    """Tuning of the LRF perception.

    Attributes:
        body: nominal leader anthropometry (prior of the waist fit; leg radius).
        mounts: scanner mounting, the same as the simulated (or real) one.
        range_sigma_m: range noise used to weight the fits.
        axis_prior_sigma_m: standard deviation of the waist semi-axes prior.
        huber_k: Huber threshold in units of range_sigma_m.
        heading_prior_sigma_deg: weak prior on the waist heading (0 = none): at the first
            fit the robot's heading (the leader faces the robot), then the previous
            estimate. It decides only for a nearly round waist section.
        waist_gate_m: waist points farther than this from the predicted waist outline are
            ignored (after the first fit).
        waist_min_points: fewer waist points make the waist measurement invalid.
        waist_max_rms_m: a larger fit residual RMS makes it invalid.
        init_search_m: at the first fit, points within this distance of the robot are used.
        waist_reacquire_m, partner_max_speed_mps: a lost waist is fitted again only to points
            within waist_reacquire_m + partner_max_speed_mps * (time lost) of where it was last
            (he cannot be elsewhere: never the nearest body to the robot, a passer-by).
        waist_jump_m, waist_max_speed_mps: a fit whose centre is farther than waist_jump_m
            plus waist_max_speed_mps times the time since the last fit taken from the last
            one is not him (a passer-by's body mixed in): the scan's waist is invalid. The
            waltz leader's waist moves at up to ~0.85 m/s (README, "The leader").
        waist_over_feet_m: so is a fit farther than this from the midpoint of his two feet,
            both seen on the last scan (half a long step, with margin).
        max_heading_from_facing_deg: and a fit whose heading is farther than this from the
            direction from the waist to the scanners (partners in hold face each other; the
            robot's heading lags the leader's by at most ~15 deg in the experiments); 0 = off.
        occluder_zone_m, occluder_min_points: as many waist returns between the scanners and
            him, beyond the gate but within occluder_zone_m of his outline, mean someone in
            between (a passer-by): the scan gives no waist fit (he coasts) for up to
            occluder_max_s, then he is looked for afresh (over his tracked feet, else where he
            can be); 0 = off. An occlusion starts within occluder_start_s of a fit (after a gap
            in the scans his own returns lie off the stale outline).
        leg_gate_m: leg points farther than this from both predicted leg surfaces are
            ignored by the trackers.
        leg_min_points: fewer points and a leg coasts.
        leg_max_coast_s: a leg not seen for longer is lost (invalid, re-detected): 0.7 s
            (25 scans at 28 ms; 0.714 s keeps the 26th hidden scan the first lost one),
            longer than a waltz step, for a stance leg hidden all along.
        leg_velocity_min_points: a leg seen by fewer points (partly hidden) is updated in
            position but not in velocity.
        cluster_link_m: single-linkage distance of the leg clustering.
        leg_velocity_gain: gain of the alpha-beta velocity update of a leg track.
        leg_max_speed_mps: clip of the predicted leg speed.
        swing_speed_mps: a leg faster than this (and the faster of the two) is the swing leg.
        max_leg_distance_m: legs farther from the waist are rejected (at detection and while
            tracked).
        leg_merge_factor: two leg fits closer than this many radii are one leg.
        leg_trim_m: after the first assignment pass, points farther than this from a leg
            circle do not count for it (trimmed fit).
        leg_radius_gain: gain of the running estimate of each leg's radius (0 = keep the
            nominal); updated from free-radius fits (prior leg_radius_prior_sigma_m) of
            scans with at least leg_radius_min_points returns on a leg clear of the other.
        leg_radius_min_points, leg_radius_prior_sigma_m: see leg_radius_gain.
        leg_reacquire_m: a hidden leg is re-acquired from unexplained points within this
            distance of its prediction, plus leg_max_speed_mps times the time it has been
            hidden.
        leg_coast_velocity_decay: factor on a hidden leg's velocity per scan.
        waist_filter_accel_std: (x m/s^2, y m/s^2, theta rad/s^2) white-acceleration std of
            an optional constant-velocity Kalman filter of the reported waist pose, one per
            axis in W (all zero = off: the raw per-scan fit is reported). The fit itself
            (gating, priors) always uses the raw fit.
        waist_filter_meas_std: (m, m, rad) per-scan fit noise the filter assumes (the fit's
            RMS error on the default scanners at d = 0.45 m: ~4 mm, ~1.7 deg).
        waist_filter_reset_s: the filter restarts from the fit after a longer gap.
        waist_filter_still_speed_std: (m/s, m/s, rad/s) sway speed of a second model, the
            partner standing (`systems.pose_smoother`, an IMM with the constant-velocity
            model above); zeros: the constant-velocity model alone.
    """

    body: LeaderBody = dataclasses.field(default_factory=LeaderBody)
    mounts: LrfMountConfig = dataclasses.field(default_factory=LrfMountConfig)
    range_sigma_m: float = 0.005
    axis_prior_sigma_m: float = 0.015
    huber_k: float = 2.5
    heading_prior_sigma_deg: float = 12.0
    waist_gate_m: float = 0.08
    waist_min_points: int = 12
    waist_max_rms_m: float = 0.02
    init_search_m: float = 1.2
    waist_reacquire_m: float = 0.4
    waist_jump_m: float = 0.02
    waist_max_speed_mps: float = 1.0
    waist_over_feet_m: float = 0.3
    max_heading_from_facing_deg: float = 60.0
    occluder_zone_m: float = 0.12
    occluder_min_points: int = 8
    occluder_max_s: float = 1.0
    occluder_start_s: float = 0.1
    partner_max_speed_mps: float = 1.5
    leg_gate_m: float = 0.07
    leg_min_points: int = 4
    leg_max_coast_s: float = 0.714
    leg_velocity_min_points: int = 8
    cluster_link_m: float = 0.03
    leg_velocity_gain: float = 0.5
    leg_max_speed_mps: float = 3.0
    swing_speed_mps: float = 0.25
    max_leg_distance_m: float = 0.8
    leg_merge_factor: float = 1.5
    leg_trim_m: float = 0.025
    leg_radius_gain: float = 0.05
    leg_radius_min_points: int = 15
    leg_radius_prior_sigma_m: float = 0.01
    leg_reacquire_m: float = 0.15
    leg_coast_velocity_decay: float = 0.8
    waist_filter_accel_std: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    waist_filter_meas_std: Tuple[float, float, float] = (0.004, 0.004, np.radians(1.7))
    waist_filter_reset_s: float = 0.3
    waist_filter_still_speed_std: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    # A return whose range differs by more than this from both neighbouring returns (an
    # isolated beam: a spurious return) is dropped before the fits; 0 = keep all.
    isolated_return_m: float = 0.05
    # Leg-only mode (no waist scanner: the recorded bags, a robot with leg scanners alone):
    # leg candidates by shape, the scenery grid and the people tracker find and keep the
    # partner (systems/leg_detection.py, scan_background.py, people_tracker.py); his pose is
    # his legs' midpoint and his walking direction.
    legs: LegDetectionConfig = dataclasses.field(default_factory=LegDetectionConfig)
    background: BackgroundConfig = dataclasses.field(default_factory=BackgroundConfig)
    people: Optional[PeopleTrackerConfig] = None  # None: front_yaw_rad from the leg mounts
    # returns within this distance of a confirmed person's leg stay out of the scenery grid
    person_clearance_m: float = 0.2
    # Leg-only mode without odometry (a bag of a moving robot): the first leg scanner's scans
    # registered to each other (systems/scan_matching.py) give the robot's pose, composed
    # onto the robot_pose given (zeros: the frame of the first scan).
    scan_odometry: bool = False
    scan_matching: ScanMatchingConfig = dataclasses.field(default_factory=ScanMatchingConfig)


# ----------------------------------------------------------------------------------------
# The tracker


@dataclasses.dataclass
class PerceptionOutput:
    """One measurement, mocap-like (W), plus diagnostics.

    `valid` = the waist was fitted from this scan (enough points, small residual) and both
    leg tracks are alive (seen now, or coasting behind the other leg for at most
    `leg_max_coast_s`). Without a fit this scan the last waist pose is held; before the
    first fit, and for a lost leg, the values are NaN.
    """

    waist_pose: np.ndarray  # (3,) x, y, theta (continuous)
    feet: np.ndarray  # (4,) lx, ly, rx, ry
    valid: bool
    waist_valid: bool
    feet_valid: np.ndarray  # (2,) bool, left, right
    feet_seen: np.ndarray  # (2,) bool: updated from this scan's points (not coasting)
    waist_rms_m: float
    waist_points: int
    leg_points: np.ndarray  # (2,) int
    leg_speed_mps: np.ndarray  # (2,)
    swing: int  # -1 none, 0 left, 1 right (the faster leg above swing_speed_mps)
    axes: np.ndarray  # (2,) fitted waist semi-axes
    leg_radius_m: np.ndarray  # (2,) running estimate of each leg's radius
    # what measured the partner: "waist" (the waist fit), "legs" (leg-only mode: his legs'
    # midpoint and walking direction) or "none"
    mode: str = "none"
    # (P, 3) rows [id, x, y] in W: every confirmed person the people tracker holds (leg-only mode)
    people: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    # (K, 2) W: the centroids of the returns of the partner's legs seen on this scan (leg-only
    # mode; what labelled scans mark)
    leg_centroids: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    # (M, 2) W: the centroids of the returns of every tracked person's legs seen on this scan
    # (leg-only mode; the partner's among them)
    people_leg_centroids: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    # (C, 2) W and (C,) bool: this scan's leg candidates and whether each lay on the scenery
    candidates: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    candidates_scenery: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, bool))
    # (3,) W: the robot pose the scans were placed at (the one given, composed with the scan
    # odometry where that is on)
    robot_pose: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, np.nan))

    def measurement(self) -> Tuple[np.ndarray, np.ndarray, float]:
        """(measured_waist_pose (3,), measured_feet (4,), valid 0/1) as on the sensor blocks' ports."""
        return self.waist_pose.copy(), self.feet.copy(), float(self.valid)


class LrfPerception:
    """Stateful waist fit + two leg tracks. Call `update` once a scan."""

    def __init__(self, config: Optional[PerceptionConfig] = None):
        self.config = config or PerceptionConfig()
        self.reset()

    def __deepcopy__(self, memo):
        """A copy that continues exactly as this tracker (what Drake makes of an abstract
        state); the config, never mutated, is shared."""
        new = LrfPerception.__new__(LrfPerception)
        memo[id(self)] = new
        for key, value in self.__dict__.items():
            new.__dict__[key] = value if key == "config" else copy.deepcopy(value, memo)
        return new

    def reset(self) -> None:
        self._waist: Optional[np.ndarray] = None  # (3,) continuous heading
        self._last_heading: Optional[float] = None
        self._wf_x: Optional[np.ndarray] = None  # (3, 2) waist filter: [pose, rate] per axis
        self._wf_P: Optional[np.ndarray] = None  # (3, 2, 2)
        self._wf_t: Optional[float] = None
        cfg = self.config
        self._smoother = None  # the two-model waist smoother, when configured
        if any(v > 0 for v in cfg.waist_filter_still_speed_std):
            self._smoother = PoseSmoother(PoseSmootherSettings(
                moving_accel_std=tuple(cfg.waist_filter_accel_std),
                still_speed_std=tuple(cfg.waist_filter_still_speed_std),
                meas_std=tuple(cfg.waist_filter_meas_std)))
        self._axes = np.array(self.config.body.waist_semi_axes, dtype=float)
        self._legs = np.zeros((2, 2))
        self._vel = np.zeros((2, 2))
        self._leg_ok = np.zeros(2, bool)
        self._missed = np.zeros(2, int)
        self._hidden_s = np.zeros(2)  # how long each leg has been hidden [s]
        self._waist_lost = None  # (last waist xy, time) once the waist was lost
        self._waist_t: Optional[float] = None  # time of the last waist fit taken
        self._occluded_since: Optional[float] = None  # someone in between since then
        self._radius = np.full(2, self.config.body.leg_radius_m)  # learned per leg
        self._t: Optional[float] = None
        cfg = self.config
        # leg-only mode's tracker and scenery grid (not made otherwise: the grid is ~1.4 MB,
        # and the simulated follower's block copies its perception every scan)
        self._leg_only = LegOnlyPerception(cfg) if self.leg_only else None

    # -- waist ---------------------------------------------------------------------------
    def _update_waist(self, pts: np.ndarray, org: np.ndarray, robot_pose: np.ndarray):
        cfg = self.config
        prior = np.array(cfg.body.waist_semi_axes)
        if self._waist is not None and pts.shape[0]:
            # Gate: keep points near the previous outline.
            x0 = np.concatenate([self._waist, self._axes])
            d = np.abs(sampson_distances(x0[None, :], pts)[0])
            sel = d < cfg.waist_gate_m
            if cfg.occluder_zone_m > 0:
                # someone between the scanners and him (a passer-by): his outline's points may
                # be another body's; no fit until the view is clear
                o = org.mean(0)
                nearer = np.hypot(*(pts - o).T) < np.hypot(*(self._waist[:2] - o))
                between = (d >= cfg.waist_gate_m) & (d < cfg.occluder_zone_m) & nearer
                now = self._t
                # an occlusion starts right after a fit (not after a gap in the scans, when
                # his own returns lie off the stale outline) and lasts at most occluder_max_s
                fresh = self._waist_t is None or now is None or now - self._waist_t <= cfg.occluder_start_s
                if between.sum() >= cfg.occluder_min_points and (fresh or self._occluded_since is not None):
                    if self._occluded_since is None:
                        self._occluded_since = now
                    if now is None or now - self._occluded_since <= cfg.occluder_max_s:
                        # a scanner whose view is clear still measures him: only its points
                        _, scanner = np.unique(org, axis=0, return_inverse=True)
                        scanner = scanner.reshape(-1)
                        blocked = np.zeros(pts.shape[0], bool)
                        for k in range(scanner.max() + 1):
                            mine = scanner == k
                            if (between & mine).sum() >= max(2, cfg.occluder_min_points // 2):
                                blocked |= mine
                        clear = sel & ~blocked
                        if blocked.all() or clear.sum() < cfg.waist_min_points:
                            return None
                        sel = clear
                    else:
                        sel[:] = False  # hidden too long: looked for afresh below
                else:
                    self._occluded_since = None
            if sel.sum() >= cfg.waist_min_points:
                pts, org = pts[sel], org[sel]
            else:
                # lost: looked for again only where he can be since
                self._waist_lost = (self._waist[:2].copy(), self._t)
                self._waist = None
        if self._waist is None and pts.shape[0]:
            if self._waist_lost is None:
                # the first fit: the leader stands in front of the robot
                near = np.hypot(*(pts - robot_pose[:2]).T) < cfg.init_search_m
            elif self._leg_ok.all():
                # his waist is over his tracked feet
                near = np.hypot(*(pts - self._legs.mean(0)).T) < cfg.waist_over_feet_m + cfg.body.waist_semi_axes[1]
            else:
                last, t_lost = self._waist_lost
                since = 0.0 if (self._t is None or t_lost is None) else max(self._t - t_lost, 0.0)
                reach = cfg.waist_reacquire_m + cfg.partner_max_speed_mps * since
                near = np.hypot(*(pts - last).T) < reach
            pts, org = pts[near], org[near]
        if pts.shape[0] < cfg.waist_min_points:
            return None
        sig_phi = np.radians(cfg.heading_prior_sigma_deg)
        if self._waist is None:
            g = initial_waist_guess(pts, org, prior)
            # Heading prior: the leader faces the robot, whose heading tracks the leader's.
            phi_prior = (robot_pose[2], sig_phi) if sig_phi > 0 else None
            fits = [
                fit_ellipse_prior(pts, np.array([g[0], g[1], g[2] + dphi]), tuple(prior),
                                  cfg.range_sigma_m, cfg.axis_prior_sigma_m, cfg.huber_k,
                                  phi_prior=phi_prior)
                for dphi in (0.0, np.pi / 4, -np.pi / 4, np.pi / 2)
            ]
            fit = min(fits, key=lambda f: f.cost)
            # The leader faces the scanners: heading points from the waist to them.
            o = org.mean(0)
            ref = np.arctan2(o[1] - fit.center[1], o[0] - fit.center[0])
        else:
            fit = fit_ellipse_prior(pts, np.concatenate([self._waist, self._axes]),
                                    tuple(prior), cfg.range_sigma_m,
                                    cfg.axis_prior_sigma_m, cfg.huber_k,
                                    phi_prior=(self._waist[2], sig_phi) if sig_phi > 0
                                    else None)
            ref = self._waist[2]
        th = resolve_heading(fit.phi, ref)
        return fit, th

    # -- legs ----------------------------------------------------------------------------
    def _detect_all(self, pts, org, heading_hint, waist_xy):
        cfg = self.config
        r = cfg.body.leg_radius_m
        cands = detect_legs(pts, org, r, cfg.cluster_link_m, cfg.leg_min_points,
                            cfg.range_sigma_m)
        if waist_xy is not None:
            cands = [c for c in cands if np.linalg.norm(c[0] - waist_xy) < cfg.max_leg_distance_m]
        return cands

    def _lateral(self, c, heading, origin_xy):
        return -np.sin(heading) * (c[0] - origin_xy[0]) + np.cos(heading) * (c[1] - origin_xy[1])

    def _update_legs(self, pts, org, dt, heading_hint, waist_xy, robot_xy):
        cfg = self.config
        r = cfg.body.leg_radius_m
        seen = np.zeros(2, bool)
        npts = np.zeros(2, int)
        ref_xy = waist_xy if waist_xy is not None else robot_xy
        if not self._leg_ok.any():
            cands = self._detect_all(pts, org, heading_hint, waist_xy)
            if len(cands) >= 2:
                cands = sorted(cands, key=lambda c: -c[1])[:2]
                lat = [self._lateral(c[0], heading_hint, ref_xy) for c in cands]
                il = int(np.argmax(lat))
                self._legs[LEFT], self._legs[RIGHT] = cands[il][0], cands[1 - il][0]
                self._vel[:] = 0.0
                self._leg_ok[:] = True
                self._missed[:] = 0
                self._hidden_s[:] = 0.0
                seen[:] = True
                npts[:] = [cands[il][1], cands[1 - il][1]]
            return seen, npts
        pred = self._legs + self._vel * dt
        rad = self._radius
        centers = pred.copy()
        active = self._leg_ok.copy()
        a = np.full(pts.shape[0], -1)
        for it in range(3):
            if pts.shape[0] == 0:
                break
            d = np.stack([np.abs(np.hypot(*(pts - centers[k]).T) - rad[k]) if active[k]
                          else np.full(pts.shape[0], np.inf) for k in range(2)], axis=1)
            a_new = np.argmin(d, axis=1)
            gate = cfg.leg_gate_m if it == 0 else cfg.leg_trim_m
            a_new = np.where(d[np.arange(len(a_new)), a_new] < gate, a_new, -1)
            if it > 0 and np.array_equal(a_new, a):
                break  # assignment settled: the fits would not change
            a = a_new
            for k in range(2):
                if not active[k]:
                    continue
                sel = a == k
                seen[k] = False
                centers[k] = pred[k]
                if sel.sum() >= cfg.leg_min_points:
                    c, n_in = fit_leg(pts[sel], org[sel], rad[k], pred[k], cfg.leg_trim_m)
                    npts[k] = n_in
                    if n_in >= cfg.leg_min_points:
                        centers[k], seen[k] = c, True
                else:
                    npts[k] = int(sel.sum())
        if waist_xy is not None:
            # his legs are under his waist: a fit farther is someone else's leg
            for k in range(2):
                if seen[k] and np.linalg.norm(centers[k] - waist_xy) > cfg.max_leg_distance_m:
                    seen[k], npts[k], centers[k] = False, 0, pred[k]
        if seen.all() and np.linalg.norm(centers[0] - centers[1]) < cfg.leg_merge_factor * r:
            # Both tracks on one visible leg (the other is hidden behind it): the track
            # that predicted it better keeps it, the other coasts.
            k_keep = int(np.argmin([np.linalg.norm(pred[k] - centers[k]) for k in range(2)]))
            seen[1 - k_keep], npts[1 - k_keep] = False, 0
            centers[1 - k_keep] = pred[1 - k_keep]
        # Points no track explains may be a hidden (coasting) or lost leg coming back.
        if pts.shape[0] and not (seen.all()):
            d = np.stack([np.abs(np.hypot(*(pts - centers[k]).T) - rad[k]) if self._leg_ok[k]
                          else np.full(pts.shape[0], np.inf) for k in range(2)], axis=1)
            rest = d.min(axis=1) > cfg.leg_trim_m
            cands = self._detect_all(pts[rest], org[rest], heading_hint, waist_xy)
            for k in range(2):
                if seen[k] or not cands:
                    continue
                other = 1 - k
                ok = [c for c in cands
                      if (not self._leg_ok[other])
                      or np.linalg.norm(c[0] - centers[other]) > 2.0 * r * 0.9]
                if self._leg_ok[k]:
                    # The longer a leg has been hidden, the farther it may have swung.
                    gate = cfg.leg_reacquire_m + cfg.leg_max_speed_mps * (self._hidden_s[k] + max(dt, 0.0))
                    ok = [c for c in ok if np.linalg.norm(c[0] - pred[k]) < gate]
                if not ok:
                    continue
                c, n = max(ok, key=lambda c: c[1])
                centers[k], seen[k], npts[k] = c, True, n
                if self._leg_ok[k]:
                    self._vel[k] = 0.0  # unknown motion while hidden
                self._leg_ok[k], self._missed[k], self._hidden_s[k] = True, 0, 0.0
                cands = [cc for cc in cands if cc is not c]
                pred[k] = c  # no velocity innovation from a re-acquisition
        for k in range(2):
            if not self._leg_ok[k]:
                continue
            if seen[k]:
                if dt > 0 and npts[k] >= cfg.leg_velocity_min_points:
                    innov = (centers[k] - pred[k]) / dt
                    self._vel[k] = self._vel[k] + cfg.leg_velocity_gain * innov
                    sp = np.linalg.norm(self._vel[k])
                    if sp > cfg.leg_max_speed_mps:
                        self._vel[k] *= cfg.leg_max_speed_mps / sp
                self._legs[k] = centers[k]
                self._missed[k] = 0
                self._hidden_s[k] = 0.0
                self._learn_radius(k, pts, centers[k])
            else:
                self._legs[k] = pred[k]
                self._vel[k] *= cfg.leg_coast_velocity_decay
                self._missed[k] += 1
                self._hidden_s[k] += max(dt, 0.0)
                if self._hidden_s[k] > cfg.leg_max_coast_s:
                    self._leg_ok[k] = False
        return seen, npts

    def _learn_radius(self, k: int, pts: np.ndarray, c: np.ndarray) -> None:
        """Running estimate of leg k's radius from free-radius fits of well-seen scans."""
        cfg = self.config
        if cfg.leg_radius_gain <= 0 or pts.shape[0] == 0:
            return
        d = np.hypot(*(pts - c).T)
        inl = np.abs(d - self._radius[k]) < cfg.leg_trim_m
        if inl.sum() < cfg.leg_radius_min_points:
            return
        other = self._legs[1 - k]
        if self._leg_ok[1 - k] and np.linalg.norm(other - c) < 2.0 * self._radius.max() + 0.03:
            return  # legs too close: the points may mix
        _, r_hat = fit_circle_radius_prior(pts[inl], c, cfg.body.leg_radius_m,
                                           cfg.leg_radius_prior_sigma_m, cfg.range_sigma_m)
        r_new = self._radius[k] + cfg.leg_radius_gain * (r_hat - self._radius[k])
        self._radius[k] = float(np.clip(r_new, 0.5 * cfg.body.leg_radius_m,
                                        2.0 * cfg.body.leg_radius_m))

    # -- waist filter --------------------------------------------------------------------
    def _filter_waist(self, z: np.ndarray, t: Optional[float], dt: float) -> np.ndarray:
        """Constant-velocity Kalman filter per axis of the fitted waist pose z (3,), or the
        two-model smoother (standing / moving) when a still model is configured."""
        cfg = self.config
        h = dt if (t is None or self._wf_t is None) else t - self._wf_t
        if self._smoother is not None:
            self._wf_t = t
            if h > cfg.waist_filter_reset_s:
                return self._smoother.start(z)
            return self._smoother.update(z, h)  # (it starts itself at the first fit)
        r = np.asarray(cfg.waist_filter_meas_std, dtype=float) ** 2
        if self._wf_x is None or h <= 0 or h > cfg.waist_filter_reset_s:
            self._wf_x = np.column_stack([z, np.zeros(3)])
            self._wf_P = np.zeros((3, 2, 2))
            self._wf_P[:, 0, 0] = r
            self._wf_P[:, 1, 1] = (np.array([1.0, 1.0, 1.5]) ** 2)  # unknown rate at start
            self._wf_t = t
            return z.copy()
        self._wf_t = t
        F = np.array([[1.0, h], [0.0, 1.0]])
        G = np.array([0.5 * h * h, h])
        q = np.asarray(cfg.waist_filter_accel_std, dtype=float) ** 2
        out = z.copy()
        for k in range(3):
            x = F @ self._wf_x[k]
            P = F @ self._wf_P[k] @ F.T + q[k] * np.outer(G, G)
            if q[k] <= 0:  # this axis unfiltered
                x = np.array([z[k], (z[k] - self._wf_x[k, 0]) / h])
                self._wf_x[k], self._wf_P[k] = x, P
                continue
            S = P[0, 0] + r[k]
            K = P[:, 0] / S
            x = x + K * (z[k] - x[0])
            P = P - np.outer(K, P[0, :])
            self._wf_x[k], self._wf_P[k] = x, P
            out[k] = x[0]
        return out

    # -- one scan ------------------------------------------------------------------------
    @property
    def leg_only(self) -> bool:
        """No waist scanner: the partner is measured by his legs alone."""
        return len(self.config.mounts.waist_mounts) == 0

    def update(self, scans: Dict[str, np.ndarray], robot_pose, t: Optional[float] = None,
               geometry: Optional[Dict[str, ScanGeometry]] = None) -> PerceptionOutput:
        """Process one set of scans taken at robot pose `robot_pose` (x, y, th in W).

        Args:
            scans: {scanner name (`LrfMountConfig.named_mounts`): ranges [m]}; a scanner
                missing from the dict has no scan this time.
            t: the scans' time stamp [s] (None: one scan period after the last).
            geometry: {scanner name: its beams} for scans that are not the mounts' scanner
                model (recorded scans carry their own); a scan of another beam count raises
                `systems.scan_geometry.ScanShapeError`.
        """
        cfg = self.config
        rp = np.asarray(robot_pose, dtype=float)
        dt = cfg.mounts.scanner.scan_period_s if (t is None or self._t is None) else t - self._t
        if t is not None:
            self._t = t
        geometry = geometry or {}
        if self.leg_only:
            # the shape detector needs 3 returns a candidate: an isolated return starts none
            return self._update_leg_only(scans, rp, geometry, dt)
        if cfg.isolated_return_m > 0:
            scans = {k: drop_isolated_returns(v, geometry.get(k, cfg.mounts.scanner), cfg.isolated_return_m)
                     for k, v in scans.items()}
        world = scans_to_world(scans, rp, cfg.mounts, geometry)

        res = self._update_waist(*world["waist"], rp)
        waist_valid = False
        rms, nw = float("inf"), 0
        if res is not None:
            fit, th = res
            rms, nw = fit.rms, fit.n
            jumped = False
            if self._waist is not None and self._waist_t is not None and self._t is not None:
                # he cannot have moved farther than his top speed allows since the last fit
                reach = cfg.waist_jump_m + cfg.waist_max_speed_mps * max(self._t - self._waist_t, 0.0)
                jumped = bool(np.hypot(*(fit.center - self._waist[:2])) > reach)
            if self._leg_ok.all() and not self._hidden_s.any() and self._waist is not None:
                # his waist is over his feet: a fit pulled away from them is someone else's body
                jumped |= bool(np.hypot(*(fit.center - self._legs.mean(0))) > cfg.waist_over_feet_m)
            if cfg.max_heading_from_facing_deg > 0 and self._waist is not None:
                # the leader faces his follower: a heading far from the direction from his
                # waist to the scanners is a mixed or flipped fit (a 90 deg axis swap)
                o = world["waist"][1].mean(0) if world["waist"][1].shape[0] else rp[:2]
                facing = np.arctan2(o[1] - fit.center[1], o[0] - fit.center[0])
                off = wrap_angle_float(th - facing)
                jumped |= bool(abs(off) > np.radians(cfg.max_heading_from_facing_deg))
            if fit.rms <= cfg.waist_max_rms_m and not jumped:
                self._waist_t = self._t
                if self._last_heading is not None:
                    # Keep the heading continuous also across a re-initialisation.
                    th += 2.0 * np.pi * np.round((self._last_heading - th) / (2.0 * np.pi))
                self._last_heading = th
                self._waist = np.array([fit.center[0], fit.center[1], th])
                self._axes = fit.axes
                waist_valid = True
        if self._waist is not None:
            heading_hint, waist_xy = self._waist[2], self._waist[:2]
        else:
            heading_hint, waist_xy = rp[2], None

        seen, npts = self._update_legs(*world["legs"], dt, heading_hint, waist_xy, rp[:2])
        speed = np.linalg.norm(self._vel, axis=1)
        swing = -1
        if self._leg_ok.all():
            k = int(np.argmax(speed))
            if speed[k] > cfg.swing_speed_mps:
                swing = k
        waist = self._waist.copy() if self._waist is not None else np.full(3, np.nan)
        if waist_valid and any(a > 0 for a in cfg.waist_filter_accel_std):
            waist = self._filter_waist(waist, self._t if t is not None else None, dt)
        feet = np.where(self._leg_ok[:, None], self._legs, np.nan).reshape(4)
        feet_valid = self._leg_ok.copy()
        return PerceptionOutput(
            waist_pose=waist,
            feet=feet,
            valid=bool(waist_valid and feet_valid.all()),
            waist_valid=waist_valid,
            feet_valid=feet_valid,
            feet_seen=seen,
            waist_rms_m=rms,
            waist_points=nw,
            leg_points=npts,
            leg_speed_mps=speed,
            swing=swing,
            axes=self._axes.copy(),
            leg_radius_m=self._radius.copy(),
            mode="waist" if waist_valid else "none",
        )

    # -- leg-only mode -------------------------------------------------------------------
    def _update_leg_only(self, scans, rp: np.ndarray, geometry, dt: float) -> PerceptionOutput:
        """The partner from the leg scanners alone (`systems.leg_only_perception`)."""
        step = self._leg_only.update(scans, rp, geometry, self._t if self._t is not None else 0.0)
        out, cands, scenery, rp, pose = step.people, step.candidates, step.scenery, step.robot_pose, step.partner_pose
        partner = out.partner_id >= 0
        feet_valid = np.isfinite(out.partner_legs).all(axis=1)
        return PerceptionOutput(
            waist_pose=pose,
            feet=out.partner_legs.reshape(4).copy(),
            valid=bool(partner and feet_valid.all()),
            waist_valid=bool(partner),
            feet_valid=feet_valid,
            feet_seen=out.partner_legs_seen.copy(),
            waist_rms_m=float("nan"),
            waist_points=0,
            leg_points=np.zeros(2, int),
            leg_speed_mps=np.zeros(2),
            swing=-1,
            axes=self._axes.copy(),
            leg_radius_m=self._radius.copy(),
            mode="legs" if partner else "none",
            people=out.people[out.people[:, 3] > 0, :3].copy(),
            leg_centroids=out.partner_leg_centroids.copy(),
            people_leg_centroids=out.people_leg_centroids,
            candidates=cands.centroid.copy(),
            candidates_scenery=np.asarray(scenery, bool).copy(),
            robot_pose=np.array(rp, dtype=float),
        )

    @property
    def partner_counts(self) -> Tuple[int, int]:
        """(times the partner was lost, times he was found again) in leg-only mode."""
        return self._leg_only.partner_counts
