"""Reference implementations that only the tests use (oracles built on the production blocks).

* :func:`mean_moments` -- moments of an RBF network with its parameter derivatives in the
  full layout (``d{M,S,C}d{support,beta,log_ell,log_sf}``), from the production core's
  compact parameter derivatives (:func:`pirem.gp.moments.se_moments`).
* the GP belief step chained block by block with local Jacobians
  (:func:`joint_state_control`, :func:`gp_input_moments`, :func:`next_state`,
  :func:`belief_step`), independent of the policy search's tangent propagation.
* :class:`LinearPolicy` -- a squashed linear policy, a second Gaussian block to chain.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pirem.control.squash import squash, squash_with_gain
from pirem.features import augment_moments
from pirem.gaussian import Derivatives, pack, sym, unpack, unpack_jacobian
from pirem.gp.moments import SEFunction, propagate, se_moments

# ----------------------------------------------------------------------------- RBF networks
@dataclass
class ParamDerivatives:
    """Derivatives of :func:`mean_moments`' ``(M, S, C)`` w.r.t. its parameters, full layout:
    the output's axes first, then the parameter array's axes (``support (E,P,D)``,
    ``beta (E,P)``, ``log_ell (E,D)``, ``log_sf (E,)``), e.g. ``dSdsupport[a,b,c,p,d]``."""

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


def _block_diag(x: np.ndarray, axis: int) -> np.ndarray:
    """Insert a parameter output axis after ``axis`` (block-diagonal in the output)."""
    E = x.shape[axis]
    shape = list(x.shape)
    shape.insert(axis + 1, E)
    out = np.zeros(shape)
    idx = np.arange(E)
    sl: list[Any] = [slice(None)] * len(shape)
    sl[axis] = idx
    sl[axis + 1] = idx
    out[tuple(sl)] = x
    return out


def _full_layout(p: dict, M: np.ndarray, C: np.ndarray, Epair: np.ndarray) -> ParamDerivatives:
    """The compact derivatives of :func:`_param_derivatives` in the full layout."""
    E = M.size
    ia, ib = np.triu_indices(E)
    kmap = np.zeros((E, E), dtype=int)
    kmap[ia, ib] = np.arange(ia.size)
    kmap[ib, ia] = np.arange(ia.size)
    aa, bb = np.meshgrid(np.arange(E), np.arange(E), indexing="ij")
    kk = kmap[aa, bb]
    low = aa > bb  # (a, b), a > b: output a is the "b side" of the pair (b, a)
    pair = dict(p, sfa=2.0 * Epair, sfb=2.0 * Epair)

    def s_param(ka: str, kb: str, dM: np.ndarray) -> np.ndarray:
        xa, xb = pair[ka][kk], pair[kb][kk]
        msk = low.reshape(low.shape + (1,) * (xa.ndim - 2))
        first, second = np.where(msk, xb, xa), np.where(msk, xa, xb)
        extra = (1,) * (dM.ndim - 1)
        first = first - dM[:, None] * M.reshape((1, E) + extra)
        second = second - M.reshape((E, 1) + extra) * dM[None, :]
        full = np.zeros((E, E, E) + first.shape[2:])
        full[aa, bb, aa] += first
        full[aa, bb, bb] += second
        return full

    return ParamDerivatives(
        dMdsupport=_block_diag(p["M_X"], 0), dMdbeta=_block_diag(p["M_b"], 0),
        dMdlog_ell=_block_diag(p["M_l"], 0), dMdlog_sf=np.diag(2.0 * M),
        dSdsupport=s_param("xa", "xb", p["M_X"]), dSdbeta=s_param("ba", "bb", p["M_b"]),
        dSdlog_ell=s_param("la", "lb", p["M_l"]), dSdlog_sf=s_param("sfa", "sfb", 2.0 * M),
        dCdsupport=_block_diag(np.transpose(p["C_X"], (2, 0, 1, 3)), 1),
        dCdbeta=_block_diag(np.transpose(p["C_b"], (2, 0, 1)), 1),
        dCdlog_ell=_block_diag(np.transpose(p["C_l"], (1, 0, 2)), 1),
        dCdlog_sf=_block_diag(2.0 * C, 1))


def mean_moments(support, beta, log_ell, log_sf, m, s, derivatives: bool = False,
                 param_derivatives: bool = False, *, factorise: bool = True):
    """Moments of a deterministic RBF network ``f_e(x) = sum_p beta[e,p] k_e(support[e,p], x)``
    (a GP mean without variance: PILCO's preliminary RBF policy, eqs. 2.43-2.47).

    ``support (E,P,D)`` (or ``(P,D)`` shared by all outputs; parameter derivatives are
    then w.r.t. per-output copies), ``beta (E,P)``, ``log_ell (E,D)``, ``log_sf (E,)``.
    Returns ``(M, S, C[, d][, p])``: ``d`` a :class:`~pirem.gaussian.Derivatives` iff
    ``derivatives``, ``p`` a :class:`ParamDerivatives` iff ``param_derivatives``.
    """
    beta = np.atleast_2d(np.asarray(beta, dtype=np.float64))
    E = beta.shape[0]
    X = np.asarray(support, dtype=np.float64)
    if X.ndim == 2:
        X = np.broadcast_to(X, (E,) + X.shape)
    D = X.shape[2]
    m = np.asarray(m, dtype=np.float64).reshape(D)
    s = sym(np.asarray(s, dtype=np.float64).reshape(D, D))
    lam = np.exp(-2.0 * np.asarray(log_ell, dtype=np.float64).reshape(E, D))
    sf2 = np.exp(2.0 * np.asarray(log_sf, dtype=np.float64).reshape(E))
    r = se_moments(SEFunction(X, beta, lam, sf2), m[None], s[None], derivatives=derivatives or param_derivatives,
                   params=param_derivatives, factorise=factorise)
    out: tuple = (r.M[0], r.S[0], r.C[0])
    if derivatives:
        out += (r.d.at(0),)
    if param_derivatives:
        ia, ib = np.triu_indices(E)
        Epair = r.S[0][ia, ib] + r.M[0][ia] * r.M[0][ib]
        out += (_full_layout(r.p, r.M[0], r.C[0], Epair),)
    return out


# ----------------------------------------------------------------------------- belief chain
def _chain(YM, YS, XM, XS):
    """``dY/dz = dY/dM . dM/dz + dY/dS : dS/dz`` for an intermediate Gaussian (M, S)."""
    return np.tensordot(YM, XM, axes=([-1], [0])) + np.tensordot(YS, XS, axes=([-2, -1], [0, 1]))


class FixedControl:
    """A deterministic control ``u``; ``moments`` treats ``u`` as the parameter vector."""

    def __init__(self, u):
        self.u = np.asarray(u, dtype=np.float64).reshape(-1)

    def moments(self, m, s, derivatives=False, param_derivatives=False):
        n, k = np.asarray(m).size, self.u.size
        M, S, C = self.u.copy(), np.zeros((k, k)), np.zeros((n, k))
        if not (derivatives or param_derivatives):
            return M, S, C
        d = Derivatives(np.zeros((k, n)), np.zeros((k, n, n)), np.zeros((k, k, n)), np.zeros((k, k, n, n)),
                        np.zeros((n, k, n)), np.zeros((n, k, n, n)), np.eye(k), np.zeros((k, k, k)),
                        np.zeros((n, k, k)))
        return M, S, C, d


def _as_policy(policy):
    return policy if hasattr(policy, "moments") else FixedControl(policy)


def joint_state_control(m, s, policy, derivatives=False, param_derivatives=False):
    """Gaussian of ``[x; u]``, ``u = policy(x)``, and its Jacobians (``E = n+k``)."""
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = sym(np.asarray(s, dtype=np.float64))
    want = derivatives or param_derivatives
    out = _as_policy(policy).moments(m, s, derivatives=want, param_derivatives=param_derivatives)
    Mu, Su, Cu = out[:3]
    n, k = m.size, Mu.size
    J = n + k
    mj = np.concatenate([m, Mu])
    sj = np.block([[s, Cu], [Cu.T, sym(Su)]])
    if not want:
        return mj, sj
    du = out[3]
    I = np.eye(n)

    def blocks(dC, dS, top_left, tail):
        d = np.zeros((J, J) + tail)
        if top_left is not None:
            d[:n, :n] = top_left
        d[:n, n:] = dC
        d[n:, :n] = np.swapaxes(dC, 0, 1)
        d[n:, n:] = dS
        return d

    res = Derivatives(np.concatenate([I, du.dMdm]), np.concatenate([np.zeros((n, n, n)), du.dMds]),
                      blocks(du.dCdm, du.dSdm, None, (n,)),
                      blocks(du.dCds, du.dSds, sym(I[:, None, :, None] * I[None, :, None, :]), (n, n)))
    if param_derivatives:
        P = du.dMdp.shape[-1]
        res.dMdp = np.concatenate([np.zeros((n, P)), du.dMdp])
        res.dSdp = blocks(du.dCdp, du.dSdp, None, (P,))
    return mj, sj, res


def gp_input_moments(m, s, policy, angle_idx=(), derivatives=False, param_derivatives=False):
    """Gaussian of the GP input ``[x, sin/cos(x[angle_idx]), u]`` and its Jacobians."""
    want = derivatives or param_derivatives
    out = joint_state_control(m, s, policy, want, param_derivatives)
    mj, sj = out[:2]
    idx = list(angle_idx)
    if not idx:
        return out
    n, J = np.asarray(m).size, mj.size
    perm = np.r_[np.arange(n), np.arange(J, J + 2 * len(idx)), np.arange(n, J)]
    aout = augment_moments(mj, sj, idx, derivatives=want)
    mt, st = aout[0][perm], aout[1][np.ix_(perm, perm)]
    if not want:
        return mt, st
    dj, da = out[2], aout[3]
    AM, AMs = da.dMdm[perm], da.dMds[perm]
    AS, ASs = da.dSdm[np.ix_(perm, perm)], da.dSds[np.ix_(perm, perm)]
    res = Derivatives(_chain(AM, AMs, dj.dMdm, dj.dSdm), _chain(AM, AMs, dj.dMds, dj.dSds),
                      _chain(AS, ASs, dj.dMdm, dj.dSdm), _chain(AS, ASs, dj.dMds, dj.dSds))
    if param_derivatives:
        res.dMdp = _chain(AM, AMs, dj.dMdp, dj.dSdp)
        res.dSdp = _chain(AS, ASs, dj.dMdp, dj.dSdp)
    return mt, st, res


def next_state(m, s, policy, gp, angle_idx=(), derivatives=False, param_derivatives=False):
    """One GP belief step (eqs. 2.21-2.22): ``m' = m + M``, ``s' = s + S + C_x + C_x^T +
    diag(sn^2)``, and its Jacobians w.r.t. ``(m, s)`` (and the policy parameters)."""
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = sym(np.asarray(s, dtype=np.float64))
    n = m.size
    want = derivatives or param_derivatives
    out = gp_input_moments(m, s, policy, angle_idx, want, param_derivatives)
    gout = propagate(gp, out[0], out[1], derivatives=want)
    MD, SD, CD = gout[:3]
    Cx = CD[:n]
    sn2 = np.exp(2.0 * np.asarray(gp.log_hyp, dtype=np.float64)[:, -1])
    m1, s1 = m + MD, sym(s + SD + Cx + Cx.T + np.diag(sn2))
    if not want:
        return m1, s1
    dt, dg = out[2], gout[3]
    I = np.eye(n)

    def through(XM, XS):
        dM = _chain(dg.dMdm, dg.dMds, XM, XS)
        dC = _chain(dg.dCdm[:n], dg.dCds[:n], XM, XS)
        return dM, _chain(dg.dSdm, dg.dSds, XM, XS) + dC + np.swapaxes(dC, 0, 1)

    dMm, dSm = through(dt.dMdm, dt.dSdm)
    dMs, dSs = through(dt.dMds, dt.dSds)
    res = Derivatives(I + dMm, dMs, dSm, sym(I[:, None, :, None] * I[None, :, None, :]) + dSs)
    if param_derivatives:
        res.dMdp, res.dSdp = through(dt.dMdp, dt.dSdp)
    return m1, s1, res


def pack_jacobian(n: int):
    """``(db/dm (L,n), db/ds (L,n,n))`` of :func:`pirem.gaussian.pack` (symmetrised)."""
    L = n + n * (n + 1) // 2
    dbdm = np.zeros((L, n))
    dbdm[:n] = np.eye(n)
    dbds = np.zeros((L, n, n))
    r, c = np.tril_indices(n)
    k = np.arange(n, L)
    dbds[k, r, c] += 0.5
    dbds[k, c, r] += 0.5
    return dbdm, dbds


def belief_step(b, policy, gp, angle_idx=(), derivatives=False):
    """:func:`next_state` on packed beliefs; with derivatives ``(b', db'/db, db'/dp)``."""
    m, s = unpack(b)
    if not derivatives:
        return pack(*next_state(m, s, policy, gp, angle_idx))
    m1, s1, d = next_state(m, s, policy, gp, angle_idx, derivatives=True, param_derivatives=True)
    dbdm, dbds = pack_jacobian(m.size)
    dmdb, dsdb = unpack_jacobian(m.size)
    dMdb = d.dMdm @ dmdb + np.tensordot(d.dMds, dsdb, axes=([-2, -1], [0, 1]))
    dSdb = d.dSdm @ dmdb + np.tensordot(d.dSds, dsdb, axes=([-2, -1], [0, 1]))
    return pack(m1, s1), _chain(dbdm, dbds, dMdb, dSdb), _chain(dbdm, dbds, d.dMdp, d.dSdp)


# ----------------------------------------------------------------------------- linear policy
class LinearPolicy:
    """``u = u_max sigma(A x + b)`` (eq. 2.40) with moments chained by hand; parameters
    ``[A.ravel(), b]``."""

    def __init__(self, A, b, u_max):
        self.A = np.atleast_2d(np.asarray(A, dtype=np.float64)).copy()
        self.b = np.asarray(b, dtype=np.float64).reshape(self.A.shape[0]).copy()
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=np.float64), self.b.shape).copy()

    def __call__(self, x, t=None):
        return squash(np.asarray(x, dtype=np.float64) @ self.A.T + self.b, self.u_max)

    def get_params(self):
        return np.concatenate([self.A.ravel(), self.b])

    def to_dict(self):
        return {"A": self.A.tolist(), "b": self.b.tolist(), "u_max": self.u_max.tolist()}

    @classmethod
    def from_dict(cls, d):
        return cls(d["A"], d["b"], d["u_max"])

    def set_params(self, theta):
        theta = np.asarray(theta, dtype=np.float64)
        self.A = theta[: self.A.size].reshape(self.A.shape).copy()
        self.b = theta[self.A.size:].copy()

    def moments(self, m, s, derivatives=False, param_derivatives=False):
        A, b = self.A, self.b
        E, D = A.shape
        m = np.asarray(m, dtype=np.float64)
        s = sym(np.asarray(s, dtype=np.float64))
        Mp, Sp, Cp = A @ m + b, sym(A @ s @ A.T), s @ A.T
        want = derivatives or param_derivatives
        M, S, g, dq, dgdm, dgds = squash_with_gain(Mp, Sp, self.u_max, want)
        if not want:
            return M, S, Cp * g[None, :]
        I, IE = np.eye(D), np.eye(E)
        X = {"m": (A.copy(), np.zeros((E, E, D)), np.zeros((D, E, D))),
             "s": (np.zeros((E, D, D)), sym(A[:, None, :, None] * A[None, :, None, :]),
                   sym(I[:, None, :, None] * A[None, :, None, :]))}
        dMdA = IE[:, :, None] * m[None, None, :]
        dSdA = IE[:, None, :, None] * Cp.T[None, :, None, :] + IE[None, :, :, None] * (A @ s)[:, None, None, :]
        dCdA = IE[None, :, :, None] * s[:, None, None, :]
        X["p"] = (np.concatenate([dMdA.reshape(E, -1), IE], axis=1),
                  np.concatenate([dSdA.reshape(E, E, -1), np.zeros((E, E, E))], axis=2),
                  np.concatenate([dCdA.reshape(D, E, -1), np.zeros((D, E, E))], axis=2))
        out = {}
        for z, nz in (("m", 1), ("s", 2), ("p", 1)):
            XM, XS, XC = X[z]
            dg = _chain(dgdm, dgds, XM, XS)
            out[f"dMd{z}"] = _chain(dq.dMdm, dq.dMds, XM, XS)
            out[f"dSd{z}"] = _chain(dq.dSdm, dq.dSds, XM, XS)
            out[f"dCd{z}"] = XC * g.reshape((1, -1) + (1,) * nz) + Cp.reshape(Cp.shape + (1,) * nz) * dg[None]
        return M, S, Cp * g[None, :], Derivatives(**out)



def random_rbf_policy(n_basis: int, state_mean, state_std, u_max, rng: np.random.Generator,
                      sigma_pi2: float = 0.01):
    """An RBF policy with centres ~ N(state_mean, diag(state_std^2)), targets ~ 0.1 N(0, 1),
    length-scales = state_std (per control dimension)."""
    from pirem.control.policies import RBFPolicy

    mean = np.asarray(state_mean, dtype=np.float64).reshape(-1)
    std = np.broadcast_to(np.asarray(state_std, dtype=np.float64), mean.shape)
    u_max = np.atleast_1d(np.asarray(u_max, dtype=np.float64))
    centres = mean + std * rng.standard_normal((n_basis, mean.size))
    targets = 0.1 * rng.standard_normal((n_basis, u_max.size))
    return RBFPolicy(centres, targets, np.tile(np.log(np.maximum(std, 1e-8)), (u_max.size, 1)), u_max, sigma_pi2)
