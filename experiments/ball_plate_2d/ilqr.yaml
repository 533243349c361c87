# Ball and plate 2D (thesis 3.2): control-limited iLQR on the approximate model
# (rolling without slipping, a = 5/7 g sin(theta), eq. 3.5), executed as
# u = u_bar + K (x - x_bar) on the PyBullet plant with the soft sponge ball.
# State [x, y, vx, vy, theta_x, theta_y] (m, m/s, rad); control = change of tilt per
# step (rad), |u| <= 6 deg/s * dt per axis (u_max left to the system default).
#
# Feasibility (benchmarks/feasibility.py): at a tilt rate of 6 deg/s the ball is
# jerk-limited, |x'''| <= J = 5/7 g * 6 deg/s = 0.73 m/s^3.  The longest rest-to-rest
# move with the plate level at both ends (bang-bang jerk +J,-J,-J,+J) is J T^3 / 32:
# 0.36 m in the thesis' 2.5 s (100 steps), ~0.56 m if the plate may end tilted --
# short of the 0.70 m start on y (iLQR on the model ends 1.6 cm off at 15 cm/s with
# the plate at 4.6 deg).  0.70 m needs T >= 3.12 s at 6 deg/s (or >= 11.7 deg/s in
# 2.5 s).  We keep the robot's 6 deg/s and lengthen the horizon instead: 125 steps is
# the bare minimum for the rigid-ball model, 140 steps (3.5 s, reach 0.98 m) is
# feasible for both the rolling and the tanh-friction (3 deg) models.  The sponge in
# PyBullet rolls at only ~45-70 % of 5/7 g sin(theta) (a hollow, faceted shell: 3/5 g
# and a ~1.5 deg threshold), which cuts the reach at 3.5 s to ~0.6 m; 160 steps
# (4.0 s, model reach 1.47 m, sponge ~0.85 m) leaves margin, so we use 160.
extends: _base.yaml
name: ball-plate-2d-sponge-ilqr
algorithm: ilqr
system:
  actuator: {lag_s: 0.05}
# Cost: no running state cost and a control penalty R that matters (u ~ 2.6e-3 rad per
# step): the plan is then a smooth tilt profile well inside the rate limit instead of
# bang-bang, so the feedback K still has authority (clamped controls get no feedback).
cost:                            # 0.5 (x-z)^T Q (x-z) + 0.5 u^T R u per step, 0.5 (x-z)^T Qf (x-z) at the end
  kind: quadratic
  Q: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  R: [1000.0, 1000.0]
  Qf: [10000.0, 10000.0, 1000.0, 1000.0, 1000.0, 1000.0]
ilqr: {max_iter: 200, tol: 1.0e-9, grad_tol: 1.0e-9, reg_init: 1.0e-6, reg_min: 1.0e-9}
stop:
  max_rollouts: 1
# the model plan fits no GP: the defaults, not the learners' settings of _base.yaml
gp: {restarts: 2, max_iter: 300, input_groups: null}
