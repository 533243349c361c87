# Control study: the rigid ball, whose rolling the approximate model describes exactly (a PIREM
# variant that succeeds with its first, model-only plan learns nothing: the report says so).
# Start spread and success rule as experiments/ball_plate_2d/ (the policy holds).
# PILCO (thesis Algorithm 1, section 2.2) on the 2D ball and plate, rigid ball (thesis 3.2.1, tables 3.3/3.4).
# Setting: PyBullet plate with a rigid ball of radius 10 cm, approximate model rolling
# without slipping (a = 5/7 g sin theta, eq. 3.5), 40 Hz, tilt rate limited to 6 deg/s,
# start (0.60, 0.70) m, target the centre at rest with the plate level.
# State [x, y, vx, vy, theta_x, theta_y]; control = change of tilt per step, |u| <= 6 deg/s * dt.
# Horizon: 160 steps (4.0 s).  The thesis' 100 steps cannot bring the ball from 0.70 m to
# rest at the centre at 6 deg/s (jerk-limited: rest to rest with the plate level at both ends
# reaches J T^3 / 32 = 0.36 m in 2.5 s; benchmarks/feasibility.py), 125 steps is the bare
# minimum for the rolling model, 160 steps leaves margin.
# Velocity: a constant-ACCELERATION Kalman filter on the measured position (velocity_estimate:
# kalman_ca) -- the thesis' difference of 2 mm-noise positions gives ~0.11 m/s of velocity
# noise, which saturates the feedback (the plain difference: velocity_estimate: difference);
# the constant-velocity filter of the other plate specs (kalman) trails the rolling ball by
# 0.017 m/s, and the GP, which learns the dynamics of that estimate, mispredicted the approach
# (the ball stopped 7-8 cm out where the plan had it at 3-4 cm); with it no seed succeeded (README).
# Success (thesis tables 3.4): the TRUE state at rest at the centre -- the last 5 steps
# within 5 cm on every position coordinate and the last step within 5 cm/s on every
# velocity coordinate.
# Fence contact: transitions in contact with the fence, and the 24 steps the constant-
# acceleration filter needs to settle after the bounce, stay out of the GP
# (gp.contact_margin_steps: auto); the snapshot lists them.
# Policy: one RBF output per plate axis, each reading only its axis' states
# (policy.input_groups; not in the thesis): with every control reading all six states the
# search settled for the ball at rest or crawling 4-8 cm off on three seeds of five (README).
name: ball-plate-2d-rigid-pilco
seed: 0
algorithm: pilco
system:
  kind: ball_plate
  dims: 2
  approx_model: rolling          # the Bullet experiments of the thesis used the rolling model
  rate_limit_deg_s: 6.0          # thesis value
  ball: rigid
  ball_radius: 0.10
  mount: plate
  plate_half_extent: 1.0
  fence_height: 0.05
  actuator: {lag_s: 0.0, delay_steps: 0}   # the plate follows its command at once, as in the thesis' Bullet study (the robot study has the arm's lag)
  position_noise_std: 0.002      # depth-camera noise on the ball position [m]
  velocity_estimate: kalman_ca
  kalman_jerk_std: 1.0           # white-noise jerk [m/s^3]; the rolling ball's at 6 deg/s is 0.73
  physics_hz: 1000
dt: 0.025                        # 40 Hz control
horizon: 160                     # 4.0 s (thesis: 100 steps, infeasible, see above)
start: {mean: [0.60, 0.70, 0.0, 0.0, 0.0, 0.0], std: [0.01, 0.01, 0.0, 0.0, 0.0, 0.0]}   # a ball placed by hand: 1 cm
target: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # centre, at rest, plate level
cost:
  kind: saturating
  width: 0.5
  final_weight: 30.0             # the ball at rest at the end (not in the thesis)
  weights: [1.0, 1.0, 1.0, 1.0, 10.0, 10.0]   # position, velocity, tilt: centre, at rest, plate level
gp:
  restarts: 0
  max_iter: 200
  sparse_above: 200      # FITC above 200 points: flat cost per rollout; 50 pseudo-inputs: a
  n_inducing: 50         # quicker search and fewer rollouts than 100 (README, uniform random levels: 6, x, 6, 9, 5 against 7, x, 10, 9, 4)
  fit_points: 480        # FITC's hyperparameters fitted on 480 random points (the predictor uses all)
  contact_margin_steps: auto
  # per output its physical inputs, per plate axis (the axes are nearly decoupled; the
  # reference PILCO code's per-output input lists): dx <- vx; dvx <- vx, theta_x, u_x;
  # dtheta_x <- theta_x, u_x; the same for y
  input_groups:
    - {states: [0], inputs: [2]}
    - {states: [1], inputs: [3]}
    - {states: [2], inputs: [2, 4], controls: [0]}
    - {states: [3], inputs: [3, 5], controls: [1]}
    - {states: [4], inputs: [4], controls: [0]}
    - {states: [5], inputs: [5], controls: [1]}
# one search from a fresh random policy beside the warm-started one, the better kept: without
# it two seeds of five held a warm-started constant tilt that rolls the ball through the
# centre for the whole run (predicted cost 111 of 190, where a fresh search reached 83)
policy:
  kind: rbf
  n_basis: 20
  max_iter: 50
  restarts: 1
  search_workers: 2      # the two searches at once in two processes (same results, half the wall time)
  input_groups:          # tilt about x from [x, vx, theta_x], tilt about y from [y, vy, theta_y]
    - {controls: [0], states: [0, 2, 4]}
    - {controls: [1], states: [1, 3, 5]}
stop:
  evaluation_episodes: 7      # thesis fig. 3.8: 7 executions of each policy
  evaluation_workers: 2       # run at once, bit for bit the episodes run in turn
  max_rollouts: 10
  initial_random_rollouts: 1
  # the random rollout's levels +-u_max with random signs, held 0.5 s (not in the thesis): a spread
  # of the tilt 1.7 times that of uniform levels, so both axes are excited before the ball reaches a
  # fence; with uniform levels seed 1's random rollout hit the y fence after 50 steps having barely
  # tilted about x, the GP never learned the x axis and the ball stayed at x = 0.60 m (README)
  random_levels: extremes
  success: {judged_by: hold, last_steps: 5, dims: [0, 1], tolerance: 0.05, final_dims: [2, 3], final_tolerance: 0.05}
