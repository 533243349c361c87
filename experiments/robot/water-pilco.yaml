# PILCO (thesis Algorithm 1) on the KUKA-held plate with the water-filled bouncy ball (an elastic 0.2 kg shell around 0.8 kg of liquid that does not spin with it and sloshes)
# The approximate model (tanh friction with a 3 deg rolling threshold, thesis fig. 3.3, and 1 deg of
# rolling resistance) is named for the record only: PILCO-family algorithms learn the whole
# dynamics from the rollouts.
extends: _base.yaml
name: robot-water-pilco
algorithm: pilco
system:
  ball: water
cost:
  width: 0.5
  final_weight: 30.0             # the ball at rest at the end (not in the thesis)
policy: {kind: rbf, n_basis: 20, max_iter: 50}
stop:
  initial_random_rollouts: 1
