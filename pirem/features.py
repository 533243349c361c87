"""Sin/cos augmentation of angle dimensions (PILCO's ``gTrig``), deterministic and in moments.

The augmented vector of a state ``x (n,)`` with angle indices ``i_1 .. i_k`` is

    y = [x_1 .. x_n, sin x_{i_1}, cos x_{i_1}, .., sin x_{i_k}, cos x_{i_k}]   (n + 2k,)

(the state unchanged, then one (sin, cos) pair per angle, in the order given).  For
``x ~ N(m, s)`` the moments of ``y`` are exact; every feature is written as
``f_a(x) = sin(w_a^T x + phi_a)`` (cos = phase pi/2) and

* ``E[f_a] = exp(-w_a^T s w_a / 2) sin(w_a^T m + phi_a)``
* ``E[f_a f_b] = (g(w_a - w_b, phi_a - phi_b) - g(w_a + w_b, phi_a + phi_b)) / 2`` with
  ``g(w, phi) = exp(-w^T s w / 2) cos(w^T m + phi)``
* ``cov[x, f_a] = s w_a g(w_a, phi_a)`` (Stein's lemma).

:func:`augment_moments` is a Gaussian block (:mod:`pirem.gaussian`), batched over a
leading axis of beliefs, with optional derivatives.
"""

from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace

import numpy as np

from .gaussian import Derivatives, sym

__all__ = ["augment", "augment_moments", "augment_jacobian"]


def _idx(angle_idx) -> np.ndarray:
    return np.asarray(list(angle_idx), dtype=int).reshape(-1)


def augment(x, angle_idx) -> np.ndarray:
    """Deterministic augmentation ``x (..., n) -> (..., n+2k)``."""
    x = np.asarray(x, dtype=np.float64)
    idx = _idx(angle_idx)
    if idx.size == 0:
        return x.copy()
    a = x[..., idx]
    trig = np.stack([np.sin(a), np.cos(a)], axis=-1).reshape(x.shape[:-1] + (2 * idx.size,))
    return np.concatenate([x, trig], axis=-1)


def augment_jacobian(x, angle_idx) -> np.ndarray:
    """Jacobian ``dy/dx`` of :func:`augment` at one state ``x (n,)``: ``(n+2k, n)``."""
    x = np.asarray(x, dtype=np.float64)
    idx = _idx(angle_idx)
    n = x.size
    J = np.zeros((n + 2 * idx.size, n))
    J[:n] = np.eye(n)
    J[n + 2 * np.arange(idx.size), idx] = np.cos(x[idx])
    J[n + 2 * np.arange(idx.size) + 1, idx] = -np.sin(x[idx])
    return J


@lru_cache(maxsize=None)
def _geometry(n: int, idx: tuple[int, ...]) -> SimpleNamespace:
    """Feature directions ``w_a`` (rows of ``Wf``), phases and their pairwise sums/differences."""
    k = len(idx)
    F = 2 * k
    Wf = np.zeros((F, n))
    Wf[np.arange(0, F, 2), list(idx)] = 1.0
    Wf[np.arange(1, F, 2), list(idx)] = 1.0
    ph = np.tile([0.0, 0.5 * np.pi], k)
    Dw = Wf[:, None, :] - Wf[None, :, :]
    Pw = Wf[:, None, :] + Wf[None, :, :]
    E, I = n + F, np.eye(n)
    dMdm = np.zeros((E, n))  # the derivative skeleton: y = [x, f(x)], the x part is the identity
    dMdm[:n] = I
    dSds = np.zeros((E, E, n, n))
    dSds[:n, :n] = sym(I[:, None, :, None] * I[None, :, None, :])  # d s_ij / d s_pq
    g = SimpleNamespace(Wf=Wf, ph=ph, Dw=Dw, Pw=Pw, Dp=ph[:, None] - ph[None, :], Pp=ph[:, None] + ph[None, :],
                        ww=Wf[:, :, None] * Wf[:, None, :], DD=Dw[..., :, None] * Dw[..., None, :],
                        PP=Pw[..., :, None] * Pw[..., None, :], I=I, dMdm=dMdm, dSds=dSds)
    for v in vars(g).values():
        v.flags.writeable = False
    return g


