# open-loop PIREM-iLQR (thesis Algorithm 4, section 2.6) on the 1D ball and plate, sponge ball (thesis 3.2.1, tables 3.5/3.6).
# Fence contact: transitions in contact with the fence, and 2 after, stay out of the GP
# (gp.contact_margin_steps); the snapshot lists them.
extends: _base.yaml
name: ball-plate-1d-pirem-ilqr-open
algorithm: pirem-ilqr-open
cost:
  width: 0.25
  variance_weight: 0.0
  # the objective is the hold test: the last 20 states (0.5 s) weigh 10, so that the plan brings the
  # ball to rest at the centre with margin instead of arriving at the last step (1D closed-loop,
  # seed 0: the first residual plan holds 6 of 7; with the plain sum it never held in 10 rollouts)
  final_weight: 10.0
  final_steps: 20
  control_weight: 0.01
ilqr:
  max_iter: 200                  # approximate-model plan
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
  belief_feedback_init: model      # first residual search: the model plan's gains (not in the thesis)
gp:
  # FITC with 100 pseudo-inputs above 200 points, i.e. from the second rollout on: the exact GP on
  # 320 points made 46-99 % of the search with 400 (seeds 0-4: 5/5 hold after 4, 5, 3, 4, 4 rollouts
  # and 33 s median search, against 4/5 after 5, 3, 4, -, 3 and 86 s)
  sparse_above: 200
  n_inducing: 100
  residual_prior: model  # the model's linearisation as the residual's prior mean (not in the thesis)
  # the GP learns from states smoothed after each episode (an RTS smoother over the measured
  # positions, not in the thesis): the camera's 2 mm noise and the Kalman filter's lag are most of
  # a one-step change of the measured state.  On seed 6's data the velocity GP explained 18 % of
  # its targets' variance from the measured states and 91 % from the smoothed ones; along a
  # held-out rollout its predictions erred by 10.7 cm and 13.4 cm/s (RMS), against 3.3 cm and
  # 2.1 cm/s (benchmarks/training_states.py, docs/notebook.md).  Seeds 0-4: 4/5 (5, 3, 4, -, 3 rollouts) against 3/5 measured.
  # The closed-loop specs keep the measured states: their feedback acts on the filter's estimate,
  # which a GP of smoothed states does not describe (robot, seed 0: the learned plans held 5, 0, 0
  # and 0 of 7 from smoothed states, the first one 6 of 7 from measured ones)
  training_states: smoothed
