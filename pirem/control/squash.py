"""Sin squashing ``u = e * (9 sin x + sin 3x) / 8`` and its Gaussian moments (eq. 2.40).

``sigma(x) = sum_k c_k sin(a_k x)`` with ``c = (9/8, 1/8)``, ``a = (1, 3)`` (:data:`COEF`,
:data:`FREQ`, the only place these numbers stand).  For ``x ~ N(m, s)`` every dimension
is squashed elementwise and the moments are exact (a trigonometric polynomial):

* ``E[sin(a x_i)] = exp(-a^2 s_ii / 2) sin(a m_i)``
* ``E[sin(a x_i) sin(b x_j)] = (E[cos(a x_i - b x_j)] - E[cos(a x_i + b x_j)]) / 2`` with
  ``E[cos(w^T x)] = exp(-w^T s w / 2) cos(w^T m)``
* ``cov[x, sin(a x_j)] = s[:, j] a exp(-a^2 s_jj / 2) cos(a m_j)`` (Stein's lemma),

so ``C = cov[x, u] = s diag(g)`` with the expected slope ``g_j = E[du_j/dx_j]``, and for
any ``y`` jointly Gaussian with ``x``, ``cov[y, u] = cov[y, x] diag(g)``: a squashing
chains after a preliminary policy without a solve.  Derivatives follow
:mod:`pirem.gaussian`.
"""

from __future__ import annotations

import math
from functools import lru_cache
from types import SimpleNamespace

import numpy as np

from ..gaussian import Derivatives, sym

__all__ = ["COEF", "FREQ", "squash", "squash_slope", "inverse_squash", "squash_moments", "squash_with_gain"]

COEF = np.array([9.0 / 8.0, 1.0 / 8.0])  # sigma(x) = sum_k c_k sin(a_k x)   (eq. 2.40)
FREQ = np.array([1.0, 3.0])
_TERMS = tuple(zip(COEF.tolist(), FREQ.tolist()))


def _frequency_products() -> SimpleNamespace:
    """The products of :data:`COEF` and :data:`FREQ` the vector moments read (as they are
    evaluated there, formed once): per term ``(2,1)`` and per pair of terms ``(1,1,2,2)``."""
    a, c = FREQ[:, None], COEF[:, None]
    A, Bf = FREQ[None, None, :, None], FREQ[None, None, None, :]
    k = SimpleNamespace(a=a, c=c, A=A, Bf=Bf, h2=-0.5 * a**2, ca=c * a, ca2=c * a**2, ch2=c * (-0.5 * a**2),
                        cah2=c * a * (-0.5 * a**2), A2=A**2, Bf2=Bf**2, AB2=2 * A * Bf, hA2=-0.5 * A**2,
                        hBf2=-0.5 * Bf**2, AB=A * Bf, cc=(0.5 * COEF[:, None] * COEF[None, :])[None, None])
    for v in vars(k).values():
        v.flags.writeable = False
    return k


_K = _frequency_products()


def squash(x, scale) -> np.ndarray:
    """Deterministic squashing ``scale * sigma(x)`` (eq. 2.40), elementwise."""
    x = np.asarray(x, dtype=np.float64)
    return np.asarray(scale, dtype=np.float64) * np.tensordot(COEF, np.sin(FREQ.reshape((2,) + (1,) * x.ndim) * x), 1)


def squash_slope(x, scale) -> np.ndarray:
    """Derivative ``scale * sigma'(x)``, elementwise."""
    x = np.asarray(x, dtype=np.float64)
    return np.asarray(scale, dtype=np.float64) * np.tensordot(
        COEF * FREQ, np.cos(FREQ.reshape((2,) + (1,) * x.ndim) * x), 1)


