# PIREM (thesis Algorithm 2, section 2.4) on the 2D ball and plate, sponge ball (thesis 3.2.1, tables 3.3/3.4).
# Velocity: a constant-ACCELERATION Kalman filter on the measured position (velocity_estimate:
# kalman_ca) -- the thesis' difference of 2 mm-noise positions gives ~0.11 m/s of velocity
# noise, which saturates the feedback (the plain difference: velocity_estimate: difference);
# behind the constant-velocity filter (kalman), which trails the rolling ball by 0.017 m/s, the
# approximate-model policy of seed 4 ended 30-40 cm past the centre and its residual search
# never recovered (seeds 0-4: 3, 3, 3, 6, x rollouts; with kalman_ca 3, 3, 4, 3, 3; README).
# Fence contact: transitions in contact with the fence, and the 24 after (the filter's settling
# time after a bounce, gp.contact_margin_steps: auto), stay out of the GP; the snapshot lists them.
extends: _base.yaml
name: ball-plate-2d-pirem
algorithm: pirem
system:
  velocity_estimate: kalman_ca
  kalman_jerk_std: 1.0           # white-noise jerk [m/s^3]; the rolling ball's at 6 deg/s is 0.73
cost:
  width: [0.1, 0.5]              # a scale mixture (the reference PILCO code sums over its widths): 0.5 for a gradient far away, 0.1 to tell 6 cm from the centre (width 0.5 alone: the ball came to rest 5-15 cm off)
  final_weight: 30.0             # the ball at rest at the end (not in the thesis)
ilqr:                            # iLQR seed of the approximate-model RBF policy
  max_iter: 200
  tol: 1.0e-9
  grad_tol: 1.0e-9
  reg_init: 1.0e-6
  reg_min: 1.0e-9
  model_cost: {kind: quadratic, Q: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], R: [1000.0, 1000.0], Qf: [10000.0, 10000.0, 1000.0, 1000.0, 1000.0, 1000.0]}
gp:
  sparse_above: 200      # FITC with 100 pseudo-inputs above 200 points: flat cost per rollout (400: the exact GP on 320 points took 156-270 s of the search)
  n_inducing: 100
  contact_margin_steps: auto   # the constant-acceleration filter rings for 24 steps after a bounce
policy: {kind: rbf, n_basis: 20, max_iter: 50, approx_max_iter: 100}
