# PILCO (thesis Algorithm 1) on the KUKA-held plate with the rice-filled balloon (a lumpy rigid polyhedron: the hull of 300 points drawn on the sphere every episode)
# The approximate model (tanh friction with a 3 deg rolling threshold, thesis fig. 3.3, and 1 deg of
# rolling resistance) is named for the record only: PILCO-family algorithms learn the whole
# dynamics from the rollouts.
extends: _base.yaml
name: robot-rice-pilco
algorithm: pilco
system:
  ball: rice
cost:
  width: 0.5
  final_weight: 30.0             # the ball at rest at the end (not in the thesis)
policy: {kind: rbf, n_basis: 20, max_iter: 50}
stop:
  initial_random_rollouts: 1
