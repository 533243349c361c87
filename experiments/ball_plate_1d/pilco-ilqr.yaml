# The thesis' Bullet study (3.2.1) on a DEFORMABLE ball: "a ball-on-plate scenario where a
# deformable object is requested to be brought to the center", whose rolling the approximate
# model gets only roughly right.  The ball is PyBullet's sponge (a stiff, consistent mass-spring
# ball that rolls at ~45-70 % of the rigid ball's 5/7 g sin theta and sticks until ~3.9 deg of
# tilt): of the soft balls it is the one the thesis' words fit, a deformable ball whose residual
# against the rolling model is systematic (the water ball is a heavy shell, the rice ball a lumpy
# rigid polyhedron, both studied on the robot).  experiments/ball_plate_1d_rigid/ is the
# control study on the rigid ball, which the model describes exactly.
# Start: placed by hand, N(0.60 m, 1 cm) per position coordinate.  Success: the policy holds --
# at least 6 of 7 evaluation episodes from fresh start draws (never trained on) end at rest at
# the centre on the true state (stop.success.judged_by: hold); the training rollout's own test
# (the thesis' tables) is reported beside it.
# PILCO-iLQR (thesis Algorithm 3, section 2.5) on the 1D ball and plate, sponge ball (thesis 3.2.1, tables 3.5/3.6).
# Setting: PyBullet plate with the sponge ball of radius 10 cm, approximate model rolling
# without slipping (a = 5/7 g sin theta, eq. 3.5), 40 Hz, tilt rate limited to 6 deg/s,
# start 0.60 m, target the centre at rest with the plate level.
# State [x, vx, theta_x]; control = change of tilt per step, |u| <= 6 deg/s * dt.
# Horizon: 160 steps (4.0 s).  The thesis' 100 steps cannot bring the ball from 0.60 m to
# rest at the centre at 6 deg/s (jerk-limited: rest to rest with the plate level at both ends
# reaches J T^3 / 32 = 0.36 m in 2.5 s; benchmarks/feasibility.py), 125 steps is the bare
# minimum for the rolling model, 160 steps leaves margin.
# Velocity: a constant-velocity Kalman filter on the measured position (velocity_estimate:
# kalman) -- the thesis' difference of 2 mm-noise positions gives ~0.11 m/s of velocity
# noise, which saturates the feedback (the plain difference: velocity_estimate: difference).
# Success (thesis tables 3.6): the TRUE state at rest at the centre -- the last 5 steps
# within 5 cm on every position coordinate and the last step within 5 cm/s on every
# velocity coordinate.
# Fence contact: transitions in contact with the fence, and the 7 after (the Kalman filter's
# settling time after a bounce, gp.contact_margin_steps: auto), stay out of the GP; the
# snapshot lists them.
name: ball-plate-1d-pilco-ilqr
seed: 0
algorithm: pilco-ilqr
system:
  kind: ball_plate
  dims: 1
  approx_model: rolling          # the Bullet experiments of the thesis used the rolling model
  rate_limit_deg_s: 6.0          # thesis value
  ball: sponge
  ball_radius: 0.10
  mount: plate
  plate_half_extent: 1.0
  fence_height: 0.05
  actuator: {lag_s: 0.0, delay_steps: 0}   # the plate follows its command at once, as in the thesis' Bullet study (the robot study has the arm's lag)
  position_noise_std: 0.002      # depth-camera noise on the ball position [m]
  velocity_estimate: kalman
  kalman_accel_std: 0.5
  physics_hz: 1000
dt: 0.025                        # 40 Hz control
horizon: 160                     # 4.0 s (thesis: 100 steps, infeasible, see above)
start: {mean: [0.60, 0.0, 0.0], std: [0.01, 0.0, 0.0]}   # a ball placed by hand: 1 cm
target: [0.0, 0.0, 0.0]   # centre, at rest, plate level
cost:
  kind: saturating
  width: 0.25
  weights: [1.0, 1.0, 10.0]
  variance_weight: 0.0
  # the objective is the hold test: the last 20 states (0.5 s) weigh 10, so that the plan brings the
  # ball to rest at the centre with margin instead of arriving at the last step (1D closed-loop,
  # seed 0: the first residual plan holds 6 of 7; with the plain sum it never held in 10 rollouts)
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
  belief_restarts: 2             # a plan stalled after a failed rollout: two more iLQR runs ...
  belief_restart_centre: zero    # ... from perturbed zero controls (a plan stuck at the fence has a saturated cost)
gp:
  restarts: 0
  max_iter: 200
  sparse_above: 400      # FITC with 100 pseudo-inputs above 400 points: flat cost per rollout
  n_inducing: 100
  contact_margin_steps: auto   # the filter rings for 7 steps after a bounce (2 before: 4, 9, 6, 5, 5 rollouts)
  # per output its physical inputs (the reference PILCO code's per-output input lists):
  # dx <- v; dv <- v, theta, u; dtheta <- theta, u.  With every input the position GP
  # picked up a spurious dependence on x that the policy search exploited (ball to the fence)
  input_groups:
    - {states: [0], inputs: [1]}
    - {states: [1], inputs: [1, 2], controls: [0]}
    - {states: [2], inputs: [2], controls: [0]}
stop:
  evaluation_episodes: 7      # thesis fig. 3.8: 7 executions of each policy
  evaluation_workers: 2       # run at once, bit for bit the episodes run in turn
  max_rollouts: 10
  initial_random_rollouts: 1
  random_hold_s: 0.5             # each random level held 0.5 s (thesis Algorithm 3: per step, which barely tilts the plate)
  success: {judged_by: hold, last_steps: 5, dims: [0], tolerance: 0.05, final_dims: [1], final_tolerance: 0.05}
