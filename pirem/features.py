"""Sin/cos augmentation of angle dimensions (PILCO's ``gTrig``), deterministic and in moments.

The augmented vector of a state ``x (n,)`` with angle indices ``i_1 .. i_k`` is

    y = [x_1 .. x_n, sin x_{i_1}, cos x_{i_1}, .., sin x_{i_k}, cos x_{i_k}]   (n + 2k,)

(the state is kept unchanged, then one (sin, cos) pair per angle, in the order given).
For ``x ~ N(m, s)`` the moments of ``y`` are exact; every feature is written as
``f_a(x) = sin(w_a^T x + phi_a)`` (cos = phase pi/2) and

* ``E[f_a] = exp(-w_a^T s w_a / 2) sin(w_a^T m + phi_a)``
* ``E[f_a f_b] = (g(w_a - w_b, phi_a - phi_b) - g(w_a + w_b, phi_a + phi_b)) / 2`` with
  ``g(w, phi) = exp(-w^T s w / 2) cos(w^T m + phi)``
* ``cov[x, f_a] = s w_a g(w_a, phi_a)`` (Stein's lemma).

Derivatives follow the block convention (``d*/ds`` symmetrised over the last two axes).
"""

from __future__ import annotations

import numpy as np

from pirem.control.squash import MomentDerivatives, sym

__all__ = ["augment", "augment_moments", "augmented_dim", "augment_jacobian"]


def _idx(angle_idx) -> np.ndarray:
    return np.asarray(list(angle_idx), dtype=int).reshape(-1)


def augmented_dim(n: int, angle_idx) -> int:
    """Dimension ``n + 2k`` of the augmented vector."""
    return n + 2 * _idx(angle_idx).size


def augment(x, angle_idx) -> np.ndarray:
    """Deterministic augmentation ``x (B,n) -> (B, n+2k)`` (or ``(n,) -> (n+2k,)``)."""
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
    for j, i in enumerate(idx):
        J[n + 2 * j, i] = np.cos(x[i])
        J[n + 2 * j + 1, i] = -np.sin(x[i])
    return J


def _trig_moments(m, s, Wf, ph, derivatives):
    """Moments of ``f = sin(Wf x + ph)`` (F features) for ``x ~ N(m, s)``."""
    n = m.size
    a = Wf @ m + ph  # (F,)
    sw = Wf @ s  # (F,n) rows s w_a (s symmetric)
    qa = np.einsum("ai,ai->a", sw, Wf)
    ea = np.exp(-0.5 * qa)
    mu = ea * np.sin(a)
    h = ea * np.cos(a)
    Cf = sw.T * h[None, :]  # (n,F)

    Dw = Wf[:, None, :] - Wf[None, :, :]  # (F,F,n)
    Pw = Wf[:, None, :] + Wf[None, :, :]
    Dp = ph[:, None] - ph[None, :]
    Pp = ph[:, None] + ph[None, :]

    def g(U, p):
        q = np.einsum("abi,ij,abj->ab", U, s, U)
        e = np.exp(-0.5 * q)
        arg = np.einsum("abi,i->ab", U, m) + p
        return e * np.cos(arg), e * np.sin(arg)

    gd, gds = g(Dw, Dp)
    gp, gps = g(Pw, Pp)
    Eff = 0.5 * (gd - gp)
    Sf = Eff - np.outer(mu, mu)
    Sf = 0.5 * (Sf + Sf.T)
    if not derivatives:
        return mu, Sf, Cf, None

    ww = Wf[:, :, None] * Wf[:, None, :]  # (F,n,n)
    dmu_dm = h[:, None] * Wf
    dmu_ds = -0.5 * mu[:, None, None] * ww
    dE_dm = 0.5 * (-gds[:, :, None] * Dw + gps[:, :, None] * Pw)
    DD = Dw[..., :, None] * Dw[..., None, :]
    PP = Pw[..., :, None] * Pw[..., None, :]
    dE_ds = 0.5 * (-0.5 * gd[..., None, None] * DD + 0.5 * gp[..., None, None] * PP)
    dS_dm = dE_dm - dmu_dm[:, None, :] * mu[None, :, None] - mu[:, None, None] * dmu_dm[None]
    dS_ds = dE_ds - dmu_ds[:, None] * mu[None, :, None, None] - mu[:, None, None, None] * dmu_ds[None]
    # C[p,a] = (s w_a)_p h_a,  dh_a/dm = -mu_a w_a,  dh_a/ds = -h_a w_a w_a^T / 2
    dC_dm = sw.T[:, :, None] * (-mu[:, None] * Wf)[None]
    I = np.eye(n)
    dC_ds = I[:, None, :, None] * (h[:, None] * Wf)[None, :, None, :]
    dC_ds = dC_ds + sw.T[:, :, None, None] * (-0.5 * h[:, None, None] * ww)[None]
    return mu, Sf, Cf, (dmu_dm, dmu_ds, dS_dm, dS_ds, dC_dm, sym(dC_ds))


