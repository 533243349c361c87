"""PILCO/PIREM policy evaluation and improvement (thesis 2.2.2-2.2.5, 2.4).

The expected long-term cost ``J(theta) = sum_{t=1..T} E[c(x_t)]`` (eq. 2.15) is computed
by moment matching (eqs. 2.21-2.35) through the squashed RBF policy (eqs. 2.40-2.47),
the sin/cos features of the angles and the GP; its gradient ``dJ/dtheta`` follows the
forward chain rule through the belief steps (eqs. 2.36-2.39).

Implementation: *tangent propagation* (forward mode).  Every Gaussian quantity of a
step carries its derivative w.r.t. all ``K`` policy parameters as a trailing axis
(``dm (n,K)``, ``ds (n,n,K)``); the small blocks (squashing, sin/cos features, cost)
propagate these tangents directly, the two SE-kernel blocks (policy, GP) build their
local Jacobians w.r.t. their input Gaussian (eqs. 2.24-2.35 differentiated) and
contract them with the incoming tangents.  This is the same arithmetic as chaining
:func:`pirem.belief.next_state` derivatives, written with ~10x fewer numpy calls
(the step is overhead-bound, not flop-bound); the tests check it against finite
differences, Monte Carlo and :mod:`pirem.belief`.

The policy is differentiated w.r.t. its *raw* parameters ``(centres, alpha,
log_ell)`` (``alpha = (K + sigma_pi^2 I)^{-1} t``, eq. 2.41) and the summed gradient is
chained once per evaluation to the flat parameters ``(centres, targets, log_ell)`` of
:class:`~pirem.control.policies.RBFPolicy`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable

import numpy as np
from scipy.optimize import minimize

from ..control.policies import RBFPolicy
from .trig_cost import TrigSaturatingCost

__all__ = [
    "pilco_step_inputs",
    "prepare_gp",
    "expected_cost",
    "predict_trajectory",
    "ResidualTask",
    "minimize_policy",
    "OptimResult",
    "deterministic_cost_and_grad",
]

_SQ_COEF = np.array([9.0 / 8.0, 1.0 / 8.0])  # squashing sigma(p) = sum_k c_k sin(a_k p) (eq. 2.40)
_SQ_FREQ = np.array([1.0, 3.0])


# ============================================================================ cost
# ============================================================================ small blocks (tangent form)
def _trig_tangent(m, s, dm, ds, angle_idx):
    """Moments of ``y = [x, sin x_i, cos x_i ..]`` for ``x ~ N(m, s)`` and their tangents.

    Features ``f_a = sin(x_{d_a} + phi_a)``; ``E f_a = e^{-s_dd/2} sin(m_d + phi)``,
    ``E f_a f_b = (g(-) - g(+))/2`` with ``g = e^{-w^T s w/2} cos(w^T m + phi)``,
    ``cov[x, f_a] = s[:, d] E[f_a']`` (Stein).
    """
    idx = list(angle_idx)
    n = m.size
    if not idx:
        return m, s, dm, ds
    d = np.repeat(np.asarray(idx, dtype=int), 2)
    ph = np.tile([0.0, 0.5 * np.pi], len(idx))
    F = d.size
    sd = s[d, d]
    ex = np.exp(-0.5 * sd)
    a = m[d] + ph
    sa, ca = np.sin(a), np.cos(a)
    mu = ex * sa
    h = ex * ca
    Cf = s[:, d] * h[None, :]  # (n,F)
    # pair terms
    sdd = s[np.ix_(d, d)]
    qm = sd[:, None] + sd[None, :] - 2.0 * sdd
    qp = sd[:, None] + sd[None, :] + 2.0 * sdd
    am = a[:, None] - a[None, :]
    ap = a[:, None] + a[None, :]
    em, ep = np.exp(-0.5 * qm), np.exp(-0.5 * qp)
    Eff = 0.5 * (em * np.cos(am) - ep * np.cos(ap))
    Sf = Eff - np.outer(mu, mu)
    Sf = 0.5 * (Sf + Sf.T)
    E = n + F
    My = np.concatenate([m, mu])
    Sy = np.empty((E, E))
    Sy[:n, :n] = s
    Sy[:n, n:] = Cf
    Sy[n:, :n] = Cf.T
    Sy[n:, n:] = Sf
    if dm is None:
        return My, Sy, None, None
    K = dm.shape[-1]
    dsd = ds[d, d]  # (F,K)
    da = dm[d]
    dex = -0.5 * ex[:, None] * dsd
    dmu = dex * sa[:, None] + (ex * ca)[:, None] * da
    dh = dex * ca[:, None] - (ex * sa)[:, None] * da
    dCf = ds[:, d] * h[None, :, None] + s[:, d][:, :, None] * dh[None]
    dsdd = ds[np.ix_(d, d)]
    dqm = dsd[:, None] + dsd[None, :] - 2.0 * dsdd
    dqp = dsd[:, None] + dsd[None, :] + 2.0 * dsdd
    dam = da[:, None] - da[None, :]
    dap = da[:, None] + da[None, :]
    dEff = 0.5 * (
        em[..., None] * (-0.5 * np.cos(am)[..., None] * dqm - np.sin(am)[..., None] * dam)
        - ep[..., None] * (-0.5 * np.cos(ap)[..., None] * dqp - np.sin(ap)[..., None] * dap)
    )
    dSf = dEff - dmu[:, None] * mu[None, :, None] - mu[:, None, None] * dmu[None]
    dSf = 0.5 * (dSf + np.swapaxes(dSf, 0, 1))
    dMy = np.concatenate([dm, dmu])
    dSy = np.empty((E, E, K))
    dSy[:n, :n] = ds
    dSy[:n, n:] = dCf
    dSy[n:, :n] = np.swapaxes(dCf, 0, 1)
    dSy[n:, n:] = dSf
    return My, Sy, dMy, dSy


def _squash_scalar(mp, sp, dmp, dsp, e):
    """:func:`_squash_tangent` for one control: scalar partials (``math``), two-term tangents."""
    mu, v, e = float(mp[0]), float(sp[0, 0]), float(e[0])
    M = g = Mv = gm = gv = 0.0
    for ck, ak in zip((9.0 / 8.0, 1.0 / 8.0), (1.0, 3.0)):
        Ek = math.exp(-0.5 * ak * ak * v)
        sk, ck_ = math.sin(ak * mu), math.cos(ak * mu)
        M += ck * Ek * sk
        g += ck * ak * Ek * ck_
        Mv += ck * (-0.5 * ak * ak) * Ek * sk
        gm -= ck * ak * ak * Ek * sk
        gv += ck * ak * (-0.5 * ak * ak) * Ek * ck_
    E2 = E2m = E2v = 0.0
    for ck, ak in zip((9.0 / 8.0, 1.0 / 8.0), (1.0, 3.0)):
        for cl, al in zip((9.0 / 8.0, 1.0 / 8.0), (1.0, 3.0)):
            wgt = 0.5 * ck * cl
            for sign, w in ((1.0, ak - al), (-1.0, ak + al)):
                ex = math.exp(-0.5 * w * w * v)
                cw, sw = math.cos(w * mu), math.sin(w * mu)
                E2 += sign * wgt * ex * cw
                E2m -= sign * wgt * w * ex * sw
                E2v -= sign * wgt * 0.5 * w * w * ex * cw
    Mm = g
    M, g, Mm, Mv, gm, gv = e * M, e * g, e * Mm, e * Mv, e * gm, e * gv
    E2, E2m, E2v = e * e * E2, e * e * E2m, e * e * E2v
    S = E2 - M * M
    Sm, Sv = E2m - 2 * M * Mm, E2v - 2 * M * Mv
    if dmp is None:
        return np.array([M]), np.array([[S]]), np.array([g]), None, None, None
    dmu, dv = dmp[0], dsp[0, 0]
    return (np.array([M]), np.array([[S]]), np.array([g]), (Mm * dmu + Mv * dv)[None],
            (Sm * dmu + Sv * dv)[None, None], (gm * dmu + gv * dv)[None])


def _squash_tangent(mp, sp, dmp, dsp, e):
    """Moments of ``u = e * sigma(p)``, ``p ~ N(mp, sp)`` (eq. 2.40), the gain
    ``g = E[du/dp]`` (so ``cov[x, u] = cov[x, p] diag(g)``) and their tangents."""
    D = mp.size
    if D == 1:
        return _squash_scalar(mp, sp, dmp, dsp, e)
    a = _SQ_FREQ[:, None]
    c = _SQ_COEF[:, None]
    v = np.diag(sp)
    ex = np.exp(-0.5 * a**2 * v[None, :])  # (2,D)
    arg = a * mp[None, :]
    sn, cs = np.sin(arg), np.cos(arg)
    M = e * np.sum(c * ex * sn, axis=0)
    g = e * np.sum(c * a * ex * cs, axis=0)
    # pairs (i,j,k,l): w = a_k e_i -/+ a_l e_j
    A = _SQ_FREQ[None, None, :, None]
    B = _SQ_FREQ[None, None, None, :]
    w = (e[:, None] * e[None, :])[:, :, None, None] * (0.5 * _SQ_COEF[:, None] * _SQ_COEF[None, :])[None, None]
    vi = v[:, None, None, None]
    vj = v[None, :, None, None]
    sij = sp[:, :, None, None]
    base = A**2 * vi + B**2 * vj
    qm = base - 2 * A * B * sij
    qp = base + 2 * A * B * sij
    mi = mp[:, None, None, None]
    mj = mp[None, :, None, None]
    am = A * mi - B * mj
    ap = A * mi + B * mj
    em, ep = np.exp(-0.5 * qm), np.exp(-0.5 * qp)
    cm, cp = np.cos(am), np.cos(ap)
    Euu = np.sum(w * (em * cm - ep * cp), axis=(2, 3))
    S = Euu - np.outer(M, M)
    S = 0.5 * (S + S.T)
    if dmp is None:
        return M, S, g, None, None, None
    dv = np.einsum("iik->ik", dsp)  # (D,K)
    # M, g
    dex = -0.5 * (a**2)[:, :, None] * ex[:, :, None] * dv[None]  # (2,D,K)
    darg = a[:, :, None] * dmp[None]
    dM = e[:, None] * np.sum(c[:, :, None] * (dex * sn[:, :, None] + ex[:, :, None] * cs[:, :, None] * darg), axis=0)
    dg = e[:, None] * np.sum((c * a)[:, :, None] * (dex * cs[:, :, None] - ex[:, :, None] * sn[:, :, None] * darg), axis=0)
    # Euu
    A5, B5 = A[..., None], B[..., None]
    dbase = A5**2 * dv[:, None, None, None, :] + B5**2 * dv[None, :, None, None, :]
    dsij = dsp[:, :, None, None, :]
    dqm = dbase - 2 * A5 * B5 * dsij
    dqp = dbase + 2 * A5 * B5 * dsij
    dmi = dmp[:, None, None, None, :]
    dmj = dmp[None, :, None, None, :]
    dam = A5 * dmi - B5 * dmj
    dap = A5 * dmi + B5 * dmj
    t_m = em[..., None] * (-0.5 * cm[..., None] * dqm - np.sin(am)[..., None] * dam)
    t_p = ep[..., None] * (-0.5 * cp[..., None] * dqp - np.sin(ap)[..., None] * dap)
    dEuu = np.sum(w[..., None] * (t_m - t_p), axis=(2, 3))
    dS = dEuu - dM[:, None] * M[None, :, None] - M[:, None, None] * dM[None]
    dS = 0.5 * (dS + np.swapaxes(dS, 0, 1))
    return M, S, g, dM, dS, dg


# ============================================================================ SE-kernel moment block
@lru_cache(maxsize=None)
def _eye(D):
    e = np.eye(D)
    e.flags.writeable = False
    return e


@lru_cache(maxsize=None)
def _arange(D):
    a = np.arange(D)
    a.flags.writeable = False
    return a


@lru_cache(maxsize=None)
def _triu(E):
    ia, ib = np.triu_indices(E)
    ia.flags.writeable = False
    ib.flags.writeable = False
    return ia, ib


def _inv_spd(B):
    """Inverse and log-determinant of a stack of SPD matrices (Cholesky + triangular solve)."""
    L = np.linalg.cholesky(B)
    Linv = np.linalg.solve(L, np.broadcast_to(_eye(B.shape[-1]), B.shape))
    return np.swapaxes(Linv, -1, -2) @ Linv, 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)


def _sym(x):
    return 0.5 * (x + np.swapaxes(x, -1, -2))


def _contract(Jm, Js, dm, ds):
    """Chain rule ``J_m dm + J_s : ds`` for local Jacobians ``Jm (..., D)``, ``Js (..., D, D)``
    and tangents ``dm (D, K)``, ``ds (D, D, K)`` (one BLAS call each)."""
    D = dm.shape[0]
    lead = Jm.shape[:-1]
    out = Jm.reshape(-1, D) @ dm + Js.reshape(-1, D * D) @ ds.reshape(D * D, -1)
    return out.reshape(lead + (dm.shape[1],))


@dataclass
class _Block:
    M: np.ndarray
    S: np.ndarray
    C: np.ndarray
    dMdm: np.ndarray
    dMds: np.ndarray
    dSdm: np.ndarray
    dSds: np.ndarray
    dCdm: np.ndarray
    dCds: np.ndarray
    par: dict | None = None


def _se_block(X, beta, lam, sf2, m, s, W=None, crows=None, params=False, derivatives=True, cache=None):
    """Moments of ``f_e(x) = sum_p beta[e,p] sf2_e exp(-(X_ep - x)^T diag(lam_e) (X_ep - x)/2)``
    for ``x ~ N(m, s)`` (eqs. 2.23-2.35, 2.43-2.47) and local Jacobians w.r.t. ``(m, s)``.

    ``X (E,P,D)``, ``beta (E,P)``, ``lam = 1/l^2 (E,D)``, ``sf2 (E,)``; ``W (E,P,P)`` adds the
    GP variance term ``E[var] = sf2 - tr(W Q)`` (eq. 2.30).  ``s`` may be singular
    (deterministic inputs).  ``crows`` selects the rows of ``C = cov[x, f]`` returned
    (default all).  ``params=True`` (no ``W``) also returns compact derivatives w.r.t.
    ``X``, ``beta`` and ``log l`` (policy parameters).  ``d*/ds`` are symmetrised.
    ``cache``: dict holding the input-independent ``G = beta_a beta_b^T - delta_ab W_a``
    per pair and a work buffer (filled on first use; one per GP).
    """
    E, P, D = X.shape
    I = _eye(D)
    rows = _arange(D) if crows is None else crows
    sr = s[rows]
    nu = X - m  # (E,P,D)
    ell2 = 1.0 / lam
    ia, ib = _triu(E)
    A = lam[ia] + lam[ib]  # (Kp,D)
    sqA = np.sqrt(A)
    # one batched factorisation: (s + Lambda_e) per output, A^1/2 s A^1/2 + I per pair
    inv, lds = _inv_spd(np.concatenate([s[None] + ell2[:, :, None] * I,
                                        sqA[:, :, None] * s[None] * sqA[:, None, :] + I]))
    iB, ldB = inv[:E], lds[:E]  # (s + Lambda)^-1
    F, ldR = inv[E:], lds[E:]
    ld = ldB + np.sum(np.log(lam), axis=1)  # log|s Lambda^-1 + I|
    t = nu @ iB  # (E,P,D)
    quad = np.sum(nu * t, axis=2)
    q = (sf2 * np.exp(-0.5 * ld))[:, None] * np.exp(-0.5 * quad)
    bq = beta * q
    M = bq.sum(1)
    v = np.einsum("ep,epd->ed", bq, t)  # dM/dm
    C = sr @ v.T  # (R,E)
    # --- pairs (a <= b), vectorised (eqs. 2.26-2.30)
    zeta = nu * lam[:, None, :]
    logk = np.log(sf2)[:, None] - 0.5 * np.sum(nu * zeta, axis=2)
    Xi = _sym((I - F) / (sqA[:, :, None] * sqA[:, None, :]))  # R^-1 s
    za, zb = zeta[ia], zeta[ib]
    ua = za @ Xi
    ub = zb @ Xi
    al = logk[ia] + 0.5 * np.sum(za * ua, axis=2)
    ga = logk[ib] + 0.5 * np.sum(zb * ub, axis=2)
    same = np.flatnonzero(ia == ib)
    if cache is None:
        cache = {}
    if "G" not in cache:
        G = beta[ia][:, :, None] * beta[ib][:, None, :]
        if W is not None:
            for k in same:
                G[k] -= W[ia[k]]
        cache["G"] = G
        cache["buf"] = np.empty_like(G)
    GQ = cache["buf"]
    np.matmul(ua, np.swapaxes(zb, 1, 2), out=GQ)
    GQ += (al - 0.5 * ldR[:, None])[:, :, None]  # |R|^-1/2 folded into the exponent
    GQ += ga[:, None, :]
    np.exp(GQ, out=GQ)
    if params:  # the policy's parameter derivatives need Q itself
        Q = GQ.copy()
    GQ *= cache["G"]
    if derivatives:
        r = GQ.sum(2)
        c = GQ.sum(1)
        Esum = r.sum(1)
    else:
        Esum = GQ.sum(axis=(1, 2))
    Eab = Esum.copy()
    if W is not None:
        Eab[same] += sf2[ia[same]]
    S = np.empty((E, E))
    S[ia, ib] = Eab - M[ia] * M[ib]
    S[ib, ia] = S[ia, ib]
    if derivatives:
        RinvT = sqA[:, :, None] * F / sqA[:, None, :]
        GQzb = GQ @ zb
        w = np.einsum("kpd,kp->kd", za, r) + np.einsum("kpd,kp->kd", zb, c)
        dE_dm = np.einsum("kij,kj->ki", RinvT, w)
        Tz = np.swapaxes(za, 1, 2) @ GQzb
        Z = np.swapaxes(za * r[:, :, None], 1, 2) @ za + np.swapaxes(zb * c[:, :, None], 1, 2) @ zb + Tz + np.swapaxes(Tz, 1, 2)
        dE_ds = _sym(-0.5 * Esum[:, None, None] * RinvT * A[:, None, :]) + 0.5 * (RinvT @ Z @ np.swapaxes(RinvT, 1, 2))
        dSdm = np.empty((E, E, D))
        dSdm[ia, ib] = dE_dm - (v[ia] * M[ib][:, None] + M[ia][:, None] * v[ib])
        dSdm[ib, ia] = dSdm[ia, ib]
        dSds = np.empty((E, E, D, D))
        dSds[ia, ib] = dE_ds
        dSds[ib, ia] = dE_ds
        if params:
            par_pairs = dict(ia=ia, ib=ib, Q=Q, GQ=GQ.copy(), r=r, c=c, Xi=Xi, ua=ua, ub=ub, GQzb=GQzb, za=za, zb=zb, Esum=Esum)
    if not derivatives:
        return _Block(M, S, C, *(None,) * 6)
    T2 = np.swapaxes(bq[:, :, None] * t, 1, 2) @ t  # (E,D,D) sum bq t t^T
    dMds = 0.5 * (T2 - M[:, None, None] * iB)
    dSds -= dMds[:, None] * M[None, :, None, None] + M[:, None, None, None] * dMds[None, :]
    dCdm = 2.0 * np.einsum("rj,ejk->rek", sr, dMds)  # (R,E,D)
    tt = (t[:, :, :, None] * t[:, :, None, :]).reshape(E, P, D * D)
    T3 = (np.swapaxes(bq[:, :, None] * t, 1, 2) @ tt).reshape(E, D, D, D)
    siB = np.einsum("rj,ejk->rek", sr, iB)  # (R,E,D)
    Irow = I[rows]  # (R,D)
    dCds = (Irow[:, None, :, None] - siB[:, :, :, None]) * v[None, :, None, :]
    dCds = dCds + 0.5 * np.einsum("rj,ejpq->repq", sr, T3) - 0.5 * C[:, :, None, None] * iB[None]
    blk = _Block(M, S, C, v, dMds, dSdm, dSds, dCdm, _sym(dCds))
    if params:
        blk.par = _se_params(X, beta, lam, ell2, m, s, nu, t, iB, q, bq, M, zeta, par_pairs, sr)
    return blk


def _se_params(X, beta, lam, ell2, m, s, nu, t, iB, q, bq, M, zeta, pairs, sr):
    """Compact derivatives of ``(M, S, C)`` w.r.t. support ``X``, ``beta``, ``log l`` (no W)."""
    E, P, D = X.shape
    out = {}
    out["M_X"] = -bq[:, :, None] * t  # (E,P,D)
    out["M_b"] = q  # (E,P)
    diB = np.diagonal(iB, axis1=1, axis2=2)
    dlogq = 1.0 - (ell2 * diB)[:, None, :] + ell2[:, None, :] * t * t
    out["M_l"] = np.einsum("ep,epd->ed", bq, dlogq)  # (E,D)
    siB = np.einsum("rj,ejk->erk", sr, iB)  # (E,R,D)
    siBnu = np.einsum("epj,erj->epr", nu, siB)  # (E,P,R)
    out["C_b"] = siBnu * q[:, :, None]  # (E,P,R)
    out["C_X"] = bq[:, :, None, None] * (siB[:, None, :, :] - siBnu[:, :, :, None] * t[:, :, None, :])  # (E,P,R,D)
    cvec = np.einsum("ep,epd->ed", bq, nu)
    iBc = np.einsum("eij,ej->ei", iB, cvec)
    Nmat = np.swapaxes(bq[:, :, None] * nu, 1, 2) @ dlogq  # (E,D,D)
    out["C_l"] = siB @ Nmat - 2.0 * ell2[:, None, :] * siB * iBc[:, None, :]  # (E,R,D)
    pp = pairs
    ia, ib = pp["ia"], pp["ib"]
    za, zb, ua, ub, GQ, r, c, Xi = pp["za"], pp["zb"], pp["ua"], pp["ub"], pp["GQ"], pp["r"], pp["c"], pp["Xi"]
    GQub = pp["GQzb"] @ Xi
    GQtua = (np.swapaxes(GQ, 1, 2) @ za) @ Xi
    Ep = pp["Esum"]
    rr, cc = r[:, :, None], c[:, :, None]
    la, lb = lam[ia][:, None, :], lam[ib][:, None, :]
    dxa = -za * rr + la * (ua * rr + GQub)
    dxb = -zb * cc + lb * (ub * cc + GQtua)
    common = -0.5 * np.diagonal(Xi, axis1=1, axis2=2) * Ep[:, None] - 0.5 * (
        np.einsum("kp,kpd->kd", r, ua * ua) + np.einsum("kp,kpd->kd", c, ub * ub) + 2.0 * np.sum(ua * GQub, axis=1))
    na, nb = nu[ia], nu[ib]
    dla = common - 0.5 * np.einsum("kp,kpd->kd", r, na * na) + np.sum(na * (ua * rr + GQub), axis=1)
    dlb = common - 0.5 * np.einsum("kp,kpd->kd", c, nb * nb) + np.sum(nb * (ub * cc + GQtua), axis=1)
    Q = pp["Q"]
    Sp = {}
    for k, (a, b) in enumerate(zip(ia, ib)):
        Sp[(int(a), int(b))] = dict(xa=dxa[k], xb=dxb[k], la=-2.0 * lam[a] * dla[k], lb=-2.0 * lam[b] * dlb[k],
                                    ba=Q[k] @ beta[b], bb=Q[k].T @ beta[a])
    out["S"] = Sp
    return out


# ============================================================================ policy block
class _RawRBF:
    """Raw-parameter view ``(centres (N,n), alpha (m,N), log_ell (m,n))`` of an RBFPolicy.

    Tangent columns are ordered ``[centres.ravel(), alpha.ravel(), log_ell.ravel()]``.
    """

    def __init__(self, policy: RBFPolicy):
        self.policy = policy
        self.c = policy.centres
        self.alpha = policy.alpha
        self.log_ell = policy.log_ell
        self.u_max = policy.u_max
        self.N, self.n = self.c.shape
        self.mu = self.alpha.shape[0]
        self.K = self.N * self.n + self.mu * self.N + self.mu * self.n
        self.lam = np.exp(-2.0 * self.log_ell)
        self.X = np.broadcast_to(self.c, (self.mu, self.N, self.n))

    def to_flat(self, g):
        """Chain a gradient w.r.t. the raw parameters to ``policy.get_params()`` order."""
        N, n, mu = self.N, self.n, self.mu
        gc = g[: N * n].reshape(N, n)
        ga = g[N * n: N * n + mu * N].reshape(mu, N)
        gl = g[N * n + mu * N:].reshape(mu, n)
        Gs = np.zeros((1, mu, N, n))
        Gs[0, 0] = gc
        return self.policy._flat_param_grad(Gs, ga[None], gl[None])[0]

    def moments(self, m, s, dm, ds, offset=None):
        """Squashed control moments ``(Mu, Su, Cu = cov[x,u])`` and tangents; ``offset``
        (m,) is added to the preliminary policy (PIREM's pre-squash superposition)."""
        N, n, mu, K = self.N, self.n, self.mu, self.K
        blk = _se_block(self.X, self.alpha, self.lam, np.ones(mu), m, s, params=dm is not None,
                        derivatives=dm is not None)
        Mp = blk.M if offset is None else blk.M + offset
        if dm is None:
            Mu, Su, g, *_ = _squash_tangent(Mp, blk.S, None, None, self.u_max)
            return Mu, Su, blk.C * g[None, :], None, None, None
        # tangents of the preliminary moments: through (m, s) and the parameters
        dMp = _contract(blk.dMdm, blk.dMds, dm, ds)
        dSp = _contract(blk.dSdm, blk.dSds, dm, ds)
        dCp = _contract(blk.dCdm, blk.dCds, dm, ds)
        p = blk.par
        oa, ol = N * n, N * n + mu * N
        for e in range(mu):
            dMp[e, :oa] += p["M_X"][e].ravel()
            dMp[e, oa + e * N: oa + (e + 1) * N] += p["M_b"][e]
            dMp[e, ol + e * n: ol + (e + 1) * n] += p["M_l"][e]
            dCp[:, e, :oa] += p["C_X"][e].transpose(1, 0, 2).reshape(n, N * n)
            dCp[:, e, oa + e * N: oa + (e + 1) * N] += p["C_b"][e].T
            dCp[:, e, ol + e * n: ol + (e + 1) * n] += p["C_l"][e]
        for (a, b), d in p["S"].items():
            blockS = np.zeros(K)
            blockS[:oa] = (d["xa"] + d["xb"]).ravel() - (p["M_X"][a] * blk.M[b] + blk.M[a] * p["M_X"][b]).ravel()
            blockS[oa + a * N: oa + (a + 1) * N] += d["ba"] - p["M_b"][a] * blk.M[b]
            blockS[oa + b * N: oa + (b + 1) * N] += d["bb"] - blk.M[a] * p["M_b"][b]
            blockS[ol + a * n: ol + (a + 1) * n] += d["la"] - p["M_l"][a] * blk.M[b]
            blockS[ol + b * n: ol + (b + 1) * n] += d["lb"] - blk.M[a] * p["M_l"][b]
            dSp[a, b] += blockS
            if a != b:
                dSp[b, a] += blockS
        Mu, Su, g, dMu, dSu, dg = _squash_tangent(Mp, blk.S, dMp, dSp, self.u_max)
        Cu = blk.C * g[None, :]
        dCu = dCp * g[None, :, None] + blk.C[:, :, None] * dg[None]
        return Mu, Su, Cu, dMu, dSu, dCu


def _gp_arrays(gp):
    lh = np.asarray(gp.log_hyp, dtype=np.float64)
    D = lh.shape[1] - 2
    return dict(X=np.asarray(gp.support), beta=np.asarray(gp.beta), W=np.asarray(gp.W),
                lam=np.exp(-2.0 * lh[:, :D]), sf2=np.exp(2.0 * lh[:, D]), sn2=np.exp(2.0 * lh[:, D + 1]),
                cache={})


def prepare_gp(gp) -> dict:
    """The arrays (and cached pair matrices) of ``gp`` that every belief step uses; pass
    the result instead of ``gp`` to :func:`expected_cost` to reuse it across evaluations."""
    return gp if isinstance(gp, dict) else _gp_arrays(gp)


# ============================================================================ steps
def _joint(m, s, dm, ds, Mu, Su, Cu, dMu, dSu, dCu):
    """Gaussian of ``[x; u]`` and its tangents."""
    n, k = m.size, Mu.size
    mj = np.concatenate([m, Mu])
    sj = np.empty((n + k, n + k))
    sj[:n, :n] = s
    sj[:n, n:] = Cu
    sj[n:, :n] = Cu.T
    sj[n:, n:] = Su
    if dm is None:
        return mj, sj, None, None
    K = dm.shape[1]
    dmj = np.concatenate([dm, dMu])
    dsj = np.empty((n + k, n + k, K))
    dsj[:n, :n] = ds
    dsj[:n, n:] = dCu
    dsj[n:, :n] = np.swapaxes(dCu, 0, 1)
    dsj[n:, n:] = dSu
    return mj, sj, dmj, dsj


def _gp_step(g, mt, st, dmt, dst, rows):
    """GP moment matching on the input Gaussian and the change ``(M, S + C + C^T)`` of
    the state whose input rows are ``rows`` (eqs. 2.21-2.22), with tangents."""
    blk = _se_block(g["X"], g["beta"], g["lam"], g["sf2"], mt, st, W=g["W"], crows=rows,
                    derivatives=dmt is not None, cache=g["cache"])
    Cx = blk.C
    dS_tot = blk.S + Cx + Cx.T + np.diag(g["sn2"])
    if dmt is None:
        return blk.M, dS_tot, None, None
    dM = _contract(blk.dMdm, blk.dMds, dmt, dst)
    dS = _contract(blk.dSdm, blk.dSds, dmt, dst)
    dC = _contract(blk.dCdm, blk.dCds, dmt, dst)
    return blk.M, dS_tot, dM, dS + dC + np.swapaxes(dC, 0, 1)


def pilco_step_inputs(m, s, dm, ds, Mu, Su, Cu, dMu, dSu, dCu, angle_idx):
    """GP input Gaussian ``[x, sin/cos(x_angles), u]`` (the column order of
    :func:`pirem.algorithms.dataset.transition_dataset`) and its tangents."""
    n, k = m.size, Mu.size
    mj, sj, dmj, dsj = _joint(m, s, dm, ds, Mu, Su, Cu, dMu, dSu, dCu)
    J = n + k
    my, sy, dmy, dsy = _trig_tangent(mj, sj, dmj, dsj, angle_idx)
    F = my.size - J
    perm = np.r_[np.arange(n), np.arange(J, J + F), np.arange(n, J)]
    mt, st = my[perm], sy[np.ix_(perm, perm)]
    if dm is None:
        return mt, st, None, None
    return mt, st, dmy[perm], dsy[np.ix_(perm, perm)]


@dataclass
class ResidualTask:
    """PIREM's residual prediction (eqs. 2.61-2.67): the nominal approximate-model
    trajectory ``x_a (T+1,n)``, ``u_a (T,m)`` and the pre-squash nominal policy
    values ``p_a (T,m)`` (``u_a = u_max sigma(p_a)``).  The GP input is
    ``[x_a, u_a, dx, du]`` (column order of :func:`~pirem.algorithms.dataset.residual_dataset`)
    and the control is ``u = u_max sigma(p_a + pi~_r(dx))``, ``du = u - u_a``."""

    x_a: np.ndarray
    u_a: np.ndarray
    p_a: np.ndarray


def _rollout(policy, gp, m0, s0, horizon, cost, angle_idx=(), residual: ResidualTask | None = None,
             gradient=True, keep=False):
    """Forward pass of the belief (and its tangents); returns ``J``, ``dJ/dtheta_raw``,
    and optionally the trajectory of the predicted (real-state) Gaussians."""
    raw = _RawRBF(policy)
    g = prepare_gp(gp)
    n = m0.size
    K = raw.K
    m, s = np.asarray(m0, float).copy(), np.asarray(s0, float).copy()
    dm = np.zeros((n, K)) if gradient else None
    ds = np.zeros((n, n, K)) if gradient else None
    J, dJ = 0.0, np.zeros(K)
    means, covs = [], []

    def real(t, m):
        return m if residual is None else residual.x_a[t] + m

    if keep:
        means.append(real(0, m))
        covs.append(s.copy())
    k = raw.mu
    if residual is None:  # constant index sets of the PILCO step
        Fd = 2 * len(tuple(angle_idx))
        Jn = n + k
        perm = np.r_[np.arange(n), np.arange(Jn, Jn + Fd), np.arange(n, Jn)]
        pp = np.ix_(perm, perm)
        xi = perm[: n + Fd]
        xx = np.ix_(xi, xi)
        rows = _arange(n)
    else:
        nd = residual.x_a.shape[1] + residual.u_a.shape[1]
        Dt = nd + n + k
        st = np.zeros((Dt, Dt))
        dmt = np.zeros((Dt, K)) if gradient else None
        dst = np.zeros((Dt, Dt, K)) if gradient else None
        rows = np.arange(nd, nd + n)
    for t in range(horizon):
        if residual is None:
            Mu, Su, Cu, dMu, dSu, dCu = raw.moments(m, s, dm, ds)
            mj, sj, dmj, dsj = _joint(m, s, dm, ds, Mu, Su, Cu, dMu, dSu, dCu)
            my, sy, dmy, dsy = _trig_tangent(mj, sj, dmj, dsj, angle_idx)
            mt, st = my[perm], sy[pp]
            dmt = dmy[perm] if gradient else None
            dst = dsy[pp] if gradient else None
            if t > 0:  # cost of x_t from the shared sin/cos moments
                if gradient:
                    c, dc = cost.expected_augmented(my[xi], sy[xx], dmy[xi], dsy[xx])
                    dJ += dc
                else:
                    c = cost.expected_augmented(my[xi], sy[xx])
                J += c
        else:
            xa, ua, pa = residual.x_a[t], residual.u_a[t], residual.p_a[t]
            Mu, Su, Cu, dMu, dSu, dCu = raw.moments(m, s, dm, ds, offset=pa)
            mj, sj, dmj, dsj = _joint(m, s, dm, ds, Mu - ua, Su, Cu, dMu, dSu, dCu)
            mt = np.concatenate([xa, ua, mj])
            st[nd:, nd:] = sj
            if gradient:
                dmt[nd:] = dmj
                dst[nd:, nd:] = dsj
        M, dSig, dM, dSg = _gp_step(g, mt, st, dmt, dst, rows)
        m = m + M
        s = s + dSig
        s = 0.5 * (s + s.T)
        if gradient:
            dm = dm + dM
            ds = ds + dSg
        mr = real(t + 1, m)
        if residual is not None or t == horizon - 1:
            if gradient:
                c, dc = cost.expected_augmented(*_trig_tangent(mr, s, dm, ds, cost.angle_idx))
                dJ += dc
            else:
                c = cost.expected(mr, s)  # the Gaussian of the real state (eq. 2.50)
            J += c
        if keep:
            means.append(mr)
            covs.append(s.copy())
    out = {"J": J, "dJ_raw": dJ, "raw": raw}
    if keep:
        out["mean"] = np.array(means)
        out["cov"] = np.array(covs)
    return out


def expected_cost(policy, gp, m0, s0, horizon, cost, angle_idx=(), residual=None, gradient=True):
    """``J = sum_{t=1..T} E[c(x_t)]`` (eq. 2.15) and, with ``gradient``, ``dJ/dtheta`` w.r.t.
    ``policy.get_params()`` (eqs. 2.36-2.39).  ``residual``: PIREM's residual task."""
    out = _rollout(policy, gp, np.asarray(m0, float), np.asarray(s0, float), horizon, cost,
                   angle_idx, residual, gradient)
    if not gradient:
        return out["J"]
    return out["J"], out["raw"].to_flat(out["dJ_raw"])


def predict_trajectory(policy, gp, m0, s0, horizon, cost, angle_idx=(), residual=None):
    """Predicted Gaussians of the real state ``(mean (T+1,n), cov (T+1,n,n))`` and ``J``."""
    out = _rollout(policy, gp, np.asarray(m0, float), np.asarray(s0, float), horizon, cost,
                   angle_idx, residual, gradient=False, keep=True)
    return out["mean"], out["cov"], out["J"]


# ============================================================================ optimiser
@dataclass
class OptimResult:
    theta: np.ndarray
    cost: float
    initial_cost: float
    iterations: int
    evaluations: int
    message: str
    trace: list[dict] = field(default_factory=list)


def minimize_policy(fun: Callable[[np.ndarray], tuple[float, np.ndarray]], theta0, max_iter: int,
                    bounds=None) -> OptimResult:
    """L-BFGS-B on ``fun(theta) -> (J, dJ)`` with a per-iteration trace
    ``{iteration, cost, grad_norm, time_s}``; returns the best parameters seen."""
    t0 = time.perf_counter()
    best = {"J": np.inf, "theta": np.array(theta0, float), "g": None}
    last = {}
    trace: list[dict] = []
    count = [0]

    def f(th):
        count[0] += 1
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
                J, g = fun(th)
        except (np.linalg.LinAlgError, FloatingPointError, ValueError, OverflowError):
            return 1e10, np.zeros_like(th)
        if not np.isfinite(J) or not np.all(np.isfinite(g)):
            return 1e10, np.zeros_like(th)
        if J < best["J"]:
            best.update(J=J, theta=th.copy(), g=g)
        last.update(J=J, g=g)
        return J, g

    J0, g0 = f(np.asarray(theta0, float))
    trace.append({"iteration": 0, "cost": float(J0), "grad_norm": float(np.linalg.norm(g0)),
                  "time_s": time.perf_counter() - t0})

    def cb(xk):
        trace.append({"iteration": len(trace), "cost": float(last.get("J", np.nan)),
                      "grad_norm": float(np.linalg.norm(last.get("g", np.zeros(1)))),
                      "time_s": time.perf_counter() - t0})

    res = minimize(f, np.asarray(theta0, float), jac=True, method="L-BFGS-B", bounds=bounds, callback=cb,
                   options={"maxiter": int(max_iter), "maxfun": int(2 * max_iter + 10), "ftol": 1e-13, "gtol": 1e-12})
    return OptimResult(theta=best["theta"], cost=float(best["J"]), initial_cost=float(J0),
                       iterations=int(res.nit), evaluations=count[0], message=str(res.message), trace=trace)


# ============================================================================ deterministic (approximate model)
def _fd_jacobians(model, X, U, eps=1e-5):
    """Central finite-difference Jacobians ``F_x (B,n,n)``, ``F_u (B,n,m)`` in one batched call."""
    B, n = X.shape
    k = U.shape[1]
    Z = np.concatenate([X, U], axis=1)
    E = np.eye(n + k) * eps
    Zp = (Z[:, None, :] + E[None]).reshape(-1, n + k)
    Zm = (Z[:, None, :] - E[None]).reshape(-1, n + k)
    Zall = np.concatenate([Z, Zp, Zm])
    out = model.step(Zall[:, :n], Zall[:, n:])
    x1 = out[:B]
    p = out[B: B + B * (n + k)].reshape(B, n + k, n)
    mneg = out[B + B * (n + k):].reshape(B, n + k, n)
    Jz = np.swapaxes((p - mneg) / (2 * eps), 1, 2)  # (B,n,n+k)
    return x1, Jz[:, :, :n], Jz[:, :, n:]


def deterministic_cost_and_grad(policy: RBFPolicy, model, X0, horizon, cost: TrigSaturatingCost, gradient=True,
                                keep=False):
    """Mean over start states ``X0 (B,n)`` of ``sum_{t=1..T} c(x_t)`` for the deterministic
    closed loop ``x_{t+1} = f(x_t, pi(x_t))`` of the approximate model, and its gradient
    w.r.t. ``policy.get_params()`` by forward tangents through the model's
    finite-difference Jacobians (PIREM's init, Algorithm 2)."""
    raw = _RawRBF(policy)
    N, n, mu, K = raw.N, raw.n, raw.mu, raw.K
    oa, ol = N * n, N * n + mu * N
    X = np.array(X0, float)
    B = X.shape[0]
    dX = np.zeros((B, n, K))
    J, dJ = 0.0, np.zeros(K)
    xs, us, ps = [X.copy()], [], []
    for t in range(horizon):
        d = X[:, None, :] - raw.c[None]  # (B,N,n)
        kx = np.exp(-0.5 * np.einsum("bid,ad->bai", d * d, raw.lam))  # (B,mu,N)
        ak = kx * raw.alpha[None]  # (B,mu,N)
        p = ak.sum(2)  # (B,mu)
        lam_d = d[:, None, :, :] * raw.lam[None, :, None, :]  # (B,mu,N,n)
        u = raw.u_max * np.sum(_SQ_COEF[:, None, None] * np.sin(_SQ_FREQ[:, None, None] * p[None]), axis=0)
        if keep:
            us.append(u)
            ps.append(p)
        if gradient:
            dudp = raw.u_max * np.sum((_SQ_COEF * _SQ_FREQ)[:, None, None] * np.cos(_SQ_FREQ[:, None, None] * p[None]), axis=0)
            dpdx = -np.einsum("bai,baid->bad", ak, lam_d)  # (B,mu,n)
            dpth = np.zeros((B, mu, K))
            dpth[:, :, :oa] = np.einsum("bai,baid->baid", ak, lam_d).reshape(B, mu, oa)
            for e in range(mu):
                dpth[:, e, oa + e * N: oa + (e + 1) * N] = kx[:, e]
                dpth[:, e, ol + e * n: ol + (e + 1) * n] = np.einsum("bi,bid->bd", ak[:, e], d * lam_d[:, e])
            dU = dudp[:, :, None] * (np.einsum("bad,bdk->bak", dpdx, dX) + dpth)
            X1, Fx, Fu = _fd_jacobians(model, X, u)
            dX = np.einsum("bij,bjk->bik", Fx, dX) + np.einsum("bij,bjk->bik", Fu, dU)
        else:
            X1 = model.step(X, u)
        X = X1
        if gradient:
            c, gx = cost.gradient(X)
            dJ += np.einsum("bd,bdk->k", gx, dX) / B
        else:
            c = cost(X)
        J += float(np.mean(c))
        if keep:
            xs.append(X.copy())
    out = {"J": J}
    if gradient:
        out["grad"] = raw.to_flat(dJ)
    if keep:
        out["x"] = np.stack(xs, axis=1)  # (B,T+1,n)
        out["u"] = np.stack(us, axis=1)
        out["p"] = np.stack(ps, axis=1)
    return out
