"""Moment matching for Gaussian inputs through SE-kernel GPs (thesis 2.2.2).

For ``x ~ N(m, s)`` and a (multi-output) function whose output ``e`` is a weighted
sum of squared-exponential bumps,

    f_e(x) = sum_p beta[e,p] k_e(support[e,p], x),
    k_e(a, b) = sf_e^2 exp(-1/2 (a-b)^T Lambda_e^{-1} (a-b)),  Lambda_e = diag(l_e^2),

this module computes exactly (analytically) the mean ``M = E[f(x)]`` (eqs. 2.23-2.24),
the covariance ``S`` (eqs. 2.25-2.30) and the input-output covariance
``C = cov[x, f(x)]`` (eqs. 2.31-2.35), together with their analytic derivatives.

* :func:`propagate` -- a GP (exact or FITC): ``f`` is the latent GP, so ``S`` also
  contains ``E_x[var_f(x)] = sf^2 - tr(W Q)`` on the diagonal (eq. 2.30 without the
  observation noise ``sigma_w^2``).
* :func:`mean_moments` -- a deterministic RBF network (e.g. PILCO's RBF policy, which
  is a GP mean without variance), with optional derivatives w.r.t. its parameters.

Both are the same code (:func:`_moments`), the variance term being switched on by
passing ``W``.

Conventions
-----------
* ``C`` is the raw covariance ``cov[x, f(x)]`` of shape ``(D, E)``, *not* PILCO's
  ``s^{-1}``-premultiplied version.
* Derivatives w.r.t. ``s``: ``s`` is treated as a full matrix of ``D*D`` independent
  entries and every ``dX/ds`` is symmetrised, ``1/2 (A + A^T)`` over its last two
  axes.  For a symmetric perturbation ``ds`` the first-order change is therefore
  ``dX = sum(dXds * ds)`` over the last two axes (this is *not* the derivative w.r.t.
  the ``D(D+1)/2`` free entries: perturbing ``s_ij`` and ``s_ji`` together by ``h``
  changes ``X`` by ``2 h dXds[..., i, j]`` for ``i != j``).
* Derivative layouts put the output's axes first and the variable's axes last:
  ``dMdm (E,D)``, ``dMds (E,D,D)``, ``dSdm (E,E,D)``, ``dSds (E,E,D,D)``,
  ``dCdm (D,E,D)``, ``dCds (D,E,D,D)``.

Deterministic input dimensions
------------------------------
A dimension ``d`` whose row of ``s`` is exactly zero (e.g. PIREM's approximate-model
inputs) is handled by the SE kernel's factorisation: its contribution becomes the
per-support-point weight ``exp(-1/2 (m_d - support_d)^2 / l_d^2)``, and all matrix
factorisations and all ``P x P`` work only involve the random dimensions.  The
result is *exactly* the general formula evaluated at ``s_det = 0`` -- which is
well-defined because ``s`` is never inverted (only ``s + Lambda`` and
``R = s (Lambda_a^{-1} + Lambda_b^{-1}) + I`` are, eq. 2.29) -- and so are all the
derivatives, including ``dX/ds`` in the rows/columns of deterministic dimensions
(these are the one-sided limits of the general formula; they are computed at
essentially no extra cost).

Numerics
--------
float64 throughout.  The small ``D_r x D_r`` matrices (``D_r`` = number of random
dimensions) are handled through the well-conditioned symmetric forms
``Lambda^{-1/2} s Lambda^{-1/2} + I`` and ``A^{1/2} s A^{1/2} + I``
(``A = Lambda_a^{-1} + Lambda_b^{-1}``), whose eigenvalues are >= 1: a Cholesky
factorisation gives the log-determinant and a triangular solve gives the inverse
that the derivative formulas need.  Output pairs ``(a <= b)`` are processed in
batches whose ``P x P`` temporaries stay below ``_CHUNK_ELEMS`` elements.  No state
is cached between calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "MomentDerivatives",
    "ParamDerivatives",
    "propagate",
    "mean_moments",
]

#: maximum number of elements of one (pairs, P, P) temporary
_CHUNK_ELEMS = 1 << 21


@dataclass
class MomentDerivatives:
    """Analytic derivatives of ``(M, S, C)`` w.r.t. the input mean ``m`` and covariance ``s``.

    Shapes: ``dMdm (E,D)``, ``dMds (E,D,D)``, ``dSdm (E,E,D)``, ``dSds (E,E,D,D)``,
    ``dCdm (D,E,D)``, ``dCds (D,E,D,D)``.  All ``d*ds`` are symmetrised over their last
    two axes, so that ``dX = sum(dXds * ds)`` for a symmetric ``ds``.
    """

    dMdm: np.ndarray
    dMds: np.ndarray
    dSdm: np.ndarray
    dSds: np.ndarray
    dCdm: np.ndarray
    dCds: np.ndarray


@dataclass
class ParamDerivatives:
    """Analytic derivatives of ``(M, S, C)`` of :func:`mean_moments` w.r.t. its parameters.

    Layout: the output's axes first, then the full parameter array's axes
    (``support (E,P,D)``, ``beta (E,P)``, ``log_ell (E,D)``, ``log_sf (E,)``):

    * ``dMdsupport (E, E,P,D)``, ``dMdbeta (E, E,P)``, ``dMdlog_ell (E, E,D)``,
      ``dMdlog_sf (E, E)``
    * ``dSdsupport (E,E, E,P,D)``, ``dSdbeta (E,E, E,P)``, ``dSdlog_ell (E,E, E,D)``,
      ``dSdlog_sf (E,E, E)``
    * ``dCdsupport (D,E, E,P,D)``, ``dCdbeta (D,E, E,P)``, ``dCdlog_ell (D,E, E,D)``,
      ``dCdlog_sf (D,E, E)``

    e.g. ``dSdsupport[a, b, c, p, d] = dS[a,b] / dsupport[c,p,d]``.  ``M_e`` and
    ``C[:, e]`` depend only on output ``e``'s parameters (block-diagonal in the output
    and the parameter's output axis); ``S[a, b]`` only on those of outputs ``a`` and
    ``b``.  If the caller shares one array between outputs (e.g. the same centres for
    every control dimension), sum over the parameter's output axis.
    """

    dMdsupport: np.ndarray
    dMdbeta: np.ndarray
    dMdlog_ell: np.ndarray
    dMdlog_sf: np.ndarray
    dSdsupport: np.ndarray
    dSdbeta: np.ndarray
    dSdlog_ell: np.ndarray
    dSdlog_sf: np.ndarray
    dCdsupport: np.ndarray
    dCdbeta: np.ndarray
    dCdlog_ell: np.ndarray
    dCdlog_sf: np.ndarray


# ----------------------------------------------------------------------------- helpers


def _T(x: np.ndarray) -> np.ndarray:
    return np.swapaxes(x, -1, -2)


def _sym(x: np.ndarray) -> np.ndarray:
    return 0.5 * (x + _T(x))


def _spd_inv_logdet(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse and log-determinant of a stack of SPD matrices (eigenvalues >= 1 here).

    Cholesky ``H = L L^T``; ``L^{-1}`` by a solve; ``H^{-1} = L^{-T} L^{-1}``.
    """
    n = H.shape[-1]
    if n == 0:
        return np.zeros(H.shape), np.zeros(H.shape[:-2])
    L = np.linalg.cholesky(H)
    Linv = np.linalg.solve(L, np.broadcast_to(np.eye(n), H.shape))
    Hinv = _T(Linv) @ Linv
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)
    return Hinv, logdet


