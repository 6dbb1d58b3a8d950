"""What does not move is scenery: a place hit on most of the recent scans that saw it.

Pure numpy. Leigh et al. ("Person Tracking and Following with 2D Laser Scanners", ICRA
2015) start a person only where an occupancy grid has seen free space: a wall, a table leg
or a chair is never seen through, while the floor a person walks onto was seen through
before he got there. Here the same evidence is read off the recent scans themselves instead
of a grid: the background keeps the last `time_constant_s` of scans (their ranges, beam
geometry and the scanner's pose in the tracking frame), and for a query point asks each of
them what its beam towards the point saw:

- a return within `hit_margin_m` of the point's distance: the point was **hit**;
- a return farther than that: the beam went **through** the point (free);
- a nearer return, or no beam towards it (outside the field of view): **not observed**.

The point's share is hits over observations, each scan weighted by exp(-age /
time_constant_s); a point observed on fewer than `min_observations` scans has no evidence
and counts as scenery (`unknown_is_scenery`): a moving robot keeps seeing new places, and a
person is started where the floor was seen, not where nothing is known. The cost is
(points asked) x (scans kept), for the few leg candidates of a scan, and the scanner's pose
makes it work in W while the robot moves (the follower's odometry, or the scans' own
registration: `systems/scan_matching.py`). From the first scan on, a person standing still
is scenery until he moves (the partner's start region decides that: `systems/people_tracker.py`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, Optional, Tuple

import numpy as np

from systems.scan_geometry import ScanGeometry


@dataclasses.dataclass(frozen=True)
class BackgroundConfig:
    """The scenery test.

    Attributes:
        time_constant_s: the scans of the last this many seconds are kept, weighted by
            exp(-age / time_constant_s): a person standing still this long becomes scenery
            (the tracker keeps a person it already tracks).
        hit_margin_m: a return within this of the point's distance hits the point.
        static_share: a point hit on at least this share of its observations is scenery.
        min_observations: fewer observations and the point is unknown.
        unknown_is_scenery: what an unknown point is.
        keep_interval_s: at most one scan of a scanner is kept this often (36 Hz scanners
            keep every third or fourth scan: the evidence is the same, the cost a third).
        horizon_s: scans older than this are dropped (their weight is exp(-2) at 6 s).
        max_half_beams: at most this many beams either side of the point's bearing are
            asked (as many as the margin subtends at the point's distance).
    """

    time_constant_s: float = 3.0
    hit_margin_m: float = 0.1
    static_share: float = 0.5
    min_observations: int = 2
    unknown_is_scenery: bool = False
    keep_interval_s: float = 0.1
    max_half_beams: int = 4
    horizon_s: float = 6.0


class _KeptScans:
    """The kept scans of one beam geometry, oldest first, in arrays that grow at the end and
    are dropped from the front (a view of rows [start, end)). Each row of `ranges` holds
    the scan's ranges between `pad` columns of inf either side, up to the full turn's beam
    index plus `pad`: a bearing's window of beams is read without clipping, and a beam outside
    the field of view reads inf, a beam that went through (no return)."""

    def __init__(self, geometry: ScanGeometry, pad: int):
        self.pad = pad
        self.per_turn = 2.0 * math.pi / abs(geometry.angle_increment_rad)
        self.n_cols = pad + max(geometry.n_beams, int(math.ceil(self.per_turn)) + 1) + pad
        self.n_beams = geometry.n_beams
        self.times = np.zeros(0)
        self.poses = np.zeros((0, 3))
        self.ranges = np.zeros((0, self.n_cols))
        self.start = self.end = 0

    def __len__(self) -> int:
        return self.end - self.start

    def last_time(self) -> float:
        return float(self.times[self.end - 1])

    def append(self, t: float, pose: np.ndarray, ranges: np.ndarray) -> None:
        if self.end == self.times.size:
            live = len(self)
            if self.times.size and 2 * live <= self.times.size:  # the live rows to the front, in place
                self.times[:live] = self.times[self.start:self.end]
                self.poses[:live] = self.poses[self.start:self.end]
                self.ranges[:live] = self.ranges[self.start:self.end]
            else:  # room for as many again
                cap = max(2 * live, 8)
                times, poses = np.zeros(cap), np.zeros((cap, 3))
                rng = np.full((cap, self.n_cols), np.inf)
                times[:live], poses[:live] = self.times[self.start:self.end], self.poses[self.start:self.end]
                rng[:live] = self.ranges[self.start:self.end]
                self.times, self.poses, self.ranges = times, poses, rng
            self.start, self.end = 0, live
        self.times[self.end] = t
        self.poses[self.end] = pose
        self.ranges[self.end, self.pad:self.pad + self.n_beams] = ranges
        self.end += 1

    def drop_before(self, t: float) -> None:
        while self.start < self.end and self.times[self.start] < t:
            self.start += 1


class ScanBackground:
    """The recent scans; `add` each scan (after asking about it), then `share` of any points."""

    def __init__(self, config: Optional[BackgroundConfig] = None):
        self.config = config or BackgroundConfig()
        self.reset()

    def reset(self) -> None:
        # per beam geometry: the scans kept (times, scanner poses, ranges)
        self._kept: Dict[ScanGeometry, _KeptScans] = {}
        self._t: Optional[float] = None

    def add(self, t: float, scanner_pose, ranges, geometry: ScanGeometry, valid: np.ndarray,
            unseen: Optional[np.ndarray] = None) -> None:
        """Keep a scan: its time [s], the scanner's pose (3,) in the tracking frame, its ranges
        and which of them are returns (REP 117: `systems.scan_geometry.valid_returns`; a beam
        with no return saw through to its range limit). `unseen` (n_beams,) bool marks beams
        that observe nothing here (the returns of people the tracker holds: where a partner
        stands is neither hit nor free). Scans closer than `keep_interval_s` to the last kept
        one of the same geometry are not kept."""
        c = self.config
        kept = self._kept.get(geometry)
        if kept is None:
            kept = self._kept[geometry] = _KeptScans(geometry, c.max_half_beams)
        self._t = float(t) if self._t is None else max(self._t, float(t))
        if len(kept) and t - kept.last_time() < c.keep_interval_s - 1e-9:  # a scan period of exactly the interval keeps all
            return
        r = np.where(valid, np.asarray(ranges, dtype=float), np.inf)
        if unseen is not None:
            r = np.where(unseen, np.nan, r)  # NaN: neither a hit nor through
        kept.append(float(t), np.asarray(scanner_pose, dtype=float), r)
        kept.drop_before(t - c.horizon_s)

    def evidence(self, points: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(weighted hits (K,), weighted observations (K,), number of observations (K,)) of
        points (K, 2) in the tracking frame, over the scans kept."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        hits = np.zeros(pts.shape[0])
        seen = np.zeros(pts.shape[0])
        count = np.zeros(pts.shape[0], int)
        if self._t is None or pts.shape[0] == 0:
            return hits, seen, count
        margin = self.config.hit_margin_m
        h = self.config.max_half_beams
        offsets = np.arange(-h, h + 1)
        for g, kept in self._kept.items():
            if not len(kept):
                continue
            T = kept.times[kept.start:kept.end]
            P = kept.poses[kept.start:kept.end]
            d = pts[None, :, :] - P[:, None, :2]  # (S, K, 2)
            dist = np.hypot(d[..., 0], d[..., 1])
            bearing = np.arctan2(d[..., 1], d[..., 0]) - P[:, 2:3]
            k = np.rint(((bearing - g.angle_min_rad) / g.angle_increment_rad) % kept.per_turn).astype(int)
            # the beams within the margin's angle either side: a thin table leg between two
            # beams of an old scan is not seen through
            w = np.clip(np.ceil(margin / np.maximum(dist * abs(g.angle_increment_rad), 1e-9)), 1, h)
            # (S, K, 2h + 1) the ranges of the beams around each bearing (inf: outside the
            # window, or outside the field of view: they see neither a hit nor anything before)
            row = (np.arange(kept.start, kept.end) * kept.n_cols + h)[:, None, None]
            r = np.take(kept.ranges, row + (k[..., None] + offsets))
            r[np.abs(offsets) > w[..., None]] = np.inf
            dd = dist[..., None]
            with np.errstate(invalid="ignore"):
                hit = (np.abs(r - dd) <= margin).any(-1)
                near = (r < dd - margin).any(-1)  # some beam of the window returned before the point
                beyond = (r > dd + margin).all(-1)  # every beam of the window went past it (NaN: unseen)
            inside_any = k - w < g.n_beams  # some beam of the window is in the field of view
            through = inside_any & beyond & ~near
            obs = hit | through
            w = np.exp(-np.maximum(self._t - T, 0.0) / self.config.time_constant_s)[:, None]
            hits += (w * hit).sum(0)
            seen += (w * obs).sum(0)
            count += obs.sum(0)
        return hits, seen, count

    def share(self, points: np.ndarray) -> np.ndarray:
        """(K,) hits over observations (NaN where unknown: fewer than min_observations)."""
        hits, seen, count = self.evidence(points)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = hits / seen
        out[count < self.config.min_observations] = np.nan
        return out

    def seen_free(self, points: np.ndarray) -> np.ndarray:
        """(K,) bool: the floor is seen at these points (observed at least min_observations
        times, hit on fewer than static_share of them): nothing stands there now."""
        s = self.share(points)
        return ~np.isnan(s) & (np.nan_to_num(s, nan=1.0) < self.config.static_share)

    def is_scenery(self, points: np.ndarray) -> np.ndarray:
        """(K,) bool: hit on at least `static_share` of its observations, or unknown and
        `unknown_is_scenery`."""
        s = self.share(points)
        unknown = np.isnan(s)
        return np.where(unknown, self.config.unknown_is_scenery, np.nan_to_num(s) >= self.config.static_share)
