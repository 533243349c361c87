"""Training sets of the dynamics GPs (PILCO: thesis 2.2.1; PIREM: eqs. 2.58-2.62).

Both functions take a list of real rollouts (:class:`pirem.systems.base.Rollout`, ``x
(T+1,n)``, ``u (T,m)``; a rollout that ended early contributes the steps it has) and
return ``X (N, D)``, ``Y (N, n)`` stacked rollout by rollout, time step by time step.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..features import augment

__all__ = ["transition_dataset", "residual_dataset", "transition_columns", "residual_columns"]


def transition_dataset(rollouts: Sequence, angle_idx=()) -> tuple[np.ndarray, np.ndarray]:
    """PILCO's transitions ``(x_t, u_t) -> x_{t+1} - x_t`` (eqs. 2.18-2.19).

    Columns of ``X`` (``D = n + 2k + m``), the order :func:`pirem.belief.gp_input_moments`
    and :mod:`pirem.algorithms.policy_search` use::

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


def residual_dataset(rollouts: Sequence, x_a, u_a) -> tuple[np.ndarray, np.ndarray]:
    """PIREM's residual set against the approximate-model trajectory (eqs. 2.59-2.62).

    ``x_a (T+1, n)``, ``u_a (T, m)``: the nominal trajectory of the approximate model.
    For every real rollout and step ``t`` (``Dx_t = x^r_t - x^a_t``, ``Du_t = u^r_t - u^a_t``)
    the input is ``xi_t`` with columns (``D = 2n + 2m``)::

        [x^a_t (n) | u^a_t (m) | Dx_t (n) | Du_t (m)]

    and the target is ``Dx_{t+1} - Dx_t`` (``n`` columns).  Angles are differenced
    without wrapping (both trajectories are continuous).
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
        ys.append(dx[1:T + 1] - dx[:T])
    if not xs:
        raise ValueError("no transitions in the given rollouts")
    return np.concatenate(xs), np.concatenate(ys)


def residual_columns(n: int, m: int) -> list[str]:
    """Names of the columns of :func:`residual_dataset`."""
    return ([f"xa{i}" for i in range(n)] + [f"ua{j}" for j in range(m)] + [f"dx{i}" for i in range(n)]
            + [f"du{j}" for j in range(m)])