def _scatter_pairs(first: np.ndarray, second: np.ndarray, E: int) -> np.ndarray:
    """(E,E,*t) per-ordered-pair derivatives w.r.t. output a's / b's parameter -> (E,E,E,*t)."""
    out = np.zeros((E, E, E) + first.shape[2:])
    aa, bb = np.meshgrid(np.arange(E), np.arange(E), indexing="ij")
    out[aa, bb, aa] += first
    out[aa, bb, bb] += second
    return out


def _scatter_diag(x: np.ndarray, axis_out: int) -> np.ndarray:
    """Per-output compact derivative, output axis ``axis_out`` = parameter output axis,
    to the block-diagonal full layout: inserts a parameter output axis after ``axis_out``."""
    E = x.shape[axis_out]
    shape = list(x.shape)
    shape.insert(axis_out + 1, E)
    out = np.zeros(shape)
    idx = np.arange(E)
    sl_out: list[Any] = [slice(None)] * len(shape)
    sl_out[axis_out] = idx
    sl_out[axis_out + 1] = idx
    out[tuple(sl_out)] = x  # adjacent advanced indices: the selection has x's shape
    return out


# ----------------------------------------------------------------------------- pair block


def _pair_block(
    a: np.ndarray,
    b: np.ndarray,
    *,
    Dr: int,
    sR: np.ndarray,
    lam: np.ndarray,
    nu: np.ndarray,
    zeta: np.ndarray,
    logk: np.ndarray,
    beta: np.ndarray,
    W: np.ndarray | None,
    want_d: bool,
    want_p: bool,
) -> dict[str, np.ndarray]:
    """``E'_ab = t_ab sum_ij G_ij Q_ij`` for a batch of output pairs (eqs. 2.27-2.30).

    ``Q_ij = k_a(x_i, m) k_b(x_j, m) exp(1/2 z_ij^T R^{-1} s z_ij)`` (eq. 2.28, PILCO form),
    ``t = |R|^{-1/2}``, ``G = beta_a beta_b^T - delta_ab W_a``.
    """
    Kc = a.size
    P = nu.shape[1]
    D = nu.shape[2]
    out: dict[str, np.ndarray] = {}

    A = lam[a] + lam[b]  # (Kc, D)
    sqA = np.sqrt(A[:, :Dr])
    H0 = sqA[:, :, None] * sR * sqA[:, None, :]  # A^1/2 s A^1/2
    F, ld = _spd_inv_logdet(H0 + np.eye(Dr))  # (H0 + I)^-1, log|R|
    # Xi = R^{-1} s = A^-1/2 (H0+I)^-1 H0 A^-1/2  (symmetric; zero on deterministic dims)
    XiR = _sym((F @ H0) / (sqA[:, :, None] * sqA[:, None, :]))

    za = zeta[a]
    zb = zeta[b]
    zaR = za[:, :, :Dr]
    zbR = zb[:, :, :Dr]
    uaR = zaR @ XiR
    ubR = zbR @ XiR
    # log Q_ij (with log t) = alpha_i + gam_j + ua_i . zb_j, as one matrix product
    alpha = logk[a] + 0.5 * np.einsum("kpd,kpd->kp", zaR, uaR) - 0.5 * ld[:, None]
    gam = logk[b] + 0.5 * np.einsum("kpd,kpd->kp", zbR, ubR)
    one = np.ones((Kc, P, 1))
    Q = np.concatenate([uaR, alpha[:, :, None], one], axis=2) @ _T(
        np.concatenate([zbR, one, gam[:, :, None]], axis=2)
    )
    np.exp(Q, out=Q)  # t * Q
    same = np.flatnonzero(a == b) if W is not None else np.zeros(0, dtype=int)

    if not (want_d or want_p):
        Ep = (beta[a][:, None, :] @ (Q @ beta[b][:, :, None]))[:, 0, 0]
        for k in same:
            Ep[k] -= np.vdot(W[a[k]], Q[k])
        out["E"] = Ep
        return out

    # GQ = (beta_a beta_b^T - delta_ab W_a) * t Q, in place unless Q is needed later
    WQ = [W[a[k]] * Q[k] for k in same]
    if want_p:
        tQ = Q
        GQ = Q * beta[a][:, :, None]
    else:
        GQ = Q
        GQ *= beta[a][:, :, None]
    del Q
    GQ *= beta[b][:, None, :]
    for k, wq in zip(same, WQ):
        GQ[k] -= wq
    r = GQ.sum(2)  # (Kc, P)
    Ep = r.sum(1)
    out["E"] = Ep
    c = (np.ones((Kc, 1, P)) @ GQ)[:, 0, :]
    GQzb = GQ @ zb  # (Kc, P, D)

    if want_d:
        RinvT = np.zeros((Kc, D, D))
        RinvT[:, :Dr, :Dr] = sqA[:, :, None] * F / sqA[:, None, :]  # R^-T
        idx = np.arange(Dr, D)
        RinvT[:, idx, idx] = 1.0
        # d log Q_ij / dm = R^-T z_ij
        v = np.einsum("kp,kpd->kd", r, za) + np.einsum("kp,kpd->kd", c, zb)
        out["dEdm"] = np.einsum("kij,kj->ki", RinvT, v)
        # d log Q_ij / ds = -1/2 R^-T A + 1/2 R^-T z z^T R^-1
        Tz = _T(za) @ GQzb
        Z = _T(za) @ (r[:, :, None] * za) + _T(zb) @ (c[:, :, None] * zb) + Tz + _T(Tz)
        out["dEds"] = _sym(-0.5 * Ep[:, None, None] * RinvT * A[:, None, :]) + 0.5 * (
            RinvT @ Z @ _T(RinvT)
        )

    if want_p:
        GQtza = _T(GQ) @ za
        Xi = np.zeros((Kc, D, D))
        Xi[:, :Dr, :Dr] = XiR
        ua = za @ Xi
        ub = zb @ Xi
        GQub = GQzb @ Xi  # sum_j GQ_ij (Xi zb_j)
        GQtua = GQtza @ Xi
        rr = r[:, :, None]
        cc = c[:, :, None]
        out["dEdxa"] = -za * rr + lam[a][:, None, :] * (ua * rr + GQub)
        out["dEdxb"] = -zb * cc + lam[b][:, None, :] * (ub * cc + GQtua)
        common = -0.5 * np.diagonal(Xi, axis1=1, axis2=2) * Ep[:, None] - 0.5 * (
            np.einsum("kp,kpd->kd", r, ua * ua)
            + np.einsum("kp,kpd->kd", c, ub * ub)
            + 2.0 * np.einsum("kpd,kpd->kd", ua, GQub)
        )
        na = nu[a]
        nb = nu[b]
        dla = common - 0.5 * np.einsum("kp,kpd->kd", r, na * na) + np.einsum(
            "kpd,kpd->kd", na, ua * rr + GQub
        )
        dlb = common - 0.5 * np.einsum("kp,kpd->kd", c, nb * nb) + np.einsum(
            "kpd,kpd->kd", nb, ub * cc + GQtua
        )
        out["dEdloga"] = -2.0 * lam[a] * dla  # d/dlog l = -2 lambda d/dlambda
        out["dEdlogb"] = -2.0 * lam[b] * dlb
        out["dEdba"] = (tQ @ beta[b][:, :, None])[:, :, 0]
        out["dEdbb"] = (_T(tQ) @ beta[a][:, :, None])[:, :, 0]
    return out


