"""The Gaussian blocks of a belief step, each ``Belief -> Moments`` (or the joint ``Belief``).

* :func:`trig_features` -- ``[x, sin, cos]`` of the angles (``gTrig``; the joint with ``x``);
* :func:`policy_moments` -- an RBF policy, squashed (eqs. 2.40-2.47), on the state or on its
  trig features (:class:`~pirem.control.policies.TrigInputPolicy`);
* :func:`affine_control` -- the joint of ``x`` and an affine control
  ``u = K_mean x + v + K_dev (x - m)`` (time-varying feedback, thesis 2.6);
* :func:`constants_first` -- deterministic inputs in front (PIREM's ``x^a, u^a``);
* :func:`gp_moments` -- GP moment matching (eqs. 2.21-2.35), :func:`linear_prior` a residual
  GP's linear prior mean ``G z`` added exactly, :func:`next_state` the belief update
  ``m + M``, ``s + S + C + C^T + diag(sn^2)`` (eq. 2.22);
* :func:`expected_cost` -- the saturating cost's expectation on (trig) moments (eq. 2.50).

Tangents (``Belief.dm``) pass through every block by the chain rule; policy blocks take
one Gaussian (``B = 1``), the others a batch.
"""
from __future__ import annotations

import numpy as np

from ..features import augment_moments
from ..gaussian import sym
from ..gp.moments import SEFunction, se_moments
from .tangents import Belief, Moments, push

__all__ = ["trig_features", "policy_moments", "affine_control", "constants_first", "gp_moments", "linear_prior",
           "next_state", "expected_cost"]


def trig_features(x: Belief, angle_idx) -> Belief:
    """The Gaussian of ``y = [x, sin x_i, cos x_i ..]`` (:func:`~pirem.features.augment_moments`,
    ``gTrig``).  Without angles ``y`` is ``x`` symmetrised, tangents included (what pushing
    them through the identity Jacobians gives, bit for bit, without the products)."""
    if not x.tangents:
        M, S, _ = augment_moments(x.m, x.s, angle_idx)
        return Belief(M, S)
    if not len(angle_idx):
        return Belief(x.m.copy(), sym(x.s), x.dm.copy(), 0.5 * (x.ds + x.ds.swapaxes(1, 2)))
    M, S, _, d = augment_moments(x.m, x.s, angle_idx, derivatives=True, cross=False)
    dM, dS, _ = push(d, x)
    return Belief(M, S, dM, dS)


def policy_moments(policy, x: Belief, offset=None, on_features: bool = False) -> Moments:
    """Control moments ``(M, S, C = cov[x, u])`` of an RBF policy for one Gaussian ``x``
    (:meth:`~pirem.control.policies.RBFPolicy.propagate`; ``on_features``: ``x`` is the
    trig-feature Gaussian a :class:`~pirem.control.policies.TrigInputPolicy` reads), with
    the tangents of the input and of the policy's raw parameters (the first ``n_raw``
    tangent columns).  ``offset`` is added before the squashing (PIREM)."""
    block = policy.propagate_features if on_features else policy.propagate
    tangents = (x.dm[0], x.ds[0]) if x.tangents else (None, None)
    out = block(x.m[0], x.s[0], *tangents, offset=offset)
    return Moments(*(None if a is None else a[None] for a in out))


def affine_control(x: Belief, v: np.ndarray, dv=None, K_mean=None, K_cov=None) -> Belief:
    """The joint Gaussian of ``[x; u]`` for ``u = K_mean x + v + (K_cov - K_mean)(x - m)``:
    mean ``[m; K_mean m + v]``, covariance ``A s A^T``, ``A = [I; K_cov]`` (``K_cov = None``:
    ``u`` deterministic, ``K_mean = None``: mean ``v``).  Batched ``v (B,k)``, ``K_* (B,k,n)``;
    ``dv (B,k,K)`` the tangents of ``v``."""
    B, n = x.m.shape
    k = v.shape[1]
    um = v if K_mean is None else np.einsum("bij,bj->bi", K_mean, x.m) + v
    eye = np.broadcast_to(np.eye(n), (B, n, n))
    A = eye if K_cov is None else np.concatenate([eye, K_cov], axis=1)
    w = A.shape[1]
    m = np.concatenate([x.m, um], axis=1)
    s = np.zeros((B, n + k, n + k))
    s[:, :w, :w] = A @ x.s @ A.mT
    if not x.tangents:
        return Belief(m, s)
    P = x.dm.shape[2]
    dum = dv if K_mean is None else K_mean @ x.dm + dv
    ds = np.zeros((B, n + k, n + k, P))
    ds[:, :w, :w] = np.einsum("bik,bjl,bklp->bijp", A, A, x.ds)
    return Belief(m, s, np.concatenate([x.dm, dum], axis=1), ds)


def constants_first(c: np.ndarray, x: Belief) -> Belief:
    """The Gaussian of ``[c; x]`` with deterministic ``c (B,q)`` (zero rows of the covariance)."""
    B, q = c.shape
    n = x.m.shape[1]
    m = np.concatenate([c, x.m], axis=1)
    s = np.zeros((B, q + n, q + n))
    s[:, q:, q:] = x.s
    if not x.tangents:
        return Belief(m, s)
    P = x.dm.shape[2]
    dm = np.zeros((B, q + n, P))
    dm[:, q:] = x.dm
    ds = np.zeros((B, q + n, q + n, P))
    ds[:, q:, q:] = x.ds
    return Belief(m, s, dm, ds)