def inverse_squash(u, scale, limit: float = 0.98) -> np.ndarray:
    """``x`` with ``scale * sigma(x) = u`` (eq. 2.40 inverted on ``[-pi/2, pi/2]``, Newton),
    ``|u / scale|`` clipped to ``limit`` so that the squashing keeps a slope there."""
    y = np.clip(np.asarray(u, dtype=np.float64) / scale, -limit, limit)
    x = np.arcsin(y)
    for _ in range(30):
        x = x - (squash(x, 1.0) - y) / squash_slope(x, 1.0)
    return x


def _scalar(mu: float, v: float, e: float, derivatives: bool):
    """:func:`squash_with_gain` for one dimension, in scalar arithmetic (the policy search's
    hot path: one control)."""
    M = g = Mm = Mv = gm = gv = 0.0
    for c, a in _TERMS:
        ek = math.exp(-0.5 * a * a * v)
        sk, ck = math.sin(a * mu), math.cos(a * mu)
        M += c * ek * sk
        g += c * a * ek * ck
        Mv -= 0.5 * c * a * a * ek * sk
        gm -= c * a * a * ek * sk
        gv -= 0.5 * c * a ** 3 * ek * ck
    Mm = g
    E2 = E2m = E2v = 0.0
    for c1, a1 in _TERMS:
        for c2, a2 in _TERMS:
            w = 0.5 * c1 * c2
            for sign, f in ((1.0, a1 - a2), (-1.0, a1 + a2)):
                ex = math.exp(-0.5 * f * f * v)
                cf = math.cos(f * mu)
                E2 += sign * w * ex * cf
                E2m -= sign * w * f * ex * math.sin(f * mu)
                E2v -= sign * w * 0.5 * f * f * ex * cf
    S = np.array([[e * e * (E2 - M * M)]])
    Mu, gu = np.array([e * M]), np.array([e * g])
    if not derivatives:
        return Mu, S, gu, None, None, None
    Sm = e * e * (E2m - 2 * M * Mm)
    Sv = e * e * (E2v - 2 * M * Mv)
    d = Derivatives(np.array([[e * Mm]]), np.array([[[e * Mv]]]), np.array([[[Sm]]]), np.array([[[[Sv]]]]))
    return Mu, S, gu, d, np.array([[e * gm]]), np.array([[[e * gv]]])


@lru_cache(maxsize=None)
def _selectors(D: int) -> SimpleNamespace:
    """Constant tensors of the ``D``-dimensional moments, formed once per ``D`` (read-only):
    the identity, ``d s_ii / d s_pq`` (``Pii``, ``Pjj``) and ``d s_ij / d s_pq`` (``Pij``)."""
    I = np.eye(D)
    c = SimpleNamespace(I=I, idx=np.arange(D), Pii=I[:, None, :, None] * I[:, None, None, :],
                        Pjj=I[None, :, :, None] * I[None, :, None, :], Pij=I[:, None, :, None] * I[None, :, None, :])
    for v in vars(c).values():
        v.flags.writeable = False
    return c


