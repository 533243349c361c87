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

import re
from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from .features import augment
from .kinematics import smooth

__all__ = ["transition_dataset", "residual_dataset", "transition_columns", "residual_columns",
           "contact_exclusions", "training_record", "dataset_from_record", "training_set",
           "active_inputs", "gp_snapshot", "smoothed_rollouts"]

#: Why a transition is left out of a training set (the snapshot's ``data.excluded``).
CONTACT_REASON = "fence contact"


def _kept(excluded: dict | None, T: int) -> np.ndarray:
    """Mask ``(T,)`` of the transitions of one rollout that enter the training set."""
    keep = np.ones(T, dtype=bool)
    if excluded:
        steps = np.asarray([t for t in excluded.get("steps", ()) if t < T], dtype=int)
        keep[steps] = False
    return keep


def contact_exclusions(rollouts: Sequence, margin: int, before: int = 0) -> list[dict]:
    """The transitions a fence contact spoils, per rollout (thesis fig. 3.11).

    A plant that reports ``fence_contact`` (the extra of step ``t``: contact at the state
    ``x_{t+1}``) marks the transitions ``x_t -> x_{t+1}`` that start or end in contact, and
    the ``margin`` transitions after a contact (the differenced or filtered velocity still
    carries the bounce) and the ``before`` transitions before it (a smoother's estimate
    carries it backwards too).  Returns ``[{"iteration": i, "steps": [t, ...], "reason": ...}]``
    for the rollouts with any, ``i`` the rollout's index.
    """
    out = []
    for i, r in enumerate(rollouts):
        contact = np.asarray(r.extras.get("fence_contact", ()), dtype=bool).reshape(-1)
        if not contact.any():
            continue
        T = int(np.asarray(r.u).shape[0])
        at_state = np.zeros(T + 1, dtype=bool)        # contact at x_s, s = 0..T
        at_state[1:len(contact) + 1] = contact[:T]
        bad = np.zeros(T, dtype=bool)
        for t in np.flatnonzero(at_state):
            bad[max(0, t - 1 - before):min(T, t + margin + 1)] = True   # ends (t-1), starts (t) in contact, margins
        out.append({"iteration": i, "steps": np.flatnonzero(bad).tolist(), "reason": CONTACT_REASON})
    return out


def transition_dataset(rollouts: Sequence, angle_idx=(), excluded: Sequence[dict] = ()
                       ) -> tuple[np.ndarray, np.ndarray]:
    """PILCO's transitions ``(x_t, u_t) -> x_{t+1} - x_t`` (eqs. 2.18-2.19).

    Columns of ``X`` (``D = n + 2k + m``), the order :mod:`pirem.algorithms.policy_search`
    and :mod:`pirem.algorithms.belief_ilqr` use::

        [x_t (n) | sin x_t[i_1], cos x_t[i_1], ..., sin x_t[i_k], cos x_t[i_k] | u_t (m)]

    (the raw angle stays in ``x_t``).  ``Y = x_{t+1} - x_t`` (``n`` columns).  ``excluded``
    (:func:`contact_exclusions`) names transitions left out, by rollout index.
    """
    skip = {e["iteration"]: e for e in excluded}
    xs, ys = [], []
    for i, r in enumerate(rollouts):
        x = np.asarray(r.x, dtype=np.float64)
        u = np.asarray(r.u, dtype=np.float64).reshape(x.shape[0] - 1, -1)
        T = u.shape[0]
        keep = _kept(skip.get(i), T)
        if not keep.any():
            continue
        xs.append(np.concatenate([augment(x[:T], angle_idx), u], axis=1)[keep])
        ys.append((x[1:T + 1] - x[:T])[keep])
    if not xs:
        raise ValueError("no transitions in the given rollouts")
    return np.concatenate(xs), np.concatenate(ys)


def transition_columns(n: int, m: int, angle_idx=()) -> list[str]:
    """Names of the columns of :func:`transition_dataset`."""
    return ([f"x{i}" for i in range(n)] + [f"{f}(x{i})" for i in angle_idx for f in ("sin", "cos")]
            + [f"u{j}" for j in range(m)])


