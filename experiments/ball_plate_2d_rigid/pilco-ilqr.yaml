# PILCO-iLQR (thesis Algorithm 3, section 2.5) on the 2D ball and plate, rigid ball (thesis 3.2.1, tables 3.3/3.4).
# Velocity: a constant-velocity Kalman filter on the measured position (velocity_estimate:
# kalman) -- the thesis' difference of 2 mm-noise positions gives ~0.11 m/s of velocity
# noise, which saturates the feedback (the plain difference: velocity_estimate: difference).
# Fence contact: transitions in contact with the fence, and 2 after, stay out of the GP
# (gp.contact_margin_steps); the snapshot lists them.
extends: _base.yaml
name: ball-plate-2d-rigid-pilco-ilqr
algorithm: pilco-ilqr
system:
  velocity_estimate: kalman
  kalman_accel_std: 0.5
cost:
  width: 0.25
  variance_weight: 0.0
  control_weight: 0.01
ilqr:
  max_iter: 40
  tol: 1.0e-4
  reg_init: 0.01
  belief_alphas: [1.0, 0.5, 0.25, 0.1]
  belief_feedback: true          # propagate the belief with the previous search's feedback
  belief_proximal_weight: 1.0e+5 # trust region around the previous plan (not in the thesis)
  belief_restarts: 2             # a plan stalled after a failed rollout: two more iLQR runs ...
  belief_restart_centre: zero    # ... from perturbed zero controls (a plan stuck at the fence has a saturated cost)
gp:
  sparse_above: 400      # FITC with 100 pseudo-inputs above 400 points: flat cost per rollout
  n_inducing: 100
  # hyperparameters fitted from the data initialisation every iteration, not from the last
  # iteration's: warm-started, seed 1 (its random rollout ends at the fence) kept the ball there
  # for ten rollouts; seeds 0-4: 5, x, 5, 4, 8 rollouts warm-started, 5, 9, 6, 4, 5 fitted afresh
  warm_start: false
stop:
  initial_random_rollouts: 1
  random_hold_s: 0.5             # each random level held 0.5 s (thesis Algorithm 3: per step, which barely tilts the plate)
