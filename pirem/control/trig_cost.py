"""The saturating cost on trig features of the state, so an angle target is reached from either side.

One class serves every algorithm: deterministic values and gradients (iLQR on a model,
deterministic policy search), expectations under a Gaussian state with derivatives
(PILCO's policy gradient, belief-space iLQR), batched over beliefs (line searches): the
expectation is the trig-feature block (:func:`pirem.features.augment_moments`) followed
by the saturating cost's expectation (:meth:`pirem.control.cost.SaturatingCost.expected`).
"""
from __future__ import annotations

import numpy as np

from ..features import augment, augment_moments
from .cost import saturating

__all__ = ["TrigSaturatingCost"]


class TrigSaturatingCost:
    """Saturating cost (eq. 2.48) on trig features ``y = [x, sin x_i, cos x_i]`` of the state.

    ``W_y`` puts the state weight ``w_j / width^2`` on every non-angle dimension and, for
    an angle ``i``, on both ``sin x_i`` and ``cos x_i`` (raw angle weight zero), so
    ``(y - z_y)^T W_y (y - z_y) = sum_j w_j d_j^2 / width^2`` with the chord distance
    ``d_i^2 = 2 - 2 cos(x_i - z_i)`` for angles: upright from either side is the target.
    The expectation (eq. 2.50) uses the exact Gaussian moments of ``y`` (moment matching,
    as PILCO does).  ``final_weight`` weighs the final state's cost in a trajectory's sum
    (the algorithms that sum it read it; the per-state values here are unweighted).
    """

    def __init__(self, target, weights, width: float | list[float], angle_idx=(), final_weight: float = 1.0):
        self.target = np.asarray(target, dtype=np.float64).reshape(-1)
        self.final_weight = float(final_weight)
        n = self.target.size
        self.angle_idx = tuple(int(i) for i in angle_idx)
        w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64).reshape(n)
        wy = np.concatenate([w, np.repeat(w[list(self.angle_idx)], 2)])
        wy[list(self.angle_idx)] = 0.0
        self.sat = saturating(augment(self.target, self.angle_idx), wy, width)   # a mixture for a list of widths

    def __call__(self, x) -> np.ndarray:
        """Deterministic cost of states ``x (B,n)`` (or ``(n,)``)."""
        return self.sat(augment(np.asarray(x, dtype=np.float64), self.angle_idx))

    def expected(self, m, s, derivatives: bool = False):
        """``E[c(x)]`` (eq. 2.50) for ``x ~ N(m, s)``, one belief ``(n,)`` or a batch ``(B,n)``;
        with derivatives ``(value, dm, ds)`` (chain rule through the trig moments, ``ds``
        symmetric)."""
        out = augment_moments(m, s, self.angle_idx, derivatives=derivatives)
        if not derivatives:
            return self.sat.expected(out[0], out[1])
        M, S, _, d = out
        val, gM, gS = self.sat.expected(M, S, derivatives=True)
        dm = np.einsum("...i,...ik->...k", gM, d.dMdm) + np.einsum("...ij,...ijk->...k", gS, d.dSdm)
        ds = np.einsum("...i,...ikl->...kl", gM, d.dMds) + np.einsum("...ij,...ijkl->...kl", gS, d.dSds)
        return val, dm, 0.5 * (ds + ds.mT)

    def gradient(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Cost and its gradient for a batch ``x (B, n)``: ``(B,), (B, n)``."""
        c, gy = self.sat.value_and_gradient(augment(x, self.angle_idx))   # c and dc/dy
        n = self.target.size
        gx = gy[:, :n].copy()
        for j, i in enumerate(self.angle_idx):
            gx[:, i] += gy[:, n + 2 * j] * np.cos(x[:, i]) - gy[:, n + 2 * j + 1] * np.sin(x[:, i])
        return c, gx
