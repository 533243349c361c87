# PILCO on the gym pendulum of nrontsis/PILCO, examples/pendulum_swing_up.py (gym
# Pendulum: theta'' = 3 g / (2 l) sin(phi) + 3 / (m l^2) u with phi = 0 upright, i.e. a
# rod with the torque at the pivot, our eq. 3.1 with theta = phi + pi, theta = 0 hanging).
# The torque limit (2 N m) is well below the gravity torque (m g l / 2 = 5 N m): the
# swing-up needs several swings.  gym integrates semi-implicit Euler at 0.05 s (and clips
# |dtheta| at 8 rad/s); we integrate the same ODE by RK4.
name: pendulum-pilco-gym
seed: 0
algorithm: pilco
system:
  kind: pendulum
  real: {friction: 0.0, mass: 1.0, length: 1.0, gravity: 10.0}    # gym: m = l = 1, g = 10, no friction
  approx: {friction: 0.0, mass: 1.0, length: 1.0, gravity: 10.0}   # unused by PILCO
  measurement_noise_std: 0.0  # the example observes the state exactly
dt: 0.15                     # env dt 0.05 s x SUBS = 3
horizon: 40                  # T = 40 (6 s)
start: {mean: [0.0, 0.0], std: 0.01}   # the example's reset: hanging, with small noise
target: [0.0, 3.141592653589793]      # ExponentialReward t = [1, 0, 0] (cos phi, sin phi, dphi): upright
u_max: [2.0]                 # max_action = 2 (env.max_torque)
cost:                        # ExponentialReward: exp(-(x - t)^T W (x - t) / 2); ours: 1 - the same shape
  kind: saturating
  width: 1.0                 # ours, on the tip distance (the example: about 0.707, with a velocity term).  This
                             # swing-up needs several swings, and a width of 1 m (half the tip's range) gives the
                             # policy search a slope from the first swings on; 0.5 left seed 0 spinning (README)
  weights: [0.0, 1.0]        # tip distance only (the example also weights dphi)
gp: {restarts: 1, max_iter: 100, sparse_above: 400, n_inducing: 100}
# The example: RbfController with num_basis_functions = 30 on (cos phi, sin phi, dphi), optimised
# with restarts = 2.  Ours: 20 centres on [dtheta, sin theta, cos theta] (policy.inputs: trig), 50
# L-BFGS iterations from length-scales half the visited states' std, warm-started, plus three
# searches from fresh random policies per iteration (the lowest expected cost wins).  The
# warm-started search stalls in a local optimum (a swing that spins through upright, or stalls
# 0.4 rad short where gravity's torque equals 2 N m); a fresh search is what leaves it
# (docs/pilco-tasks.md, issue 30: with 1 fresh search 3 of 5 unseen seeds failed).
# The four searches run in 2 worker processes (search_workers), the same rollouts bit for bit:
# median search 38.5 s instead of 67.3 s on seeds 10-14, idle (docs/pilco-tasks.md).
policy: {kind: rbf, n_basis: 20, max_iter: 50, init_ell_factor: 0.5, restarts: 3, inputs: trig, search_workers: 2}
stop:
  max_rollouts: 10
  initial_random_rollouts: 1 # the example: 4 random rollouts (env.action_space.sample() per step)
  random_levels: extremes    # ours: +-u_max with random signs, each held 0.45 s (3 steps)
  random_hold_s: 0.45
  success: {last_steps: 4, dims: [1], tolerance: 0.2}   # last 4 states (0.6 s, at least 0.5 s) within 0.2 rad
