# Simulation, velocity-level MPC (paper Sect. V-A; Tables III-IV).
dancer: {m: 55.0, m_s: 10.0, I: 2.5, z_c: 0.9}      # Table III
sensor:
  kind: mocap
  period_s: 0.01
controller:
  # Not the paper's MPC (Sect. IV-V: `--set controller.profile=paper` runs it, the README's
  # tables show both): the robust profile, the default of every shipped scenario since the
  # paper's nearly greedy weights swing on real dancers (docs/CONTROL.md, real motion).
  profile: robust
  kind: velocity
  N: 10                                             # Table III
  dt: 0.01                                          # Table III
  d: 0.3                                            # Table III
  v_max: [1.5, 1.5, 180.0]                          # Table IV (m/s, m/s, deg/s)
  a_max: [3.0, 3.0, 360.0]                          # Table IV
  j_max: [105.0, 105.0, 25200.0]                    # Table IV
  use_jerk: true
robot:
  initial_pose: [0.32, -0.03, 3.0]                  # 3.6 cm and 3 deg off the target, as in Fig. 3
  servo_lag_s: 0.0
sim:
  duration_s: 20.0
  control_start_s: 1.0
  # The ideal velocity base (servo_lag_s 0) integrates pose' = u, u constant between the
  # controller's events, at which every step ends: explicit Euler is exact (to rounding) and
  # costs one derivative a step (error-controlled RK3: three). tests/test_integration_exactness.py.
  simulator: {integration_scheme: explicit_euler, max_step_size: 0.01, use_error_control: false, accuracy: 0.0001}
