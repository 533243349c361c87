"""How well a stored run's residual GP predicts the real ball from measured or smoothed states.

For one PIREM-iLQR run folder and iteration ``k``: the residual GP is fitted (with the run's spec
settings) on the train rollouts of iterations ``0..k-1``, once from the states as measured and
once from states re-estimated by the RTS smoother (``gp.training_states: smoothed``), and its
mean is propagated along the controls of iteration ``k``'s rollout, which it never saw.  Printed
per variant: each output's target std, the RMS of the fit on its own data, the learned noise std,
the share of the target variance the fit explains, and the RMS error of the propagated mean
against the simulator's true position and velocity over the held-out rollout.  The prior alone
(the approximate model's linearisation, ``gp.residual_prior: model``) is the baseline.

Run: ``python benchmarks/training_states.py RUN_FOLDER ITERATION``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pirem.algorithms.build import build_experiment
from pirem.algorithms.pilco import fit_dynamics_gp
from pirem.dataset import training_set
from pirem.spec import parse_spec
from pirem.store import RunReader
from pirem.store.reader import rollout_from_record
from pirem.systems import contact_margin, training_smoother


def propagate(gp, x_a, u_a, G, x0, u):
    """Mean residual trajectory ``x^a + Dx`` along the controls ``u``: ``Dx_{t+1} = Dx_t + G_t [Dx; Du] + m(xi_t)``."""
    dx, out = x0 - x_a[0], []
    for t in range(u.shape[0]):
        du = u[t] - u_a[t]
        step = G[t] @ np.concatenate([dx, du])
        if gp is not None:
            step = step + gp.predict(np.concatenate([x_a[t], u_a[t], dx, du])[None])[0][0]
        dx = dx + step
        out.append(x_a[t + 1] + dx)
    return np.array(out)


def held_out_split(description: str, algorithms: tuple[str, ...]):
    """``(args, spec, train rollouts 0..k-1, rollout k, its true states)`` of the command line's
    ``RUN ITERATION`` for a run of one of ``algorithms``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("run", type=Path)
    ap.add_argument("iteration", type=int)
    args = ap.parse_args()
    reader = RunReader(args.run)
    spec = parse_spec(reader.metadata()["spec"])
    if spec.algorithm not in algorithms:
        raise SystemExit(f"{args.run} is a {spec.algorithm} run; this compares the residual GP of {algorithms}")
    train = {r["iteration"]: rollout_from_record(r) for r in reader.rollouts(kind="train")}
    if args.iteration not in train or args.iteration < 1:
        raise SystemExit(f"iteration {args.iteration} needs a train rollout and one before it")
    held_out = train[args.iteration]
    return (args, spec, [train[k] for k in range(args.iteration)], held_out,
            np.asarray(held_out.extras["true_state"])[1:])


def main() -> None:
    args, spec, history, held_out, truth = held_out_split(__doc__.splitlines()[0],
                                                          ("pirem-ilqr-open", "pirem-ilqr-closed"))
    exp = build_experiment(spec)
    try:
        alg = exp.algorithm
        nominal = alg.nominal()[0]
        G = alg.prior_gains()
        smoothed = spec.model_copy(update={"gp": spec.gp.model_copy(update={"training_states": "smoothed"})})
        variants = {"measured": None, "smoothed": training_smoother(smoothed)}
        d = spec.system.dims
        pos, vel = list(range(d)), list(range(d, 2 * d))
        baseline = propagate(None, nominal.x, nominal.u, G, held_out.x[0], held_out.u)[:len(truth)]
        print(f"{args.run.name}, GP on iterations 0-{args.iteration - 1}, held out: {args.iteration}")
        print(f"prior alone: position {np.sqrt(np.mean((baseline[:, pos] - truth[:, pos]) ** 2)) * 100:.2f} cm, "
              f"velocity {np.sqrt(np.mean((baseline[:, vel] - truth[:, vel]) ** 2)) * 100:.2f} cm/s RMS")
        for name, smoother in variants.items():
            X, Y, data = training_set(history, "residual", contact_margin(spec), x_a=nominal.x, u_a=nominal.u,
                                      prior=G, smoother=smoother)
            gp = fit_dynamics_gp(spec, X, Y, np.random.default_rng(spec.seed), None, data["columns"])
            fit = gp.predict(X)[0]
            print(f"{name}: {X.shape[0]} transitions")
            for e in pos + vel:
                std, rms = Y[:, e].std(), np.sqrt(np.mean((fit[:, e] - Y[:, e]) ** 2))
                print(f"  output {e}: target std {std:.2e}, fit RMS {rms:.2e}, noise std "
                      f"{np.exp(gp.log_hyp[e, -1]):.1e}, explained {100 * (1 - (rms / std) ** 2):.0f} %")
            pred = propagate(gp, nominal.x, nominal.u, G, held_out.x[0], held_out.u)[:len(truth)]
            print(f"  held out: position {np.sqrt(np.mean((pred[:, pos] - truth[:, pos]) ** 2)) * 100:.2f} cm, "
                  f"velocity {np.sqrt(np.mean((pred[:, vel] - truth[:, vel]) ** 2)) * 100:.2f} cm/s RMS")
    finally:
        exp.plant.close()


if __name__ == "__main__":
    main()