def squash_with_gain(m, s, scale, derivatives: bool = False):
    """Moments ``(M, S)`` of ``u = scale * sigma(x)``, ``x ~ N(m, s)``, the expected slope
    ``g = E[du/dx]`` and, with ``derivatives``, ``(d, dg/dm (D,D), dg/ds (D,D,D))`` where
    ``d`` is a :class:`~pirem.gaussian.Derivatives` of ``(M, S)`` (no ``C`` fields)."""
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = np.asarray(s, dtype=np.float64)
    D = m.size
    scale = np.asarray(scale, dtype=np.float64)
    if D == 1 and scale.shape in ((), (1,)):
        return _scalar(float(m[0]), float(s[0, 0]), float(scale.reshape(-1)[0]), derivatives)
    e = np.broadcast_to(scale, (D,))
    v = np.diag(s)
    K = _K
    a, c, A, Bf = K.a, K.c, K.A, K.Bf
    ex = np.exp(K.h2 * v[None, :])                       # (2,D)
    am1 = a * m[None, :]
    sn, cs = np.sin(am1), np.cos(am1)
    M = e * np.sum(c * ex * sn, axis=0)
    g = e * np.sum(K.ca * ex * cs, axis=0)
    # pairs (i, j, k, l): frequencies a_k on x_i and a_l on x_j
    w = (e[:, None] * e[None, :])[:, :, None, None] * K.cc
    base = K.A2 * v[:, None, None, None] + K.Bf2 * v[None, :, None, None]
    cross = K.AB2 * s[:, :, None, None]
    am = A * m[:, None, None, None] - Bf * m[None, :, None, None]
    ap = A * m[:, None, None, None] + Bf * m[None, :, None, None]
    em, ep = np.exp(-0.5 * (base - cross)), np.exp(-0.5 * (base + cross))
    cos_am, cos_ap = np.cos(am), np.cos(ap)
    S = sym(np.sum(w * (em * cos_am - ep * cos_ap), axis=(2, 3)) - np.outer(M, M))
    if not derivatives:
        return M, S, g, None, None, None
    k = _selectors(D)
    I, idx = k.I, k.idx
    dMdm = np.diag(g)
    dMds = np.zeros((D, D, D))
    dMds[idx, idx, idx] = e * np.sum(K.ch2 * ex * sn, axis=0)
    # d/dm_p of E[u_i u_j]: through am, ap (coefficients A on m_i, B on m_j)
    tm, tp = w * em * np.sin(am), w * ep * np.sin(ap)      # (D,D,2,2)
    dEdm = (-np.sum(tm * A - tp * A, axis=(2, 3))[:, :, None] * I[:, None, :]
            + np.sum(tm * Bf + tp * Bf, axis=(2, 3))[:, :, None] * I[None, :, :])
    # d/ds_pq: through base (s_ii, s_jj) and cross (s_ij)
    cm, cp = w * em * cos_am, w * ep * cos_ap
    cmp = cm - cp
    dii = np.sum(K.hA2 * cmp, axis=(2, 3))
    djj = np.sum(K.hBf2 * cmp, axis=(2, 3))
    dij = np.sum(K.AB * (cm + cp), axis=(2, 3))
    dEds = dii[..., None, None] * k.Pii + djj[..., None, None] * k.Pjj + dij[..., None, None] * k.Pij
    dSdm = dEdm - dMdm[:, None, :] * M[None, :, None] - M[:, None, None] * dMdm[None, :, :]
    dSds = dEds - dMds[:, None] * M[None, :, None, None] - M[:, None, None, None] * dMds[None]
    dgdm = np.diag(-e * np.sum(K.ca2 * ex * sn, axis=0))
    dgds = np.zeros((D, D, D))
    dgds[idx, idx, idx] = e * np.sum(K.cah2 * ex * cs, axis=0)
    return M, S, g, Derivatives(dMdm, sym(dMds), dSdm, sym(dSds)), dgdm, dgds


def squash_moments(m, s, scale, derivatives: bool = False):
    """Moments of ``u = scale * sigma(x)``, ``x ~ N(m, s)`` (eq. 2.40): ``M (D,)``,
    ``S (D,D)``, ``C = cov[x, u] (D,D)`` and, with ``derivatives``, a
    :class:`~pirem.gaussian.Derivatives`."""
    s = np.asarray(s, dtype=np.float64)
    M, S, g, d, dgdm, dgds = squash_with_gain(m, s, scale, derivatives)
    C = s * g[None, :]
    if not derivatives:
        return M, S, C
    D = M.size
    I = np.eye(D)
    d.dCdm = s[:, :, None] * (I * np.diag(dgdm)[None, :])[None, :, :]      # delta_jr g'_j
    dCds = I[:, None, :, None] * (I * g[None, :])[None, :, None, :]           # delta_pq delta_jr g_j
    d.dCds = sym(dCds + s[:, :, None, None] * (I[:, :, None] * I[:, None, :] * dgds[np.arange(D), np.arange(D),
                                                                                      np.arange(D)][:, None, None])[None])
    return M, S, C, d
