# Pendulum swing-up with PIREM (thesis Algorithm 2, section 3.1).
# Init: an RBF policy pi^a for the approximate model (friction 0.1), seeded by iLQR and
# refined on deterministic model rollouts; pi^a is executed first.  Then: GP on the
# residuals w.r.t. the nominal approximate trajectory (inputs [x^a, u^a, dx, du],
# targets dx_{t+1} - dx_t), expected saturating cost of x^a + dx by moment matching,
# L-BFGS on the residual RBF policy, u = u_max sigma(p^a_t + pi~_r(x - x^a_t)).
extends: _base.yaml
name: pendulum-pirem
algorithm: pirem
system:
  measurement_noise_std: 0.0
cost:                        # 1 - exp(-d^2 / (2 width^2)) on [dtheta, sin theta, cos theta]
  kind: saturating
  width: 0.5                 # PILCO's pendulum cost width
  weights: [0.0, 1.0]        # dtheta free; the angle weight acts on (sin, cos): tip distance
ilqr: {max_iter: 30, tol: 1.0e-4}     # iLQR seed of the approximate-model policy
gp: {restarts: 1, max_iter: 100, sparse_above: 400, n_inducing: 100}
# restarts (not in the thesis): both policy searches run from 1 + 2 draws and the lowest cost wins:
# the approximate-model policy from three draws of centres on the iLQR swing-up (with one draw
# seeds 3, 4 and 8 kept a policy that spins through upright on the model, a nominal no residual
# recovers: seed 3 never held), the residual search from the warm start and two fresh random
# residual policies.  Seeds 0-4: 5, 4, 4, 3, 4 rollouts (one draw: 1, 4, 1, x, 6); docs/pendulum-study.md.
policy: {kind: rbf, n_basis: 15, max_iter: 30, approx_max_iter: 40, restarts: 2}
stop:
  max_rollouts: 10
  initial_random_rollouts: 1
