# Simulation in hold: sim-velocity with the partners joined by the arms.
# The hold is a spring-damper between the leader's hand and the robot's (systems/hold.py: stiffness,
# damping and their sources); the synthetic leader feels it (systems/reactive_leader.py:
# the hold's wrench is the f of model (2), his balance control keeps him to his plan); the
# robot's force sensor is an ATI Mini45 (systems/ft_sensor.py).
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
  force: none                                       # the paper's follower; cost (force-aware) | cost_predicted | admittance | cost_admittance | estimator | observer (docs/HOLD.md)
robot:
  # In hold from the start: the partners take the hold before the music, so the robot starts
  # on the target p_h(0) (the leader at the origin facing +x) with the hold at rest.
  initial_pose: [0.3, 0.0, 0.0]
  servo_lag_s: 0.0
hold:
  enabled: true
  stiffness_n_per_m: 300.0                          # Mussa-Ivaldi et al. 1985; Tsuji et al. 1995 (100-1000)
  damping_n_s_per_m: 15.0                           # Tsuji et al. 1995 (5-40)
  leader_hand_m: [0.25, -0.10]                      # closed hold: in front of his chest, to his right
sim:
  duration_s: 20.0
  control_start_s: 1.0
  # As sim-velocity: the ideal velocity base is integrated exactly by explicit Euler.
  simulator: {integration_scheme: explicit_euler, max_step_size: 0.01, use_error_control: false, accuracy: 0.0001}
