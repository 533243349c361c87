"""Moment matching for Gaussian inputs through SE-kernel GPs (thesis 2.2.2): the one core.

For ``x ~ N(m, s)`` and a (multi-output) function whose output ``e`` is a weighted
sum of squared-exponential bumps,

    f_e(x) = sum_p beta[e,p] k_e(support[e,p], x),
    k_e(a, b) = sf_e^2 exp(-1/2 (a-b)^T Lambda_e^{-1} (a-b)),  Lambda_e = diag(l_e^2),

:func:`se_moments` computes exactly the mean ``M = E[f(x)]`` (eqs. 2.23-2.24), the
covariance ``S`` (eqs. 2.25-2.30) and the input-output covariance ``C = cov[x, f(x)]``
(eqs. 2.31-2.35), batched over a leading axis of input Gaussians, optionally with the
analytic Jacobians w.r.t. ``(m, s)`` (a :class:`~pirem.gaussian.Derivatives`) and
w.r.t. the function's own parameters (the RBF policy, eqs. 2.43-2.47).  With ``W`` the
latent GP variance ``E_x[var_f(x)] = sf^2 - tr(W Q)`` enters ``S`` (eq. 2.30 without the
observation noise).  Every user calls this core:

* :func:`propagate` -- one input Gaussian through a GP (exact or FITC);
* :func:`propagate_batch` -- many (belief-iLQR line searches);
* :meth:`pirem.control.policies.RBFPolicy.propagate` -- the RBF policy (no ``W``, with
  parameter derivatives), and the policy search's tangent chain through both.

Conventions: ``C`` is the raw ``cov[x, f(x)]`` (not PILCO's ``s^{-1}``-premultiplied
one); derivative layouts and the symmetrised ``d/ds`` follow :mod:`pirem.gaussian`.

Deterministic input dimensions (rows of ``s`` exactly zero, e.g. PIREM's approximate-
model inputs) need no special formula: only ``s + Lambda`` and ``R = s (Lambda_a^{-1} +
Lambda_b^{-1}) + I`` are factorised, never ``s``, and ``R^{-1} s`` vanishes exactly in
those rows and columns, so the ``P x P`` pair products are formed over the random
dimensions only (``factorise=False`` forms them over all, for tests and benchmarks).
Derivatives w.r.t. ``s`` in deterministic rows are the one-sided limits of the general
formula.  Output pairs are processed in chunks whose ``(B, pairs, P, P)`` temporaries
stay below ``_CHUNK_ELEMS`` elements.  float64, Cholesky and triangular solves only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from ..gaussian import Derivatives, eye, spd_inv_logdet, sym, triu_pairs

__all__ = ["SEFunction", "SEMoments", "se_moments", "se_function_of", "propagate", "propagate_batch"]

#: maximum number of elements of one (B, pairs, P, P) temporary
_CHUNK_ELEMS = 1 << 21


_EMPTY = np.zeros(0, dtype=int)
_EMPTY.flags.writeable = False


@lru_cache(maxsize=None)
def _arange(D: int) -> np.ndarray:
    a = np.arange(D)
    a.flags.writeable = False
    return a


@lru_cache(maxsize=None)
def _all_true(D: int) -> np.ndarray:
    a = np.ones(D, dtype=bool)
    a.flags.writeable = False
    return a


@lru_cache(maxsize=64)
def _ones(shape: tuple[int, ...]) -> np.ndarray:
    """An array of ones, cached and read-only (the pair products' constant columns; one per
    batch and chunk shape)."""
    a = np.ones(shape)
    a.flags.writeable = False
    return a


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Positions of the pairs ``a == b`` (the variance term's pairs)."""
    return np.flatnonzero(a == b)


@lru_cache(maxsize=None)
def _pair_of(E: int) -> np.ndarray:
    """``(E,E)`` positions in :func:`~pirem.gaussian.triu_pairs` of the pair ``(min, max)``:
    a symmetric matrix from its upper-triangle pairs is one gather."""
    ia, ib = triu_pairs(E)
    k = np.empty((E, E), dtype=int)
    k[ia, ib] = k[ib, ia] = np.arange(ia.size)
    k.flags.writeable = False
    return k


