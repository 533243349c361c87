# A 12-step closed-loop PIREM-iLQR run on the KUKA mount with a rigid ball (tests of the live
# view and the arm in the scene: a model plan, then one GP fit and residual belief plan).
name: kuka-tiny
seed: 0
algorithm: pirem-ilqr-closed
system:
  kind: ball_plate
  dims: 1
  approx_model: tanh_friction
  friction_kinetic_deg: 1.0
  rate_limit_deg_s: 6.0
  ball: rigid
  ball_radius: 0.05
  mount: kuka
  plate_half_extent: 0.5
  fence_height: 0.1
  actuator:
    lag_s: 0.1
    delay_steps: 4
  position_noise_std: 0.002
  velocity_estimate: kalman
  kalman_accel_std: 0.5
  physics_hz: 1000
dt: 0.025
horizon: 12
start:
  mean:
  - 0.2
  - 0.0
  - 0.0
  std: 0.0
target:
- 0.0
- 0.0
- 0.0
cost:
  kind: saturating
  width: 0.25
  weights:
  - 1.0
  - 1.0
  - 10.0
  variance_weight: 0.0
  control_weight: 0.01
ilqr:
  max_iter: 200
  init_control: -0.0013
  tol: 1.0e-09
  grad_tol: 1.0e-09
  reg_init: 1.0e-06
  reg_min: 1.0e-09
  model_cost:
    kind: quadratic
    Q:
    - 0.0
    - 0.0
    - 0.0
    R:
    - 1000.0
    Qf:
    - 10000.0
    - 1000.0
    - 1000.0
  belief_max_iter: 5
  belief_tol: 0.0001
  belief_alphas:
  - 1.0
  - 0.5
  - 0.25
  - 0.1
  belief_feedback: true
  belief_proximal_weight: 100000.0
gp:
  restarts: 0
  max_iter: 30
  sparse_above: 400
  n_inducing: 100
  fit_points: 500
  residual_prior: model
  input_groups:
  - states:
    - 0
    inputs:
    - 1
  - states:
    - 1
    inputs:
    - 1
    - 2
    controls:
    - 0
  - states:
    - 2
    inputs:
    - 2
    controls:
    - 0
stop:
  max_rollouts: 2
  evaluation_episodes: 1
  success:
    last_steps: 5
    dims:
    - 0
    tolerance: 0.05
    final_dims:
    - 1
    final_tolerance: 0.05
