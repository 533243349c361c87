# PILCO (thesis Algorithm 1, section 2.2) on the 1D ball and plate (thesis 3.2, table
# 3.5) with the PyBullet sponge ball.  Rollout 0 applies random tilt changes; then: GP on
# all real transitions (inputs [x, vx, theta_x, u], targets x_{t+1} - x_t), expected
# saturating cost by moment matching, L-BFGS on the squashed RBF policy (PILCO never
# sees the approximate model).
# STATUS (measured with the earlier position-only success rule): MARGINAL, 1 of 3 seeds.  Seed 0 meets the criterion only on its 10th (last
# allowed) rollout (x = 2.4 cm, 185 s policy search); seeds 1 and 2 fail: from rollout 2 or 3
# on the learned policy keeps the tilt below the sponge's ~1.5-2 deg threshold and the ball
# never leaves 0.60 m (a local optimum of the saturating cost).  The time-invariant RBF
# policy also acts on the noisy differenced velocity (~0.11 m/s std).
# State [x, vx, theta_x] (m, m/s, rad), control = change of tilt per step,
# |u| <= 6 deg/s * dt (u_max left to the system default).
# Horizon: 160 steps at 40 Hz (4.0 s) as in ilqr.yaml -- the thesis' 100 steps cannot
# bring the ball from 0.60 m to rest at the centre at 6 deg/s (see the comments there and
# benchmarks/feasibility.py).
name: ball-plate-1d-sponge-pilco
seed: 0
algorithm: pilco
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
  physics_hz: 1000
dt: 0.025
horizon: 160
start: {mean: [0.60, 0.0, 0.0], std: 0.0}
target: [0.0, 0.0, 0.0]
cost:
  kind: saturating
  width: 0.5                         # 0.25: cost ~1 from 0.6 m, the policy settled on a ball that never moved
  weights: [1.0, 1.0, 10.0]          # x, vx, theta: centre, at rest, plate level
gp: {restarts: 1, max_iter: 100, sparse_above: 400, n_inducing: 100}
policy: {kind: rbf, n_basis: 12, max_iter: 25}
stop:
  max_rollouts: 10
  initial_random_rollouts: 1
  success: {last_steps: 5, dims: [0], tolerance: 0.05, final_dims: [1], final_tolerance: 0.05}   # at rest: last 5 steps within 5 cm, last step within 5 cm/s (true state)