def _trig_moments(m, s, g, derivatives):
    """Moments of ``f = sin(Wf x + ph)`` for ``x ~ N(m (B,n), s (B,n,n))`` and their Jacobians."""
    Wf = g.Wf
    a = m @ Wf.T + g.ph                                  # (B,F)
    sw = s @ Wf.T                                        # (B,n,F): columns s w_a
    ea = np.exp(-0.5 * np.einsum("bia,ai->ba", sw, Wf))
    mu = ea * np.sin(a)
    h = ea * np.cos(a)
    Cf = sw * h[:, None, :]                              # cov[x, f] (Stein)

    def pair(U, p):
        e = np.exp(-0.5 * np.einsum("aci,zij,acj->zac", U, s, U))
        arg = np.einsum("aci,zi->zac", U, m) + p
        return e * np.cos(arg), e * np.sin(arg)

    gd, gds = pair(g.Dw, g.Dp)
    gp, gps = pair(g.Pw, g.Pp)
    Sf = sym(0.5 * (gd - gp) - mu[:, :, None] * mu[:, None, :])
    if not derivatives:
        return mu, Sf, Cf, None
    dmu_dm = h[..., None] * Wf                           # (B,F,n)
    dmu_ds = -0.5 * mu[..., None, None] * g.ww           # (B,F,n,n)
    dE_dm = 0.5 * (-gds[..., None] * g.Dw + gps[..., None] * g.Pw)
    dE_ds = 0.25 * (-gd[..., None, None] * g.DD + gp[..., None, None] * g.PP)
    dS_dm = dE_dm - dmu_dm[:, :, None] * mu[:, None, :, None] - mu[:, :, None, None] * dmu_dm[:, None]
    dS_ds = (dE_ds - dmu_ds[:, :, None] * mu[:, None, :, None, None]
             - mu[:, :, None, None, None] * dmu_ds[:, None])
    # C[p,a] = (s w_a)_p h_a,  dh_a/dm = -mu_a w_a,  dh_a/ds = -h_a w_a w_a^T / 2
    dC_dm = sw[..., None] * (-mu[..., None] * Wf)[:, None]
    dC_ds = (g.I[None, :, None, :, None] * (h[..., None] * Wf)[:, None, :, None, :]
             + sw[..., None, None] * (-0.5 * h[..., None, None] * g.ww)[:, None])
    return mu, Sf, Cf, (dmu_dm, dmu_ds, dS_dm, dS_ds, dC_dm, sym(dC_ds))


def augment_moments(m, s, angle_idx, derivatives: bool = False, cross: bool = True):
    """Moments of ``y = [x, sin x_i, cos x_i ..]`` for ``x ~ N(m, s)`` (a Gaussian block).

    ``m (n,)``, ``s (n,n)`` or a batch ``m (B,n)``, ``s (B,n,n)``.  Returns ``M (n+2k,)``,
    ``S (n+2k, n+2k)``, ``C = cov[x, y] (n, n+2k)`` (batched: leading ``B``) and, with
    ``derivatives``, a :class:`~pirem.gaussian.Derivatives` (``E = n+2k``, ``D = n``);
    ``cross=False`` leaves out the derivatives of ``C`` (they are rows of those of ``S``).
    """
    m = np.asarray(m, dtype=np.float64)
    single = m.ndim == 1
    m = np.atleast_2d(m)
    Bn, n = m.shape
    s = sym(np.asarray(s, dtype=np.float64).reshape(Bn, n, n))
    idx = tuple(int(i) for i in _idx(angle_idx))
    F = 2 * len(idx)
    E = n + F
    S = np.empty((Bn, E, E))
    S[:, :n, :n] = s
    if F:
        mu, Sf, Cf, dd = _trig_moments(m, s, _geometry(n, idx), derivatives)
        M = np.concatenate([m, mu], axis=1)
        S[:, :n, n:] = Cf
        S[:, n:, :n] = Cf.swapaxes(1, 2)
        S[:, n:, n:] = Sf
    else:
        M, dd = m.copy(), None
    C = S[:, :n].copy()
    out: tuple = (M, S, C)
    if derivatives:
        g = _geometry(n, idx)
        dMdm = g.dMdm[None].copy() if Bn == 1 else np.repeat(g.dMdm[None], Bn, axis=0)
        dMds = np.zeros((Bn, E, n, n))
        dSdm = np.zeros((Bn, E, E, n))
        dSds = g.dSds[None].copy() if Bn == 1 else np.repeat(g.dSds[None], Bn, axis=0)
        if dd is not None:
            dmu_dm, dmu_ds, dSf_dm, dSf_ds, dCf_dm, dCf_ds = dd
            dMdm[:, n:] = dmu_dm
            dMds[:, n:] = dmu_ds
            dSdm[:, :n, n:] = dCf_dm
            dSdm[:, n:, :n] = dCf_dm.swapaxes(1, 2)
            dSdm[:, n:, n:] = dSf_dm
            dSds[:, :n, n:] = dCf_ds
            dSds[:, n:, :n] = dCf_ds.swapaxes(1, 2)
            dSds[:, n:, n:] = dSf_ds
        out += (Derivatives(dMdm, dMds, dSdm, dSds, *((dSdm[:, :n], dSds[:, :n]) if cross else ())),)
    if single:
        out = tuple(x[0] for x in out[:3]) + ((out[3].at(0),) if derivatives else ())
    return out
