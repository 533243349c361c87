# closed-loop PIREM-iLQR (thesis Algorithm 4, section 2.6) on the KUKA-held plate with the sponge ball (162-vertex mass-spring shell, 0.2 kg;
# the plate study's: the 92-vertex shell rocks on this plate at 10-13 cm/s for 1-2 s after stopping,
# benchmarks/sponge_mesh.py --settle)
# Approximate model: tanh friction with a 3 deg rolling threshold (thesis fig. 3.3) and a rolling
# resistance of 1 deg once the ball moves (system.friction_kinetic_deg; the thesis' model takes it
# equal to the threshold).  The 1 deg was matched on the 92-vertex shell, which rolls like the
# 162-vertex one once moving (0.5-0.7 times 5/7 g sin(theta); breakaway 3.8 deg): set down on the tilted
# KUKA plate it accelerated at 1.00, 0.61 and 0.55 times 5/7 g sin(theta) at 2, 4 and 6 deg, where the
# thesis' model gives 0, 0.25 and 0.50 (docs/notebook.md).  At rest below the threshold the model has no gradient in the tilt, so
# iLQR starts from a ramp towards the centre (ilqr.init_control: -0.0013 rad per step, half the
# rate limit); from zero it stops at once.
extends: _base.yaml
name: robot-sponge-pirem-ilqr-closed
algorithm: pirem-ilqr-closed
system:
  ball: sponge
  sponge_vertices: 162
  # a faster velocity filter than the plate's (0.5): behind the arm's 0.2 s of delay and lag the
  # filter's lag at the braking stop made the feedback over-tilt and roll the ball back through the
  # centre.  The model plan held 6, 22, 26, 28 and 9 of 35 evaluation episodes (seeds 0-4) at
  # 0.5, 5, 7, 10 and 20 m/s^2 (at 2: 5 of 21, seeds 0-2; above 10 the noise takes over); 7 sits
  # inside the plateau
  kalman_accel_std: 7.0
cost:
  width: 0.25
  variance_weight: 0.0
  # the objective is the hold test: the last 20 states (0.5 s) weigh 10 (as on the plate)
  final_weight: 10.0
  final_steps: 20
  control_weight: 0.01
ilqr:
  max_iter: 200                  # approximate-model plan
  init_control: -0.0013          # a ramp towards the centre (see above)
  tol: 1.0e-9
  grad_tol: 1.0e-9
  reg_init: 1.0e-6
  reg_min: 1.0e-9
  model_cost: {kind: quadratic, Q: [0.0, 0.0, 0.0], R: [1000.0], Qf: [10000.0, 1000.0, 1000.0]}
  belief_max_iter: 40            # residual belief-space iLQR
  belief_tol: 1.0e-4
  belief_alphas: [1.0, 0.5, 0.25, 0.1]
  belief_feedback: true
  # trust region around the previous plan (the model plan at first; not in the thesis): without
  # it the first residual search on the 2D plate (seed 3) rushed the ball past its data and never recovered
  belief_proximal_weight: 1.0e+5
gp:
  residual_prior: model  # the model's linearisation as the residual's prior mean (not in the thesis)
