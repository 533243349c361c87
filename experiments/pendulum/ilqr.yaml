# Pendulum swing-up by control-limited iLQR on the approximate model (friction 0.1),
# executed as u = u_bar + K (x - x_bar) on the real pendulum (friction 0.7).
# The main job of the README: nothing is learned, so this is the baseline the five
# learning algorithms are compared with.  Settings: thesis 3.1.
extends: _base.yaml
name: pendulum-ilqr
algorithm: ilqr
system:
  measurement_noise_std: 0.0
cost:                        # 0.5 (x-z)^T Q (x-z) + 0.5 u^T R u per step, 0.5 (x-z)^T Qf (x-z) at the end
  kind: quadratic
  Q: [0.01, 0.1]
  R: [0.01]
  Qf: [100.0, 1000.0]
ilqr: {max_iter: 200, tol: 1.0e-7}
stop:
  max_rollouts: 1