def residual_dataset(rollouts: Sequence, x_a, u_a, prior=None, excluded: Sequence[dict] = (),
                     inputs: str = "nominal") -> tuple[np.ndarray, np.ndarray]:
    """PIREM's residual set against the approximate-model trajectory (eqs. 2.59-2.62).

    ``x_a (T+1, n)``, ``u_a (T, m)``: the nominal trajectory of the approximate model.
    For every real rollout and step ``t`` (``Dx_t = x^r_t - x^a_t``, ``Du_t = u^r_t - u^a_t``)
    the input is ``xi_t`` with columns (``D = 2n + 2m``)::

        [x^a_t (n) | u^a_t (m) | Dx_t (n) | Du_t (m)]

    and the target is ``Dx_{t+1} - Dx_t`` (``n`` columns).  Angles are differenced
    without wrapping (both trajectories are continuous).  With a linear prior mean
    ``prior = G (T, n, n+m)`` the target is ``Dx_{t+1} - Dx_t - G_t [Dx_t; Du_t]`` (the GP
    models what the prior does not explain).  ``excluded`` as in :func:`transition_dataset`.
    ``inputs="state"`` (``gp.residual_inputs``, not in the thesis): the input is the real
    ``[x^r_t | u^r_t] = [x^a_t + Dx_t | u^a_t + Du_t]`` instead of ``xi_t``; with the model's
    linearisation as ``prior`` the target is then, to first order, the model's mismatch
    ``f^r(x^r_t, u^r_t) - f^a(x^r_t, u^r_t)``, a function of the real state alone.
    """
    if inputs not in ("nominal", "state"):
        raise ValueError(f"residual inputs {inputs!r}: expected 'nominal' or 'state'")
    x_a = np.asarray(x_a, dtype=np.float64)
    u_a = np.asarray(u_a, dtype=np.float64).reshape(x_a.shape[0] - 1, -1)
    skip = {e["iteration"]: e for e in excluded}
    xs, ys = [], []
    for i, r in enumerate(rollouts):
        x = np.asarray(r.x, dtype=np.float64)
        u = np.asarray(r.u, dtype=np.float64).reshape(x.shape[0] - 1, -1)
        T = min(u.shape[0], u_a.shape[0])
        keep = _kept(skip.get(i), T)
        if not keep.any():
            continue
        dx = x[:T + 1] - x_a[:T + 1]
        du = u[:T] - u_a[:T]
        rows = [x[:T], u[:T]] if inputs == "state" else [x_a[:T], u_a[:T], dx[:T], du]
        xs.append(np.concatenate(rows, axis=1)[keep])
        y = dx[1:T + 1] - dx[:T]
        if prior is not None:
            y = y - np.einsum("tiq,tq->ti", np.asarray(prior)[:T], np.concatenate([dx[:T], du], axis=1))
        ys.append(y[keep])
    if not xs:
        raise ValueError("no transitions in the given rollouts")
    return np.concatenate(xs), np.concatenate(ys)


def residual_columns(n: int, m: int, inputs: str = "nominal") -> list[str]:
    """Names of the columns of :func:`residual_dataset`."""
    if inputs == "state":
        return transition_columns(n, m)
    return ([f"xa{i}" for i in range(n)] + [f"ua{j}" for j in range(m)] + [f"dx{i}" for i in range(n)]
            + [f"du{j}" for j in range(m)])


def smoothed_rollouts(rollouts: Sequence, smoother: dict | None) -> list:
    """``rollouts`` with the states a :func:`training_record`'s ``smoother`` re-estimates
    (None: unchanged): the RTS smoother (:func:`pirem.kinematics.smooth`) over each rollout's
    measured positions ``x[:, positions]`` gives the positions and the velocities
    ``x[:, velocities]``; the other states stay as measured."""
    if smoother is None:
        return list(rollouts)
    pos, vel = list(smoother["positions"]), list(smoother["velocities"])
    out = []
    for r in rollouts:
        x = np.array(r.x, dtype=np.float64)
        est = smooth(x[:, pos], smoother["dt"], smoother["process_std"], smoother["noise_std"], smoother["order"])
        x[:, pos], x[:, vel] = est[:, :, 0], est[:, :, 1]
        out.append(replace(r, x=x))
    return out


def training_record(rollouts: Sequence, kind: str, *, angle_idx=(), x_a=None, u_a=None, prior=None,
                    inputs: str = "nominal", excluded: Sequence[dict] = (), smoother: dict | None = None) -> dict:
    """The composition of a training set: ``kind`` (``transition`` or ``residual``), the
    rollouts (index ``i`` = the train rollout of iteration ``i``) and the steps each gave,
    ``angle_idx`` or the nominal trajectory ``x_a, u_a`` and the prior mean ``G``, the
    column names (a residual set's ``inputs``: ``nominal`` or ``state``, as
    :func:`residual_dataset`), the transitions left out with the reason (``excluded``) and the
    ``smoother`` of the states (:func:`smoothed_rollouts`; None: the measured states)."""
    T_a = None if u_a is None else np.asarray(u_a).shape[0]
    used = []
    for i, r in enumerate(rollouts):
        T = int(np.asarray(r.u).shape[0]) if T_a is None else min(int(np.asarray(r.u).shape[0]), T_a)
        if T:
            used.append({"iteration": i, "steps": T})
    rec = {"kind": kind, "rollouts": used, "excluded": [dict(e) for e in excluded]}
    if smoother is not None:
        rec["smoother"] = dict(smoother)
    first = next(r for r in rollouts if np.asarray(r.u).shape[0])
    n, m = np.asarray(first.x).shape[1], np.asarray(first.u).reshape(np.asarray(first.u).shape[0], -1).shape[1]
    rec["columns"] = transition_columns(n, m, angle_idx) if kind == "transition" else residual_columns(n, m, inputs)
    if kind == "transition":
        rec["angle_idx"] = [int(i) for i in angle_idx]
    else:
        rec["x_a"] = np.asarray(x_a, dtype=np.float64).tolist()
        rec["u_a"] = np.asarray(u_a, dtype=np.float64).tolist()
        rec["prior_mean"] = None if prior is None else {"kind": "linear", "G": np.asarray(prior).tolist()}
        if inputs != "nominal":
            rec["inputs"] = inputs
    return rec