def gp_moments(g: SEFunction, z: Belief, rows=None) -> Moments:
    """GP moment matching on the input Gaussian ``z`` (eqs. 2.21-2.35): latent ``(M, S)``
    and ``C = cov[z[rows], f]`` (all rows by default), with tangents.  With tangents, the
    inputs that share their deterministic dimensions (rows of ``s`` exactly zero) are matched
    together, so each input takes the path of :func:`~pirem.gp.moments.se_moments` it takes
    alone (its rounding does not depend on the rest of the batch)."""
    if not z.tangents:
        r = se_moments(g, z.m, sym(z.s), rows=rows)
        return Moments(r.M, r.S, r.C)
    groups = _same_deterministic_dims(z.s)
    if len(groups) == 1:
        r = se_moments(g, z.m, sym(z.s), derivatives=True, rows=rows)
        return Moments(r.M, r.S, r.C, *push(r.d, z))
    parts = [(i, gp_moments(g, Belief(z.m[i], z.s[i], z.dm[i], z.ds[i]), rows)) for i in groups]
    fields = []
    for name in ("M", "S", "C", "dM", "dS", "dC"):
        out = np.empty((z.m.shape[0],) + getattr(parts[0][1], name).shape[1:])
        for i, f in parts:
            out[i] = getattr(f, name)
        fields.append(out)
    return Moments(*fields)


def _same_deterministic_dims(s: np.ndarray) -> list[np.ndarray]:
    """Indices of the batch rows grouped by their deterministic dimensions (zero rows of ``s``);
    one row is one group (no ``np.unique``: the policy search's case, on its hot path)."""
    if s.shape[0] == 1:
        return [np.zeros(1, dtype=int)]
    _, group = np.unique((s != 0.0).any(axis=1), axis=0, return_inverse=True)
    group = group.reshape(-1)
    return [np.flatnonzero(group == k) for k in range(group.max() + 1)]


def linear_prior(f: Moments, z: Belief, G: np.ndarray, zs: slice, x_rows: slice) -> Moments:
    """Moments of ``y = f(z) + G z[zs]`` (a residual GP on the prior mean ``G (B,n,q)``) from
    the GP's ``f`` with ``C`` over all input rows; ``C`` of the result has the rows
    ``x_rows`` (inside ``zs``): ``M + G m_z``, ``S + G s_zz G^T + G C_z + C_z^T G^T``,
    ``C_x + s_xz G^T``."""
    sz = z.s[:, zs, zs]
    GC = G @ f.C[:, zs]
    xo = slice(x_rows.start - zs.start, x_rows.stop - zs.start)
    M = f.M + np.einsum("biq,bq->bi", G, z.m[:, zs])
    S = f.S + G @ sz @ G.mT + GC + GC.mT
    C = f.C[:, x_rows] + sz[:, xo] @ G.mT
    if not z.tangents:
        return Moments(M, S, C)
    dsz = z.ds[:, zs, zs]
    dGC = np.einsum("biq,bqep->biep", G, f.dC[:, zs])
    dM = f.dM + G @ z.dm[:, zs]
    dS = f.dS + np.einsum("biq,bqrp,bjr->bijp", G, dsz, G) + dGC + dGC.swapaxes(1, 2)
    dC = f.dC[:, x_rows] + np.einsum("birp,bjr->bijp", dsz[:, xo], G)
    return Moments(M, S, C, dM, dS, dC)


def next_state(x: Belief, f: Moments, sn2: np.ndarray, grouped: bool = True) -> Belief:
    """The next belief of ``x' = x + y`` (eq. 2.22): ``m + M``, ``s + S + C + C^T +
    diag(sn^2)`` (``C = cov[x, y]``, ``sn2`` the process noise), symmetrised.  ``grouped``:
    the increment is summed first (policy search's order), else term by term onto ``s``
    (belief-space iLQR's); the two orders round differently and the learning loops amplify
    rounding (docs/belief.md), so each user keeps its own."""
    C, dC = f.C, f.dC
    if grouped:
        s = x.s + (f.S + C + C.swapaxes(1, 2) + np.diag(sn2))
    else:
        s = x.s + f.S + C + C.swapaxes(1, 2) + np.diag(sn2)
    s = 0.5 * (s + s.swapaxes(1, 2))
    if not x.tangents:
        return Belief(x.m + f.M, s)
    ds = x.ds + (f.dS + dC + dC.swapaxes(1, 2)) if grouped else x.ds + f.dS + dC + dC.swapaxes(1, 2)
    return Belief(x.m + f.M, s, x.dm + f.dM, ds)


def expected_cost(sat, y: Belief):
    """``E[c(y)] (B,)`` of a saturating cost on ``y ~ N(m, s)`` (eq. 2.50) and its tangents
    ``(B,K)`` (``None`` without)."""
    if not y.tangents:
        return np.atleast_1d(sat.expected(y.m, y.s)), None
    c, gm, gs = sat.expected(y.m, y.s, derivatives=True)
    B, n, K = y.dm.shape
    dc = (gm[:, None] @ y.dm)[:, 0] + (gs.reshape(B, 1, n * n) @ y.ds.reshape(B, n * n, K))[:, 0]
    return np.atleast_1d(c), dc
