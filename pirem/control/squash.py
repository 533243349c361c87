"""Sin squashing ``u = e * (9 sin x + sin 3x) / 8`` and its Gaussian moments (eq. 2.40).

For ``x ~ N(m, s)`` every dimension is squashed elementwise.  The moments are exact
(the squashing is a trigonometric polynomial):

* ``E[sin(a x_i)] = exp(-a^2 s_ii / 2) sin(a m_i)``
* ``E[sin(a x_i) sin(b x_j)] = (E[cos(a x_i - b x_j)] - E[cos(a x_i + b x_j)]) / 2`` with
  ``E[cos(w^T x)] = exp(-w^T s w / 2) cos(w^T m)``
* ``cov[x, sin(a x_j)] = s[:, j] a exp(-a^2 s_jj / 2) cos(a m_j)`` (Stein's lemma),

so ``C = cov[x, u] = s * g`` with ``g_j = E[du_j/dx_j]``.

Derivative convention (shared by all probabilistic blocks): derivatives w.r.t. ``s``
treat it as ``D*D`` independent entries and are symmetrised over the last two axes, so
``dX = sum(dXds * ds)`` for a symmetric perturbation ``ds``.
"""

from __future__ import annotations

import numpy as np

from ..gp.moments import MomentDerivatives

__all__ = ["MomentDerivatives", "squash", "squash_gain", "squash_moments", "sym"]

_COEF = np.array([9.0 / 8.0, 1.0 / 8.0])  # sigma(x) = sum_k c_k sin(a_k x)   (eq. 2.40)
_FREQ = np.array([1.0, 3.0])


def sym(a: np.ndarray) -> np.ndarray:
    """Symmetrise over the last two axes: ``(A + A^T) / 2``."""
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def squash(x, scale) -> np.ndarray:
    """Deterministic squashing ``scale * (9 sin x + sin 3x) / 8`` (eq. 2.40), batched."""
    x = np.asarray(x, dtype=np.float64)
    return np.asarray(scale, dtype=np.float64) * (9.0 * np.sin(x) + np.sin(3.0 * x)) / 8.0


