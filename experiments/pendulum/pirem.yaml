# Pendulum swing-up with PIREM (thesis Algorithm 2, section 3.1).
# Init: an RBF policy pi^a for the approximate model (friction 0.1), seeded by iLQR and
# refined on deterministic model rollouts; pi^a is executed first.  Then: GP on the
# residuals w.r.t. the nominal approximate trajectory (inputs [x^a, u^a, dx, du],
# targets dx_{t+1} - dx_t), expected saturating cost of x^a + dx by moment matching,
# L-BFGS on the residual RBF policy, u = u_max sigma(p^a_t + pi~_r(x - x^a_t)).
name: pendulum-pirem
seed: 0
algorithm: pirem
system:
  kind: pendulum
  real: {friction: 0.7}      # the "real" system
  approx: {friction: 0.1}    # the approximate model PIREM plans on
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
ilqr: {max_iter: 30, tol: 1.0e-4}     # iLQR seed of the approximate-model policy
gp: {restarts: 1, max_iter: 100, sparse_above: 400, n_inducing: 100}
policy: {kind: rbf, n_basis: 15, max_iter: 30, approx_max_iter: 40}
stop:
  evaluation_episodes: 7        # fresh episodes from the start distribution, never trained on
  evaluation_workers: 2         # run at once, bit for bit the episodes run in turn
  max_rollouts: 10
  initial_random_rollouts: 1
  success: {judged_by: hold, last_steps: 5, dims: [1], tolerance: 0.2}   # the policy holds: 6 of 7 evaluation episodes upright for the last 0.5 s (true state)
