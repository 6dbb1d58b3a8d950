# Experiment, velocity-level MPC (paper Sect. VI-A) in a room: experiment-velocity with walls, a table and a passer-by.
#
# Every setting but `sensor.lrf.room` is experiment-velocity's, copied below with its comments
# (scenario files do not inherit; tests/test_room.py checks that the two agree). The paper's
# laboratory is not described; this room is a dance studio's corner around the dance's path
# (the leader's waist, feet and tracked frame p_h over 30 s, seeds 0 and 5: x -0.06 .. 1.54 m,
# y -0.89 .. 1.18 m), so that the scanners, which look back at the leader over 240 deg, see
# more than him:
#   - two walls meeting at (-2.0, -2.6) m, 3 m high (seen by all four scanners): the west one
#     along x = -2.0 m, 1.94 m from the path at its nearest, behind the leader while he faces
#     +x (the first 9 s), so that the waist scanners see it around him; the south one along
#     y = -2.6 m, 1.72 m from the path, with a 0.9 m doorway at x = -1.1 .. -0.2 m;
#   - a 1.2 x 0.6 m side table at (-1.0, 1.3) m turned 45 deg, its 0.75 m top above the leg
#     scanners and below the waist scanners: the leg scanners see its four 25 mm legs,
#     1.20 - 1.88 m from the path (four thin "legs" that are not the leader's), the waist
#     scanners nothing of it;
#   - one passer-by, at 1.2 m/s and 1.8 steps/s, who comes in by the doorway and walks
#     north-east through the partners: he crosses the line from the robot to the leader at
#     t ~ 10 s (seeds 0 and 5), hiding the leader from the scanners and standing in their view
#     as a second person; in the room from 7.3 to 16.0 s, beyond the scanners' 5.6 m range at
#     the end. (No one fits between partners in hold 0.45 m apart: for about a third of a
#     second his outline overlaps the leader's and the robot's; the crossing is the worst case
#     of something cutting the scanners' view, not a walk that could happen.)
#
# experiment-velocity.yaml:
# Experiment, velocity-level MPC (paper Sect. VI-A): the Tohoku PBDR with laser scanners.
#
# What Sect. VI fixes: the sensing (2 LRFs on the waist, 2 on the legs, 28 ms output
# period), dt = 0.028 s and N = 4 (preview T = N dt ~ 0.1 s as in simulation), d = 0.45 m.
# What the text lost: the velocity-level bounds (the equation after "have been set to:" is
# missing). Chosen here, see `controller` below.
dancer: {m: 55.0, m_s: 10.0, I: 2.5, z_c: 0.9}      # Table III: the estimator's nominal model
leader:
  # The leader dances slower than the simulated 29 bpm, to what the bounds allow (the
  # paper's leader did): at 14 bars/min and 0.30 m steps the tracked frame p_h (d = 0.45 m)
  # peaks at ~0.6 m/s per axis, ~55 deg/s and ~1.4 m/s^2 (its turns are the figures' own).
  tempo_bpm: 14.0
  step_length_m: 0.30
sensor:
  kind: lrf_scan
  period_s: 0.028                                   # UBG-04LX-F01 scan time; Sect. VI "28 ms"
  offset_s: 0.0
  lrf:
    # Default mounts (2 waist scanners at (-0.08, +-0.12) m, 2 leg scanners at (0, +-0.22) m,
    # all looking at the leader), ANSUR II leader, datasheet range noise and drop-outs.
    # The per-scan waist fit is noisy in heading (~1.7 deg RMS at d = 0.45 m: the visible
    # front arc of a nearly round section), which moves p_h by ~1.3 cm at d = 0.45 m; the
    # perception smooths the fitted pose with a constant-velocity Kalman filter whose white
    # acceleration (1.5 m/s^2, 100 deg/s^2) is the leader's own at this tempo.
    waist_filter_accel_std: [1.5, 1.5, 100.0]
    # The one constant-velocity model: with experiment-velocity's still model the passer-by's
    # occlusion costs seed 0 2.54 cm of mean error against 1.83 (docs/CONTROL.md section 7).
    waist_filter_still_speed_std: [0.0, 0.0, 0.0]
    room:
      walls:
        - {start_m: [-2.0, -2.6], end_m: [-2.0, 3.0], height_m: 3.0}    # west, behind the leader at the start
        - {start_m: [-2.0, -2.6], end_m: [-1.1, -2.6], height_m: 3.0}   # south, west of the doorway
        - {start_m: [-0.2, -2.6], end_m: [3.5, -2.6], height_m: 3.0}    # south, east of the doorway
      tables:
        - {center_m: [-1.0, 1.3], yaw_deg: 45.0, length_m: 1.2, width_m: 0.6, top_height_m: 0.75,
           top_thickness_m: 0.03, leg_diameter_m: 0.025, leg_inset_m: 0.05}
      passers:
        # through the doorway at (-0.64, -2.6) m at t = 7.9 s, across the robot-leader line at
        # (0.68, -0.43) m at t = 10.0 s (the partners' midpoint then), out of range at the end
        - {start_m: [-1.0, -3.2], end_m: [4.4, 5.7], start_s: 7.3, speed_mps: 1.2, cadence_steps_per_s: 1.8}
