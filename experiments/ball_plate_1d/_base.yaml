# The thesis' Bullet study (3.2.1) on a DEFORMABLE ball: "a ball-on-plate scenario where a
# deformable object is requested to be brought to the center", whose rolling the approximate
# model gets only roughly right.  The ball is PyBullet's sponge (a stiff, consistent mass-spring
# ball that rolls at ~45-70 % of the rigid ball's 5/7 g sin theta and sticks until ~3.8 deg of
# tilt): of the soft balls it is the one the thesis' words fit, a deformable ball whose residual
# against the rolling model is systematic (the water ball is a heavy shell, the rice ball a lumpy
# rigid polyhedron, both studied on the robot).  Its shell has 162 vertices: on the coarser
# 92-vertex shell (facets ~21 deg apart) a ball rolled in at 9-12 cm/s keeps rocking on the level
# plate at up to 7.7-11.5 cm/s for 1.6-2.4 s after it stops and springs back after a braking stop
# at 2.75 times the rigid ball's acceleration, so no controller can leave it at rest (5 cm/s) but
# by the phase of its rocking; the 162-vertex ball stays under 4 cm/s and springs back at 1.28
# times (benchmarks/sponge_mesh.py --settle), as a foam ball does, at twice the simulation time.
# experiments/ball_plate_1d_rigid/ is the control study on the rigid ball, which the model
# describes exactly.
# Start: placed by hand, N(0.60 m, 1 cm) per position coordinate.  Success: the policy holds --
# at least 6 of 7 evaluation episodes from fresh start draws (never trained on) end at rest at
# the centre on the true state (stop.success.judged_by: hold); the training rollout's own test
# (the thesis' tables) is reported beside it.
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
seed: 0
system:
  kind: ball_plate
  dims: 1
  approx_model: rolling          # the Bullet experiments of the thesis used the rolling model
  rate_limit_deg_s: 6.0          # thesis value
  ball: sponge
  sponge_vertices: 162            # a shell that comes to rest (see above)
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
  weights: [1.0, 1.0, 10.0]
gp:
  restarts: 0
  max_iter: 200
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
  success: {judged_by: hold, last_steps: 5, dims: [0], tolerance: 0.05, final_dims: [1], final_tolerance: 0.05}
