# Experiment, acceleration-level MPC (paper Sect. VI-B): the Tohoku PBDR with laser scanners.
#
# Sect. VI: dt = 0.028 s (the LRFs' 28 ms output period), N = 4, d = 0.45 m. Sect. VI-B: the
# commanded acceleration is integrated into the velocity reference of the base's 1 kHz servo
# loops, under bounds "more strict than those used in the velocity-level control experiment".
dancer: {m: 55.0, m_s: 10.0, I: 2.5, z_c: 0.9}      # Table III: the estimator's nominal model
leader:
  # "It is apparent that the human is now moving quite slowly, in order to enable good
  # tracking by the PBDR" (Sect. VI-B). The heading-rate bound of 23 deg/s fixes the tempo:
  # the routine's turns scale with it (~3.5 deg/s per bar/min at d = 0.45 m), so 5.5 bars/min
  # keeps the leader below ~17 deg/s; 0.20 m steps keep p_h's forward speed within 0.2 m/s
  # (the lateral weight shift between the feet stays faster than that at any tempo: the
  # robot cannot follow it fully, it is a few cm).
  tempo_bpm: 5.5
  step_length_m: 0.20
sensor:
  kind: lrf_scan
  period_s: 0.028                                   # UBG-04LX-F01 scan time; Sect. VI "28 ms"
  offset_s: 0.0
  lrf:
    waist_filter_accel_std: [1.5, 1.5, 100.0]       # see experiment-velocity.yaml
    waist_filter_still_speed_std: [0.01, 0.01, 1.0]  # see experiment-velocity.yaml
estimator:
  pose_filter_noise_std: [0.002, 0.002, 0.8]        # m, m, deg: see experiment-velocity.yaml
  pose_filter_jerk_std: [5.0, 5.0, 500.0]           # m/s^3, m/s^3, deg/s^3: the same
  swing_speed_on_mps: 0.15                          # phase detection on LRF legs: see
  swing_speed_off_mps: 0.08                         # experiment-velocity.yaml
  phase_cutoff_hz: 8.0
  lift_off_from_rhythm: false                       # see experiment-velocity.yaml
controller:
  # Not the paper's MPC (Sect. IV-V: profile paper): the robust profile, chosen by the numbers
  # (docs/CONTROL.md: experiment_table and the fault matrix, both profiles).
  profile: robust
  kind: acceleration
  N: 4                                              # Sect. VI
  dt: 0.028                                         # Sect. VI
  d: 0.45                                           # Sect. VI
  v_max: [0.2, 0.2, 23.0]                           # Sect. VI-B (m/s, m/s, deg/s)
  a_max: [0.7, 0.7, 46.0]                           # Sect. VI-B (m/s^2, m/s^2, deg/s^2)
  j_max: [35.0, 35.0, 2005.0]                       # Sect. VI-B (m/s^3, m/s^3, deg/s^3)
  use_jerk: true
robot:
  initial_pose: [0.47, -0.03, 3.0]                  # 3 cm, 3 deg off the target at the start
  servo_lag_s: 0.04                                 # same base as experiment-velocity.yaml
sim:
  duration_s: 30.0
  control_start_s: 1.0
  # The 40 ms servo lag (v' = (v_ref - v) / tau) has no exact fixed-step scheme:
  # error-controlled RK3 (see tests/test_integration_exactness.py).
  simulator: {integration_scheme: runge_kutta3, max_step_size: 0.01, use_error_control: true, accuracy: 0.0001}
hil:
  # The LRF world casts 4 x 682 beams a scan and integrates the lagged base with RK3: ticking
  # every 0.2 ms (the default, made for 10 ms periods) it ran at 1.1x real time while its
  # watchdog braked (before the first command) and 1.3x followed, so a hiccup left its scans
  # 70-220 ms late for the rest of a `pbdr hil` run (4 of 6 runs); every 1 ms it runs at 3.3-
  # 3.8x followed (`python benchmarks/bench_world_speed.py`, BENCHMARKS.md "Fourth pass",
  # "Fifth pass") and takes a command in within 1 ms of its arrival, 4% of the 28 ms period.
  poll_period_s: 0.001
