# closed-loop PIREM-iLQR (thesis Algorithm 4, section 2.6) on the KUKA-held plate with the water-filled bouncy ball (an elastic 0.2 kg shell around 0.8 kg of liquid that does not spin with it and sloshes)
# Approximate model: tanh friction with a 3 deg rolling threshold (thesis fig. 3.3) and a rolling
# resistance of 1 deg once the ball moves (system.friction_kinetic_deg; the thesis' model takes it
# equal to the threshold).  One model for every ball; its 1 deg was matched on the sponge, which,
# set down on the tilted KUKA plate, accelerates at 1.00, 0.61 and 0.55 times 5/7 g sin(theta) at
# 2, 4 and 6 deg (0-2.7 deg of resistance), where the thesis' model gives 0, 0.25 and 0.50; with it
# closed-loop PIREM-iLQR seed 0 missed in 10 rollouts, with 1 deg it succeeded in 4.  At rest below
# the threshold the model has no gradient in the tilt, so iLQR starts from a ramp towards the
# centre (ilqr.init_control: -0.0013 rad per step, half the rate limit); from zero it stops at
# once.
# The water ball rolls at 0.88 g (sin theta - 0.026 cos theta) (docs/water-ball.md): 0.63, 1.03 and
# 1.11 times the model's moving ball at 2, 4 and 6 deg.
extends: _base.yaml
name: robot-water-pirem-ilqr-closed
algorithm: pirem-ilqr-closed
system:
  ball: water
  # the learner's state is the measurement predicted over the 4 commands in flight (the arm's 0.1 s
  # command delay; a Smith predictor, pirem/systems/delay.py), with the plate's velocity filter
  # (0.5 m/s^2).  The model plan held 35 of 35 evaluation episodes (seeds 0-4) this way, and 16 and
  # 0 of 35 predicting over 4 with a 2 m/s^2 filter and over 8 steps (delay and lag); without the
  # prediction it held 1, 17, 22, 14, 0, 2 and 7 of 35 at filters of 0.5, 1, 2, 3, 5, 7 and 10 m/s^2
  delay_compensation_steps: 4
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