def squash_moments(m, s, scale, derivatives: bool = False):
    """Moments of ``u = scale * sigma(x)``, ``x ~ N(m, s)`` (eq. 2.40).

    Returns ``M (D,)``, ``S (D,D)``, ``C = cov[x, u] (D,D)`` and, with
    ``derivatives=True``, a :data:`MomentDerivatives` as fourth element.
    """
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = np.asarray(s, dtype=np.float64)
    D = m.size
    e = np.broadcast_to(np.asarray(scale, dtype=np.float64), (D,))
    v = np.diag(s)
    a = _FREQ[:, None]  # (K,1)
    c = _COEF[:, None]
    ex = np.exp(-0.5 * a**2 * v[None, :])  # (K,D)
    sn = np.sin(a * m[None, :])
    cs = np.cos(a * m[None, :])

    M = e * np.sum(c * ex * sn, axis=0)
    g = e * np.sum(c * a * ex * cs, axis=0)  # E[du/dx]
    C = s * g[None, :]

    # E[u_i u_j] = e_i e_j sum_{k,l} c_k c_l E[sin(a_k x_i) sin(a_l x_j)]
    ee = e[:, None] * e[None, :]
    Euu = np.zeros((D, D))
    if derivatives:
        I = np.eye(D)
        dEdm = np.zeros((D, D, D))
        dEds = np.zeros((D, D, D, D))
        Pii = (I[:, :, None] * I[:, None, :])[:, None, :, :]  # (i,1,p,q) d s_ii / d s_pq
        Pjj = (I[:, :, None] * I[:, None, :])[None, :, :, :]  # (1,j,p,q)
        Pij = I[:, None, :, None] * I[None, :, None, :]  # (i,j,p,q) d s_ij / d s_pq
        Di = I[:, None, :]  # (i,1,p) d m_i / d m_p
        Dj = I[None, :, :]
    for k in range(2):
        for l in range(2):
            A, B = _FREQ[k], _FREQ[l]
            w = ee * _COEF[k] * _COEF[l] * 0.5
            base = A**2 * v[:, None] + B**2 * v[None, :]
            qm = -0.5 * (base - 2 * A * B * s)
            qp = -0.5 * (base + 2 * A * B * s)
            am = A * m[:, None] - B * m[None, :]
            ap = A * m[:, None] + B * m[None, :]
            em, ep = np.exp(qm), np.exp(qp)
            Euu += w * (em * np.cos(am) - ep * np.cos(ap))
            if derivatives:
                dEdm += w[:, :, None] * (
                    -em[:, :, None] * np.sin(am)[:, :, None] * (A * Di - B * Dj)
                    + ep[:, :, None] * np.sin(ap)[:, :, None] * (A * Di + B * Dj)
                )
                dqm = -0.5 * (A**2 * Pii + B**2 * Pjj) + A * B * Pij
                dqp = -0.5 * (A**2 * Pii + B**2 * Pjj) - A * B * Pij
                dEds += w[:, :, None, None] * (
                    (em * np.cos(am))[:, :, None, None] * dqm
                    - (ep * np.cos(ap))[:, :, None, None] * dqp
                )
    S = Euu - np.outer(M, M)
    S = 0.5 * (S + S.T)
    if not derivatives:
        return M, S, C

    I = np.eye(D)
    dMdm = np.diag(g)
    dMds = np.zeros((D, D, D))
    dM_dv = e * np.sum(c * (-0.5 * a**2) * ex * sn, axis=0)
    idx = np.arange(D)
    dMds[idx, idx, idx] = dM_dv
    dSdm = dEdm - dMdm[:, None, :] * M[None, :, None] - M[:, None, None] * dMdm[None, :, :]
    dSds = dEds - dMds[:, None] * M[None, :, None, None] - M[:, None, None, None] * dMds[None]
    dg_dm = -e * np.sum(c * a**2 * ex * sn, axis=0)
    dg_dv = e * np.sum(c * a * (-0.5 * a**2) * ex * cs, axis=0)
    # C[p,j] = s[p,j] g_j
    dCdm = s[:, :, None] * (I * dg_dm[None, :])[None, :, :]  # (p,j,r): delta_jr g'_j
    dCds = I[:, None, :, None] * (I * g[None, :])[None, :, None, :]  # delta_pq delta_jr g_j
    dCds = dCds + (s[:, :, None, None] * (I[:, :, None] * I[:, None, :] * dg_dv[:, None, None])[None])
    d = MomentDerivatives(
        dMdm=dMdm,
        dMds=sym(dMds),
        dSdm=dSdm,
        dSds=sym(dSds),
        dCdm=dCdm,
        dCds=sym(dCds),
    )
    return M, S, C, d


def squash_gain(m, s, scale, derivatives: bool = False):
    """Expected slope ``g = E[du/dx]`` (elementwise) of the squashing, ``x ~ N(m, s)``.

    By Stein's lemma ``cov[y, u] = cov[y, x] diag(g)`` for any ``y`` jointly Gaussian
    with ``x``; this chains the squashing after a preliminary policy without solving
    with the preliminary covariance.  With ``derivatives=True`` also returns
    ``dg/dm (D,D)`` and ``dg/ds (D,D,D)`` (symmetrised).
    """
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = np.asarray(s, dtype=np.float64)
    D = m.size
    e = np.broadcast_to(np.asarray(scale, dtype=np.float64), (D,))
    v = np.diag(s)
    a = _FREQ[:, None]
    c = _COEF[:, None]
    ex = np.exp(-0.5 * a**2 * v[None, :])
    g = e * np.sum(c * a * ex * np.cos(a * m[None, :]), axis=0)
    if not derivatives:
        return g
    idx = np.arange(D)
    dgdm = np.diag(-e * np.sum(c * a**2 * ex * np.sin(a * m[None, :]), axis=0))
    dgds = np.zeros((D, D, D))
    dgds[idx, idx, idx] = e * np.sum(c * a * (-0.5 * a**2) * ex * np.cos(a * m[None, :]), axis=0)
    return g, dgdm, dgds
