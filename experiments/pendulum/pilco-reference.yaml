# PILCO on the pendulum task of the reference implementation (UCL-SML/pilco-matlab,
# scenarios/pendulum, settings.m), with that implementation's name for each setting.
# Physics as eq. 3.1 (a rod, I = m l^2 / 3, torque at the pivot, theta = 0 hanging); the
# reference measures theta = 0 hanging too, so its target [0, pi] is ours.
name: pendulum-pilco-reference
seed: 0
algorithm: pilco
system:
  kind: pendulum
  real: {friction: 0.01, mass: 1.0, length: 1.0, gravity: 9.82}   # plant.dynamics (dynamics_pendulum.m): b, m, l, g
  approx: {friction: 0.01, mass: 1.0, length: 1.0, gravity: 9.82}  # unused by PILCO
  measurement_noise_std: [0.1, 0.01]   # plant.noise: std 0.1 rad/s on dtheta, 0.01 rad on theta
dt: 0.1                      # dt (zero-order hold, plant.ctrl = @zoh)
horizon: 40                  # H = T/dt, T = 4 s
start: {mean: [0.0, 0.0], std: 0.1}   # mu0 = [0 0]', S0 = 0.01 eye(2): hanging
target: [0.0, 3.141592653589793]      # cost.target: upright, at rest
u_max: [2.5]                 # policy.maxU
cost:                        # loss.m: 1 - exp(-d^2 / (2 cost.width^2)), d the tip's distance from upright
  kind: saturating
  width: 0.5                 # cost.width
  weights: [0.0, 1.0]        # cost.p = l = 1: the angle acts through (sin, cos), i.e. the tip distance
gp: {restarts: 1, max_iter: 100, sparse_above: 400, n_inducing: 100}   # dynmodel (trainGP); ours, warm-started
# nc = 20 centres (conCat(@congp, @gSat)) on poli = [1 3 4], i.e. [dtheta, sin theta, cos theta]:
# policy.inputs: trig (with the raw angle the policy is not periodic, and a swing past upright
# meets an untrained policy at 3 pi).  The reference bounds its optimiser by opt.length line
# searches; we run 75 L-BFGS iterations from length-scales half the visited states' std.
policy: {kind: rbf, n_basis: 20, max_iter: 75, init_ell_factor: 0.5, inputs: trig}
stop:
  max_rollouts: 10           # N: learning episodes (ours: 10 real rollouts in all)
  initial_random_rollouts: 1 # J = 1
  # The reference's random rollout draws U(-maxU, maxU) each step; ours holds +-u_max with
  # random signs for 0.4 s (a random telegraph signal), which swings the pendulum far wider.
  random_levels: extremes
  random_hold_s: 0.4
  success: {last_steps: 5, dims: [1], tolerance: 0.2}   # last 0.5 s within 0.2 rad of upright
