# PILCO (thesis Algorithm 1, section 2.2) on the 2D ball and plate, sponge ball (thesis 3.2.1, tables 3.3/3.4).
# Velocity: a constant-ACCELERATION Kalman filter on the measured position (velocity_estimate:
# kalman_ca) -- the thesis' difference of 2 mm-noise positions gives ~0.11 m/s of velocity
# noise, which saturates the feedback (the plain difference: velocity_estimate: difference);
# the constant-velocity filter of the other plate specs (kalman) trails the rolling ball by
# 0.017 m/s, and the GP, which learns the dynamics of that estimate, mispredicted the approach
# (the ball stopped 7-8 cm out where the plan had it at 3-4 cm); with it no seed succeeded (README).
# Fence contact: transitions in contact with the fence, and the 24 steps the constant-
# acceleration filter needs to settle after the bounce, stay out of the GP
# (gp.contact_margin_steps: auto); the snapshot lists them.
# Policy: one RBF output per plate axis, each reading only its axis' states
# (policy.input_groups; not in the thesis): with every control reading all six states the
# search settled for the ball at rest or crawling 4-8 cm off on three seeds of five (README).
extends: _base.yaml
name: ball-plate-2d-pilco
algorithm: pilco
system:
  velocity_estimate: kalman_ca
  kalman_jerk_std: 1.0           # white-noise jerk [m/s^3]; the rolling ball's at 6 deg/s is 0.73
cost:
  width: 0.5
  final_weight: 30.0             # the ball at rest at the end (not in the thesis)
gp:
  sparse_above: 200      # FITC above 200 points: flat cost per rollout; 50 pseudo-inputs: a
  n_inducing: 50         # quicker search and fewer rollouts than 100 (README, uniform random levels: 6, x, 6, 9, 5 against 7, x, 10, 9, 4)
  fit_points: 480        # FITC's hyperparameters fitted on 480 random points (the predictor uses all)
  contact_margin_steps: auto
# one search from a fresh random policy beside the warm-started one, the better kept: without
# it two seeds of five held a warm-started constant tilt that rolls the ball through the
# centre for the whole run (predicted cost 111 of 190, where a fresh search reached 83)
policy:
  kind: rbf
  n_basis: 20
  max_iter: 50
  restarts: 1
  search_workers: 2      # the two searches at once in two processes (same results, half the wall time)
  input_groups:          # tilt about x from [x, vx, theta_x], tilt about y from [y, vy, theta_y]
    - {controls: [0], states: [0, 2, 4]}
    - {controls: [1], states: [1, 3, 5]}
stop:
  initial_random_rollouts: 1
  # the random rollout's levels +-u_max with random signs, held 0.5 s (not in the thesis): a spread
  # of the tilt 1.7 times that of uniform levels, so both axes are excited before the ball reaches a
  # fence; with uniform levels seed 1's random rollout hit the y fence after 50 steps having barely
  # tilted about x, the GP never learned the x axis and the ball stayed at x = 0.60 m (README)
  random_levels: extremes
