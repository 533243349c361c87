"""Costs: PILCO's saturating cost (eqs. 2.48-2.50) and a quadratic cost for iLQR.

The saturating cost uses a square root ``W = V^T V`` (``V`` of shape ``(r, n)``, from
an eigendecomposition; ``W`` may be singular) so that all solves are with the
symmetric positive-definite ``B = I_r + V s V^T``:
``|I + s W| = |B|`` and ``W (I + s W)^{-1} = V^T B^{-1} V`` (no inverse is formed).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SaturatingCost", "SaturatingMixture", "saturating", "QuadraticCost"]


class SaturatingCost:
    """``c(x) = 1 - exp(-(x - z)^T W (x - z) / 2)`` (eq. 2.48); ``W = T^{-1}`` of eq. 2.49.

    ``target (n,)``, ``W (n, n)`` symmetric positive semi-definite.
    """

    def __init__(self, target, W):
        self.target = np.asarray(target, dtype=np.float64).reshape(-1)
        W = np.asarray(W, dtype=np.float64)
        n = self.target.size
        if W.shape != (n, n):
            raise ValueError(f"W must have shape {(n, n)}, got {W.shape}")
        self.W = 0.5 * (W + W.T)
        lam, U = np.linalg.eigh(self.W)
        if lam.min(initial=0.0) < -1e-10 * max(1.0, abs(lam).max(initial=0.0)):
            raise ValueError("W must be positive semi-definite")
        keep = lam > 1e-14 * max(1.0, lam.max(initial=0.0))
        self._V = (np.sqrt(lam[keep])[:, None] * U[:, keep].T)  # (r, n), W = V^T V

    @property
    def state_dim(self) -> int:
        return self.target.size

    def __call__(self, x) -> np.ndarray:
        """Deterministic cost of a batch ``x (B, n) -> (B,)`` (or ``(n,) -> ()``)."""
        d = np.asarray(x, dtype=np.float64) - self.target
        return 1.0 - np.exp(-0.5 * np.einsum("...i,ij,...j->...", d, self.W, d))

    def value_and_gradient(self, x) -> tuple[np.ndarray, np.ndarray]:
        """``c(x) (B,)`` and ``dc/dx (B, n)`` for a batch ``x (B, n)``."""
        d = x - self.target
        Wd = d @ self.W
        e = np.exp(-0.5 * np.sum(d * Wd, axis=1))
        return 1.0 - e, e[:, None] * Wd

    def _q(self, m, s, V, derivatives):
        """``q = E[exp(-d^T V^T V d / 2)] = |B|^{-1/2} exp(-y^T B^{-1} y / 2)``, ``y = V d``, for a
        batch ``m (B,n)``, ``s (B,n,n)``; with derivatives also ``dq/dm (B,n)``, ``dq/ds (B,n,n)``."""
        d = m - self.target
        r = V.shape[0]
        if r == 0:
            q = np.ones(m.shape[0])
            return (q, np.zeros_like(m), np.zeros_like(s)) if derivatives else q
        Bm = V @ s @ V.T
        Bm += np.eye(r)
        L = np.linalg.cholesky(Bm)                        # reads the lower triangle only
        logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)
        y = d @ V.T                                       # (B,r)
        sol = np.linalg.solve(Bm, np.concatenate([y[..., None], np.broadcast_to(V, (m.shape[0],) + V.shape)],
                                                 axis=-1) if derivatives else y[..., None])
        z = sol[..., 0]
        q = np.exp(-0.5 * logdet - 0.5 * (y * z).sum(-1))
        if not derivatives:
            return q
        Wt = V.T @ sol[..., 1:]                           # W (I + s W)^{-1}
        Wt = 0.5 * (Wt + Wt.mT)
        w = z @ V                                         # = Wt d
        return q, -q[:, None] * w, -0.5 * q[:, None, None] * (Wt - w[:, :, None] * w[:, None, :])

    def _batched(self, fn, m, s, derivatives):
        m = np.asarray(m, dtype=np.float64)
        single = m.ndim == 1
        m2 = np.atleast_2d(m)
        s2 = np.asarray(s, dtype=np.float64).reshape(m2.shape + (m2.shape[1],))
        out = fn(m2, s2, derivatives)
        if not single:
            return out
        return float(out[0]) if not derivatives else tuple(o[0] if i else float(o[0]) for i, o in enumerate(out))

    def expected(self, m, s, derivatives: bool = False):
        """``E[c(x)]`` for ``x ~ N(m, s)`` (eq. 2.50); ``m (n,)`` or a batch ``(B,n)``.

        With ``derivatives=True`` returns ``(value, dm, ds)`` with ``ds`` symmetric
        (convention: ``dE = dm.dm_ + sum(ds * ds_)``).
        """
        def fn(m, s, derivatives):
            out = self._q(m, s, self._V, derivatives)
            return 1.0 - out if not derivatives else (1.0 - out[0], -out[1], -out[2])

        return self._batched(fn, m, s, derivatives)

    def variance(self, m, s, derivatives: bool = False):
        """``var[c(x)] = E[e^2] - E[e]^2`` with ``e = exp(-d^T W d / 2)``, ``x ~ N(m, s)``.

        With ``derivatives=True`` returns ``(value, dm, ds)``.
        """
        def fn(m, s, derivatives):
            o1 = self._q(m, s, self._V, derivatives)
            o2 = self._q(m, s, np.sqrt(2.0) * self._V, derivatives)
            if not derivatives:
                return np.maximum(o2 - o1**2, 0.0)
            return (o2[0] - o1[0] ** 2, o2[1] - 2 * o1[0][:, None] * o1[1],
                    o2[2] - 2 * o1[0][:, None, None] * o1[2])

        return self._batched(fn, m, s, derivatives)

    def to_dict(self) -> dict:
        return {"kind": "saturating", "target": self.target.tolist(), "W": self.W.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "SaturatingCost":
        return cls(d["target"], d["W"])


class SaturatingMixture:
    """The mean of saturating costs (eq. 2.48) with one target and several weight matrices
    ``Ws (k, n, n)``: a scale mixture of cost widths, as the reference PILCO code's losses
    sum over ``cost.width`` (not in the thesis).  A wide component gives a gradient far from
    the target, a narrow one the precision near it.  Same interface as
    :class:`SaturatingCost` (``__call__``, ``value_and_gradient``, ``expected``); the expectation and its
    derivatives are the components' means (eq. 2.50 is linear in the cost)."""

    def __init__(self, target, Ws):
        self.parts = [SaturatingCost(target, W) for W in Ws]
        self.target = self.parts[0].target

    @property
    def state_dim(self) -> int:
        return self.target.size

    def __call__(self, x) -> np.ndarray:
        return sum(c(x) for c in self.parts) / len(self.parts)

    def value_and_gradient(self, x) -> tuple[np.ndarray, np.ndarray]:
        """The components' mean of :meth:`SaturatingCost.value_and_gradient`."""
        k = len(self.parts)
        c, g = 0.0, 0.0
        for part in self.parts:
            cp, gp = part.value_and_gradient(x)
            c, g = c + cp / k, g + gp / k
        return c, g

    def expected(self, m, s, derivatives: bool = False):
        """``E[c(x)]`` for ``x ~ N(m, s)``, as :meth:`SaturatingCost.expected`."""
        outs = [c.expected(m, s, derivatives) for c in self.parts]
        k = len(outs)
        if not derivatives:
            return sum(outs) / k
        return tuple(sum(o[i] for o in outs) / k for i in range(3))


