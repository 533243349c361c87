# open-loop PIREM-iLQR (thesis Algorithm 4, section 2.6) on the 2D ball and plate, sponge ball (thesis 3.2.1, tables 3.3/3.4).
# Velocity: a constant-velocity Kalman filter on the measured position (velocity_estimate:
# kalman) -- the thesis' difference of 2 mm-noise positions gives ~0.11 m/s of velocity
# noise, which saturates the feedback (the plain difference: velocity_estimate: difference).
# Fence contact: transitions in contact with the fence, and 2 after, stay out of the GP
# (gp.contact_margin_steps); the snapshot lists them.
extends: _base.yaml
name: ball-plate-2d-pirem-ilqr-open
algorithm: pirem-ilqr-open
system:
  velocity_estimate: kalman
  kalman_accel_std: 0.5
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
  model_cost: {kind: quadratic, Q: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], R: [1000.0, 1000.0], Qf: [10000.0, 10000.0, 1000.0, 1000.0, 1000.0, 1000.0]}
  belief_max_iter: 40            # residual belief-space iLQR
  belief_tol: 1.0e-4
  belief_alphas: [1.0, 0.5, 0.25, 0.1]
  belief_feedback: true
  # trust region around the previous plan (the model plan at first; not in the thesis): without
  # it the first residual search on the 2D plate (seed 3) rushed the ball past its data and never recovered
  belief_proximal_weight: 1.0e+5
  belief_feedback_init: model      # first residual search: the model plan's gains (not in the thesis)
gp:
  sparse_above: 400      # FITC with 100 pseudo-inputs above 400 points: flat cost per rollout
  n_inducing: 100
  residual_prior: model  # the model's linearisation as the residual's prior mean (not in the thesis)
  # the GP learns from states smoothed after each episode (an RTS smoother over the measured
  # positions; not in the thesis, ../ball_plate_1d/pirem-ilqr-open.yaml says why).  Seeds 0-4:
  # 4/5 (-, 5, 4, 4, 3 rollouts); unseen seeds 5-9, the spec frozen: 5/5 (6, 4, 5, 4, 5)
  training_states: smoothed
