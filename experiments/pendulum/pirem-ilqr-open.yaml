# PIREM-iLQR (open-loop; thesis Algorithm 4, section 2.6) on the pendulum swing-up (thesis 3.1).
# Init: iLQR on the approximate model (friction 0.1, quadratic cost ilqr.model_cost) gives
# x^a, u^a, K^a; the first real rollout executes u^a.  Then per iteration:
# residual GP on [x^a, u^a, Delta x, Delta u] -> Delta x' - Delta x, belief-space iLQR on the
# residual system with the expected saturating cost of x^a + Delta x (moving target, eq. 2.67).
extends: _base.yaml
name: pendulum-pirem-ilqr-open
algorithm: pirem-ilqr-open
cost:
  kind: saturating             # on [dtheta, sin theta, cos theta] of the real state
  width: 1.0
  weights: [0.0, 1.0]
  variance_weight: 0.0          # Sigma still enters E[c] (eq. 2.50); an extra trace term made it worse
  control_weight: 0.01
ilqr:
  max_iter: 200                # approximate-model plan (converges in ~60 iterations)
  tol: 1.0e-7
  reg_init: 0.01               # both the model plan and the belief iLQR
  model_cost: {kind: quadratic, Q: [0.1, 1.0], R: [0.01], Qf: [10.0, 100.0]}
  belief_max_iter: 40          # residual belief-space iLQR
  belief_tol: 1.0e-4
  belief_alphas: [1.0, 0.5, 0.25, 0.1]
  # Propagate the belief with the previous search's residual feedback K^r on Delta x - Delta mu
  # (not in the thesis; without it the covariance explodes at the upright).
  belief_feedback: true
  # The first residual search has no previous K^r: propagate it with the model plan's gains K^a
  # (not in the thesis; without it its covariance explodes and the second rollout barely changes).
  belief_feedback_init: model
# residual_prior: the approximate model's linearisation as the residual GP's prior mean (not in
# the thesis; with both switches 3, 3, 4, 3, 3 real rollouts over seeds 0-4, without them 4 on each).
gp: {restarts: 0, max_iter: 200, sparse_above: 400, n_inducing: 100, residual_prior: model}   # warm-started hyperparameters
stop:
  max_rollouts: 10
