# The robot study (thesis 3.2.2-3.2.3, figs. 3.7-3.12: the real-robot study): what every
# experiments/robot/<ball>-<algorithm>.yaml shares; the specs differ only in the ball and the algorithm.
# Setting: the plate and its fence are fixed links of PyBullet's KUKA iiwa, tilted about x by
# inverse kinematics and joint position control (the arm's own lag, lag_s: 0.1 sets its gain) after
# a pure command delay of 4 control steps (0.1 s) standing in for the robot's impedance controller
# (fig. 3.9: the real tilt follows the command visibly later).  Plate half side 0.5 m (a plate an
# arm can carry) with a 10 cm barrier (a 5 cm fence let fast balls jump off), start 0.30 m,
# 160 steps at 40 Hz (4.0 s), 6 deg/s.
# After each iteration the policy runs 7 more times (stop.evaluation_episodes, fig. 3.8), stored
# as kind eval and never training data.
# Start: placed by hand, N(0.30 m, 1 cm).  Success: the policy holds -- at least 6 of 7
# evaluation episodes from fresh start draws (never trained on) end with the true state at rest
# at the centre (last 5 steps within 5 cm, last step within 5 cm/s; stop.success.judged_by:
# hold); the training rollout's own test (the thesis' criterion) is reported beside it.
seed: 0
system:
  kind: ball_plate
  dims: 1
  approx_model: tanh_friction   # thesis fig. 3.3 (3 deg rolling threshold)
  friction_kinetic_deg: 1.0      # a moving ball's rolling resistance (why 1 deg: the PIREM-iLQR specs)
  rate_limit_deg_s: 6.0          # thesis value
  ball_radius: 0.10
  mount: kuka
  plate_half_extent: 0.5
  fence_height: 0.10
  actuator: {lag_s: 0.1, delay_steps: 4}   # arm gain; 0.1 s command delay (fig. 3.9)
  position_noise_std: 0.002      # depth-camera noise on the ball position [m]
  velocity_estimate: kalman
  kalman_accel_std: 0.5
  physics_hz: 1000
dt: 0.025                        # 40 Hz control
horizon: 160                     # 4.0 s
start: {mean: [0.30, 0.0, 0.0], std: [0.01, 0.0, 0.0]}   # a ball placed by hand: 1 cm
target: [0.0, 0.0, 0.0]   # centre, at rest, plate level
cost:
  kind: saturating
  weights: [1.0, 1.0, 10.0]
gp:
  restarts: 0
  max_iter: 200
  sparse_above: 400      # FITC with 100 pseudo-inputs above 400 points: flat cost per rollout
  n_inducing: 100
  fit_points: 500        # FITC optimised on at most 500 random points: a fit time that stays flat
  # per output its physical inputs (the reference PILCO code's per-output input lists):
  # dx <- v; dv <- v, theta, u; dtheta <- theta, u.  With every input the position GP
  # picked up a spurious dependence on x that the policy search exploited (ball to the fence)
  input_groups:
    - {states: [0], inputs: [1]}
    - {states: [1], inputs: [1, 2], controls: [0]}
    - {states: [2], inputs: [2], controls: [0]}
stop:
  max_rollouts: 10
  evaluation_episodes: 7         # fig. 3.8: 7 executions per iteration
  evaluation_workers: 2          # run at once, bit for bit the episodes run in turn
  success: {judged_by: hold, last_steps: 5, dims: [0], tolerance: 0.05, final_dims: [1], final_tolerance: 0.05}
