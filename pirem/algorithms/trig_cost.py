"""The saturating cost on trig features of the state, so an angle target is reached from either side.

One class serves every algorithm: deterministic values and gradients (iLQR on a model,
deterministic policy search), expectations under a Gaussian state with derivatives
(PILCO's policy gradient, belief-space iLQR), batched over beliefs (line searches).
"""
from __future__ import annotations

import numpy as np

from ..control.cost import SaturatingCost
from ..features import augment, augment_moments, batch_augment_moments

__all__ = ["TrigSaturatingCost"]


class TrigSaturatingCost:
    """Saturating cost (eq. 2.48) on trig features ``y = [x, sin x_i, cos x_i]`` of the state.

    ``W_y`` puts the state weight ``w_j / width^2`` on every non-angle dimension and, for
    an angle ``i``, on both ``sin x_i`` and ``cos x_i`` (raw angle weight zero), so
    ``(y - z_y)^T W_y (y - z_y) = sum_j w_j d_j^2 / width^2`` with the chord distance
    ``d_i^2 = 2 - 2 cos(x_i - z_i)`` for angles: upright from either side is the target.
    The expectation (eq. 2.50) uses the exact Gaussian moments of ``y`` (moment matching,
    as PILCO does).
    """

    def __init__(self, target, weights, width: float, angle_idx=()):
        self.target = np.asarray(target, dtype=np.float64).reshape(-1)
        n = self.target.size
        self.angle_idx = tuple(int(i) for i in angle_idx)
        w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64).reshape(n)
        wy = np.concatenate([w, np.repeat(w[list(self.angle_idx)], 2)]) / width**2
        wy[list(self.angle_idx)] = 0.0
        self.sat = SaturatingCost(augment(self.target, self.angle_idx), np.diag(wy))

    @classmethod
    def from_spec(cls, spec) -> "TrigSaturatingCost":
        """The spec's saturating cost (``cost.width``, ``cost.weights``, angles of the system)."""
        from ..systems import angle_dims

        c = spec.cost
        return cls(spec.target, c.weights, c.width, angle_dims(spec))

    def __call__(self, x) -> np.ndarray:
        """Deterministic cost of states ``x (B,n)`` (or ``(n,)``)."""
        return self.sat(augment(np.asarray(x, dtype=np.float64), self.angle_idx))

    def expected_batch(self, m: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``E[c(x)]`` (eq. 2.50) for a batch ``N(m (B,n), s (B,n,n))`` -> ``(B,)``."""
        M, S = batch_augment_moments(m, s, self.angle_idx)
        V = self.sat._V
        r = V.shape[0]
        d = M - self.sat.target
        Bm = np.eye(r) + np.einsum("ri,bij,sj->brs", V, S, V)
        Lc = np.linalg.cholesky(0.5 * (Bm + np.swapaxes(Bm, 1, 2)))
        logdet = 2.0 * np.sum(np.log(np.diagonal(Lc, axis1=-2, axis2=-1)), axis=-1)
        y = d @ V.T
        z = np.linalg.solve(Lc, y[:, :, None])[:, :, 0]
        return 1.0 - np.exp(-0.5 * logdet - 0.5 * np.sum(z * z, axis=1))

    def expected(self, m, s, derivatives: bool = False):
        """``E[c(x)]`` for one belief; with derivatives ``(value, dm (n,), ds (n,n))``
        (chain rule through the trig moments, ``ds`` symmetric)."""
        out = augment_moments(m, s, self.angle_idx, derivatives=derivatives)
        if not derivatives:
            return float(self.sat.expected(out[0], out[1]))
        M, S, _, d = out
        val, gM, gS = self.sat.expected(M, S, derivatives=True)
        dm = gM @ d.dMdm + np.einsum("ij,ijk->k", gS, d.dSdm)
        ds = np.einsum("i,ikl->kl", gM, d.dMds) + np.einsum("ij,ijkl->kl", gS, d.dSds)
        return float(val), dm, 0.5 * (ds + ds.T)

    def gradient(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Cost and its gradient for a batch ``x (B, n)``: ``(B,), (B, n)``."""
        y = augment(x, self.angle_idx)
        d = y - self.sat.target
        Wd = d @ self.sat.W
        e = np.exp(-0.5 * np.sum(d * Wd, axis=1))
        gy = e[:, None] * Wd  # dc/dy
        n = self.target.size
        gx = gy[:, :n].copy()
        for j, i in enumerate(self.angle_idx):
            gx[:, i] += gy[:, n + 2 * j] * np.cos(x[:, i]) - gy[:, n + 2 * j + 1] * np.sin(x[:, i])
        return 1.0 - e, gx

    def expected_augmented(self, my, sy, dmy=None, dsy=None):
        """:meth:`expected` from the moments of the augmented state ``y`` (eq. 2.50):
        ``1 - |B|^{-1/2} exp(-y^T B^{-1} y / 2)``, ``B = I + V s V^T``, ``W = V^T V``."""
        V = self.sat._V
        d = my - self.sat.target
        B = np.eye(V.shape[0]) + V @ sy @ V.T
        L = np.linalg.cholesky(B)
        y = V @ d
        sol = np.linalg.solve(B, np.column_stack([y, V]))
        z, BV = sol[:, 0], sol[:, 1:]
        q = float(np.exp(-np.sum(np.log(np.diag(L))) - 0.5 * y @ z))
        if dmy is None:
            return 1.0 - q
        w = V.T @ z
        gm = q * w
        gs = 0.5 * q * (V.T @ BV - np.outer(w, w))
        return 1.0 - q, gm @ dmy + np.einsum("ij,ijk->k", gs, dsy)
