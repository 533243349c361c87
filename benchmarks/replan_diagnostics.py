"""Would receding-horizon re-planning make a stored closed-loop PIREM-iLQR policy hold?

Re-executes iteration ``K`` of a stored run twice over ``--episodes`` fresh start draws (the
stream of ``hold_diagnostics.py``): the stored policy, and a receding-horizon controller that
every ``--every`` steps re-plans the rest of the horizon from the *measured* state with
control-limited iLQR (thesis 2.5) on the learned residual system's mean (:class:`MeanResidual`:
the run's residual GP at that iteration, with its prior mean), warm-started from its last plan
(the stored plan's mean controls at first) and stopped after ``--iterations`` iterations.  Between
re-plans it executes the re-plan's own gains ``u = u_bar_t + K_t (Delta x - Delta x_bar_t)``.  The
objective is the plan's at zero covariance: the saturating cost of ``x^a_t + Delta x_t`` (the
final window weighted), the control weight and the trust region around the stored plan's mean
controls.  Prints per controller the hold count, the episodes' final true position/velocity
[cm, cm/s] and, for the re-planner, the median and maximum wall time of one re-plan against the
plate's 25 ms control period.

Run: ``python benchmarks/replan_diagnostics.py RUN K [--every 2] [--iterations 3] [--episodes 7]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from hold_diagnostics import episodes  # noqa: E402
from pirem.algorithms import build_experiment  # noqa: E402
from pirem.algorithms.costs import saturating_cost  # noqa: E402
from pirem.algorithms.loop import policy_from_message  # noqa: E402
from pirem.control.ilqr import ilqr  # noqa: E402
from pirem.gp.moments import se_function_of  # noqa: E402
from pirem.spec import parse_spec  # noqa: E402
from pirem.store import RunReader, load_gp  # noqa: E402


class MeanResidual:
    """The residual system's mean step ``Delta x' = Delta x + m(xi) + G_t [Delta x; Delta u]``
    (eqs. 2.58-2.62 without the covariance), ``xi = [x^a_t, u^a_t, Delta x, Delta u]``,
    ``Delta u = u - u^a_t`` for the total control ``u``; ``m`` the GP's posterior mean (eq. 2.19),
    ``G (T, n, n+m)`` its prior mean's gains or ``None``.  Batched over rows with time indices."""

    def __init__(self, gp, x_a, u_a, G=None):
        f = se_function_of(gp)
        self.support, self.lam = f.support, f.lam                    # (E,P,D), (E,D)
        self.weights = f.beta * f.sf2[:, None]                       # (E,P)
        self.x_a, self.u_a = np.asarray(x_a, float), np.asarray(u_a, float)
        self.G = None if G is None else np.asarray(G, float)
        self.n, self.m = self.x_a.shape[1], self.u_a.shape[1]

    def _inputs(self, dx, u, t):
        return np.concatenate([self.x_a[t], self.u_a[t], dx, u - self.u_a[t]], axis=1)

    def _gp_mean(self, xi, jacobian: bool):
        diff = self.support[None] - xi[:, None, None, :]                          # (B,E,P,D)
        wk = self.weights[None] * np.exp(-0.5 * np.einsum("bepd,ed->bep", diff * diff, self.lam))
        mean = wk.sum(axis=-1)                                                    # (B,E)
        return mean, (np.einsum("bep,bepd->bed", wk, diff) * self.lam[None] if jacobian else None)

    def step(self, dx, u, t):
        """``Delta x (B,n), u (B,m), t (B,) -> Delta x' (B,n)``."""
        t = np.asarray(t, dtype=int).reshape(-1)
        dx, u = np.atleast_2d(dx), np.atleast_2d(u)
        y, _ = self._gp_mean(self._inputs(dx, u, t), False)
        if self.G is not None:
            y = y + np.einsum("bij,bj->bi", self.G[t], np.concatenate([dx, u - self.u_a[t]], axis=1))
        return dx + y

    def jacobians(self, dx, u, t):
        """``f_x (B,n,n), f_u (B,n,m)`` of :meth:`step` (the GP mean's gradient in closed form)."""
        t = np.asarray(t, dtype=int).reshape(-1)
        _, J = self._gp_mean(self._inputs(np.atleast_2d(dx), np.atleast_2d(u), t), True)
        Jz = J[:, :, self.n + self.m:]                                           # w.r.t. [dx, du]
        if self.G is not None:
            Jz = Jz + self.G[t]
        return np.eye(self.n)[None] + Jz[:, :, :self.n], Jz[:, :, self.n:]


