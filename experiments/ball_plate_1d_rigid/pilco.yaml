# PILCO (thesis Algorithm 1, section 2.2) on the 1D ball and plate, rigid ball (thesis 3.2.1, tables 3.5/3.6).
# Fence contact: transitions in contact with the fence, and the 7 after (the Kalman filter's
# settling time after a bounce, gp.contact_margin_steps: auto), stay out of the GP; the
# snapshot lists them.
extends: _base.yaml
name: ball-plate-1d-rigid-pilco
algorithm: pilco
cost:
  width: 0.5
  final_weight: 30.0             # the ball at rest at the end (not in the thesis)
gp:
  sparse_above: 100      # FITC with 50 pseudo-inputs from the first search on (the first random rollout
  n_inducing: 50         # gives ~150 points): half the search time of the exact GP there and of FITC-100
                         # after it, at the same rollouts (README: 6, 4, 5, 4, 4 against 4, 3, 5, 4, 5)
  fit_points: 480        # hyperparameters fitted on at most 480 random points: a GP fit time that stays flat
  contact_margin_steps: auto   # the filter rings for 7 steps after a bounce
# one search from a fresh random policy beside the warm-started one, the better kept: without it
# seeds 3 and 4 ended 5.2-5.3 cm/s short of rest after 10 rollouts (README)
# search_workers: the two searches at once in two processes (same results, less wall time)
policy: {kind: rbf, n_basis: 20, max_iter: 50, restarts: 1, search_workers: 2}
stop:
  initial_random_rollouts: 1
