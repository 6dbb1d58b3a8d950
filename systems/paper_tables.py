"""The paper's tables as data, one definition each (Buondonno et al., "A Model Predictive
Control Approach for the Partner Ballroom Dance Robot"; ../shared/paper/pbdr_mpc_paper.md).

Units are the paper's (degrees where it prints degrees); the code that uses a value converts
at its edge.
"""

# Table I: process noise standard deviations of the EKF, identified from motion capture,
# per step of 10 ms: x m, xdot m/s, y m, ydot m/s, theta deg, thetadot deg/s.
TABLE_I_PROCESS_STD = (0.0040, 0.0216, 0.0016, 0.0198, 4.1196, 10.3591)
TABLE_I_UNITS = ("m", "m/s", "m", "m/s", "deg", "deg/s")

# Table II: RMSE of the predicted waist position [m] and heading [deg] at the horizons [s].
TABLE_II_PREDICTION_RMSE = {
    "horizons_s": [0.1, 0.2, 0.3],
    "pos_rmse_m": [0.0101, 0.0416, 0.0994],
    "ang_rmse_deg": [1.5413, 6.0275, 13.688],
}
