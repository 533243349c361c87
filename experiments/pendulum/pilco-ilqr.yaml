# PILCO-iLQR (thesis Algorithm 3, section 2.6) on the pendulum swing-up (thesis 3.1).
# One random rollout, then per iteration: GP on all real transitions (inputs
# [dtheta, theta, sin theta, cos theta, u]), belief-space iLQR (belief = mean and
# covariance, analytic Jacobians) on the expected saturating cost, executed as
# u_bar + K^mu (x - mu_bar).
extends: _base.yaml
name: pendulum-pilco-ilqr
algorithm: pilco-ilqr
cost:
  kind: saturating             # on [dtheta, sin theta, cos theta]: upright from either side
  width: 1.0                   # sigma_c of eq. 2.48 (chord distance of the angle)
  weights: [0.0, 1.0]          # no velocity term: with it iLQR stays at the bottom
  variance_weight: 0.1         # + 0.1 tr(Sigma), target zero (thesis 2.6)
  control_weight: 0.01         # + 0.01 u^2 / 2
ilqr:
  max_iter: 40
  tol: 1.0e-4
  reg_init: 0.01
  belief_alphas: [1.0, 0.5, 0.25, 0.1]
  # Propagate the belief with the previous search's feedback K^mu on x - mu: without it the
  # open-loop covariance explodes at the unstable upright and iLQR lets the mean fall.
  belief_feedback: true
  # A plan that stalls (<= 2 iLQR iterations) after a failed rollout is a local optimum the warm
  # start keeps (e.g. a swing that falls over and arrives upright the other way only at the
  # horizon's end): three more runs from perturbed zero controls, the lowest predicted cost wins.
  belief_restarts: 3
  belief_restart_centre: zero
gp: {restarts: 1, max_iter: 200, sparse_above: 400, n_inducing: 100}
stop:
  max_rollouts: 10
  initial_random_rollouts: 1