def augment_moments(m, s, angle_idx, derivatives: bool = False):
    """Moments of the augmented vector ``y = [x, sin x_i, cos x_i ..]`` for ``x ~ N(m, s)``.

    Returns ``M (n+2k,)``, ``S (n+2k, n+2k)``, ``C = cov[x, y] (n, n+2k)`` and, with
    ``derivatives=True``, a ``MomentDerivatives`` (E = n+2k, D = n).
    """
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    s = np.asarray(s, dtype=np.float64)
    s = 0.5 * (s + s.T)
    idx = _idx(angle_idx)
    n, k = m.size, idx.size
    F = 2 * k
    E = n + F
    Wf = np.zeros((F, n))
    Wf[np.arange(0, F, 2), idx] = 1.0
    Wf[np.arange(1, F, 2), idx] = 1.0
    ph = np.tile([0.0, 0.5 * np.pi], k)
    mu, Sf, Cf, dd = _trig_moments(m, s, Wf, ph, derivatives)

    M = np.concatenate([m, mu])
    S = np.zeros((E, E))
    S[:n, :n] = s
    S[:n, n:] = Cf
    S[n:, :n] = Cf.T
    S[n:, n:] = Sf
    C = S[:n].copy()
    if not derivatives:
        return M, S, C

    dmu_dm, dmu_ds, dSf_dm, dSf_ds, dCf_dm, dCf_ds = dd
    I = np.eye(n)
    Iss = sym(I[:, None, :, None] * I[None, :, None, :])  # d s_ij / d s_pq, symmetrised
    dMdm = np.concatenate([I, dmu_dm])
    dMds = np.concatenate([np.zeros((n, n, n)), dmu_ds])
    dSdm = np.zeros((E, E, n))
    dSdm[:n, n:] = dCf_dm
    dSdm[n:, :n] = np.swapaxes(dCf_dm, 0, 1)
    dSdm[n:, n:] = dSf_dm
    dSds = np.zeros((E, E, n, n))
    dSds[:n, :n] = Iss
    dSds[:n, n:] = dCf_ds
    dSds[n:, :n] = np.swapaxes(dCf_ds, 0, 1)
    dSds[n:, n:] = dSf_ds
    d = MomentDerivatives(
        dMdm=dMdm,
        dMds=dMds,
        dSdm=dSdm,
        dSds=dSds,
        dCdm=dSdm[:n].copy(),
        dCds=dSds[:n].copy(),
    )
    return M, S, C, d


def batch_augment_moments(m: np.ndarray, s: np.ndarray, angle_idx) -> tuple[np.ndarray, np.ndarray]:
    """Moments of ``y = [x, sin x_i, cos x_i ..]`` for a batch ``x ~ N(m (B,n), s (B,n,n))``.

    Same (exact) formulas as :func:`augment_moments`, vectorised over beliefs; returns
    ``M (B,n+2k)``, ``S (B,n+2k,n+2k)``.
    """
    idx = np.asarray(list(angle_idx), dtype=int).reshape(-1)
    if idx.size == 0:
        return m.copy(), s.copy()
    Bn, n = m.shape
    k = idx.size
    F = 2 * k
    Wf = np.zeros((F, n))
    Wf[np.arange(0, F, 2), idx] = 1.0
    Wf[np.arange(1, F, 2), idx] = 1.0
    ph = np.tile([0.0, 0.5 * np.pi], k)
    a = m @ Wf.T + ph                                       # (B,F)
    sw = s @ Wf.T                                           # (B,n,F): columns s w_a
    qa = np.einsum("bia,ai->ba", sw, Wf)
    ea = np.exp(-0.5 * qa)
    mu = ea * np.sin(a)
    Cf = sw * (ea * np.cos(a))[:, None, :]                  # cov[x, f] (Stein)
    Dw = Wf[:, None, :] - Wf[None, :, :]
    Pw = Wf[:, None, :] + Wf[None, :, :]

    def g(U, p):
        q = np.einsum("aci,zij,acj->zac", U, s, U)
        arg = np.einsum("aci,zi->zac", U, m) + p
        return np.exp(-0.5 * q) * np.cos(arg)

    Eff = 0.5 * (g(Dw, ph[:, None] - ph[None, :]) - g(Pw, ph[:, None] + ph[None, :]))
    Sf = Eff - mu[:, :, None] * mu[:, None, :]
    E = n + F
    M = np.concatenate([m, mu], axis=1)
    S = np.zeros((Bn, E, E))
    S[:, :n, :n] = s
    S[:, :n, n:] = Cf
    S[:, n:, :n] = np.swapaxes(Cf, 1, 2)
    S[:, n:, n:] = 0.5 * (Sf + np.swapaxes(Sf, 1, 2))
    return M, S
