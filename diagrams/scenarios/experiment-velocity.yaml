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
    # A partner who stands sways at about 1 cm/s and 1 deg/s (quiet stance: D. A. Winter,
    # Gait & Posture 3(4), 1995): a second model (systems/pose_smoother.py) averages the
    # fit's noise away while he stands (docs/CONTROL.md, real motion).
    waist_filter_still_speed_std: [0.01, 0.01, 1.0]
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
