# PILCO-iLQR (thesis Algorithm 3, section 2.5) on the 1D ball and plate, rigid ball (thesis 3.2.1, tables 3.5/3.6).
# Fence contact: transitions in contact with the fence, and the 7 after (the Kalman filter's
# settling time after a bounce, gp.contact_margin_steps: auto), stay out of the GP; the
# snapshot lists them.
extends: _base.yaml
name: ball-plate-1d-rigid-pilco-ilqr
algorithm: pilco-ilqr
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
  contact_margin_steps: auto   # the filter rings for 7 steps after a bounce (2 before: 4, 9, 6, 5, 5 rollouts)
stop:
  initial_random_rollouts: 1
  random_hold_s: 0.5             # each random level held 0.5 s (thesis Algorithm 3: per step, which barely tilts the plate)