def _wsum(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``sum_p w[..., p] x[..., p, d]`` as a matrix product: ``(..., D)``."""
    return (w[..., None, :] @ x)[..., 0, :]


@dataclass
class SEMoments:
    """Result of :func:`se_moments`: ``M (B,E)``, ``S (B,E,E)``, ``C (B,R,E)``, the batched
    Jacobians ``d`` w.r.t. ``(m, s)`` and the compact parameter derivatives ``p`` (a dict,
    unbatched; see :func:`_param_derivatives`)."""

    M: np.ndarray
    S: np.ndarray
    C: np.ndarray
    d: Derivatives | None = None
    p: dict | None = None


@dataclass(frozen=True)
class SEFunction:
    """``f_e(x) = sum_p beta[e,p] sf2_e exp(-(X_ep - x)^T diag(lam_e) (X_ep - x) / 2)``,
    prepared for moment matching: ``support X (E,P,D)``, ``beta (E,P)``, ``lam = 1/l^2
    (E,D)``, ``sf2 (E,)``; ``W (E,P,P)`` makes it a GP (variance ``sf2 - k^T W k``), ``sn2``
    and ``log_hyp`` are the GP's noise variances and hyperparameters.  The output pairs
    ``a <= b`` and their constants are formed once; with ``pair_matrices`` also
    ``G_ab = beta_a beta_b^T - delta_ab W_a`` (``(E(E+1)/2, P, P)``)."""

    support: np.ndarray
    beta: np.ndarray
    lam: np.ndarray
    sf2: np.ndarray
    W: np.ndarray | None = None
    pair_matrices: bool = False
    sn2: np.ndarray | None = None
    log_hyp: np.ndarray | None = None

    def __post_init__(self):
        E = self.beta.shape[0]
        ia, ib = triu_pairs(E)
        put = object.__setattr__
        put(self, "ia", ia)
        put(self, "ib", ib)
        put(self, "same", _same(ia, ib))
        put(self, "pair_of", _pair_of(E))
        put(self, "ell2", 1.0 / self.lam)
        put(self, "log_sf2", np.log(self.sf2))
        put(self, "lam_sum", self.lam[ia] + self.lam[ib])
        put(self, "sqA", np.sqrt(self.lam_sum))
        put(self, "sqA_outer", self.sqA[:, :, None] * self.sqA[:, None, :])
        put(self, "sum_log_lam", np.sum(np.log(self.lam), axis=1))
        G = None
        if self.pair_matrices:
            G = self.beta[ia][:, :, None] * self.beta[ib][:, None, :]
            if self.W is not None:
                G[self.same] -= self.W[ia[self.same]]
        put(self, "G", G)


def _embed(xR: np.ndarray, rnd: np.ndarray, det: np.ndarray, det_diag) -> np.ndarray:
    """A ``(..., D, D)`` matrix with block ``xR`` on the random dimensions ``rnd`` and the
    diagonal ``det_diag`` (broadcast) on the deterministic ones ``det``."""
    D = rnd.size + det.size
    out = np.zeros(xR.shape[:-2] + (D, D))
    out[..., rnd[:, None], rnd] = xR
    out[..., det, det] = det_diag
    return out


def _pair_chunk(sl, *, ia, ib, same, lam, lam_sum, sqAR, sqA_outerR, FR, ldR, nu, zeta, logk, beta, W, G, rnd, det,
                derivatives, params):
    """``E'_ab = |R|^{-1/2} sum_ij G_ij Q_ij`` for the output pairs ``sl`` (eqs. 2.26-2.30).

    ``Q_ij = k_a(x_i, m) k_b(x_j, m) exp(1/2 z_ij^T R^{-1} s z_ij)`` (eq. 2.28, PILCO form),
    ``G = beta_a beta_b^T - delta_ab W_a`` (given, or formed here).  ``R^{-1} s`` is zero outside the random
    dimensions ``rnd``; ``FR`` and ``sqAR`` are the random blocks of
    ``(A^1/2 s A^1/2 + I)^{-1}`` and ``A^1/2`` (``A = Lambda_a^{-1} + Lambda_b^{-1}``, ``lam_sum``),
    ``sqA_outerR`` the products ``A^1/2_i A^1/2_j``; ``same`` the pairs ``a = b`` of all pairs.
    """
    a, b = ia[sl], ib[sl]
    full = det.size == 0
    Fk, sq = FR[:, sl], sqAR[sl]
    XiR = sym((eye(rnd.size) - Fk) / sqA_outerR[None, sl])  # R^-1 s
    za, zb = zeta[:, a], zeta[:, b]                     # (B,k,P,D)
    zaR, zbR = (za, zb) if full else (za[..., rnd], zb[..., rnd])
    ua = zaR @ XiR
    ub = zbR @ XiR
    al = logk[:, a] + 0.5 * (zaR * ua).sum(-1) - 0.5 * ldR[:, sl, None]
    ga = logk[:, b] + 0.5 * (zbR * ub).sum(-1)
    # log(|R|^-1/2 Q_ij) = al_i + ga_j + ua_i . zb_j, as one matrix product
    one = _ones(al.shape + (1,))
    GQ = np.concatenate([ua, al[..., None], one], axis=-1) @ np.concatenate([zbR, one, ga[..., None]], axis=-1).mT
    np.exp(GQ, out=GQ)                                  # |R|^-1/2 Q
    whole = sl.start == 0 and sl.stop == ia.size
    same = () if W is None else same if whole else _same(a, b)
    out: dict[str, Any] = {}
    if not (derivatives or params):
        Ep = (beta[a][None, :, None, :] @ (GQ @ beta[b][None, :, :, None]))[..., 0, 0]
        for k in same:
            Ep[:, k] -= GQ[:, k].reshape(GQ.shape[0], -1) @ W[a[k]].ravel()
        out["E"] = Ep
        return out
    if params:
        out["Q"] = GQ[0].copy()
    if G is not None:
        GQ *= G[sl]
    else:                                               # G = beta_a beta_b^T - delta_ab W_a
        WQ = [GQ[:, k] * W[a[k]] for k in same]
        GQ *= beta[a][None, :, :, None]                 # in place: no P x P temporaries
        GQ *= beta[b][None, :, None, :]
        for k, wq in zip(same, WQ):
            GQ[:, k] -= wq
    r = GQ.sum(-1)                                      # (B,k,P)
    c = (_ones(GQ.shape[:-2] + (1, GQ.shape[-2])) @ GQ)[..., 0, :]  # column sums, contiguous
    Esum = r.sum(-1)
    out["E"] = Esum
    A = lam_sum[sl]
    RinvT = sq[None, :, :, None] * Fk / sq[None, :, None, :]
    if not full:
        RinvT = _embed(RinvT, rnd, det, 1.0)
    GQzb = GQ @ zb
    w = (za.mT @ r[..., None] + zb.mT @ c[..., None])  # (B,k,D,1)
    out["dEdm"] = (RinvT @ w)[..., 0]
    Tz = za.mT @ GQzb
    Z = (za * r[..., None]).mT @ za + (zb * c[..., None]).mT @ zb + Tz + Tz.mT
    out["dEds"] = sym(-0.5 * Esum[..., None, None] * RinvT * A[None, :, None, :]) + 0.5 * (
        RinvT @ Z @ RinvT.mT)
    if params:
        XiF = XiR[0] if full else _embed(XiR[0], rnd, det, 0.0)
        uaF, ubF = (ua[0], ub[0]) if full else (za[0] @ XiF, zb[0] @ XiF)
        GQ0, r0, c0 = GQ[0], r[0], c[0]
        GQub = GQzb[0] @ XiF
        GQtua = (GQ0.mT @ za[0]) @ XiF
        rr, cc = r0[..., None], c0[..., None]
        la, lb = lam[a][:, None, :], lam[b][:, None, :]
        out["xa"] = -za[0] * rr + la * (uaF * rr + GQub)
        out["xb"] = -zb[0] * cc + lb * (ubF * cc + GQtua)
        common = -0.5 * np.diagonal(XiF, axis1=-2, axis2=-1) * Esum[0][:, None] - 0.5 * (
            _wsum(r0, uaF * uaF) + _wsum(c0, ubF * ubF) + 2.0 * (uaF * GQub).sum(1))
        na, nb = nu[0, a], nu[0, b]
        dla = common - 0.5 * _wsum(r0, na * na) + (na * (uaF * rr + GQub)).sum(1)
        dlb = common - 0.5 * _wsum(c0, nb * nb) + (nb * (ubF * cc + GQtua)).sum(1)
        out["la"] = -2.0 * lam[a] * dla                 # d/dlog l = -2 lambda d/dlambda
        out["lb"] = -2.0 * lam[b] * dlb
    return out


def se_moments(f: SEFunction, m, s, *, derivatives: bool = False, rows=None, params: bool = False,
               factorise: bool = True) -> SEMoments:
    """Moments of the :class:`SEFunction` ``f`` for a batch of inputs
    ``x ~ N(m (B,D), s (B,D,D))`` (eqs. 2.23-2.35); with ``f.W`` the GP variance term
    (eq. 2.30).  ``rows`` selects the rows of ``C`` returned (default all).
    ``derivatives``: Jacobians w.r.t. ``(m, s)``.  ``params`` (``B = 1``, no ``W``): compact
    derivatives w.r.t. ``X``, ``beta``, ``log l`` (:func:`_param_derivatives`).  ``s`` may
    be singular: dimensions whose rows are zero in every batch element are deterministic
    and only enter through per-point weights.
    """
    X, beta, lam, sf2, W, G = f.support, f.beta, f.lam, f.sf2, f.W, f.G
    m = np.asarray(m, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    B, D = m.shape
    E, P, _ = X.shape
    rows = _arange(D) if rows is None else np.asarray(rows)
    if factorise:                                       # the dimensions random in some row
        nonzero = (s != 0.0).any(axis=1)                # (B,D)
        random = nonzero[0] if B == 1 else nonzero.any(axis=0)
    else:
        random = _all_true(D)
    full = bool(random.all())
    rnd, det = (_arange(D), _EMPTY) if full else (np.flatnonzero(random), np.flatnonzero(~random))
    Dr = rnd.size
    sR = s if full else s[:, rnd[:, None], rnd]
    nu = X[None] - m[:, None, None, :]                   # (B,E,P,D)
    ia, ib = f.ia, f.ib
    if full:
        lamR, ell2R, sqAR, sqA_outerR, sum_log_lamR = lam, f.ell2, f.sqA, f.sqA_outer, f.sum_log_lam
    else:
        lamR, ell2R, sqAR = lam[:, rnd], f.ell2[:, rnd], f.sqA[:, rnd]
        sqA_outerR = sqAR[:, :, None] * sqAR[:, None, :]
        sum_log_lamR = np.sum(np.log(lamR), axis=1)
    IR = eye(Dr)
    # one batched factorisation of the random blocks: s + Lambda_e per output,
    # A^1/2 s A^1/2 + I per pair (the deterministic blocks are Lambda_e and I)
    H = np.concatenate([sR[:, None] + ell2R[None, :, :, None] * IR,
                        sqAR[None, :, :, None] * sR[:, None] * sqAR[None, :, None, :] + IR], axis=1)
    inv, lds = spd_inv_logdet(H)
    iB = inv[:, :E] if full else _embed(inv[:, :E], rnd, det, lam[None, :, det])
    ld = lds[:, :E] + sum_log_lamR[None]                 # log|s Lambda^-1 + I|
    t = nu @ iB                                          # (B,E,P,D)
    q = (sf2[None] * np.exp(-0.5 * ld))[..., None] * np.exp(-0.5 * (nu * t).sum(-1))
    bq = beta[None] * q
    M = bq.sum(-1)                                       # (B,E)
    v = (bq[..., None, :] @ t)[..., 0, :]                # dM/dm (B,E,D)
    sr = s[:, rows]                                      # (B,R,D)
    C = sr @ v.mT                                        # (B,R,E)

    zeta = nu * lam[None, :, None, :]
    logk = f.log_sf2[None, :, None] - 0.5 * (nu * zeta).sum(-1)
    Kp = ia.size
    step = max(1, _CHUNK_ELEMS // max(1, B * P * P))
    parts = [_pair_chunk(slice(k0, min(Kp, k0 + step)), ia=ia, ib=ib, same=f.same, lam=lam, lam_sum=f.lam_sum,
                         sqAR=sqAR, sqA_outerR=sqA_outerR, FR=inv[:, E:],
                         ldR=lds[:, E:], nu=nu, zeta=zeta, logk=logk, beta=beta, W=W, G=G, rnd=rnd, det=det,
                         derivatives=derivatives, params=params)
             for k0 in range(0, Kp, step)]
    pr = parts[0] if len(parts) == 1 else {
        key: np.concatenate([p[key] for p in parts], axis=0 if key in ("Q", "xa", "xb", "la", "lb") else 1)
        for key in parts[0]}
    Eab = pr["E"].copy()
    if W is not None:
        Eab[:, f.same] += sf2[ia[f.same]]
    S = (Eab - M[:, ia] * M[:, ib])[:, f.pair_of]
    res = SEMoments(M, S, C)
    if derivatives or params:
        res.d, sriB = _input_derivatives(f, pr, M, C, v, t, iB, bq, sr, rows, None if full else random)
    if params:
        if W is not None or B != 1:
            raise ValueError("parameter derivatives need one input Gaussian and no variance term")
        res.p = _param_derivatives(f, nu[0], t[0], iB[0], q[0], bq[0], sriB[0], pr)
    return res


def _input_derivatives(f: SEFunction, pr: dict, M, C, v, t, iB, bq, sr, rows, random):
    """Jacobians of ``(M, S, C)`` w.r.t. ``(m, s)`` (eqs. 2.23-2.35 differentiated) from the
    pair chunks' ``dEdm``, ``dEds`` and the per-output terms of :func:`se_moments`; also the
    rows ``s[rows] (s + Lambda)^{-1}`` that the parameter derivatives reuse.  ``random``: the
    random dimensions (``None``: all)."""
    B, E, P, D = t.shape
    ia, ib = f.ia, f.ib
    dSdm = (pr["dEdm"] - (v[:, ia] * M[:, ib, None] + M[:, ia, None] * v[:, ib]))[:, f.pair_of]
    dSds = pr["dEds"][:, f.pair_of]
    bqt = bq[..., None] * t
    dMds = 0.5 * (bqt.mT @ t - M[..., None, None] * iB)
    dSds -= dMds[:, :, None] * M[:, None, :, None, None] + M[:, :, None, None, None] * dMds[:, None]
    dCdm = 2.0 * (sr[:, None] @ dMds).swapaxes(1, 2)   # (B,R,E,D)
    sriB = sr[:, None] @ iB                              # s iB rows, (B,E,R,D)
    siB = sriB.swapaxes(1, 2)
    dCds = (eye(D)[rows][None, :, None, :, None] - siB[..., None]) * v[:, None, :, None, :]
    dCds -= 0.5 * C[..., None, None] * iB[:, None]
    # + 1/2 sum_p beta q (s t_p)_r t_p t_p^T, only rows r of s that are not zero
    every = random is None
    rr = slice(None) if every else np.flatnonzero(random[rows])
    Rr = sr.shape[1] if every else rr.size
    if Rr:
        st = t @ (sr[:, None] if every else sr[:, None, rr]).mT   # (B,E,P,Rr)
        V = ((bq[..., None] * st)[..., :, None] * t[..., None, :]).reshape(B, E, P, Rr * D)
        T3 = (V.mT @ t).reshape(B, E, Rr, D, D)
        dCds[:, rr] += 0.5 * T3.swapaxes(1, 2)
    return Derivatives(v, dMds, dSdm, dSds, dCdm, sym(dCds)), sriB


def _param_derivatives(f: SEFunction, nu, t, iB, q, bq, siB, pr) -> dict:
    """Compact derivatives of ``(M, S, C)`` w.r.t. support ``X``, ``beta`` and ``log l``.

    Per output ``e``: ``M_X (E,P,D)``, ``M_b (E,P)``, ``M_l (E,D)``, ``C_X (E,P,R,D)``,
    ``C_b (E,P,R)``, ``C_l (E,R,D)`` (``C[:, e]`` and ``M_e`` depend on output ``e``'s
    parameters only); per output pair ``(a <= b)`` the derivatives of ``E[f_a f_b]``
    w.r.t. output ``a``'s and ``b``'s parameters: ``xa, xb (K,P,D)``, ``ba, bb (K,P)``,
    ``la, lb (K,D)`` (``S = E[f f^T] - M M^T``).
    """
    ell2, beta = f.ell2, f.beta
    out = {"M_X": -bq[:, :, None] * t, "M_b": q}
    dlogq = 1.0 - (ell2 * np.diagonal(iB, axis1=1, axis2=2))[:, None, :] + ell2[:, None, :] * t * t
    out["M_l"] = _wsum(bq, dlogq)
    siBnu = nu @ siB.mT                                  # (E,P,R)
    out["C_b"] = siBnu * q[:, :, None]
    out["C_X"] = bq[:, :, None, None] * (siB[:, None, :, :] - siBnu[:, :, :, None] * t[:, :, None, :])
    iBc = (iB @ _wsum(bq, nu)[..., None])[..., 0]
    Nmat = (bq[:, :, None] * nu).mT @ dlogq
    out["C_l"] = siB @ Nmat - 2.0 * ell2[:, None, :] * siB * iBc[:, None, :]
    Q = pr["Q"]
    out.update(xa=pr["xa"], xb=pr["xb"], la=pr["la"], lb=pr["lb"],
               ba=(Q @ beta[f.ib][:, :, None])[..., 0], bb=(Q.mT @ beta[f.ia][:, :, None])[..., 0])
    return out


# ----------------------------------------------------------------------------- GP front ends
def se_function_of(gp: Any, pair_matrices: bool = False, process_noise: bool = True) -> SEFunction:
    """The :class:`SEFunction` of a GP (exact or FITC): ``support``, ``beta``, ``W``, from
    ``log_hyp`` the length-scales, signal and noise variances (an :class:`SEFunction` is
    returned as is).  ``pair_matrices``: also form ``G``, which saves work when one GP
    serves many moment-matching calls (policy search).  ``process_noise=False`` sets the
    noise variance ``sn2`` the belief propagation adds per step to zero: the learned noise
    is measurement noise, which does not accumulate along a trajectory (``gp.noise``)."""
    if isinstance(gp, SEFunction) and (gp.G is not None or not pair_matrices):
        return gp
    lh = np.asarray(gp.log_hyp, dtype=np.float64)
    D = lh.shape[1] - 2
    return SEFunction(np.asarray(gp.support, dtype=np.float64), np.asarray(gp.beta, dtype=np.float64),
                      np.exp(-2.0 * lh[:, :D]), np.exp(2.0 * lh[:, D]), np.asarray(gp.W, dtype=np.float64),
                      pair_matrices=pair_matrices, sn2=np.exp(2.0 * lh[:, D + 1]) * float(process_noise),
                      log_hyp=lh)


def propagate(gp: Any, m: np.ndarray, s: np.ndarray, derivatives: bool = False, *, factorise: bool = True):
    """Moments of the latent GP output for one Gaussian input (eqs. 2.23-2.35).

    ``gp`` has ``support (E,P,D)``, ``beta (E,P)``, ``W (E,P,P)`` and ``log_hyp (E,D+2)``
    (PILCO order ``[log l_1..log l_D, log sf, log sn]``) such that ``m_e(x) = sum_p
    beta[e,p] k_e(support[e,p], x)`` and ``var_e(x) = sf_e^2 - k_e(x)^T W[e] k_e(x)``
    (exact GP: ``W = (K + sn^2 I)^{-1}``; FITC: ``W = K_M^{-1} - Q_M^{-1}``).

    Returns ``(M (E,), S (E,E), C (D,E))`` or, with ``derivatives``, also a
    :class:`~pirem.gaussian.Derivatives`.  ``S`` is the latent covariance (no noise).
    """
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    D = m.size
    s = sym(np.asarray(s, dtype=np.float64).reshape(D, D))
    r = se_moments(se_function_of(gp), m[None], s[None], derivatives=derivatives, factorise=factorise)
    out = (r.M[0], r.S[0], r.C[0])
    return out + (r.d.at(0),) if derivatives else out


def propagate_batch(gp: Any, m: np.ndarray, s: np.ndarray):
    """:func:`propagate` for a batch ``N(m (B,D), s (B,D,D))``: ``M (B,E), S (B,E,E), C (B,D,E)``."""
    m = np.atleast_2d(np.asarray(m, dtype=np.float64))
    s = sym(np.asarray(s, dtype=np.float64).reshape(m.shape + (m.shape[1],)))
    r = se_moments(se_function_of(gp), m, s)
    return r.M, r.S, r.C
