"""Writes salsa_leader_cmu60_04_stand.csv: a real salsa excerpt that ends in a stand.

    .venv/bin/python tests/data/recorded/make_stand_take.py

Source: ../shared/data/cmu_salsa/salsa_leader_cmu60_04.csv (CMU Graphics Lab Motion Capture
Database, mocap.cs.cmu.edu, subject 60 trial 04, "salsa dance"; the database was created with
funding from NSF EIA-0196217; converted as ../shared/data/cmu_salsa/SOURCES.md says), 120 Hz.
Frames EXCERPT_S (5.50-7.10 s) of the take: salsa steps after a spin, no capture glitch in
the window (the spin itself, 11.8 rad/s at 5.0 s, loses the laser follower: a break noted in
docs/CONTROL.md, not this file's subject). Before them the dancer stands for LEAD_S and sets off over SET_OFF_S, his velocity
and yaw rate rising from zero to the recording's along a quintic smoothstep (feet where the
excerpt has them): the robot starts beside a partner at rest, as in a dance. The file starts
at t = 0 with the pelvis at the origin. After the excerpt, the dancer's last step: over
STOP_S the pelvis' velocity and yaw rate fall to zero along a quintic smoothstep, and each
foot moves along the same smoothstep to its place beside the final pelvis (HALF_STANCE_M to
either side, at its own low height); then he stands for STAND_S, still to within the
recording's own noise (Gaussian NOISE_M on every coordinate, seed 0). Toe columns come from
the take's `_ext` file over the excerpt and follow their feet in the stop.
"""

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SHARED = HERE.parents[2].parent / "shared" / "data" / "cmu_salsa"
OUT = HERE / "salsa_leader_cmu60_04_stand.csv"
EXCERPT_S = (5.50, 7.10)  # the excerpt of take 04 [s]
LEAD_S = 1.5  # standing before he sets off (the scenarios' control starts at 1 s)
SET_OFF_S = 0.4  # setting off: from rest to the recording's velocity
STOP_S = 0.4  # the last step: from the recording's velocity to rest
STAND_S = 3.0  # standing still afterwards
HALF_STANCE_M = 0.1  # each foot's distance from the pelvis' line when standing
NOISE_M = 0.0003  # mocap noise while standing (the recording's own is of this order)


def smoothstep(s):
    """Quintic 0 -> 1 with zero first and second derivatives at both ends."""
    return s ** 3 * (10 - 15 * s + 6 * s ** 2)


def main() -> None:
    d = np.genfromtxt(SHARED / "salsa_leader_cmu60_04_ext.csv", delimiter=",", names=True)
    keep = (d["t"] >= EXCERPT_S[0]) & (d["t"] <= EXCERPT_S[1])
    t = d["t"][keep] - d["t"][keep][0]
    dt = float(np.median(np.diff(t)))
    P = lambda name: np.column_stack([d[f"{name}_{c}"][keep] for c in "xyz"])
    pelvis, yaw = P("pelvis"), np.unwrap(d["pelvis_yaw"][keep])
    pts = {k: P(k) for k in ("lfoot", "rfoot", "ltoe", "rtoe")}
    # setting off: a velocity v0 smoothstep(s) over SET_OFF_S ends where the excerpt starts
    v0 = (pelvis[5] - pelvis[0]) / (5 * dt)
    w0 = (yaw[5] - yaw[0]) / (5 * dt)
    n_lead, n_start = int(round(LEAD_S / dt)), int(round(SET_OFF_S / dt))
    s0 = np.arange(n_start) / n_start
    back = SET_OFF_S * (0.5 - s0 ** 4 * (2.5 - 3 * s0 + s0 ** 2))  # SET_OFF_S (1/2 - integral of smoothstep)
    p_start = pelvis[0] - np.outer(back, v0)
    p_start[:, 2] = pelvis[0, 2]
    yaw_start = yaw[0] - w0 * back
    lead = lambda a: np.repeat(a[:1], n_lead, axis=0)
    pelvis = np.vstack([lead(p_start), p_start, pelvis])
    yaw = np.r_[np.full(n_lead, yaw_start[0]), yaw_start, yaw]
    pts = {k: np.vstack([np.repeat(x[:1], n_lead + n_start, axis=0), x]) for k, x in pts.items()}
    t = np.r_[dt * np.arange(n_lead + n_start), t + dt * (n_lead + n_start)]
    origin = pelvis[0, :2].copy()
    pelvis[:, :2] -= origin
    for k in pts:
        pts[k][:, :2] -= origin
    # the last step: velocity and yaw rate at the cut (over the last 5 frames), brought to rest
    v = (pelvis[-1] - pelvis[-6]) / (5 * dt)
    w = (yaw[-1] - yaw[-6]) / (5 * dt)
    n_stop, n_stand = int(round(STOP_S / dt)), int(round(STAND_S / dt))
    s = np.arange(1, n_stop + 1) / n_stop
    # displacement of a velocity v (1 - smoothstep(s)) over STOP_S: v STOP_S (s - integral of smoothstep)
    integral = s ** 4 * (2.5 - 3 * s + s ** 2)  # d/ds = smoothstep(s)
    p_stop = pelvis[-1] + np.outer(STOP_S * (s - integral), v)
    p_stop[:, 2] = pelvis[-1, 2]
    yaw_stop = yaw[-1] + w * STOP_S * (s - integral)
    final_xy, final_yaw = p_stop[-1, :2], yaw_stop[-1]
    left = np.array([-np.sin(final_yaw), np.cos(final_yaw)])
    blend = smoothstep(s)[:, None]
    stop = {}
    for side, sign in (("l", 1.0), ("r", -1.0)):
        for part in ("foot", "toe"):
            k = side + part
            x = pts[k]
            offset = x[-1, :2] - pts[side + "foot"][-1, :2]  # the toe keeps its place on the foot
            target = np.r_[final_xy + sign * HALF_STANCE_M * left + offset, np.percentile(x[:, 2], 5)]
            stop[k] = x[-1] + blend * (target - x[-1])
    t_all = np.r_[t, t[-1] + dt * np.arange(1, n_stop + n_stand + 1)]
    hold = lambda a: np.repeat(a[-1:], n_stand, axis=0)
    pelvis_all = np.vstack([pelvis, p_stop, hold(p_stop)])
    yaw_all = np.r_[yaw, yaw_stop, np.full(n_stand, final_yaw)]
    pts_all = {k: np.vstack([pts[k], stop[k], hold(stop[k])]) for k in pts}
    rng = np.random.default_rng(0)
    tail = slice(len(t), None)
    pelvis_all[tail] += rng.normal(0.0, NOISE_M, pelvis_all[tail].shape)
    for k in pts_all:
        pts_all[k][tail] += rng.normal(0.0, NOISE_M, pts_all[k][tail].shape)
    import sys
    sys.path.insert(0, str(HERE.parents[2]))
    from diagrams.trajectory_csv import write_trajectory_csv

    write_trajectory_csv(OUT, t_all, pelvis_all, yaw_all, pts_all["lfoot"], pts_all["rfoot"],
                         ltoe=pts_all["ltoe"], rtoe=pts_all["rtoe"])
    print(f"wrote {OUT}: {len(t_all)} rows, last step ends at {t[-1] + STOP_S:.3f} s")


if __name__ == "__main__":
    main()
