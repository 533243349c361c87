# closed-loop PIREM-iLQR (thesis Algorithm 4, section 2.6) on the KUKA-held plate with the water-filled bouncy ball (an elastic 0.2 kg shell around 0.8 kg of liquid that does not spin with it and sloshes)
# (thesis 3.2.2-3.2.3, figs. 3.7-3.12: the real-robot study).  Generated with the other robot specs
# from the 1D rigid-plate spec; they differ only in the ball and the algorithm.
# Setting: the plate and its fence are fixed links of PyBullet's KUKA iiwa, tilted about x by
# inverse kinematics and joint position control (the arm's own lag, lag_s: 0.1 sets its gain) after
# a pure command delay of 4 control steps (0.1 s) standing in for the robot's impedance controller
# (fig. 3.9: the real tilt follows the command visibly later).  Plate half side 0.5 m (a plate an
# arm can carry) with a 10 cm barrier (a 5 cm fence let fast balls jump off), start 0.30 m,
# 160 steps at 40 Hz (4.0 s), 6 deg/s.
# Approximate model: tanh friction with a 3 deg rolling threshold (thesis fig. 3.3) and a rolling
# resistance of 1 deg once the ball moves (system.friction_kinetic_deg; the thesis' model takes it
# equal to the threshold).  Set down on the tilted KUKA plate the sponge accelerates at 1.00, 0.61
# and 0.55 times 5/7 g sin(theta) at 2, 4 and 6 deg (0-2.7 deg of resistance), where the thesis'
# model gives 0, 0.25 and 0.50; with it closed-loop PIREM-iLQR seed 0 missed in 10 rollouts, with
# 1 deg it succeeded in 4.  At rest below the threshold the model has no gradient in the tilt, so
# iLQR starts from a ramp towards the centre (ilqr.init_control: -0.0013 rad per step, half the
# rate limit); from zero it stops at once.
# After each iteration the policy runs 7 more times (stop.evaluation_episodes, fig. 3.8), stored
# as kind eval and never training data.
# Start: placed by hand, N(0.30 m, 1 cm).  Success: the policy holds -- at least 6 of 7
# evaluation episodes from fresh start draws (never trained on) end with the true state at rest
# at the centre (last 5 steps within 5 cm, last step within 5 cm/s; stop.success.judged_by:
# hold); the training rollout's own test (the thesis' criterion) is reported beside it.
name: robot-water-pirem-ilqr-closed
seed: 0
algorithm: pirem-ilqr-closed
system:
  kind: ball_plate
  dims: 1
  approx_model: tanh_friction   # thesis fig. 3.3 (3 deg rolling threshold)
  friction_kinetic_deg: 1.0      # a moving ball's rolling resistance (see above)
  rate_limit_deg_s: 6.0          # thesis value
  ball: water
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
  width: 0.25
  weights: [1.0, 1.0, 10.0]
  variance_weight: 0.0
  # the objective is the hold test: the last 20 states (0.5 s) weigh 10 (as on the plate)
  final_weight: 10.0
  final_steps: 20
  control_weight: 0.01
ilqr:
  max_iter: 200                  # approximate-model plan
  init_control: -0.0013          # a ramp towards the centre (see above)
  tol: 1.0e-9
  grad_tol: 1.0e-9
  reg_init: 1.0e-6
  reg_min: 1.0e-9
  model_cost: {kind: quadratic, Q: [0.0, 0.0, 0.0], R: [1000.0], Qf: [10000.0, 1000.0, 1000.0]}
  belief_max_iter: 40            # residual belief-space iLQR
  belief_tol: 1.0e-4
  belief_alphas: [1.0, 0.5, 0.25, 0.1]
  belief_feedback: true
  # trust region around the previous plan (the model plan at first; not in the thesis): without
  # it the first residual search on the 2D plate (seed 3) rushed the ball past its data and never recovered
  belief_proximal_weight: 1.0e+5
gp:
  restarts: 0
  max_iter: 200
  sparse_above: 400      # FITC with 100 pseudo-inputs above 400 points: flat cost per rollout
  n_inducing: 100
  fit_points: 500        # FITC optimised on at most 500 random points: a fit time that stays flat
  residual_prior: model  # the model's linearisation as the residual's prior mean (not in the thesis)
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
