"""What PIREM's residual GP learns from the thesis' inputs and from the real state.

For one PIREM run folder (``algorithm: pirem``) and iteration ``k``: the residual GP is fitted
(with the run's spec settings) on the train rollouts of iterations ``0..k-1`` three ways, and
its mean is propagated along the controls of iteration ``k``'s rollout, which it never saw:

* ``thesis``: inputs ``[x^a, u^a, dx, du]``, zero prior mean (thesis eq. 2.61);
* ``nominal + prior``: the same inputs, the model's linearisation ``G_t [dx; du]`` as prior mean
  (``gp.residual_prior: model``);
* ``state + prior``: the real ``[x^a + dx, u^a + du]`` with that prior (``gp.residual_inputs: state``).

Printed per variant: the learned length-scales and noise std of each output, and the RMS error of
the propagated mean against the simulator's true position and velocity over the held-out rollout
(the model's nominal trajectory, the rollout's own nominal, is the baseline).

Run: ``python benchmarks/residual_inputs.py RUN_FOLDER ITERATION``.
"""
from __future__ import annotations

import numpy as np
from training_states import held_out_split   # the run and its held-out rollout, read the same way

from pirem.algorithms.build import build_experiment
from pirem.algorithms.ilqr_plan import model_prior
from pirem.algorithms.pilco import fit_dynamics_gp
from pirem.dataset import training_set
from pirem.systems import contact_margin, training_smoother

#: variant -> (gp.residual_inputs, with the model's linear prior)
VARIANTS = {"thesis": ("nominal", False), "nominal + prior": ("nominal", True), "state + prior": ("state", True)}


def propagate(gp, x_a, u_a, G, inputs, x0, u):
    """Mean trajectory ``x^a + Dx`` along the controls ``u``: ``Dx_{t+1} = Dx_t + G_t [Dx; Du] +
    m(input_t)`` (``G = None``: no prior), the GP read at ``[x^a, u^a, Dx, Du]`` or at the real
    ``[x^a + Dx, u]``."""
    dx, out = x0 - x_a[0], []
    for t in range(u.shape[0]):
        du = u[t] - u_a[t]
        z = np.concatenate([x_a[t] + dx, u[t]] if inputs == "state" else [x_a[t], u_a[t], dx, du])
        step = gp.predict(z[None])[0][0] + (0.0 if G is None else G[t] @ np.concatenate([dx, du]))
        dx = dx + step
        out.append(x_a[t + 1] + dx)
    return np.array(out)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a ** 2)))


def main() -> None:
    args, spec, history, held_out, truth = held_out_split(__doc__.splitlines()[0], ("pirem",))
    exp = build_experiment(spec)
    try:
        alg = exp.algorithm
        alg.plan(0, [], np.random.default_rng([spec.seed, 0]))   # the nominal trajectory, as the run made it
        x_a, u_a = alg.nominal.x_a, alg.nominal.u_a
        G = model_prior(alg.model, x_a, u_a)
        T = min(len(truth), u_a.shape[0])
        d = spec.system.dims
        pos, vel = list(range(d)), list(range(d, 2 * d))
        base = x_a[1:T + 1] - truth[:T]
        print(f"{args.run.name}, GP on iterations 0-{args.iteration - 1}, held out: {args.iteration}")
        print(f"the model's nominal: position {rms(base[:, pos]) * 100:.2f} cm, velocity {rms(base[:, vel]) * 100:.2f}"
              " cm/s RMS")
        for name, (inputs, with_prior) in VARIANTS.items():
            prior = G if with_prior else None
            X, Y, data = training_set(history, "residual", contact_margin(spec), x_a=x_a, u_a=u_a, prior=prior,
                                      inputs=inputs, smoother=training_smoother(spec))
            gp = fit_dynamics_gp(spec, X, Y, np.random.default_rng(spec.seed), None, data["columns"])
            lh = np.asarray(gp.log_hyp)
            print(f"{name}: {X.shape[0]} transitions, inputs {', '.join(data['columns'])}")
            for e in pos + vel:
                ells = ", ".join(f"{c} {np.exp(v):.3g}" for c, v, a in
                                 zip(data["columns"], lh[e, :-2], gp.fit_info["active"][e]) if a)
                print(f"  output {e}: noise std {np.exp(lh[e, -1]):.1e}, length-scales {ells}")
            err = propagate(gp, x_a, u_a, prior, inputs, held_out.x[0], held_out.u[:T]) - truth[:T]
            print(f"  held out: position {rms(err[:, pos]) * 100:.2f} cm, velocity {rms(err[:, vel]) * 100:.2f}"
                  " cm/s RMS")
    finally:
        exp.plant.close()


if __name__ == "__main__":
    main()
