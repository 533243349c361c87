"""Belief states ``(m, s)`` and one step of the GP belief dynamics (thesis 2.2.2).

One step, for ``x_t ~ N(m, s)`` (eqs. 2.20-2.22):

1. control moments from the policy and the joint Gaussian of ``[x; u]``
   (:func:`joint_state_control`, ``cov[x, u]`` from ``policy.moments``);
2. GP input ``x~ = [x, sin x_i, cos x_i (i in angle_idx), u]``: the full state, then one
   (sin, cos) pair per angle index (in the given order, see :mod:`pirem.features`), then
   the control -- the features are computed from the joint ``[x; u]`` so that
   ``cov[features, u]`` is kept;
3. moment matching of the GP on ``Delta = x_{t+1} - x_t`` (``pirem.gp.propagate``);
4. ``m' = m + M_Delta`` (eq. 2.21), ``s' = s + S_Delta + cov[x, Delta] + cov[x, Delta]^T
   + diag(sn^2)`` (eq. 2.22, with the GP noise variances added as PILCO does for the
   predictive distribution of the next state).  Because ``x`` is itself part of
   ``x~``, ``cov[x, Delta]`` is the first ``n`` rows of the GP's ``C``.

The policy is any object with ``moments(m, s, derivatives, param_derivatives)`` (e.g.
:class:`pirem.control.policies.RBFPolicy`) or a fixed control vector ``u (m,)``
(deterministic control; its "parameters" are then ``u`` itself, for belief-space iLQR).

Derivative convention: w.r.t. ``s`` the ``D*D`` entries are independent and derivatives
are symmetrised over the last two axes.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from pirem.features import augment_moments

__all__ = [
    "BeliefDerivatives",
    "joint_state_control",
    "gp_input_moments",
    "next_state",
    "belief_step",
    "belief_dim",
    "pack",
    "unpack",
    "pack_jacobian",
    "unpack_jacobian",
]


@dataclass
class BeliefDerivatives:
    """Derivatives of an output Gaussian ``(M, S)`` w.r.t. ``(m, s)`` and policy parameters.

    ``dMdm (K,n)``, ``dMds (K,n,n)``, ``dSdm (K,K,n)``, ``dSds (K,K,n,n)``,
    ``dMdp (K,P)``, ``dSdp (K,K,P)`` (``None`` unless requested).
    """

    dMdm: np.ndarray
    dMds: np.ndarray
    dSdm: np.ndarray
    dSds: np.ndarray
    dMdp: np.ndarray | None = None
    dSdp: np.ndarray | None = None


def _chain(YM, YS, XM, XS):
    return np.tensordot(YM, XM, axes=([-1], [0])) + np.tensordot(YS, XS, axes=([-2, -1], [0, 1]))


def _sym(a):
    return 0.5 * (a + np.swapaxes(a, -1, -2))


class _FixedControl:
    """A deterministic control ``u``; ``moments`` treats ``u`` as the parameter vector."""

    def __init__(self, u):
        self.u = np.asarray(u, dtype=np.float64).reshape(-1)

    def moments(self, m, s, derivatives=False, param_derivatives=False):
        n, k = np.asarray(m).size, self.u.size
        M, S, C = self.u.copy(), np.zeros((k, k)), np.zeros((n, k))
        if not (derivatives or param_derivatives):
            return M, S, C

        d = SimpleNamespace()
        d.dMdm, d.dMds = np.zeros((k, n)), np.zeros((k, n, n))
        d.dSdm, d.dSds = np.zeros((k, k, n)), np.zeros((k, k, n, n))
        d.dCdm, d.dCds = np.zeros((n, k, n)), np.zeros((n, k, n, n))
        d.dMdp, d.dSdp, d.dCdp = np.eye(k), np.zeros((k, k, k)), np.zeros((n, k, k))
        return M, S, C, d


def _as_policy(policy):
    if hasattr(policy, "moments"):
        return policy
    return _FixedControl(policy)


def joint_state_control(m, s, policy, derivatives: bool = False, param_derivatives: bool = False):
    """Gaussian of ``[x; u]`` with ``u = policy(x)``, ``x ~ N(m, s)`` (thesis 2.2.2, 2.2.4).

    Returns ``(mj (n+k,), sj (n+k, n+k))`` and, if derivatives are requested, a
    :class:`BeliefDerivatives` (``K = n+k``).
    """
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = np.asarray(s, dtype=np.float64)
    s = 0.5 * (s + s.T)
    pol = _as_policy(policy)
    want = derivatives or param_derivatives
    out = pol.moments(m, s, derivatives=want, param_derivatives=param_derivatives)
    Mu, Su, Cu = out[:3]
    n, k = m.size, Mu.size
    J = n + k
    mj = np.concatenate([m, Mu])
    sj = np.zeros((J, J))
    sj[:n, :n] = s
    sj[:n, n:] = Cu
    sj[n:, :n] = Cu.T
    sj[n:, n:] = 0.5 * (Su + Su.T)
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

    dMdm = np.concatenate([I, du.dMdm])
    dMds = np.concatenate([np.zeros((n, n, n)), du.dMds])
    dSdm = blocks(du.dCdm, du.dSdm, None, (n,))
    Iss = _sym(I[:, None, :, None] * I[None, :, None, :])
    dSds = blocks(du.dCds, du.dSds, Iss, (n, n))
    res = BeliefDerivatives(dMdm, dMds, dSdm, dSds)
    if param_derivatives:
        P = du.dMdp.shape[-1]
        res.dMdp = np.concatenate([np.zeros((n, P)), du.dMdp])
        res.dSdp = blocks(du.dCdp, du.dSdp, None, (P,))
    return mj, sj, res


def gp_input_moments(m, s, policy, angle_idx=(), derivatives: bool = False, param_derivatives: bool = False):
    """Gaussian of the GP input ``x~ = [x, sin/cos features of angle_idx, u]``.

    Returns ``(mt, st)`` (dimension ``n + 2k + m``) and optionally a
    :class:`BeliefDerivatives` w.r.t. the state belief ``(m, s)`` and policy parameters.
    """
    want = derivatives or param_derivatives
    out = joint_state_control(m, s, policy, want, param_derivatives)
    mj, sj = out[:2]
    idx = list(angle_idx)
    if not idx:
        return out
    n = np.asarray(m).size
    J = mj.size
    perm = np.r_[np.arange(n), np.arange(J, J + 2 * len(idx)), np.arange(n, J)]
    aout = augment_moments(mj, sj, idx, derivatives=want)
    mt = aout[0][perm]
    st = aout[1][np.ix_(perm, perm)]
    if not want:
        return mt, st
    dj, da = out[2], aout[3]
    AM, AMs = da.dMdm[perm], da.dMds[perm]
    AS, ASs = da.dSdm[np.ix_(perm, perm)], da.dSds[np.ix_(perm, perm)]
    res = BeliefDerivatives(
        _chain(AM, AMs, dj.dMdm, dj.dSdm),
        _chain(AM, AMs, dj.dMds, dj.dSds),
        _chain(AS, ASs, dj.dMdm, dj.dSdm),
        _chain(AS, ASs, dj.dMds, dj.dSds),
    )
    if param_derivatives:
        res.dMdp = _chain(AM, AMs, dj.dMdp, dj.dSdp)
        res.dSdp = _chain(AS, ASs, dj.dMdp, dj.dSdp)
    return mt, st, res


def _noise_var(gp) -> np.ndarray:
    lh = np.asarray(gp.log_hyp, dtype=np.float64)
    return np.exp(2.0 * lh[:, -1])


def next_state(m, s, policy, gp, angle_idx=(), derivatives: bool = False, param_derivatives: bool = False):
    """One step of the GP belief dynamics (eqs. 2.21-2.22); the GP predicts ``Delta``.

    ``gp`` is trained on inputs ``[x, sin/cos(x[angle_idx]), u]`` and targets
    ``x_{t+1} - x_t``.  Returns ``(m', s')`` and, if requested, a
    :class:`BeliefDerivatives` of ``(m', s')`` w.r.t. ``(m, s)`` (and policy parameters).
    """
    from pirem.gp import propagate  # noqa: PLC0415 - keeps pirem.gp optional at import

    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = np.asarray(s, dtype=np.float64)
    s = 0.5 * (s + s.T)
    n = m.size
    want = derivatives or param_derivatives
    out = gp_input_moments(m, s, policy, angle_idx, want, param_derivatives)
    mt, st = out[:2]
    gout = propagate(gp, mt, st, derivatives=want)
    MD, SD, CD = gout[:3]
    if MD.size != n:
        raise ValueError(f"GP has {MD.size} outputs, state has {n} dimensions")
    Cx = CD[:n]
    m1 = m + MD
    s1 = s + SD + Cx + Cx.T + np.diag(_noise_var(gp))
    s1 = 0.5 * (s1 + s1.T)
    if not want:
        return m1, s1
    dt, dg = out[2], gout[3]
    I = np.eye(n)
    Iss = _sym(I[:, None, :, None] * I[None, :, None, :])

    def through(XM, XS):
        dM = _chain(dg.dMdm, dg.dMds, XM, XS)
        dS = _chain(dg.dSdm, dg.dSds, XM, XS)
        dC = _chain(dg.dCdm[:n], dg.dCds[:n], XM, XS)
        return dM, dS + dC + np.swapaxes(dC, 0, 1)

    dMm, dSm = through(dt.dMdm, dt.dSdm)
    dMs, dSs = through(dt.dMds, dt.dSds)
    res = BeliefDerivatives(I + dMm, dMs, dSm, Iss + dSs)
    if param_derivatives:
        res.dMdp, res.dSdp = through(dt.dMdp, dt.dSdp)
    return m1, s1, res


# ------------------------------------------------------------------ flat belief vector


def belief_dim(n: int) -> int:
    """Length ``n + n (n+1) / 2`` of a packed belief."""
    return n + n * (n + 1) // 2


def _n_from_len(L: int) -> int:
    n = int(round((-3 + np.sqrt(9 + 8 * L)) / 2))
    if belief_dim(n) != L:
        raise ValueError(f"{L} is not a packed belief length")
    return n


def pack(m, s) -> np.ndarray:
    """``b = [m, vech(s)]``; ``vech`` = lower triangle row by row (``np.tril_indices``)."""
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = np.asarray(s, dtype=np.float64)
    r, c = np.tril_indices(m.size)
    return np.concatenate([m, 0.5 * (s[r, c] + s[c, r])])


def unpack(b):
    """Inverse of :func:`pack`: ``b -> (m (n,), s (n,n))`` with ``s`` symmetric."""
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    n = _n_from_len(b.size)
    m = b[:n].copy()
    s = np.zeros((n, n))
    r, c = np.tril_indices(n)
    s[r, c] = b[n:]
    s[c, r] = b[n:]
    return m, s


def pack_jacobian(n: int):
    """``(db/dm (L,n), db/ds (L,n,n))`` of :func:`pack` (``db/ds`` symmetrised)."""
    L = belief_dim(n)
    dbdm = np.zeros((L, n))
    dbdm[:n] = np.eye(n)
    dbds = np.zeros((L, n, n))
    r, c = np.tril_indices(n)
    k = np.arange(n, L)
    dbds[k, r, c] += 0.5
    dbds[k, c, r] += 0.5
    return dbdm, dbds


def unpack_jacobian(n: int):
    """``(dm/db (n,L), ds/db (n,n,L))`` of :func:`unpack`."""
    L = belief_dim(n)
    dmdb = np.zeros((n, L))
    dmdb[:, :n] = np.eye(n)
    dsdb = np.zeros((n, n, L))
    r, c = np.tril_indices(n)
    k = np.arange(n, L)
    dsdb[r, c, k] = 1.0
    dsdb[c, r, k] = 1.0
    return dmdb, dsdb


def belief_step(b, policy, gp, angle_idx=(), derivatives: bool = False):
    """:func:`next_state` on packed beliefs: ``b -> b'`` and, with ``derivatives=True``,
    ``(b', db'/db (L,L), db'/dp (L,P))`` (``p`` = policy parameters, or the control
    vector when ``policy`` is a fixed control -- the belief-space iLQR dynamics)."""
    m, s = unpack(b)
    if not derivatives:
        return pack(*next_state(m, s, policy, gp, angle_idx))
    m1, s1, d = next_state(m, s, policy, gp, angle_idx, derivatives=True, param_derivatives=True)
    n = m.size
    dbdm, dbds = pack_jacobian(n)
    dmdb, dsdb = unpack_jacobian(n)
    dMdb = d.dMdm @ dmdb + np.tensordot(d.dMds, dsdb, axes=([-2, -1], [0, 1]))
    dSdb = d.dSdm @ dmdb + np.tensordot(d.dSds, dsdb, axes=([-2, -1], [0, 1]))
    B = _chain(dbdm, dbds, dMdb, dSdb)
    Bp = _chain(dbdm, dbds, d.dMdp, d.dSdp)
    return pack(m1, s1), B, Bp
