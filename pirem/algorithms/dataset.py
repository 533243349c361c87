"""Training sets of the dynamics GPs (PILCO: thesis 2.2.1; PIREM: eqs. 2.58-2.62).

Both functions take a list of real rollouts (:class:`pirem.systems.base.Rollout`, ``x
(T+1,n)``, ``u (T,m)``; a rollout that ended early contributes the steps it has) and
return ``X (N, D)``, ``Y (N, n)`` stacked rollout by rollout, time step by time step.

A training set is also described by a JSON-friendly *record* (:func:`training_record`:
which rollouts and steps, how the rows are formed, any prior mean) that the GP snapshot
stores, so that :func:`pirem.store.load_gp` rebuilds the exact predictor of an iteration
from the stored rollouts (:func:`dataset_from_record`).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..features import augment

__all__ = ["transition_dataset", "residual_dataset", "transition_columns", "residual_columns",
           "training_record", "dataset_from_record", "gp_snapshot"]


def transition_dataset(rollouts: Sequence, angle_idx=()) -> tuple[np.ndarray, np.ndarray]:
    """PILCO's transitions ``(x_t, u_t) -> x_{t+1} - x_t`` (eqs. 2.18-2.19).

    Columns of ``X`` (``D = n + 2k + m``), the order :mod:`pirem.algorithms.policy_search`
    and :mod:`pirem.algorithms.belief_ilqr` use::

        [x_t (n) | sin x_t[i_1], cos x_t[i_1], ..., sin x_t[i_k], cos x_t[i_k] | u_t (m)]

    (the raw angle stays in ``x_t``).  ``Y = x_{t+1} - x_t`` (``n`` columns).
    """
    xs, ys = [], []
    for r in rollouts:
        x = np.asarray(r.x, dtype=np.float64)
        u = np.asarray(r.u, dtype=np.float64).reshape(x.shape[0] - 1, -1)
        T = u.shape[0]
        if T == 0:
            continue
        xs.append(np.concatenate([augment(x[:T], angle_idx), u], axis=1))
        ys.append(x[1:T + 1] - x[:T])
    if not xs:
        raise ValueError("no transitions in the given rollouts")
    return np.concatenate(xs), np.concatenate(ys)


def transition_columns(n: int, m: int, angle_idx=()) -> list[str]:
    """Names of the columns of :func:`transition_dataset`."""
    return ([f"x{i}" for i in range(n)] + [f"{f}(x{i})" for i in angle_idx for f in ("sin", "cos")]
            + [f"u{j}" for j in range(m)])


def residual_dataset(rollouts: Sequence, x_a, u_a, prior=None) -> tuple[np.ndarray, np.ndarray]:
    """PIREM's residual set against the approximate-model trajectory (eqs. 2.59-2.62).

    ``x_a (T+1, n)``, ``u_a (T, m)``: the nominal trajectory of the approximate model.
    For every real rollout and step ``t`` (``Dx_t = x^r_t - x^a_t``, ``Du_t = u^r_t - u^a_t``)
    the input is ``xi_t`` with columns (``D = 2n + 2m``)::

        [x^a_t (n) | u^a_t (m) | Dx_t (n) | Du_t (m)]

    and the target is ``Dx_{t+1} - Dx_t`` (``n`` columns).  Angles are differenced
    without wrapping (both trajectories are continuous).  With a linear prior mean
    ``prior = G (T, n, n+m)`` the target is ``Dx_{t+1} - Dx_t - G_t [Dx_t; Du_t]`` (the GP
    models what the prior does not explain).
    """
    x_a = np.asarray(x_a, dtype=np.float64)
    u_a = np.asarray(u_a, dtype=np.float64).reshape(x_a.shape[0] - 1, -1)
    xs, ys = [], []
    for r in rollouts:
        x = np.asarray(r.x, dtype=np.float64)
        u = np.asarray(r.u, dtype=np.float64).reshape(x.shape[0] - 1, -1)
        T = min(u.shape[0], u_a.shape[0])
        if T == 0:
            continue
        dx = x[:T + 1] - x_a[:T + 1]
        du = u[:T] - u_a[:T]
        xs.append(np.concatenate([x_a[:T], u_a[:T], dx[:T], du], axis=1))
        y = dx[1:T + 1] - dx[:T]
        if prior is not None:
            y = y - np.einsum("tiq,tq->ti", np.asarray(prior)[:T], np.concatenate([dx[:T], du], axis=1))
        ys.append(y)
    if not xs:
        raise ValueError("no transitions in the given rollouts")
    return np.concatenate(xs), np.concatenate(ys)


def residual_columns(n: int, m: int) -> list[str]:
    """Names of the columns of :func:`residual_dataset`."""
    return ([f"xa{i}" for i in range(n)] + [f"ua{j}" for j in range(m)] + [f"dx{i}" for i in range(n)]
            + [f"du{j}" for j in range(m)])


def training_record(rollouts: Sequence, kind: str, *, angle_idx=(), x_a=None, u_a=None, prior=None) -> dict:
    """The composition of a training set: ``kind`` (``transition`` or ``residual``), the
    rollouts (index ``i`` = the train rollout of iteration ``i``) and the steps each gave,
    ``angle_idx`` or the nominal trajectory ``x_a, u_a`` and the prior mean ``G``, and the
    transitions left out (none: every finite step of every rollout enters)."""
    T_a = None if u_a is None else np.asarray(u_a).shape[0]
    used = []
    for i, r in enumerate(rollouts):
        T = int(np.asarray(r.u).shape[0]) if T_a is None else min(int(np.asarray(r.u).shape[0]), T_a)
        if T:
            used.append({"iteration": i, "steps": T})
    rec = {"kind": kind, "rollouts": used, "excluded": []}
    if kind == "transition":
        rec["angle_idx"] = [int(i) for i in angle_idx]
    else:
        rec["x_a"] = np.asarray(x_a, dtype=np.float64).tolist()
        rec["u_a"] = np.asarray(u_a, dtype=np.float64).tolist()
        rec["prior_mean"] = None if prior is None else {"kind": "linear", "G": np.asarray(prior).tolist()}
    return rec


def dataset_from_record(record: dict, rollouts: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(X, Y)`` of a :func:`training_record` from ``rollouts`` (iteration -> rollout)."""
    missing = [r["iteration"] for r in record["rollouts"] if r["iteration"] not in rollouts]
    if missing:
        raise KeyError(f"the training set needs the train rollouts of iterations {missing}")
    used = [rollouts[r["iteration"]] for r in record["rollouts"]]
    if record["kind"] == "transition":
        return transition_dataset(used, record["angle_idx"])
    prior = record.get("prior_mean")
    return residual_dataset(used, record["x_a"], record["u_a"], None if prior is None else prior["G"])


def gp_snapshot(gp, record: dict, X: np.ndarray, n_probe: int = 5) -> dict:
    """The ``/gp`` message: the GP's own snapshot (hyperparameters, pseudo-inputs, fit
    statistics), the training-set ``record`` and, as a check for whoever rebuilds it, the
    latent predictions at ``n_probe`` training inputs (``probe``)."""
    idx = np.unique(np.linspace(0, X.shape[0] - 1, min(n_probe, X.shape[0])).round().astype(int))
    mean, var = gp.predict(X[idx])
    return {**gp.to_snapshot(), "data": record,
            "probe": {"inputs": X[idx].tolist(), "mean": mean.tolist(), "var": var.tolist()}}
