# PIREM (thesis Algorithm 2, section 2.4) on the 1D ball and plate, sponge ball (thesis 3.2.1, tables 3.5/3.6).
# Fence contact: transitions in contact with the fence, and 2 after, stay out of the GP
# (gp.contact_margin_steps); the snapshot lists them.
extends: _base.yaml
name: ball-plate-1d-pirem
algorithm: pirem
cost:
  width: [0.1, 0.5]              # a scale mixture, as the 2D plate's: 0.5 for a gradient far away, 0.1 to tell 10 cm from the centre (width 0.5 alone: the balls came to rest 8-14 cm off)
  final_weight: 30.0             # the ball at rest at the end (not in the thesis)
ilqr:                            # iLQR seed of the approximate-model RBF policy
  max_iter: 200
  tol: 1.0e-9
  grad_tol: 1.0e-9
  reg_init: 1.0e-6
  reg_min: 1.0e-9
  model_cost: {kind: quadratic, Q: [0.0, 0.0, 0.0], R: [1000.0], Qf: [10000.0, 1000.0, 1000.0]}
gp:
  sparse_above: 400      # FITC with 100 pseudo-inputs above 400 points: flat cost per rollout
  n_inducing: 100
  # The residual GP reads the real state and control and learns the rolling model's mismatch, the
  # model's response to the deviation from its plan being its linearisation (not in the thesis).
  # With the thesis' inputs [x^a, u^a, dx, du] one rollout's data fix length-scales of 0.001-0.008
  # on them: off its path the GP predicts the model's fast rigid ball, the learned plans brake early
  # and leave the sponge stuck under its breakaway at 0.40-0.47 m (seeds 0-4: 0/5; docs/notebook.md).
  residual_prior: model
  residual_inputs: state
  # The GP's noise is the camera's and the filter's, not the ball's: not added to the belief per
  # step (process noise made the predicted position spread +-11-14 cm at the end, and the plans
  # stopped the ball 8-14 cm short).
  noise: measurement
  # hyperparameters fitted from the data initialisation every iteration, not from the last
  # iteration's: warm-started, seed 4's velocity residual GP kept length-scales of 0.0004-0.004
  # on some inputs while its noise std fell from 0.011 to 0.002 m/s, and its search predicted
  # 38-43 for ten rollouts while the ball ended 7-40 cm off; seeds 0-4: 2, 3, 2, 7, x rollouts
  # warm-started, 2, 3, 2, 4, 8 fitted afresh (README)
  warm_start: false
# policy.residual_proximal_weight (not in the thesis): a trust region w/2 |E[u_t] - u^a_t|^2 per
# step around the nominal controls in the residual search (u is the tilt change per step, at most
# 2.6e-3 rad, so 1e5 weighs a change of 1e-3 rad like 0.05 of saturating cost).  Without it the
# first residual policies threw the ball 0.5-0.9 m off the nominal path and back (seeds 0-4: 6, 5,
# 5, 6, 5 rollouts); with it 2, 4, 7, 6, 4 (README).
policy: {kind: rbf, n_basis: 20, max_iter: 50, approx_max_iter: 100, residual_proximal_weight: 1.0e+5}
