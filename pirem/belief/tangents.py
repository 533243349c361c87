"""Gaussians with forward tangents, the block output they chain through, and the joint.

A :class:`Belief` is a batch of Gaussians ``N(m (B,n), s (B,n,n))`` with, optionally,
their tangents ``dm (B,n,K)``, ``ds (B,n,n,K)`` w.r.t. ``K`` parameters (the trailing
axis); a block returns :class:`Moments` ``(M, S, C = cov[x, y])`` and their tangents;
:func:`joint` forms the Gaussian of ``[x; y]`` (``[[s, C], [C^T, S]]``, PILCO's ``conCat``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..gaussian import Derivatives

__all__ = ["Belief", "Moments", "joint", "push"]


@dataclass
class Belief:
    """``N(m (B,n), s (B,n,n))`` and optional tangents ``dm (B,n,K)``, ``ds (B,n,n,K)``."""

    m: np.ndarray
    s: np.ndarray
    dm: np.ndarray | None = None
    ds: np.ndarray | None = None

    @property
    def tangents(self) -> bool:
        return self.dm is not None

    def take(self, idx) -> "Belief":
        """The marginal Gaussian of the entries ``idx`` (in that order), C-contiguous (numpy's
        fancy indexing of a batch puts the batch axis inside, and matrix products of such
        arrays bypass BLAS: their rounding would depend on the batch size)."""
        idx = np.asarray(idx)
        rows, cols = idx[:, None], idx
        parts = (self.m[:, idx], self.s[:, rows, cols]) + (
            (self.dm[:, idx], self.ds[:, rows, cols]) if self.tangents else ())
        return Belief(*(np.ascontiguousarray(a) for a in parts))


@dataclass
class Moments:
    """A block's output ``M (B,E)``, ``S (B,E,E)``, ``C = cov[x, y] (B,R,E)`` and their
    tangents ``dM (B,E,K)``, ``dS (B,E,E,K)``, ``dC (B,R,E,K)`` (``None`` without)."""

    M: np.ndarray
    S: np.ndarray
    C: np.ndarray
    dM: np.ndarray | None = None
    dS: np.ndarray | None = None
    dC: np.ndarray | None = None

    def rows(self, idx) -> "Moments":
        """The same moments with the rows ``idx`` of ``C`` (``cov[x[idx], y]``)."""
        return Moments(self.M, self.S, self.C[:, idx], self.dM, self.dS, None if self.dC is None else self.dC[:, idx])


def push(d: Derivatives, x: Belief) -> tuple:
    """Tangents ``(dM, dS, dC)`` of a batched block's outputs from its local Jacobians ``d``
    (batched :class:`~pirem.gaussian.Derivatives`) and the input's tangents: the chain rule
    ``dY = dY/dm dm + dY/ds : ds`` per batch element."""
    if x.m.shape[0] == 1:
        return tuple(None if a is None else a[None] for a in d.at(0).push(x.dm[0], x.ds[0]))
    parts = [d.at(b).push(x.dm[b], x.ds[b]) for b in range(x.m.shape[0])]
    return tuple(None if parts[0][i] is None else np.stack([p[i] for p in parts]) for i in range(3))


def joint(x: Belief, y: Moments) -> Belief:
    """The Gaussian of ``[x; y]``: mean ``[m; M]``, covariance ``[[s, C], [C^T, S]]``."""
    B, n = x.m.shape
    k = y.M.shape[1]
    m = np.concatenate([x.m, y.M], axis=1)
    s = np.empty((B, n + k, n + k))
    s[:, :n, :n] = x.s
    s[:, :n, n:] = y.C
    s[:, n:, :n] = y.C.swapaxes(1, 2)
    s[:, n:, n:] = y.S
    if not x.tangents:
        return Belief(m, s)
    ds = np.empty((B, n + k, n + k, x.dm.shape[2]))
    ds[:, :n, :n] = x.ds
    ds[:, :n, n:] = y.dC
    ds[:, n:, :n] = y.dC.swapaxes(1, 2)
    ds[:, n:, n:] = y.dS
    return Belief(m, s, np.concatenate([x.dm, y.dM], axis=1), ds)
