# PIREM-iLQR (closed-loop; thesis Algorithm 4, section 2.6) on the 1D ball and plate
# (thesis 3.2, table 3.5) with the PyBullet sponge ball.
# Init: iLQR on the approximate model (rolling without slipping, quadratic cost
# ilqr.model_cost = the cost of experiments/ball_plate_1d_sponge/ilqr.yaml) gives x^a, u^a, K^a;
# the first real rollout executes u^a + K^a (x - x^a) (= the ilqr experiment, which ended
# ~0.16 m off, 6.3 cm since the plate fix below; its velocity is the difference estimate).
# Then per iteration: residual GP on [x^a, u^a, Delta x, Delta u] ->
# Delta x' - Delta x, belief-space iLQR on the residual system with the expected
# saturating cost of x^a + Delta x (moving target, eq. 2.67).
# Tuned on seeds 0-2 (earlier position-only success rule): the residual GP needs the approximate model's linearisation as prior
# mean (gp.residual_prior: model, not in the thesis) -- with the thesis' zero prior the
# plans after one rollout mostly overshot (presumably the residual system then predicts no
# response to Delta u away from the data): 8, 3 and 4 rollouts; with it 2, 2 and 4.  Weights
# ask for the ball at rest on a level plate (with weights [1, 0.1, 0] seed 0 "succeeded"
# with the ball rolling through the centre at 0.35 m/s and the plate at 4 deg).
# Velocity: a constant-velocity Kalman filter on the measured positions (velocity_estimate:
# kalman).  With the thesis' difference of 2 mm-noise positions (~0.11 m/s std) the feedback
# K^a saturated the controls on about half of the steps.  Success: the true state at rest
# (last 5 steps within 5 cm, last step within 5 cm/s): seed 0 in 3 rollouts (the default-suite test).
# Since the plate is effectively immovable for soft balls (plant.SOFT_PLATE_MASS_SCALE, the
# sideways-drift fix) the sponge no longer sticks at 0.6 m up to ~5.8 deg: seed 0 succeeds in
# the first rollout (ending 0.8 cm off), seeds 1-4 in 6, 1, 7 and more than 10; not retuned.
# State [x, vx, theta_x] (m, m/s, rad), control = change of tilt per step,
# |u| <= 6 deg/s * dt (u_max left to the system default).
#
# Horizon: 160 steps at 40 Hz (4.0 s) as in ilqr.yaml -- the thesis' 100 steps cannot
# bring the ball from 0.60 m to rest at the centre at 6 deg/s (see the comments there and
# benchmarks/feasibility.py).
name: ball-plate-1d-sponge-pirem-ilqr-closed
seed: 0
algorithm: pirem-ilqr-closed
system:
  kind: ball_plate
  dims: 1
  approx_model: rolling
  rate_limit_deg_s: 6.0
  ball: sponge
  ball_radius: 0.10
  mount: plate
  plate_half_extent: 1.0
  fence_height: 0.05
  actuator: {lag_s: 0.05, delay_steps: 0}
  position_noise_std: 0.002
  velocity_estimate: kalman
  kalman_accel_std: 0.5
  physics_hz: 1000
dt: 0.025
horizon: 160
start: {mean: [0.60, 0.0, 0.0], std: 0.0}
target: [0.0, 0.0, 0.0]
cost:
  kind: saturating
  width: 0.25
  weights: [1.0, 1.0, 10.0]          # x, vx, theta: centre, at rest, plate level
  variance_weight: 0.0
  control_weight: 0.01
ilqr:
  max_iter: 200
  tol: 1.0e-9
  grad_tol: 1.0e-9
  reg_init: 1.0e-6
  reg_min: 1.0e-9
  model_cost: {kind: quadratic, Q: [0.0, 0.0, 0.0], R: [1000.0], Qf: [10000.0, 1000.0, 1000.0]}
  belief_max_iter: 40
  belief_tol: 1.0e-4
  belief_alphas: [1.0, 0.5, 0.25, 0.1]
  belief_feedback: true
# 160 points per rollout: exact GP for the first two rollouts, FITC with 100 pseudo-inputs
# from the third on (keeps one policy search at ~5-20 s).
gp: {restarts: 0, max_iter: 200, sparse_above: 400, n_inducing: 100, residual_prior: model}
stop:
  max_rollouts: 10
  success: {last_steps: 5, dims: [0], tolerance: 0.05, final_dims: [1], final_tolerance: 0.05}   # at rest: last 5 steps within 5 cm, last step within 5 cm/s (true state)