# ----------------------------------------------------------------------------- core


def _moments(
    support: np.ndarray,
    beta: np.ndarray,
    log_ell: np.ndarray,
    log_sf: np.ndarray,
    m: np.ndarray,
    s: np.ndarray,
    W: np.ndarray | None,
    derivatives: bool,
    param_derivatives: bool,
    factorise: bool = True,
):
    X = np.asarray(support, dtype=np.float64)
    beta = np.asarray(beta, dtype=np.float64)
    if beta.ndim == 1:
        beta = beta[None, :]
    E = beta.shape[0]
    if X.ndim == 2:
        X = np.broadcast_to(X, (E,) + X.shape)
    E, P, D = X.shape
    log_ell = np.asarray(log_ell, dtype=np.float64).reshape(E, D)
    log_sf = np.asarray(log_sf, dtype=np.float64).reshape(E)
    m = np.asarray(m, dtype=np.float64).reshape(D)
    s = np.asarray(s, dtype=np.float64).reshape(D, D)
    s = 0.5 * (s + s.T)
    if W is not None:
        W = np.asarray(W, dtype=np.float64).reshape(E, P, P)

    # --- deterministic dimensions: rows of s exactly zero; random dims first
    if factorise:
        det = ~np.any(s != 0.0, axis=1)
    else:
        det = np.zeros(D, dtype=bool)
    perm = np.concatenate([np.flatnonzero(~det), np.flatnonzero(det)])
    Dr = int(D - det.sum())
    permuted = bool(np.any(perm != np.arange(D)))
    if permuted:
        m = m[perm]
        s = s[np.ix_(perm, perm)]
        X = X[:, :, perm]
        log_ell = log_ell[:, perm]
    sR = s[:Dr, :Dr]
    Ir = np.eye(Dr)
    dd = np.arange(Dr, D)

    lam = np.exp(-2.0 * log_ell)  # Lambda^-1 diagonal, (E, D)
    ell2 = np.exp(2.0 * log_ell)
    sf2 = np.exp(2.0 * log_sf)
    nu = X - m  # (E, P, D)
    zeta = nu * lam[:, None, :]  # Lambda^-1 nu

    # --- per output: q (eq. 2.24), M (eq. 2.23), C (eq. 2.35)
    sql = np.sqrt(lam[:, :Dr])
    Fm, ldm = _spd_inv_logdet(sql[:, :, None] * sR * sql[:, None, :] + Ir)
    iLs = np.zeros((E, D, D))  # (s + Lambda)^-1; deterministic block Lambda^-1
    iLs[:, :Dr, :Dr] = sql[:, :, None] * Fm * sql[:, None, :]
    iLs[:, dd, dd] = lam[:, Dr:]
    siLs = np.zeros((E, D, D))  # s (s + Lambda)^-1; zero deterministic rows/cols
    siLs[:, :Dr, :Dr] = sR @ iLs[:, :Dr, :Dr]
    iLsnu = nu @ iLs  # (E, P, D)
    quad = np.einsum("epd,epd->ep", nu, iLsnu)  # includes the deterministic weights
    q = (sf2 * np.exp(-0.5 * ldm))[:, None] * np.exp(-0.5 * quad)
    bq = beta * q
    M = bq.sum(1)
    cvec = np.einsum("ep,epd->ed", bq, nu)  # sum_p beta q nu
    C = np.einsum("ekl,el->ke", siLs, cvec)

    # --- pairs: E[f_a f_b] (eqs. 2.26-2.29) and E[var] (eq. 2.30)
    logk = np.log(sf2)[:, None] - 0.5 * np.einsum("epd,epd->ep", nu, zeta)
    ia, ib = np.triu_indices(E)
    K = ia.size
    chunk = max(1, _CHUNK_ELEMS // max(1, P * P))
    parts: list[dict[str, np.ndarray]] = []
    for k0 in range(0, K, chunk):
        sl = slice(k0, min(K, k0 + chunk))
        parts.append(
            _pair_block(
                ia[sl], ib[sl], Dr=Dr, sR=sR, lam=lam, nu=nu, zeta=zeta, logk=logk,
                beta=beta, W=W, want_d=derivatives, want_p=param_derivatives,
            )
        )
    if len(parts) == 1:
        pr = parts[0]
    else:
        pr = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}

    S = np.zeros((E, E))
    S[ia, ib] = pr["E"]
    S[ib, ia] = pr["E"]
    S -= np.outer(M, M)
    if W is not None:
        S[np.arange(E), np.arange(E)] += sf2

    inv = np.argsort(perm)

    def unperm(x: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
        if permuted:
            for ax in axes:
                x = np.take(x, inv, axis=ax)
        return x

    result: list[Any] = [M, S, unperm(C, (0,))]

    if derivatives:
        eye = np.eye(D)
        bqiLsnu = bq[:, :, None] * iLsnu
        dMdm = bqiLsnu.sum(1)
        dMds = 0.5 * (_T(bqiLsnu) @ iLsnu - M[:, None, None] * iLs)

        def pair_full(x: np.ndarray) -> np.ndarray:
            y = np.zeros((E, E) + x.shape[1:])
            y[ia, ib] = x
            y[ib, ia] = x
            return y

        dSdm = pair_full(pr["dEdm"])
        dSdm -= dMdm[:, None, :] * M[None, :, None] + M[:, None, None] * dMdm[None, :, :]
        dSds = pair_full(pr["dEds"])
        dSds -= (
            dMds[:, None] * M[None, :, None, None] + M[:, None, None, None] * dMds[None, :]
        )

        # C_e = s iLs c_e,  c_e = sum_p beta q nu
        dcdm = _T(bq[:, :, None] * nu) @ iLsnu - M[:, None, None] * eye
        dCdm = np.transpose(siLs @ dcdm, (1, 0, 2))  # (D, E, D)
        iLsc = np.einsum("eij,ej->ei", iLs, cvec)
        siLsnu = nu @ _T(siLs)
        t1 = (eye - siLs)[:, :, :, None] * iLsc[:, None, None, :]  # (E, k, i, j)
        # 1/2 sum_p beta q (s iLs nu)_k (iLs nu)_i (iLs nu)_j; rows k of deterministic
        # dimensions vanish (s iLs is zero there)
        V = ((bq[:, :, None] * siLsnu[:, :, :Dr])[:, :, :, None] * iLsnu[:, :, None, :])
        t2 = np.zeros((E, D, D, D))
        t2[:, :Dr] = 0.5 * (_T(V.reshape(E, P, Dr * D)) @ iLsnu).reshape(E, Dr, D, D)
        t2 -= 0.5 * C.T[:, :, None, None] * iLs[:, None, :, :]
        dCds = np.transpose(_sym(t1 + t2), (1, 0, 2, 3))  # (D, E, D, D)

        result.append(
            MomentDerivatives(
                dMdm=unperm(dMdm, (1,)),
                dMds=unperm(dMds, (1, 2)),
                dSdm=unperm(dSdm, (2,)),
                dSds=unperm(dSds, (2, 3)),
                dCdm=unperm(dCdm, (0, 2)),
                dCds=unperm(dCds, (0, 2, 3)),
            )
        )

    if param_derivatives:
        if W is not None:
            raise ValueError("parameter derivatives are only available without a variance term")
        # --- M (compact, per output)
        dMdx_c = -bq[:, :, None] * iLsnu  # (E, P, D)
        diag_iLs = np.diagonal(iLs, axis1=1, axis2=2)  # (E, D)
        dlogq = 1.0 - (ell2 * diag_iLs)[:, None, :] + ell2[:, None, :] * iLsnu * iLsnu
        dMdl_c = np.einsum("ep,epd->ed", bq, dlogq)
        dMdsf_c = 2.0 * M
        # --- C (compact): (E, k, ...)
        siLsnu = nu @ _T(siLs)
        dCdb_c = siLsnu * q[:, :, None]  # (E, P, k)
        dCdx_c = bq[:, :, None, None] * (
            siLs[:, None, :, :] - siLsnu[:, :, :, None] * iLsnu[:, :, None, :]
        )  # (E, P, k, j)
        iLsc = np.einsum("eij,ej->ei", iLs, cvec)
        Nmat = _T(bq[:, :, None] * nu) @ dlogq  # (E, l, d)
        dCdl_c = siLs @ Nmat - 2.0 * ell2[:, None, :] * siLs * iLsc[:, None, :]  # (E, k, d)
        dCdsf_c = 2.0 * C.T  # (E, k)

        # --- S: ordered pairs -> k index and side
        kmap = np.zeros((E, E), dtype=int)
        kmap[ia, ib] = np.arange(K)
        kmap[ib, ia] = np.arange(K)
        aa, bb = np.meshgrid(np.arange(E), np.arange(E), indexing="ij")
        kk = kmap[aa, bb]
        low = aa > bb  # (a, b) with a > b: output a is the "b side" of pair (b, a)

        def sides(key_a: str, key_b: str) -> tuple[np.ndarray, np.ndarray]:
            xa = pr[key_a][kk]
            xb = pr[key_b][kk]
            msk = low.reshape(low.shape + (1,) * (xa.ndim - 2))
            return np.where(msk, xb, xa), np.where(msk, xa, xb)

        def s_param(key_a: str, key_b: str, dM_c: np.ndarray) -> np.ndarray:
            first, second = sides(key_a, key_b)
            extra = (1,) * (dM_c.ndim - 1)
            first = first - dM_c[:, None] * M.reshape((1, E) + extra)
            second = second - M.reshape((E, 1) + extra) * dM_c[None, :]
            return _scatter_pairs(first, second, E)

        pr["dEdsfa"] = 2.0 * pr["E"]
        pr["dEdsfb"] = pr["dEdsfa"]
        pd = ParamDerivatives(
            dMdsupport=unperm(_scatter_diag(dMdx_c, 0), (3,)),
            dMdbeta=_scatter_diag(q, 0),
            dMdlog_ell=unperm(_scatter_diag(dMdl_c, 0), (2,)),
            dMdlog_sf=np.diag(dMdsf_c),
            dSdsupport=unperm(s_param("dEdxa", "dEdxb", dMdx_c), (4,)),
            dSdbeta=s_param("dEdba", "dEdbb", q),
            dSdlog_ell=unperm(s_param("dEdloga", "dEdlogb", dMdl_c), (3,)),
            dSdlog_sf=s_param("dEdsfa", "dEdsfb", dMdsf_c),
            dCdsupport=unperm(
                _scatter_diag(np.transpose(dCdx_c, (2, 0, 1, 3)), 1), (0, 4)
            ),
            dCdbeta=unperm(_scatter_diag(np.transpose(dCdb_c, (2, 0, 1)), 1), (0,)),
            dCdlog_ell=unperm(_scatter_diag(np.transpose(dCdl_c, (1, 0, 2)), 1), (0, 3)),
            dCdlog_sf=unperm(_scatter_diag(dCdsf_c.T, 1), (0,)),
        )
        result.append(pd)

    return tuple(result)


# ----------------------------------------------------------------------------- public API


def propagate(gp: Any, m: np.ndarray, s: np.ndarray, derivatives: bool = False,
              *, factorise: bool = True):
    """Moments of the latent GP output for a Gaussian input (eqs. 2.23-2.35).

    Parameters
    ----------
    gp : object with ``support (E,P,D)``, ``beta (E,P)``, ``W (E,P,P)`` and
        ``log_hyp (E,D+2)`` (PILCO order ``[log l_1..log l_D, log sf, log sn]``), such
        that ``m_e(x) = sum_p beta[e,p] k_e(support[e,p], x)`` and
        ``var_e(x) = sf_e^2 - k_e(x)^T W[e] k_e(x)`` (exact GP:
        ``W = (K + sn^2 I)^{-1}``; FITC: ``W = K_M^{-1} - Q_M^{-1}``).
    m : (D,) input mean.
    s : (D,D) input covariance (PSD; may be singular -- rows of exact zeros are
        deterministic dimensions and are exploited, see the module docstring).
    derivatives : also return :class:`MomentDerivatives`.
    factorise : keyword only; ``False`` disables the deterministic-dimension
        factorisation (same result, general path; for tests and benchmarks).

    Returns
    -------
    ``(M, S, C)`` or ``(M, S, C, d)``: ``M (E,)`` mean of ``f(x)``; ``S (E,E)``
    covariance of the latent ``f(x)`` (no observation noise, eq. 2.25 with
    ``E[var_f] = sf^2 - tr(W Q)``); ``C (D,E) = cov[x, f(x)]`` (eq. 2.35).
    """
    log_hyp = np.asarray(gp.log_hyp, dtype=np.float64)
    D = np.asarray(m).size
    return _moments(
        gp.support, gp.beta, log_hyp[:, :D], log_hyp[:, D], m, s, np.asarray(gp.W),
        derivatives, False, factorise,
    )


def mean_moments(
    support: np.ndarray,
    beta: np.ndarray,
    log_ell: np.ndarray,
    log_sf: np.ndarray,
    m: np.ndarray,
    s: np.ndarray,
    derivatives: bool = False,
    param_derivatives: bool = False,
    *,
    factorise: bool = True,
):
    """Moments of a deterministic RBF network ``f_e(x) = sum_p beta[e,p] k_e(support[e,p], x)``.

    This is a GP mean without a variance term (PILCO's RBF policy, before squashing):
    ``S = E[f f^T] - M M^T``.

    Parameters
    ----------
    support : (E,P,D) centres (a (P,D) array is shared by all outputs; derivatives are
        then still w.r.t. per-output copies -- sum over the parameter output axis).
    beta : (E,P) weights.  log_ell : (E,D) log length-scales.  log_sf : (E,) log sf.
    m, s : input mean (D,) and covariance (D,D).
    derivatives : append :class:`MomentDerivatives` (w.r.t. ``m``, ``s``).
    param_derivatives : append :class:`ParamDerivatives` (w.r.t. ``support``,
        ``beta``, ``log_ell``, ``log_sf``).

    Returns
    -------
    ``(M, S, C[, d][, p])`` in that order, ``d`` present iff ``derivatives``, ``p`` iff
    ``param_derivatives``.
    """
    return _moments(support, beta, log_ell, log_sf, m, s, None, derivatives,
                    param_derivatives, factorise)
