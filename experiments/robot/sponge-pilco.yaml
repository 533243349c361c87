# PILCO (thesis Algorithm 1) on the KUKA-held plate with the sponge ball (162-vertex mass-spring shell, 0.2 kg;
# the plate study's: the 92-vertex shell rocks on this plate at 10-13 cm/s for 1-2 s after stopping,
# benchmarks/sponge_mesh.py --settle)
# The approximate model (tanh friction with a 3 deg rolling threshold, thesis fig. 3.3, and 1 deg of
# rolling resistance) is named for the record only: PILCO-family algorithms learn the whole
# dynamics from the rollouts.
extends: _base.yaml
name: robot-sponge-pilco
algorithm: pilco
system:
  ball: sponge
  sponge_vertices: 162
cost:
  width: 0.5
  final_weight: 30.0             # the ball at rest at the end (not in the thesis)
policy: {kind: rbf, n_basis: 20, max_iter: 50}
stop:
  initial_random_rollouts: 1