class RecedingHorizon:
    """Re-plans ``t..T-1`` every ``every`` steps from the measured state (the module docstring);
    ``times`` collects each re-plan's wall time [s].  Stateful: an episode starts at ``t = 0``."""

    def __init__(self, dyn: MeanResidual, sat, u_ref, u_max, control_weight, proximal_weight,
                 final_weight, late, every: int, iterations: int):
        self.dyn, self.sat, self.u_ref, self.u_max = dyn, sat, np.asarray(u_ref, float), u_max
        self.rw, self.pw, self.fw, self.late = control_weight, proximal_weight, final_weight, late
        self.every, self.iterations = every, iterations
        self.T, self.n = self.u_ref.shape[0], dyn.n
        self.times: list[float] = []

    def _replan(self, dx0, t0: int, u_init):
        x_a, T = self.dyn.x_a, self.T

        def running(dx, u, t):
            tt = np.asarray(t, dtype=int) + t0
            du = u - self.u_ref[tt]
            return (np.where(tt > self.late, self.fw, 1.0) * self.sat(x_a[tt] + dx)
                    + 0.5 * self.rw * np.sum(u * u, axis=1) + 0.5 * self.pw * np.sum(du * du, axis=1))

        return ilqr(lambda dx, u, t: self.dyn.step(dx, u, np.asarray(t) + t0), running,
                    lambda dx: self.fw * self.sat(x_a[T] + np.atleast_2d(dx)), dx0, u_init,
                    -self.u_max, self.u_max, max_iter=self.iterations, tol=1e-9, grad_tol=1e-9,
                    reg_init=1e-6, reg_min=1e-9, time_varying=True,
                    dynamics_derivatives=lambda dx, u, t: self.dyn.jacobians(dx, u, np.asarray(t) + t0))

    def __call__(self, x, t: int):
        dx = np.asarray(x, float) - self.dyn.x_a[t]
        if t == 0:
            self.u, self.dx_bar, self.K = self.u_ref.copy(), np.zeros((self.T + 1, self.n)), None
        if t % self.every == 0:
            start = time.perf_counter()
            res = self._replan(dx, t, self.u[t:])
            self.times.append(time.perf_counter() - start)
            self.u[t:], self.dx_bar[t:] = res.u, res.x
            self.K = np.zeros((self.T,) + res.K.shape[1:])
            self.K[t:] = res.K
        return np.clip(self.u[t] + self.K[t] @ (dx - self.dx_bar[t]), -self.u_max, self.u_max)


def receding_horizon_of(run: Path, k: int, every: int, iterations: int) -> RecedingHorizon:
    """The re-planner of iteration ``k`` of a stored closed-loop PIREM-iLQR run."""
    reader = RunReader(run)
    spec = parse_spec(reader.metadata()["spec"], str(run))
    exp = build_experiment(spec)
    try:
        alg = exp.algorithm
        nominal = alg.nominal()[0]
        x_a, u_a = nominal.x, nominal.u
        G = alg.prior_gains() if spec.gp.residual_prior == "model" else None
        u_max = exp.u_max
    finally:
        exp.plant.close()
    policy = policy_from_message([m.data for m in reader.messages("/policy", iteration=k)][-1])
    mean = np.array([m.data["mean"] for m in reader.messages("/prediction", iteration=k)])
    u_plan = np.array([policy(mean[t], t) for t in range(spec.horizon)]).reshape(spec.horizon, -1)
    c = spec.cost
    return RecedingHorizon(MeanResidual(load_gp(run, k), x_a, u_a, G), saturating_cost(spec), u_plan, u_max,
                           c.control_weight, spec.ilqr.belief_proximal_weight, c.final_weight,
                           spec.horizon - c.final_steps, every, iterations)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("iteration", type=int)
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=7)
    args = ap.parse_args()
    reader = RunReader(args.run)
    spec_data = reader.metadata()["spec"]
    stored = policy_from_message([m.data for m in reader.messages("/policy", iteration=args.iteration)][-1])
    replanner = receding_horizon_of(args.run, args.iteration, args.every, args.iterations)
    for name, policy in (("stored", stored), (f"re-planned every {args.every} steps", replanner)):
        held, finals = episodes(spec_data, policy, args.iteration, args.episodes)
        line = f"{name}: holds {held}/{args.episodes}   final x/v [cm, cm/s]: {' '.join(finals)}"
        if policy is replanner:
            ms = 1000 * np.asarray(replanner.times)
            line += f"   re-plan median {np.median(ms):.0f} ms, max {ms.max():.0f} ms (period 25 ms)"
        print(line, flush=True)


if __name__ == "__main__":
    main()
