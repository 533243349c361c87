# Pendulum swing-up by control-limited iLQR on the approximate model (friction 0.1),
# executed as u = u_bar + K (x - x_bar) on the real pendulum (friction 0.7).
# The main job of the README: nothing is learned, so this is the baseline the five
# learning algorithms are compared with.  Settings: thesis 3.1.
name: pendulum-ilqr
seed: 0
algorithm: ilqr
system:
  kind: pendulum
  real: {friction: 0.7}      # the "real" system
  approx: {friction: 0.1}    # the rough physics model
  measurement_noise_std: 0.0
dt: 0.1                      # s, zero-order hold
horizon: 40                  # 4 s
start: {mean: [0.0, 0.0], std: 0.1}   # [dtheta, theta], theta = 0 hanging
target: [0.0, 3.141592653589793]      # upright, at rest
u_max: [5.0]                 # N m; 2.5 N m cannot swing the real pendulum up in 4 s
cost:                        # 0.5 (x-z)^T Q (x-z) + 0.5 u^T R u per step, 0.5 (x-z)^T Qf (x-z) at the end
  kind: quadratic
  Q: [0.01, 0.1]
  R: [0.01]
  Qf: [100.0, 1000.0]
ilqr: {max_iter: 200, tol: 1.0e-7}
stop:
  evaluation_episodes: 7        # fresh episodes from the start distribution, never trained on
  evaluation_workers: 2         # run at once, bit for bit the episodes run in turn
  max_rollouts: 1
  success: {judged_by: hold, last_steps: 5, dims: [1], tolerance: 0.2}   # the policy holds: 6 of 7 evaluation episodes upright for the last 0.5 s (true state)
