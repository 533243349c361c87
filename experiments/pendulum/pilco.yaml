# Pendulum swing-up with PILCO (thesis Algorithm 1, section 3.1).
# Rollout 0 applies random torques; then: GP on all real transitions (inputs
# [dtheta, theta, sin theta, cos theta, u], targets x_{t+1} - x_t), expected
# saturating cost by moment matching, L-BFGS on the squashed RBF policy.
name: pendulum-pilco
seed: 0
algorithm: pilco
system:
  kind: pendulum
  real: {friction: 0.7}      # the "real" system (PILCO never sees the approximate model)
  approx: {friction: 0.1}
  measurement_noise_std: 0.0
dt: 0.1                      # s, zero-order hold
horizon: 40                  # 4 s
start: {mean: [0.0, 0.0], std: 0.1}   # [dtheta, theta], theta = 0 hanging
target: [0.0, 3.141592653589793]      # upright, at rest
u_max: [5.0]                 # N m
cost:                        # 1 - exp(-d^2 / (2 width^2)) on [dtheta, sin theta, cos theta]
  kind: saturating
  width: 0.5                 # PILCO's pendulum cost width
  weights: [0.0, 1.0]        # dtheta free; the angle weight acts on (sin, cos): tip distance
gp: {restarts: 1, max_iter: 100, sparse_above: 400, n_inducing: 100}
# 20 basis functions (PILCO's pendulum uses 50) and 50 L-BFGS iterations: the learning
# outcome is chaotic in the numerics (a 1e-12 change of the start mean moved a seed from
# 3 to 6 rollouts with 12 basis functions and 25 iterations); with these settings seeds
# 0-9 all succeed in 2-4 rollouts.
policy: {kind: rbf, n_basis: 20, max_iter: 50}
stop:
  evaluation_episodes: 7        # fresh episodes from the start distribution, never trained on
  evaluation_workers: 2         # run at once, bit for bit the episodes run in turn
  max_rollouts: 10
  initial_random_rollouts: 1
  success: {judged_by: hold, last_steps: 5, dims: [1], tolerance: 0.2}   # the policy holds: 6 of 7 evaluation episodes upright for the last 0.5 s (true state)
