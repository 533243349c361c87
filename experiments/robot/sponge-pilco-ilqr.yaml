# PILCO-iLQR (thesis Algorithm 3) on the KUKA-held plate with the sponge ball (162-vertex mass-spring shell, 0.2 kg;
# the plate study's: the 92-vertex shell rocks on this plate at 10-13 cm/s for 1-2 s after stopping,
# benchmarks/sponge_mesh.py --settle)
# The approximate model (tanh friction with a 3 deg rolling threshold, thesis fig. 3.3, and 1 deg of
# rolling resistance) is named for the record only: PILCO-family algorithms learn the whole
# dynamics from the rollouts.
extends: _base.yaml
name: robot-sponge-pilco-ilqr
algorithm: pilco-ilqr
system:
  ball: sponge
  sponge_vertices: 162
cost:
  width: 0.25
  variance_weight: 0.0
  # the objective is the hold test: the last 20 states (0.5 s) weigh 10 (as on the plate)
  final_weight: 10.0
  final_steps: 20
  control_weight: 0.01
ilqr:
  max_iter: 40
  tol: 1.0e-4
  reg_init: 0.01
  belief_alphas: [1.0, 0.5, 0.25, 0.1]
  belief_feedback: true          # propagate the belief with the previous search's feedback
  belief_proximal_weight: 1.0e+5 # trust region around the previous plan (not in the thesis)
stop:
  initial_random_rollouts: 1