def saturating(target, weights, width):
    """The saturating cost with ``W = diag(weights) / width^2``; ``width`` a list: the
    :class:`SaturatingMixture` of those widths."""
    w = np.asarray(weights, dtype=np.float64)
    if np.ndim(width) == 0:
        return SaturatingCost(target, np.diag(w / float(width) ** 2))
    return SaturatingMixture(target, [np.diag(w / float(wd) ** 2) for wd in width])


class QuadraticCost:
    """Quadratic tracking cost for iLQR.

    ``l_t(x, u) = (x - x*_t)^T Q (x - x*_t) / 2 + (u - u*_t)^T R (u - u*_t) / 2`` and
    ``l_f(x) = (x - x*_T)^T Qf (x - x*_T) / 2``.  ``x_target`` is ``(n,)`` or
    time-varying ``(T+1, n)`` (the last row for the final cost); ``u_target`` is
    ``None`` (zero), ``(m,)`` or ``(T, m)``.
    """

    def __init__(self, Q, R, Qf, x_target, u_target=None):
        self.Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        self.R = np.atleast_2d(np.asarray(R, dtype=np.float64))
        self.Qf = np.atleast_2d(np.asarray(Qf, dtype=np.float64))
        self.Q = 0.5 * (self.Q + self.Q.T)
        self.R = 0.5 * (self.R + self.R.T)
        self.Qf = 0.5 * (self.Qf + self.Qf.T)
        self.x_target = np.asarray(x_target, dtype=np.float64)
        m = self.R.shape[0]
        self.u_target = (
            np.zeros(m) if u_target is None else np.asarray(u_target, dtype=np.float64)
        )

    def _xt(self, t):
        return self.x_target[t] if self.x_target.ndim == 2 else self.x_target

    def _ut(self, t):
        return self.u_target[t] if self.u_target.ndim == 2 else self.u_target

    def _xf(self):
        return self.x_target[-1] if self.x_target.ndim == 2 else self.x_target

    def running(self, x, u, t: int = 0) -> np.ndarray:
        """Batched running cost ``x (B,n), u (B,m) -> (B,)`` at time ``t``."""
        dx = np.asarray(x, dtype=np.float64) - self._xt(t)
        du = np.asarray(u, dtype=np.float64) - self._ut(t)
        return 0.5 * (
            np.einsum("...i,ij,...j->...", dx, self.Q, dx)
            + np.einsum("...i,ij,...j->...", du, self.R, du)
        )

    def final(self, x) -> np.ndarray:
        """Batched final cost ``x (B,n) -> (B,)``."""
        dx = np.asarray(x, dtype=np.float64) - self._xf()
        return 0.5 * np.einsum("...i,ij,...j->...", dx, self.Qf, dx)

    def running_derivatives(self, x, u):
        """Derivatives along a trajectory ``x (T,n)``, ``u (T,m)`` (row t at time t).

        Returns ``lx (T,n), lu (T,m), lxx (T,n,n), luu (T,m,m), lux (T,m,n)``.
        """
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        T = u.shape[0]
        x = x[:T]
        n, m = x.shape[1], u.shape[1]
        xt = self.x_target[:T] if self.x_target.ndim == 2 else self.x_target
        ut = self.u_target[:T] if self.u_target.ndim == 2 else self.u_target
        lx = (x - xt) @ self.Q
        lu = (u - ut) @ self.R
        lxx = np.broadcast_to(self.Q, (T, n, n)).copy()
        luu = np.broadcast_to(self.R, (T, m, m)).copy()
        lux = np.zeros((T, m, n))
        return lx, lu, lxx, luu, lux

    def final_derivatives(self, x):
        """``(lx (n,), lxx (n,n))`` of the final cost at ``x (n,)``."""
        x = np.asarray(x, dtype=np.float64)
        return (x - self._xf()) @ self.Qf, self.Qf.copy()

    def to_dict(self) -> dict:
        return {
            "kind": "quadratic",
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "Qf": self.Qf.tolist(),
            "x_target": self.x_target.tolist(),
            "u_target": self.u_target.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "QuadraticCost":
        return cls(d["Q"], d["R"], d["Qf"], d["x_target"], d.get("u_target"))
