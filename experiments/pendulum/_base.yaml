# The thesis' pendulum swing-up (section 3.1, tables 3.1/3.2): what every pendulum spec shares
# but the PILCO task files (pilco.yaml, pilco-reference.yaml, pilco-gym.yaml stay whole files:
# their sha256 sums are frozen in docs/pilco-tasks.md).  From hanging at rest to upright at rest
# in 4 s on the "real" pendulum (friction 0.7), with an approximate model of friction 0.1.
# Success: the policy holds -- 6 of 7 evaluation episodes from fresh start draws (never trained
# on) upright for the last 0.5 s, judged on the true state.
seed: 0
system:
  kind: pendulum
  real: {friction: 0.7}      # the "real" system
  approx: {friction: 0.1}    # the rough physics model
dt: 0.1                      # s, zero-order hold
horizon: 40                  # 4 s
start: {mean: [0.0, 0.0], std: 0.1}   # [dtheta, theta], theta = 0 hanging
target: [0.0, 3.141592653589793]      # upright, at rest
u_max: [5.0]                 # N m; 2.5 N m cannot swing the real pendulum up in 4 s
stop:
  evaluation_episodes: 7        # fresh episodes from the start distribution, never trained on
  evaluation_workers: 2         # run at once, bit for bit the episodes run in turn
  success: {judged_by: hold, last_steps: 5, dims: [1], tolerance: 0.2}   # the policy holds: 6 of 7 evaluation episodes upright for the last 0.5 s (true state)
