"""Policies: time-varying affine (iLQR), superposition (PIREM), linear and RBF (PILCO).

Deterministic evaluation: ``policy(x, t) -> u`` with ``x`` of shape ``(n,)`` (or a batch
``(B, n)``) and ``t`` an integer time index.  Every policy serialises to a JSON-friendly
dict (nested lists) with a ``"kind"`` key; :func:`policy_from_dict` dispatches on it.

The PILCO policies (:class:`LinearPolicy`, :class:`RBFPolicy`) also propagate a
Gaussian state ``N(m, s)`` through the squashed policy ``u = u_max * sigma(pi~(x))``
(eqs. 2.40-2.47) and return ``(M, S, C)`` of the control with ``C = cov[x, u]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from pirem.control.squash import MomentDerivatives, squash, squash_gain, squash_moments, sym

__all__ = [
    "TimeVaryingAffinePolicy",
    "SuperposedPolicy",
    "LinearPolicy",
    "RBFPolicy",
    "PolicyDerivatives",
    "policy_from_dict",
]


def _clip(u: np.ndarray, u_min, u_max) -> np.ndarray:
    if u_min is not None:
        u = np.maximum(u, u_min)
    if u_max is not None:
        u = np.minimum(u, u_max)
    return u


def _opt_array(v):
    return None if v is None else np.asarray(v, dtype=np.float64)


def _opt_list(v):
    return None if v is None else np.asarray(v, dtype=np.float64).tolist()


class TimeVaryingAffinePolicy:
    """``u_t = clip(u_ref[t] + K[t] (x - x_ref[t]), u_min, u_max)`` (iLQR feedback policy).

    ``x_ref (T+1, n)``, ``u_ref (T, m)``, ``K (T, m, n)``; ``u_min``/``u_max`` are
    ``None`` (no limit), scalars or ``(m,)`` arrays.  Time indices beyond ``T-1`` are
    an error.
    """

    kind = "affine"

    def __init__(self, x_ref, u_ref, K, u_min=None, u_max=None):
        self.x_ref = np.atleast_2d(np.asarray(x_ref, dtype=np.float64))
        self.u_ref = np.atleast_2d(np.asarray(u_ref, dtype=np.float64))
        self.K = np.asarray(K, dtype=np.float64)
        T, m = self.u_ref.shape
        n = self.x_ref.shape[1]
        if self.K.shape != (T, m, n):
            raise ValueError(f"K must have shape {(T, m, n)}, got {self.K.shape}")
        if self.x_ref.shape[0] not in (T, T + 1):
            raise ValueError("x_ref must have T+1 (or T) rows")
        self.u_min = _opt_array(u_min)
        self.u_max = _opt_array(u_max)

    @property
    def horizon(self) -> int:
        return self.u_ref.shape[0]

    @property
    def state_dim(self) -> int:
        return self.x_ref.shape[1]

    @property
    def control_dim(self) -> int:
        return self.u_ref.shape[1]

    def __call__(self, x, t: int) -> np.ndarray:
        t = int(t)
        if not 0 <= t < self.horizon:
            raise IndexError(f"time index {t} outside [0, {self.horizon})")
        x = np.asarray(x, dtype=np.float64)
        u = self.u_ref[t] + (x - self.x_ref[t]) @ self.K[t].T
        return _clip(u, self.u_min, self.u_max)

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "x_ref": self.x_ref.tolist(),
            "u_ref": self.u_ref.tolist(),
            "K": self.K.tolist(),
            "u_min": _opt_list(self.u_min),
            "u_max": _opt_list(self.u_max),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "TimeVaryingAffinePolicy":
        return cls(d["x_ref"], d["u_ref"], d["K"], d.get("u_min"), d.get("u_max"))


class SuperposedPolicy:
    """PIREM superposition ``u = clip(base(x, t) + residual(x, t), u_min, u_max)``.

    ``base`` is typically the iLQR policy of the approximate model and ``residual`` a
    learned correction; both are callables ``(x, t) -> u`` with ``to_dict``.
    """

    kind = "superposed"

    def __init__(self, base, residual, u_min=None, u_max=None):
        self.base = base
        self.residual = residual
        self.u_min = _opt_array(u_min)
        self.u_max = _opt_array(u_max)

    def __call__(self, x, t: int) -> np.ndarray:
        u = np.asarray(self.base(x, t), dtype=np.float64) + np.asarray(
            self.residual(x, t), dtype=np.float64
        )
        return _clip(u, self.u_min, self.u_max)

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "base": self.base.to_dict(),
            "residual": self.residual.to_dict(),
            "u_min": _opt_list(self.u_min),
            "u_max": _opt_list(self.u_max),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "SuperposedPolicy":
        return cls(
            policy_from_dict(d["base"]),
            policy_from_dict(d["residual"]),
            d.get("u_min"),
            d.get("u_max"),
        )


def policy_from_dict(d: dict):
    """Rebuild a policy from ``to_dict()`` output, dispatching on ``d["kind"]``."""
    kinds = {
        "affine": TimeVaryingAffinePolicy,
        "superposed": SuperposedPolicy,
        "linear": LinearPolicy,
        "rbf": RBFPolicy,
    }
    kind = d.get("kind")
    if kind not in kinds:
        raise ValueError(f"unknown policy kind {kind!r}; expected one of {sorted(kinds)}")
    return kinds[kind].from_dict(d)


# ----------------------------------------------------------------------------------
# PILCO policies: preliminary policy, then sin squashing scaled by u_max (eq. 2.40)
# ----------------------------------------------------------------------------------


@dataclass
class PolicyDerivatives:
    """Derivatives of the squashed control moments ``(M, S, C)`` of a policy.

    ``dMdm (m,n)``, ``dMds (m,n,n)``, ``dSdm (m,m,n)``, ``dSds (m,m,n,n)``,
    ``dCdm (n,m,n)``, ``dCds (n,m,n,n)`` (block convention: ``d*ds`` symmetrised) and,
    with ``param_derivatives=True``, ``dMdp (m,P)``, ``dSdp (m,m,P)``, ``dCdp (n,m,P)``
    w.r.t. the flat vector of ``get_params()``.
    """

    dMdm: np.ndarray
    dMds: np.ndarray
    dSdm: np.ndarray
    dSds: np.ndarray
    dCdm: np.ndarray
    dCds: np.ndarray
    dMdp: np.ndarray | None = None
    dSdp: np.ndarray | None = None
    dCdp: np.ndarray | None = None


def _chain(YM, YS, XM, XS):
    """``dY/dz = dY/dM . dM/dz + dY/dS : dS/dz`` for an intermediate Gaussian (M, S)."""
    return np.tensordot(YM, XM, axes=([-1], [0])) + np.tensordot(YS, XS, axes=([-2, -1], [0, 1]))


class _SquashedPolicy:
    """``u = u_max * sigma(pi~(x))`` (eq. 2.40); subclasses give the preliminary ``pi~``.

    Subclasses implement ``_prelim_eval(x (B,n)) -> (B,m)`` and
    ``_prelim(m, s, derivatives, param_derivatives) -> (Mp, Sp, Cp, dp)`` with ``dp`` a
    dict of ``dMdm dMds dSdm dSds dCdm dCds`` (and ``dMdp dSdp dCdp``).

    The control moments combine the preliminary moments with :func:`squash_moments`;
    ``cov[x, u] = cov[x, p] diag(E[du/dp])`` (Stein's lemma under the Gaussian
    approximation of ``p``, identical to ``cov[x,p] cov[p,p]^{-1} cov[p,u]`` but
    without a solve, so a singular preliminary covariance needs no jitter).
    """

    u_max: np.ndarray

    def __call__(self, x, t=None) -> np.ndarray:
        """Deterministic control ``u_max * sigma(pi~(x))`` for ``x (n,)`` or ``(B,n)``."""
        x = np.asarray(x, dtype=np.float64)
        p = self._prelim_eval(np.atleast_2d(x))
        u = squash(p, self.u_max)
        return u[0] if x.ndim == 1 else u

    def moments(self, m, s, derivatives: bool = False, param_derivatives: bool = False):
        """Moments ``(M, S, C = cov[x, u])`` of the squashed control for ``x ~ N(m, s)``.

        With ``derivatives=True`` (or ``param_derivatives=True``) also returns a
        :class:`PolicyDerivatives`.
        """
        m = np.asarray(m, dtype=np.float64).reshape(-1)
        s = np.asarray(s, dtype=np.float64)
        s = 0.5 * (s + s.T)
        want = derivatives or param_derivatives
        Mp, Sp, Cp, dp = self._prelim(m, s, want, param_derivatives)
        if not want:
            M, S, _ = squash_moments(Mp, Sp, self.u_max)
            g = squash_gain(Mp, Sp, self.u_max)
            return M, S, Cp * g[None, :]
        M, S, _, dq = squash_moments(Mp, Sp, self.u_max, derivatives=True)
        g, dgdM, dgdS = squash_gain(Mp, Sp, self.u_max, derivatives=True)
        C = Cp * g[None, :]
        out = {}
        zs = [("m", 1), ("s", 2)] + ([("p", 1)] if param_derivatives else [])
        for z, nz in zs:
            XM, XS, XC = dp[f"dMd{z}"], dp[f"dSd{z}"], dp[f"dCd{z}"]
            out[f"dMd{z}"] = _chain(dq.dMdm, dq.dMds, XM, XS)
            out[f"dSd{z}"] = _chain(dq.dSdm, dq.dSds, XM, XS)
            dg = _chain(dgdM, dgdS, XM, XS)  # (m, *z)
            gb = g.reshape((1, -1) + (1,) * nz)
            out[f"dCd{z}"] = XC * gb + Cp.reshape(Cp.shape + (1,) * nz) * dg[None]
        return M, S, C, PolicyDerivatives(**out)


class LinearPolicy(_SquashedPolicy):
    """Preliminary linear policy ``pi~(x) = A x + b`` then squashed: ``u = u_max sigma(pi~)``.

    Parameters (``get_params``): ``[A.ravel() (row-major, m*n), b (m)]``.
    """

    kind = "linear"

    def __init__(self, A, b, u_max):
        self.A = np.atleast_2d(np.asarray(A, dtype=np.float64)).copy()
        mu = self.A.shape[0]
        self.b = np.asarray(b, dtype=np.float64).reshape(mu).copy()
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=np.float64), (mu,)).copy()

    @property
    def state_dim(self) -> int:
        return self.A.shape[1]

    @property
    def control_dim(self) -> int:
        return self.A.shape[0]

    def get_params(self) -> np.ndarray:
        return np.concatenate([self.A.ravel(), self.b])

    def set_params(self, theta) -> None:
        theta = np.asarray(theta, dtype=np.float64)
        k = self.A.size
        self.A = theta[:k].reshape(self.A.shape).copy()
        self.b = theta[k : k + self.b.size].copy()

    def _prelim_eval(self, x):
        return x @ self.A.T + self.b

    def _prelim(self, m, s, derivatives, param_derivatives):
        A, b = self.A, self.b
        E, D = A.shape
        Mp = A @ m + b
        Sp = A @ s @ A.T
        Sp = 0.5 * (Sp + Sp.T)
        Cp = s @ A.T
        if not derivatives:
            return Mp, Sp, Cp, None
        I = np.eye(D)
        IE = np.eye(E)
        dp = {
            "dMdm": A.copy(),
            "dMds": np.zeros((E, D, D)),
            "dSdm": np.zeros((E, E, D)),
            "dSds": sym(A[:, None, :, None] * A[None, :, None, :]),
            "dCdm": np.zeros((D, E, D)),
            "dCds": sym(I[:, None, :, None] * A[None, :, None, :]),
        }
        if param_derivatives:
            P = A.size + E
            sAT = s @ A.T  # (D,E)
            dMdA = IE[:, :, None] * m[None, None, :]  # (a, c, i)
            dSdA = IE[:, None, :, None] * sAT.T[None, :, None, :] + IE[None, :, :, None] * (A @ s)[:, None, None, :]
            dCdA = IE[None, :, :, None] * s[:, None, None, :]  # (p, a, c, i)
            dp["dMdp"] = np.concatenate([dMdA.reshape(E, -1), IE], axis=1)
            dp["dSdp"] = np.concatenate([dSdA.reshape(E, E, -1), np.zeros((E, E, E))], axis=2)
            dp["dCdp"] = np.concatenate([dCdA.reshape(D, E, -1), np.zeros((D, E, E))], axis=2)
            assert dp["dMdp"].shape[-1] == P
        return Mp, Sp, Cp, dp

    def to_dict(self) -> dict:
        return {"kind": self.kind, "A": self.A.tolist(), "b": self.b.tolist(), "u_max": self.u_max.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "LinearPolicy":
        return cls(d["A"], d["b"], d["u_max"])


class RBFPolicy:  # placeholder, replaced below
    kind = "rbf"
