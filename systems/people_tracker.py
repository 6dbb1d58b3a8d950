"""People as pairs of tracked legs, and the one of them the robot dances with.

Pure numpy (and scipy's assignment). Input, once a scan: the leg candidates of
`systems/leg_detection.py` in the tracking frame (W), which of them lie on scenery
(`systems/scan_background.py`), the robot's pose and the scan's time. Every gate, coast and
confirmation is in metres and seconds, never in scans, so the same settings hold at 36 Hz
(the paper's 28 ms scanners) and 7.5-10 Hz (the recorded bags).

- **Legs.** Each leg track is an alpha-beta filter on the leg's centre. Candidates go to
  tracks by a global nearest-neighbour assignment (Hungarian) inside a gate of
  `leg_gate_m + leg_max_speed_mps * (time since the track was last seen)`: a leg hidden for
  0.3 s may have swung 0.75 m at 2.5 m/s, no more. A track unseen for `leg_coast_s` is gone.
  A candidate no track takes starts a track only where a person may be: within
  `track_range_m` of the robot, and off the scenery, or inside the partner's start region (a
  partner standing in hold is scenery to the grid at first), or where a lost partner is
  looked for.
- **People.** Two leg tracks closer than `pair_max_m` that belong to nobody become a person;
  a person keeps his legs (one may coast, or be replaced by a new track near the other) until
  both are gone; a leg of his unseen for `leg_swap_s` while a track of nobody's is seen
  beside his other leg gives way to it (two tracks had shared one leg, and his other leg
  walked on under a third). His position is the midpoint of his two legs (a hidden one at its
  prediction), or his one leg.
  A person is **confirmed** once his legs were tracked for `confirm_s` (the older of the
  two: the other may have replaced a hidden one) and his legs moved
  relative to each other by `gait_spread_m` (the spread of the inter-leg distance over the
  last `gait_window_s`): walking changes it every step, while two chair legs keep it whatever
  the robot does (it needs no odometry). And he has left where he was first seen: where his
  legs stood then, the scans now see the floor (`seen_free`, the scenery's free-space
  evidence, Leigh et al. 2015's test for starting a person, asked of his past): a tracker
  that hops between the legs of a chair and of a table as the robot turns past them (the
  room's apparent motion, with an imperfect scan odometry) makes up a gait and a walk from
  the hops, but the places it started on are still there. `standing_ok` (a waist fit above
  the legs, in `systems/perception.py`) confirms a partner who stands.
- **The partner** is chosen once: the nearest confirmed person whose midpoint is in the start
  region (`start_range_m` ahead, within `start_half_angle_deg` of the robot's front, the
  direction `front_yaw_rad` in the robot frame). He is kept through crossings by his own leg
  tracks. Lost (both legs gone), he is looked for only where he can be: within
  `reacquire_gate_m + partner_max_speed_mps * (time lost)` of his last position and inside
  the robot's front region, and there the nearest person is taken, never the largest
  cluster elsewhere.
- **Heading** (leg-only mode, no waist scanner): the walking direction when the midpoint moves
  faster than `walk_speed_mps`, else the previous heading; at the first sight, facing the
  robot (a partner faces his follower).

The legs and people are rows of columns (`systems.track_tables`: `LegRows`, `PersonRows`, in the order of their ids):
each step is a few numpy operations on all of them, not a Python loop over tracks (a moving
robot in a room tracks 40-80 legs).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Optional, Tuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from systems.leg_detection import LegCandidates
from systems.lipm import wrap_angle, wrap_angle_float
from systems.track_tables import LegRows, PersonRows, hypot_rows, percentile_linear


@dataclasses.dataclass(frozen=True)
class PeopleTrackerConfig:
    """Settings of the people tracker (see the module docstring). Distances [m], times [s]."""

    leg_gate_m: float = 0.15
    leg_max_speed_mps: float = 2.5
    leg_coast_s: float = 0.7
    leg_velocity_gain: float = 0.4
    leg_velocity_decay_per_s: float = 3.0
    pair_max_m: float = 0.7
    person_radius_m: float = 0.45
    confirm_s: float = 0.25
    gait_spread_m: float = 0.2
    # A leg 0.1 m wide gives 3 returns (the detector's minimum) out to ~5 m at 0.35 deg a
    # beam: farther, a person's shape cannot be told from clutter's, and he is not confirmed
    # (one confirmed nearer is kept).
    confirm_range_m: float = 5.0
    # New leg tracks start only this near the robot: farther, no one is confirmed
    # (confirm_range_m) or looked for (front_range_m), so a track there would only be kept
    # up (a third of a room's candidates lie beyond 6 m on negative_2); a track already held
    # is followed anywhere.
    track_range_m: float = 6.0
    confirm_travel_m: float = 0.6
    foreground_share: float = 0.6
    foreground_gain: float = 0.3
    scenery_drop_s: float = 1.0
    gait_window_s: float = 2.0
    start_range_m: Tuple[float, float] = (0.3, 2.5)
    start_half_angle_deg: float = 60.0
    front_yaw_rad: float = math.pi
    # A person's leg unseen this long while a track of nobody's is seen beside his other leg
    # (within pair_max_m of it, person_radius_m of him) is replaced by that track (two scans
    # at 7.5 Hz; 0 = never): a leg hidden behind the other is not seen at all, so a leg seen
    # beside his under another track is his, the unseen track a second one on the same leg.
    leg_swap_s: float = 0.25
    reacquire_gate_m: float = 0.3
    front_range_m: float = 6.0
    reacquire_window_s: float = 2.0
    standing_start_s: float = 2.0
    standing_leg_width_m: float = 0.07
    partner_max_speed_mps: float = 2.0
    walk_speed_mps: float = 0.25
    heading_gain: float = 0.3


@dataclasses.dataclass(frozen=True)
class PeopleOutput:
    """What the tracker says after a scan (all in the tracking frame).

    people: (P, 4) rows [id, x, y, confirmed 0/1] of every person;
    partner_id: the partner's id, or -1;
    partner_pose: (3,) x, y, heading of the partner (NaN without one);
    partner_legs: (2, 2) the partner's two leg centres, the left first (NaN where unknown);
    partner_legs_seen: (2,) bool: updated from this scan;
    partner_leg_centroids: (K, 2) the returns' centroids of the partner's legs seen now (his
        tracks' candidates, and those no track took within person_radius_m of him);
    people_leg_centroids: (M, 2) the returns' centroids of the legs of every person (confirmed
        or not) seen now (the candidates their leg tracks took);
    """

    people: np.ndarray
    partner_id: int
    partner_pose: np.ndarray
    partner_legs: np.ndarray
    partner_legs_seen: np.ndarray
    partner_leg_centroids: np.ndarray
    people_leg_centroids: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))


class PeopleTracker:
    """Leg tracks, people and the partner; `update` once a scan."""

    def __init__(self, config: Optional[PeopleTrackerConfig] = None):
        self.config = config or PeopleTrackerConfig()
        self.reset()

    def reset(self) -> None:
        self._standing_ok = None
        self._seen_free = None
        self._robot_xy: Optional[np.ndarray] = None
        self._legs = LegRows()
        self._people = PersonRows()
        self._next_leg = 0
        self._next_person = 0
        self._t: Optional[float] = None
        self._t0: Optional[float] = None
        self._partner = -1
        self._partner_last: Optional[np.ndarray] = None  # (x, y, heading) when last held
        self._partner_t_lost: Optional[float] = None
        self._lost = 0
        self._reacquired = 0

    def tracked_legs(self) -> np.ndarray:
        """(L, 2) the legs of the confirmed people and of the partner: their returns are kept
        out of the background."""
        H, L = self._people, self._legs
        mine = H.confirmed | (H.id == self._partner)
        ids = H.legs[mine].reshape(-1)
        return L.xy[L.rows(ids[ids >= 0])].reshape(-1, 2)

    def legs_and_people(self) -> Tuple[np.ndarray, np.ndarray]:
        """Diagnostics: (L, 5) rows [id, x, y, person id (-1: none), foreground share] of every
        leg track, (P, 5) rows [id, x, y, heading, confirmed 0/1] of every person."""
        L, H = self._legs, self._people
        legs = np.column_stack([L.id, L.xy, L.person, L.foreground]).astype(float).reshape(-1, 5)
        people = np.column_stack([H.id, H.xy, H.heading, H.confirmed]).astype(float).reshape(-1, 5)
        return legs, people

    def _standing_start(self, t: float) -> bool:
        """Before any partner was chosen, and within `standing_start_s` of the first scan (or
        with a waist to confirm a standing person: `standing_ok`), the partner may stand: tracks
        start on the scenery in the start region, and the one person there is taken."""
        if self._partner_last is not None or self._t0 is None:
            return False
        return self._standing_ok is not None or t - self._t0 <= self.config.standing_start_s

    @property
    def partner_id(self) -> int:
        return self._partner

    @property
    def lost_count(self) -> int:
        return self._lost

    @property
    def reacquired_count(self) -> int:
        return self._reacquired

    # -- regions ---------------------------------------------------------------------------
    def _bearing_range(self, xy: np.ndarray, robot_pose: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        d = np.atleast_2d(xy) - robot_pose[:2]
        rng = np.hypot(d[:, 0], d[:, 1])
        front = robot_pose[2] + self.config.front_yaw_rad
        bearing = np.arctan2(d[:, 1], d[:, 0]) - front
        bearing = wrap_angle(bearing)
        return rng, bearing

    def in_start_region(self, xy: np.ndarray, robot_pose: np.ndarray) -> np.ndarray:
        c = self.config
        rng, bearing = self._bearing_range(xy, robot_pose)
        return ((rng >= c.start_range_m[0]) & (rng <= c.start_range_m[1])
                & (np.abs(bearing) <= math.radians(c.start_half_angle_deg)))

    def _in_front(self, xy: np.ndarray, robot_pose: np.ndarray) -> np.ndarray:
        c = self.config
        rng, bearing = self._bearing_range(xy, robot_pose)
        return (rng <= c.front_range_m) & (np.abs(bearing) <= math.radians(c.start_half_angle_deg))

    def _search_region(self, xy: np.ndarray, robot_pose: np.ndarray, t: float) -> np.ndarray:
        """Where a lost partner can be now (all False when none is lost)."""
        xy = np.atleast_2d(xy)
        if self._partner >= 0 or self._partner_last is None or self._partner_t_lost is None:
            return np.zeros(xy.shape[0], bool)
        c = self.config
        if self._lost_long(t):
            return np.zeros(xy.shape[0], bool)
        radius = c.reacquire_gate_m + c.partner_max_speed_mps * max(t - self._partner_t_lost, 0.0)
        near = np.hypot(*(xy - self._partner_last[:2]).T) <= radius
        return near & self._in_front(xy, robot_pose)

    def _lost_long(self, t: float) -> bool:
        """Lost for longer than reacquire_window_s (a gap in the scans, or he left): he could
        be anywhere, and is chosen again as at the start (confirmed, in the start region)."""
        return (self._partner < 0 and self._partner_t_lost is not None
                and t - self._partner_t_lost > self.config.reacquire_window_s)

    # -- one scan --------------------------------------------------------------------------
    def update(self, cands: LegCandidates, scenery: np.ndarray, robot_pose, t: float,
               standing_ok: Optional[Callable[[np.ndarray], np.ndarray]] = None,
               seen_free: Optional[Callable[[np.ndarray], np.ndarray]] = None) -> PeopleOutput:
        """One scan's candidates (tracking frame), their scenery flags (C,), the robot's pose
        (3,) and the scan time [s]. `standing_ok(xy (P, 2)) -> (P,) bool` may confirm a
        standing person (a waist seen above his legs); `seen_free(xy (K, 2)) -> (K,) bool`:
        whether the scans see the floor at these places now (the scenery's evidence; None:
        no such test), asked of where a walker was first seen before he is confirmed."""
        c = self.config
        rp = np.asarray(robot_pose, dtype=float)
        scenery = np.asarray(scenery, bool).reshape(-1)
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        if self._t0 is None:
            self._t0 = t
        L, H = self._legs, self._people
        # predict: every leg moves on; a leg not seen on the last scan slows down
        L.xy = L.xy + L.v * dt
        coasting = t - L.t_seen > dt
        if coasting.any():
            L.v[coasting] = L.v[coasting] * math.exp(-c.leg_velocity_decay_per_s * dt)
        H.pred = H.xy + H.v * dt
        n_c = len(cands)
        assigned = np.full(n_c, -1)
        if len(L) and n_c:
            D = hypot_rows(L.xy[:, None, :] - cands.center[None, :, :])  # (L, C)
            gate = c.leg_gate_m + c.leg_max_speed_mps * (t - L.t_seen)
            ok = D <= gate[:, None]
            # a leg of a person stays near him: within person_radius_m of where he is predicted,
            # and within pair_max_m of his other leg
            prow = H.rows(L.person)
            mine = np.flatnonzero(prow >= 0)
            if mine.size:
                pr = prow[mine]
                ok[mine] &= hypot_rows(cands.center[None, :, :] - H.pred[pr][:, None, :]) <= c.person_radius_m
                legs = H.legs[pr]
                other = np.where(legs[:, 1] == L.id[mine], legs[:, 0], legs[:, 1])
                two = legs[:, 1] >= 0
                if two.any():
                    oxy = L.xy[L.rows(other[two])]
                    ok[mine[two]] &= hypot_rows(cands.center[None, :, :] - oxy[:, None, :]) <= c.pair_max_m
            cost = np.where(ok, D, 1e6)
            rows, cols = linear_sum_assignment(cost)
            take = cost[rows, cols] < 1e6
            assigned[cols[take]] = L.id[rows[take]]
        # the assigned tracks take their candidates (alpha-beta: the velocity from the innovation)
        k_as = np.flatnonzero(assigned >= 0)
        if k_as.size:
            r = L.rows(assigned[k_as])
            z = cands.center[k_as]
            h = t - L.t_seen[r]
            pos = h > 0
            if pos.any():
                rp_, hp = r[pos], h[pos]
                v = L.v[rp_] + c.leg_velocity_gain * (z[pos] - L.xy[rp_]) / hp[:, None]
                sp = hypot_rows(v)
                fast = sp > c.leg_max_speed_mps
                if fast.any():
                    v[fast] *= (c.leg_max_speed_mps / sp[fast])[:, None]
                L.v[rp_] = v
            L.xy[r] = z
            L.width_m[r] = cands.width_m[k_as]
            L.centroid[r] = cands.centroid[k_as]
            L.t_seen[r] = t
            off = ~scenery[k_as]
            L.foreground[r] += c.foreground_gain * (off.astype(float) - L.foreground[r])
            ts = L.t_on_scenery[r]
            L.t_on_scenery[r] = np.where(off, math.inf, np.where(ts == math.inf, t, ts))
        # new tracks where a person may be
        kf = np.flatnonzero(assigned < 0)
        if kf.size:
            kf = kf[hypot_rows(cands.center[kf] - rp[:2]) <= c.track_range_m]
        if kf.size:
            may = ~scenery[kf]
            if self._standing_start(t):
                may |= self.in_start_region(cands.center[kf], rp)
            kn = kf[may]
            if kn.size:
                on = scenery[kn]
                L.append(id=np.arange(self._next_leg, self._next_leg + kn.size), xy=cands.center[kn],
                         v=np.zeros((kn.size, 2)), t_seen=np.full(kn.size, t), t_start=np.full(kn.size, t),
                         centroid=cands.centroid[kn], person=np.full(kn.size, -1),
                         width_m=cands.width_m[kn], foreground=(~on).astype(float),
                         t_on_scenery=np.where(on, t, math.inf))
                self._next_leg += kn.size
        # coast out
        gone = t - L.t_seen > c.leg_coast_s
        if gone.any():
            g_rows = np.flatnonzero(gone)
            for g, p in zip(g_rows.tolist(), H.rows(L.person[g_rows]).tolist()):
                if p >= 0:
                    H.remove_leg(p, int(L.id[g]))
                    H.lost_leg_xy[p], H.lost_leg_t[p] = L.xy[g], L.t_seen[g]
            L.keep(~gone)
        seen_now = assigned[k_as]
        self._standing_ok = standing_ok
        self._seen_free = seen_free
        self._robot_xy = rp[:2].copy()
        self._update_people(t, dt, rp, standing_ok)
        self._update_partner(t, rp)
        return self._output(seen_now, cands, assigned)

    def _new_people(self, legs: np.ndarray, xy: np.ndarray, rp: np.ndarray, t: float) -> None:
        """People made of legs (K, 2) (ids; -1 none) at xy (K, 2), facing the robot (a partner
        faces his follower)."""
        k = legs.shape[0]
        to_robot = rp[:2] - xy
        heading = [math.atan2(dy, dx) for dx, dy in to_robot.tolist()]
        ids = np.arange(self._next_person, self._next_person + k)
        self._people.append(id=ids, legs=legs, t_start=np.full(k, t), xy=xy, v=np.zeros((k, 2)),
                            pred=np.full((k, 2), np.nan), heading=heading, t_update=np.full(k, t),
                            confirmed=np.zeros(k, bool), start_xy=np.zeros((k, 2)),
                            travel_set=np.zeros(k, bool), travel_m=np.zeros(k),
                            lost_leg_xy=np.full((k, 2), np.nan), lost_leg_t=np.full(k, -math.inf),
                            start_legs=np.where((legs >= 0)[:, :, None],
                                                self._legs.xy[np.maximum(self._legs.rows(legs), 0)], np.nan))
        self._legs.person[self._legs.rows(legs[legs >= 0])] = np.repeat(ids, (legs >= 0).sum(axis=1))
        self._next_person += k

    def _update_people(self, t: float, dt: float, rp: np.ndarray, standing_ok) -> None:
        c = self.config
        L, H = self._legs, self._people
        # a person whose legs have all been on the scenery for scenery_drop_s is scenery (his
        # tracks drifted onto furniture: the cells of a person tracked are kept out of the
        # grid, so a partner who stands still does not become scenery); a partner who has
        # stood since the start is scenery to the scans and stays
        if len(H):
            lr = L.rows(H.legs)  # (P, 2); -1 (no leg) reads the appended True
            on = np.append(t - L.t_on_scenery >= c.scenery_drop_s, True)[lr]
            drop = on.all(axis=1) & (lr[:, 0] >= 0) & ~((H.id == self._partner) & ~H.confirmed)
            if drop.any():
                ids = H.legs[drop].reshape(-1)
                L.keep(~np.isin(L.id, ids[ids >= 0]))
                H.legs[drop] = -1
            # people without legs are gone
            empty = H.legs[:, 0] < 0
            if empty.any():
                if self._partner >= 0 and self._partner in H.id[empty]:
                    self._lose_partner(t)
                H.keep(~empty)
        # a person's leg unseen for leg_swap_s while a free track is seen now beside his other
        # leg (within pair_max_m of it and person_radius_m of him): that track is his leg, the
        # unseen one a second track on it or on something beside him (a person has two legs)
        if len(H) and c.leg_swap_s > 0:
            self._swap_unseen_legs(t)
        # a person with one leg takes a free track near it that started after he lost the
        # other, where the lost leg could have gone since
        free = np.flatnonzero(L.person < 0)  # rows, in id order
        single = np.flatnonzero(H.legs[:, 1] < 0)
        if free.size and single.size:
            # (S, F): the distance from each one-legged person's leg to each free track, inf
            # where that track cannot be his other leg
            fxy = L.xy[free]
            near = hypot_rows(fxy[None, :, :] - H.pred[single][:, None, :]) <= c.person_radius_m
            lost = ~np.isnan(H.lost_leg_xy[single, 0])
            if lost.any():
                reach = c.leg_gate_m + c.leg_max_speed_mps * np.maximum(t - H.lost_leg_t[single[lost]], 0.0)
                near[lost] &= ((L.t_start[free][None, :] >= H.lost_leg_t[single[lost]][:, None])
                               & (hypot_rows(fxy[None, :, :] - H.lost_leg_xy[single[lost]][:, None, :])
                                  <= reach[:, None]))
            keep = L.xy[L.rows(H.legs[single, 0])]
            D = np.where(near, hypot_rows(fxy[None, :, :] - keep[:, None, :]), np.inf)
            # one person after the other (id order), each taking the nearest track still free
            taken = np.zeros(free.size, bool)
            for s_k, p in enumerate(single.tolist()):
                if taken.all():
                    break
                d = np.where(taken, np.inf, D[s_k])
                j = int(np.argmin(d))
                if d[j] <= c.pair_max_m:
                    H.legs[p, 1] = L.id[free[j]]
                    L.person[free[j]] = H.id[p]
                    taken[j] = True
            free = free[~taken]
        # free tracks pair up, nearest first
        if free.size >= 2:
            P = L.xy[free]
            D = hypot_rows(P[:, None, :] - P[None, :, :])
            k = np.arange(free.size)
            ia, ib = np.nonzero((D <= c.pair_max_m) & (k[:, None] < k[None, :]))  # pairs close enough
            order = np.argsort(D[ia, ib], kind="stable")
            used = set()
            pairs = []
            for a, b in ((int(ia[k]), int(ib[k])) for k in order):
                if a in used or b in used:
                    continue
                used |= {a, b}
                pairs.append((a, b))
            if pairs:
                ab = np.array(pairs)
                self._new_people(L.id[free[ab]], 0.5 * (P[ab[:, 0]] + P[ab[:, 1]]), rp, t)
        # at a standing start, or where a lost partner is looked for, a lone track is a person
        # whose other leg is hidden behind it (or merged with it)
        standing = self._standing_start(t)
        if (standing or self._partner_t_lost is not None) and free.size:
            lone = free[(L.person[free] < 0) & (L.t_start[free] <= t - c.confirm_s)]
            if lone.size:
                xy = L.xy[lone]
                where = self.in_start_region(xy, rp) if standing else self._search_region(xy, rp, t)
                if where.any():
                    ids = L.id[lone[where]]
                    self._new_people(np.column_stack([ids, np.full(ids.size, -1)]), xy[where], rp, t)
        if len(H):
            self._place_people(t, standing_ok)

    def _swap_unseen_legs(self, t: float) -> None:
        c = self.config
        L, H = self._legs, self._people
        free = np.flatnonzero((L.person < 0) & (L.t_seen >= t))
        if not free.size:
            return
        lr = L.rows(H.legs)
        seen = L.t_seen[lr]  # (P, 2); the second column is junk where he has one leg
        swap = (lr[:, 1] >= 0) & (seen.max(axis=1) >= t) & (t - seen.min(axis=1) >= c.leg_swap_s)
        for p in np.flatnonzero(swap).tolist():
            k_seen, k_unseen = (0, 1) if seen[p, 0] >= seen[p, 1] else (1, 0)
            other = L.xy[lr[p, k_seen]]
            fxy = L.xy[free]
            ok = ((hypot_rows(fxy - other) <= c.pair_max_m) & (hypot_rows(fxy - H.pred[p]) <= c.person_radius_m)
                  & (L.person[free] < 0))
            if not ok.any():
                continue
            j = free[int(np.argmin(np.where(ok, hypot_rows(fxy - other), np.inf)))]
            old = lr[p, k_unseen]
            L.person[old] = -1
            L.person[j] = H.id[p]
            H.legs[p, k_unseen] = L.id[j]

    def _place_people(self, t: float, standing_ok) -> None:
        """Every person's position (his legs' midpoint), velocity, heading, gait and confirmation."""
        c = self.config
        L, H = self._legs, self._people
        lr = L.rows(H.legs)  # (P, 2)
        two = lr[:, 1] >= 0
        a = L.xy[lr[:, 0]]
        b = L.xy[np.where(two, lr[:, 1], lr[:, 0])]
        xy = np.where(two[:, None], 0.5 * (a + b), a)
        h = t - H.t_update
        pos = np.flatnonzero(h > 0)
        if pos.size:
            # the midpoint's velocity, low-passed over 0.3 s
            hp = h[pos]
            g = np.array([1.0 - math.exp(-x / 0.3) for x in hp.tolist()])
            H.v[pos] = H.v[pos] + g[:, None] * ((xy[pos] - H.xy[pos]) / hp[:, None] - H.v[pos])
        H.xy, H.t_update = xy, np.full(len(H), t)
        sp = hypot_rows(H.v)
        for p in np.flatnonzero(sp > c.walk_speed_mps):
            walk, heading = math.atan2(H.v[p, 1], H.v[p, 0]), float(H.heading[p])
            H.heading[p] = heading + c.heading_gain * wrap_angle_float(walk - heading)
        gap = hypot_rows(a - b)
        far = two & (gap > c.pair_max_m + c.leg_gate_m)
        for p in np.flatnonzero(far):
            # no one's legs are that far apart: the farther-predicted one leaves him
            d = hypot_rows(np.stack([a[p], b[p]]) - H.pred[p])
            k = 0 if d[0] >= d[1] else 1
            drop = lr[p, k]
            L.person[drop] = -1
            H.remove_leg(int(p), int(L.id[drop]))
            H.lost_leg_xy[p], H.lost_leg_t[p] = L.xy[drop], t
        both_seen = two & ~far & (L.t_seen[lr[:, 0]] >= t) & (L.t_seen[np.where(two, lr[:, 1], lr[:, 0])] >= t)
        for p in np.flatnonzero(both_seen):
            H.gaps[p].append((t, float(gap[p])))
        new = ~H.travel_set
        if new.any():
            H.start_xy[new] = xy[new]
            H.travel_set[new] = True
        H.travel_m = np.maximum(H.travel_m, hypot_rows(xy - H.start_xy))
        since = t - c.gait_window_s
        H.gaps = [[g for g in gaps if g[0] >= since] for gaps in H.gaps]
        # (a person who has just dropped a far leg is judged with both, as they were)
        judge = np.flatnonzero(two & ~H.confirmed)
        if judge.size:
            H.confirmed[judge] = self._confirms(judge, lr[judge], t, standing_ok)

    def _confirms(self, p: np.ndarray, leg_rows: np.ndarray, t: float, standing_ok) -> np.ndarray:
        """(K,) whether people p (K,) with leg rows (K, 2) are confirmed: the older of his legs
        tracked for confirm_s (the younger may have replaced a hidden one), within
        confirm_range_m of the robot, and either walking (the inter-leg distance spread by
        gait_spread_m between its 10th and 90th percentiles, the legs off the scenery on most
        scans, and the floor seen where his legs were when he was first seen) or seen standing
        by `standing_ok`."""
        c = self.config
        L, H = self._legs, self._people
        out = np.zeros(p.size, bool)
        ok = L.t_start[leg_rows].min(axis=1) <= t - c.confirm_s
        if self._robot_xy is not None:
            # farther, his legs' shapes cannot be told apart
            ok &= ~(hypot_rows(H.xy[p] - self._robot_xy) > c.confirm_range_m)
        walking = (L.foreground[leg_rows] >= c.foreground_share).all(axis=1) & ~(H.travel_m[p] < c.confirm_travel_m)
        for k in np.flatnonzero(ok).tolist():
            if standing_ok is not None and bool(np.asarray(standing_ok(H.xy[p[k]][None, :]))[0]):
                out[k] = True
            elif walking[k] and len(H.gaps[p[k]]) >= 3:
                g = [x for _, x in H.gaps[p[k]]]
                # the percentiles' spread is at most the range's (cheaper: most fail this)
                if max(g) - min(g) >= c.gait_spread_m - 1e-9:
                    g.sort()
                    out[k] = (percentile_linear(g, 90.0) - percentile_linear(g, 10.0) >= c.gait_spread_m
                              and self._left_start(p[k]))
        return out

    def _left_start(self, p: int) -> bool:
        """Person p's legs have left where they were when he was made: the floor is seen there
        (where a chair or table leg stands, the scans still hit it)."""
        if self._seen_free is None:
            return True
        start = self._people.start_legs[p]
        start = start[np.isfinite(start[:, 0])]
        return bool(np.all(self._seen_free(start)))

    def _lose_partner(self, t: float) -> None:
        self._partner = -1
        self._partner_t_lost = t
        self._lost += 1

    def _update_partner(self, t: float, rp: np.ndarray) -> None:
        H, L = self._people, self._legs
        if self._partner >= 0:
            p = int(H.rows(self._partner))
            self._partner_last = np.array([H.xy[p, 0], H.xy[p, 1], H.heading[p]])
            return
        if not len(H):
            return
        region = self.in_start_region(H.xy, rp)
        cands = np.flatnonzero(H.confirmed)
        long_lost = self._lost_long(t)
        if self._partner_last is not None and not long_lost:
            # lost: anyone where he can be is him (off the scenery: tracks start nowhere else)
            cands = np.arange(len(H))
        if not region[cands].any() and self._standing_start(t):
            # a partner who stands: the one person in the start region, tracked for confirm_s
            if region.sum() == 1:
                p = int(np.flatnonzero(region)[0])
                lr = L.rows(H.legs[p])
                lr = lr[lr >= 0]
                if (L.t_start[lr].min() <= t - self.config.confirm_s
                        and L.width_m[lr].min() >= self.config.standing_leg_width_m):
                    cands = np.array([p])
        if not cands.size:
            return
        xy = H.xy[cands]
        if self._partner_last is None or long_lost:
            ok = region[cands]
            ref = rp[:2]
        else:
            ok = self._search_region(xy, rp, t)
            ref = self._partner_last[:2]
        if not ok.any():
            return
        # the nearest, walkers first (a person confirmed by his gait before one who stands)
        d = np.hypot(*(xy - ref).T) + np.where(H.confirmed[cands], 0.0, 1e3)
        d[~ok] = np.inf
        p = int(cands[int(np.argmin(d))])
        if self._partner_last is not None:
            self._reacquired += 1
            # continuous heading across the loss
            H.heading[p] = self._partner_last[2] + wrap_angle_float(H.heading[p] - self._partner_last[2])
        self._partner = int(H.id[p])
        self._partner_t_lost = None
        self._partner_last = np.array([H.xy[p, 0], H.xy[p, 1], H.heading[p]])

    def _output(self, seen_now: np.ndarray, cands: LegCandidates, assigned: np.ndarray) -> PeopleOutput:
        H, L = self._people, self._legs
        people = np.column_stack([H.id, H.xy, H.confirmed]).astype(float).reshape(-1, 4)
        pose = np.full(3, np.nan)
        legs = np.full((2, 2), np.nan)
        seen = np.zeros(2, bool)
        cents = np.zeros((0, 2))
        if self._partner >= 0:
            p = int(H.rows(self._partner))
            pxy, heading = H.xy[p], float(H.heading[p])
            pose = np.array([pxy[0], pxy[1], heading])
            rows = [int(r) for r in L.rows(H.legs[p]) if r >= 0]
            # left first: the leg on the left of the partner's heading
            left = np.array([-math.sin(heading), math.cos(heading)])
            rows.sort(key=lambda r: -float((L.xy[r] - pxy) @ left))
            for k, r in enumerate(rows[:2]):
                slot = k if len(rows) == 2 else (0 if float((L.xy[r] - pxy) @ left) >= 0 else 1)
                legs[slot] = L.xy[r]
                seen[slot] = L.id[r] in seen_now
            cents = [L.centroid[r] for r in rows if L.id[r] in seen_now]
            # and the candidates no track took that lie within his reach (a leg cut in two
            # segments, or the one of his legs whose track is coasting)
            free = np.flatnonzero(assigned < 0)
            near = free[hypot_rows(cands.center[free] - pxy) <= self.config.person_radius_m]
            cents = np.vstack([np.array(cents, dtype=float).reshape(-1, 2), cands.centroid[near]])
        # every person's legs seen now: the candidates taken by tracks that belong to someone
        taken = np.flatnonzero(assigned >= 0)
        lr = L.rows(assigned[taken])
        ok = lr >= 0
        theirs = taken[ok][L.person[lr[ok]] >= 0]
        return PeopleOutput(people=people, partner_id=self._partner, partner_pose=pose,
                            partner_legs=legs, partner_legs_seen=seen, partner_leg_centroids=cents,
                            people_leg_centroids=cands.centroid[theirs].copy())