def dataset_from_record(record: dict, rollouts: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(X, Y)`` of a :func:`training_record` from ``rollouts`` (iteration -> rollout)."""
    missing = [r["iteration"] for r in record["rollouts"] if r["iteration"] not in rollouts]
    if missing:
        raise KeyError(f"the training set needs the train rollouts of iterations {missing}")
    used = smoothed_rollouts([rollouts[r["iteration"]] for r in record["rollouts"]], record.get("smoother"))
    position = {r["iteration"]: j for j, r in enumerate(record["rollouts"])}
    excluded = [{**e, "iteration": position[e["iteration"]]} for e in record.get("excluded", ())
                if e["iteration"] in position]
    if record["kind"] == "transition":
        return transition_dataset(used, record["angle_idx"], excluded)
    prior = record.get("prior_mean")
    return residual_dataset(used, record["x_a"], record["u_a"], None if prior is None else prior["G"], excluded,
                            record.get("inputs", "nominal"))


def training_set(rollouts: Sequence, kind: str, contact_margin: int | None, smoother: dict | None = None,
                 **kw) -> tuple[np.ndarray, np.ndarray, dict]:
    """``(X, Y, record)`` of the GP training set of ``rollouts``: the :func:`training_record`
    (``kw``: ``angle_idx`` or ``x_a, u_a, prior``) with the fence-contact transitions left
    out (:func:`contact_exclusions`; ``contact_margin=None`` keeps them; with a ``smoother`` as many
    before a contact as after it), and the data built from that record, the same way
    :func:`pirem.store.load_gp` rebuilds it."""
    excluded = [] if contact_margin is None else contact_exclusions(
        rollouts, contact_margin, before=0 if smoother is None else contact_margin)
    record = training_record(rollouts, kind, excluded=excluded, smoother=smoother, **kw)
    X, Y = dataset_from_record(record, dict(enumerate(rollouts)))
    return X, Y, record


def _column_owner(name: str) -> tuple[str, int]:
    """``("state", i)`` or ``("control", j)`` of a training-set column name."""
    match = re.fullmatch(r"(?:sin\(|cos\()?(x|xa|dx)(\d+)\)?", name)
    if match:
        return "state", int(match.group(2))
    match = re.fullmatch(r"(u|ua|du)(\d+)", name)
    if match:
        return "control", int(match.group(2))
    raise ValueError(f"unknown training-set column {name!r}")


def active_inputs(columns: Sequence[str], groups: Sequence[Any] | None, n: int) -> np.ndarray | None:
    """Per-output input mask ``(n, D)`` from ``gp.input_groups`` (None: all inputs).

    Output ``e`` (the change of state ``e``) belongs to the group that lists state ``e``;
    its GP sees the columns derived from that group's input states (``inputs``, default its
    states) and controls (``x_i``, ``sin/cos x_i``, ``xa_i``, ``dx_i``; ``u_j``, ``ua_j``,
    ``du_j``), e.g. one group per plate axis (the axes' dynamics are nearly decoupled), or
    per output its physical inputs (the reference PILCO code's per-output input lists)."""
    if not groups:
        return None
    owners = [_column_owner(c) for c in columns]
    mask = np.zeros((n, len(columns)), dtype=bool)
    for g in groups:
        states = g.states if g.inputs is None else g.inputs
        use = np.array([(kind == "state" and i in states) or (kind == "control" and i in g.controls)
                        for kind, i in owners])
        for e in g.states:
            mask[e] = use
    return mask


def gp_snapshot(gp, record: dict, X: np.ndarray, n_probe: int = 5) -> dict:
    """The ``/gp`` message: the GP's own snapshot (hyperparameters, pseudo-inputs, fit
    statistics), the training-set ``record`` and, as a check for whoever rebuilds it, the
    latent predictions at ``n_probe`` training inputs (``probe``)."""
    idx = np.unique(np.linspace(0, X.shape[0] - 1, min(n_probe, X.shape[0])).round().astype(int))
    mean, var = gp.predict(X[idx])
    return {**gp.to_snapshot(), "data": record,
            "probe": {"inputs": X[idx].tolist(), "mean": mean.tolist(), "var": var.tolist()}}
