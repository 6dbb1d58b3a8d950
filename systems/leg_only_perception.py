"""The partner from leg scanners alone (no waist scanner): what `pbdr perceive` runs on
recorded scans, and `systems.perception.LrfPerception` in its leg-only mode.

Once a scan: leg candidates by shape per scanner, in scan order (`systems.leg_detection`),
then in W; with `scan_odometry` the robot's motion from the first scanner's registration
(`systems.scan_matching`); the scenery of the recent scans (`systems.scan_background`), which
takes each scan without the returns of the people tracked (a partner who stands still stays
a person); the people and the partner (`systems.people_tracker`), his heading kept
continuous. Pure numpy.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Optional, Tuple

import numpy as np

from systems.leg_detection import LegCandidates, detect_leg_candidates
from systems.lipm import wrap_angle_float
from systems.lrf_scan import compose_pose, unit_directions
from systems.people_tracker import PeopleOutput, PeopleTracker, PeopleTrackerConfig
from systems.scan_background import ScanBackground
from systems.scan_geometry import ScanGeometry, checked_ranges, valid_returns
from systems.scan_matching import ScanOdometry
from systems.scan_points import inverse_pose, transform_points


@dataclasses.dataclass
class LegOnlyStep:
    """One scan's result: the tracker's output, this scan's candidates (W) and their scenery
    flags, the pose the scans were placed at, and the partner's pose (x, y, heading
    continuous; NaN without a partner)."""

    people: PeopleOutput
    candidates: LegCandidates
    scenery: np.ndarray
    robot_pose: np.ndarray
    partner_pose: np.ndarray


class LegOnlyPerception:
    """Leg tracks, people and the partner from the leg scanners of a
    `systems.perception.PerceptionConfig` (its `mounts`, `legs`, `background`, `people`,
    `scan_matching`, `scan_odometry`, `person_clearance_m`)."""

    def __init__(self, config):
        self.config = config
        people = config.people
        if people is None:
            # the partner is looked for in front of the leg scanners
            yaws = [m[2] for m in config.mounts.leg_mounts] or [np.pi]
            front = float(np.arctan2(np.mean(np.sin(yaws)), np.mean(np.cos(yaws))))
            people = PeopleTrackerConfig(front_yaw_rad=front)
        self._people = PeopleTracker(people)
        self._background = ScanBackground(config.background)
        self._odometry = ScanOdometry(config.scan_matching) if config.scan_odometry else None
        self._partner_heading: Optional[float] = None

    @property
    def partner_counts(self) -> Tuple[int, int]:
        """(times the partner was lost, times he was found again)."""
        return self._people.lost_count, self._people.reacquired_count

    def update(self, scans: Dict[str, np.ndarray], rp: np.ndarray, geometry: Dict[str, ScanGeometry],
               t: float) -> LegOnlyStep:
        """One set of scans (`systems.perception.LrfPerception.update`'s arguments) at time t [s]."""
        cfg = self.config
        cents, centers, widths, ns, scores = [], [], [], [], []
        local = []
        for name, (kind, m) in cfg.mounts.named_mounts().items():
            if kind != "legs" or name not in scans:
                continue
            g = geometry.get(name) or ScanGeometry.of_scanner(cfg.mounts.scanner)
            r = checked_ranges(scans[name], g, name)
            valid = valid_returns(r, g)
            idx = np.flatnonzero(valid)
            dirs = g.unit_directions() if name in geometry else unit_directions(cfg.mounts.scanner)
            local.append((name, m, g, r, valid, idx, dirs[idx] * r[idx, None]))
        if self._odometry is not None and local:
            name, m, _, _, _, _, P = local[0]
            # the first scanner's motion, moved to the robot frame
            pose_s = self._odometry.update(P)
            rp = compose_pose(compose_pose(rp, m), compose_pose(pose_s, inverse_pose(m)))
        kept = []
        for name, m, g, r, valid, idx, P in local:
            c = detect_leg_candidates(P, idx, r[idx], g.angle_increment_rad, cfg.legs)
            pose_w = compose_pose(rp, m)
            kept.append((pose_w, g, r, valid, idx, P))
            if len(c):
                cents.append(transform_points(c.centroid, pose_w))
                centers.append(transform_points(c.center, pose_w))
                widths.append(c.width_m)
                ns.append(c.n)
                scores.append(c.score)
        if cents:
            cands = LegCandidates(np.vstack(cents), np.vstack(centers), np.concatenate(widths),
                                  np.concatenate(ns), np.concatenate(scores))
        else:
            cands = LegCandidates.empty()
        scenery = self._background.is_scenery(cands.centroid)
        out = self._people.update(cands, scenery, rp, t, seen_free=self._background.seen_free)
        # the scan goes into the background without the returns of the people tracked (a
        # partner who stands still stays a person)
        legs = self._people.tracked_legs()
        for pose_w, g, r, valid, idx, P in kept:
            unseen = np.zeros(g.n_beams, bool)
            if len(legs) and len(P):
                pts = transform_points(P, pose_w)
                d2 = ((pts[:, None, :] - legs[None, :, :]) ** 2).sum(-1).min(1)
                unseen[idx[d2 <= cfg.person_clearance_m ** 2]] = True
            self._background.add(t, pose_w, r, g, valid, unseen)
        pose = out.partner_pose.copy()
        if out.partner_id >= 0:
            if self._partner_heading is not None:
                pose[2] = self._partner_heading + wrap_angle_float(pose[2] - self._partner_heading)
            self._partner_heading = float(pose[2])
        return LegOnlyStep(people=out, candidates=cands, scenery=np.asarray(scenery, bool),
                           robot_pose=np.array(rp, dtype=float), partner_pose=pose)