estimator:
  # The pose filter's measurement noise: the perception's (smoothed) waist fit, ~2 mm and
  # ~0.8 deg RMS, not the motion capture's 0.1 mm / 0.03 deg of the default.
  pose_filter_noise_std: [0.002, 0.002, 0.8]        # m, m, deg
  # With that noise the default heading jerk (115 deg/s^3) makes the filter lag the onset of
  # a turn by several degrees, and the MPC, seeing the robot "ahead" of the lagging target,
  # brakes the turn: heading-error peaks of 12-14 deg on seeds 1-4. 500 deg/s^3 (the leader's
  # turn onsets reach a few thousand): worst 8.5 deg on the same seeds (xy jerk kept: 15 m/s^3
  # was no better).
  pose_filter_jerk_std: [5.0, 5.0, 500.0]           # m/s^3, m/s^3, deg/s^3
  # Phase detection on the perception's leg tracks (~1 mm RMS per scan at 36 Hz, against
  # the mocap's 0.2 mm at 100 Hz that the defaults are set for): with the defaults (0.05 /
  # 0.035 m/s, 12 Hz) the estimated phase toggled ~10x as often as the truth (agreement 0.45);
  # 0.15 / 0.08 m/s at 8 Hz toggles as often as the truth and agrees on 0.83 (seeds 1-4).
  swing_speed_on_mps: 0.15
  swing_speed_off_mps: 0.08
  phase_cutoff_hz: 8.0
  # The rhythm's lift-off dates swings from 1-4 mm of foot displacement: set for the
  # mocap feet (0.2 mm noise), not evaluated on these leg tracks (~1 mm per scan).
  lift_off_from_rhythm: false
controller:
  # Not the paper's MPC (Sect. IV-V: profile paper): the robust profile, chosen by the numbers
  # (docs/CONTROL.md: experiment_table and the fault matrix, both profiles).
  profile: robust
  kind: velocity
  N: 4                                              # Sect. VI
  dt: 0.028                                         # Sect. VI
  d: 0.45                                           # Sect. VI
  # Bounds: tighter than simulation's Table IV (1.5, 3, 105 m/s.. and 180, 360, 25200 deg..)
  # "for safety reasons" (Sect. VI-A), looser than the acceleration experiment's (0.2, 0.7,
  # 35; 23, 46, 2005), which Sect. VI-B calls "more strict than those used in the
  # velocity-level control experiment". A lab putting a 100 kg base next to a person would
  # cap it near a brisk walking pace: 0.8 m/s is below the 1 m/s that is commonly taken as
  # the limit of a collaborative mobile platform near people, and 90 deg/s is a quarter turn
  # a second (a waltz natural turn is 3/8 turn a bar). Accelerations of 2 m/s^2 (0.2 g) keep
  # a standing partner in hold without a jolt, and 240 deg/s^2 is the same 2 m/s^2 at the
  # hold's ~0.48 m radius (at 180 deg/s^2 the heading error peaked at 12-15 deg on seeds 1-4);
  # jerk 60 m/s^3 still lets the acceleration change sign within two periods at that level
  # (2 * 2 / (2 * 0.028) ~ 70), which keeps the MPC reactive; 12000 deg/s^3 does the same
  # for the heading (2 * 240 / (2 * 0.028) ~ 8600, with margin).
  v_max: [0.8, 0.8, 90.0]                           # m/s, m/s, deg/s
  a_max: [2.0, 2.0, 240.0]                          # m/s^2, m/s^2, deg/s^2
  j_max: [60.0, 60.0, 12000.0]                      # m/s^3, m/s^3, deg/s^3
  use_jerk: true
  # Sect. VII's smoothing term (weight on the squared commanded acceleration, here the finite
  # difference of the velocity commands). With the paper's pure tracking cost (accel_cost 0)
  # the MPC is dead-beat: any target noise above a_max dt^2 ~ 1.6 mm saturates the
  # acceleration, and against the 40 ms servo lag (which the MPC does not model) the loop
  # settles into a bang-bang limit cycle of 10-20 cm (measured on seeds 1-4, 30 s, an earlier
  # estimator: worst max 21.9 cm, 13.9 deg; acceleration saturated 76 % of the time). 1e-4
  # cuts the saturation to ~35 %. With every setting of this file, 30 s, seeds 1-4 and 6-9
  # (not the acceptance seeds 0 and 5): worst mean 3.3 cm, max 15.4 cm, 2.1 deg, 11.3 deg.
  accel_cost: 0.0001
robot:
  # Near its target at the start (p_h = (0.45, -0.007, 0) for the leader at the origin):
  # 3 cm and 3 deg off, as when the partners take hold.
  initial_pose: [0.47, -0.03, 3.0]
  # First-order velocity servo. The base's wheel velocity loops run at 1 kHz, but a loop's
  # rate is not its bandwidth: a ~100 kg omnidirectional base with current limits and the
  # conservative gains of a robot carrying a person's hand closes its velocity loop at about
  # 4 Hz, i.e. tau = 1 / (2 pi 4 Hz) ~ 40 ms (30-60 ms for 3-5 Hz). It is why Sect. VI-A
  # sees the robot's acceleration exceed the nominal bounds now and then.
  servo_lag_s: 0.04
sim:
  duration_s: 30.0
  control_start_s: 1.0
  # The 40 ms servo lag (v' = (u - v) / tau) has no exact fixed-step scheme: error-controlled
  # RK3 (checked against the matrix exponential in tests/test_integration_exactness.py).
  simulator: {integration_scheme: runge_kutta3, max_step_size: 0.01, use_error_control: true, accuracy: 0.0001}
hil:
  # The LRF world casts 4 x 682 beams a scan and integrates the lagged base with RK3: ticking
  # every 0.2 ms (the default, made for 10 ms periods) it ran at 1.1x real time while its
  # watchdog braked (before the first command) and 1.3x followed, so a hiccup left its scans
  # 70-220 ms late for the rest of a `pbdr hil` run (4 of 6 runs); every 1 ms it runs at 3.3-
  # 3.8x followed (`python benchmarks/bench_world_speed.py`, BENCHMARKS.md "Fourth pass",
  # "Fifth pass") and takes a command in within 1 ms of its arrival, 4% of the 28 ms period.
  poll_period_s: 0.001
