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

from pirem.control.squash import squash, squash_gain, squash_moments, sym

__all__ = [
    "TimeVaryingAffinePolicy",
    "SuperposedPolicy",
    "LinearPolicy",
    "RBFPolicy",
    "PolicyDerivatives",
    "policy_from_dict",
    "ResidualPolicy",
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
        "residual": ResidualPolicy,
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
            sAT = s @ A.T  # (D,E)
            dMdA = IE[:, :, None] * m[None, None, :]  # (a, c, i)
            dSdA = IE[:, None, :, None] * sAT.T[None, :, None, :] + IE[None, :, :, None] * (A @ s)[:, None, None, :]
            dCdA = IE[None, :, :, None] * s[:, None, None, :]  # (p, a, c, i)
            dp["dMdp"] = np.concatenate([dMdA.reshape(E, -1), IE], axis=1)
            dp["dSdp"] = np.concatenate([dSdA.reshape(E, E, -1), np.zeros((E, E, E))], axis=2)
            dp["dCdp"] = np.concatenate([dCdA.reshape(D, E, -1), np.zeros((D, E, E))], axis=2)
        return Mp, Sp, Cp, dp

    def to_dict(self) -> dict:
        return {"kind": self.kind, "A": self.A.tolist(), "b": self.b.tolist(), "u_max": self.u_max.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "LinearPolicy":
        return cls(d["A"], d["b"], d["u_max"])


def _mean_moments():
    from pirem.gp.moments import mean_moments  # noqa: PLC0415

    return mean_moments


class RBFPolicy(_SquashedPolicy):
    """PILCO's RBF policy (eqs. 2.41-2.47) followed by the sin squashing scaled by ``u_max``.

    Preliminary policy ``pi~_a(x) = sum_i alpha_ai k_a(c_i, x)`` with unit signal
    variance ``k_a(c, x) = exp(-(c-x)^T Lambda_a^{-1} (c-x) / 2)``, ``Lambda_a =
    diag(exp(2 log_ell[a]))`` and ``alpha_a = (K_a + sigma_pi^2 I)^{-1} t_a`` (Cholesky),
    i.e. a GP mean through the pseudo-targets ``targets[:, a]`` at ``centres``.

    Parameters (``get_params``), in this order: ``centres.ravel()`` (N*n, row-major),
    ``targets.ravel()`` (N*m, row-major), ``log_ell.ravel()`` (m*n, row-major).
    Moments of the preliminary policy come from :func:`pirem.gp.moments.mean_moments`.
    """

    kind = "rbf"

    def __init__(self, centres, targets, log_ell, u_max, sigma_pi2: float = 0.01):
        self.centres = np.atleast_2d(np.asarray(centres, dtype=np.float64)).copy()
        N, n = self.centres.shape
        self.targets = np.asarray(targets, dtype=np.float64).reshape(N, -1).copy()
        mu = self.targets.shape[1]
        self.log_ell = np.broadcast_to(np.asarray(log_ell, dtype=np.float64), (mu, n)).copy()
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=np.float64), (mu,)).copy()
        self.sigma_pi2 = float(sigma_pi2)
        self._update()

    # ------------------------------------------------------------------ parameters
    @property
    def state_dim(self) -> int:
        return self.centres.shape[1]

    @property
    def control_dim(self) -> int:
        return self.targets.shape[1]

    @property
    def n_basis(self) -> int:
        return self.centres.shape[0]

    def _update(self):
        c, ell2 = self.centres, np.exp(2.0 * self.log_ell)  # (N,n), (m,n)
        diff = c[:, None, :] - c[None, :, :]  # (N,N,n)
        self._sq = diff[None] ** 2 / ell2[:, None, None, :]  # (m,N,N,n)
        self._Delta = diff[None] / ell2[:, None, None, :]
        self._K = np.exp(-0.5 * self._sq.sum(-1))  # (m,N,N)
        N = c.shape[0]
        self._cho = []
        alpha = np.empty((self.control_dim, N))
        for a in range(self.control_dim):
            cf = cho_factor(self._K[a] + self.sigma_pi2 * np.eye(N), lower=True)
            self._cho.append(cf)
            alpha[a] = cho_solve(cf, self.targets[:, a])
        self.alpha = alpha  # (m,N), eq. 2.41

    def get_params(self) -> np.ndarray:
        return np.concatenate([self.centres.ravel(), self.targets.ravel(), self.log_ell.ravel()])

    def set_params(self, theta) -> None:
        theta = np.asarray(theta, dtype=np.float64).reshape(-1)
        a, b = self.centres.size, self.targets.size
        if theta.size != a + b + self.log_ell.size:
            raise ValueError("parameter vector has the wrong length")
        self.centres = theta[:a].reshape(self.centres.shape).copy()
        self.targets = theta[a : a + b].reshape(self.targets.shape).copy()
        self.log_ell = theta[a + b :].reshape(self.log_ell.shape).copy()
        self._update()

    @property
    def n_params(self) -> int:
        return self.centres.size + self.targets.size + self.log_ell.size

    # ------------------------------------------------------------------ evaluation
    def _prelim_eval(self, x):
        ell2 = np.exp(2.0 * self.log_ell)  # (m,n)
        d = x[:, None, :] - self.centres[None]  # (B,N,n)
        q = np.einsum("bik,ak->bai", d**2, 1.0 / ell2)  # (B,m,N)
        return np.einsum("bai,ai->ba", np.exp(-0.5 * q), self.alpha)

    def _prelim(self, m, s, derivatives, param_derivatives):
        mu, (N, n) = self.control_dim, self.centres.shape
        support = np.broadcast_to(self.centres, (mu, N, n))
        out = _mean_moments()(
            support, self.alpha, self.log_ell, np.zeros(mu), m, s,
            derivatives=derivatives, param_derivatives=param_derivatives,
        )
        Mp, Sp, Cp = out[0], out[1], out[2]
        if not derivatives:
            return Mp, Sp, Cp, None
        d = out[3]
        dp = {k: getattr(d, k) for k in ("dMdm", "dMds", "dSdm", "dSds", "dCdm", "dCds")}
        if param_derivatives:
            pd = out[4]
            for Y in "MSC":
                dp[f"d{Y}dp"] = self._flat_param_grad(
                    getattr(pd, f"d{Y}dsupport"), getattr(pd, f"d{Y}dbeta"), getattr(pd, f"d{Y}dlog_ell")
                )
        return Mp, Sp, Cp, dp

    def _flat_param_grad(self, Gs, Gb, Gl):
        """Chain ``d/d(support, beta, log_ell)`` to ``d/d(centres, targets, log_ell)``.

        ``alpha_a = A_a^{-1} t_a``, ``A_a = K_a + sigma_pi^2 I``: with
        ``lam_a = A_a^{-1} dY/dalpha_a``, ``dY/dt[:, a] = lam_a`` and
        ``dY/dK_a = -lam_a alpha_a^T``, then ``K_a``'s dependence on centres/log_ell.
        """
        mu, (N, n) = self.control_dim, self.centres.shape
        lead = Gb.shape[:-2]
        L = int(np.prod(lead)) if lead else 1
        Gs = Gs.reshape(L, mu, N, n)
        Gb = Gb.reshape(L, mu, N)
        Gl = Gl.reshape(L, mu, n)
        lam = np.empty_like(Gb)
        for a in range(mu):
            lam[:, a] = cho_solve(self._cho[a], Gb[:, a].T).T
        dt = np.swapaxes(lam, 1, 2)  # (L,N,m)
        H = lam[:, :, :, None] * self.alpha[None, :, None, :] * self._K[None]  # (L,m,N,N)
        Hs = H + np.swapaxes(H, -1, -2)
        dc = Gs.sum(axis=1) + np.einsum("lajk,ajkd->ljd", Hs, self._Delta)
        dl = Gl - np.einsum("lajk,ajkd->lad", H, self._sq)
        flat = np.concatenate([dc.reshape(L, -1), dt.reshape(L, -1), dl.reshape(L, -1)], axis=1)
        return flat.reshape(lead + (flat.shape[1],))

    # ------------------------------------------------------------------ construction
    @classmethod
    def random(cls, n_basis: int, state_mean, state_std, u_max, rng: np.random.Generator,
               sigma_pi2: float = 0.01) -> "RBFPolicy":
        """PILCO-style initialisation: centres ~ N(state_mean, diag(state_std^2)),
        targets ~ 0.1 N(0, 1), length-scales = state_std (per control dimension)."""
        mean = np.asarray(state_mean, dtype=np.float64).reshape(-1)
        std = np.broadcast_to(np.asarray(state_std, dtype=np.float64), mean.shape)
        u_max = np.atleast_1d(np.asarray(u_max, dtype=np.float64))
        mu = u_max.size
        centres = mean + std * rng.standard_normal((n_basis, mean.size))
        targets = 0.1 * rng.standard_normal((n_basis, mu))
        log_ell = np.tile(np.log(np.maximum(std, 1e-8)), (mu, 1))
        return cls(centres, targets, log_ell, u_max, sigma_pi2)

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "centres": self.centres.tolist(),
            "targets": self.targets.tolist(),
            "log_ell": self.log_ell.tolist(),
            "u_max": self.u_max.tolist(),
            "sigma_pi2": self.sigma_pi2,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "RBFPolicy":
        return cls(d["centres"], d["targets"], d["log_ell"], d["u_max"], d.get("sigma_pi2", 0.01))


class ResidualPolicy:
    """PIREM's superposition before the squashing (thesis 2.4, Algorithm 2):
    ``u_t = u_max sigma(p_ref[t] + pi~_r(x - x_ref[t]))``.

    ``x_ref (T+1,n)`` is the approximate model's nominal trajectory, ``p_ref (T,m)`` its
    nominal preliminary (pre-squash) controls, so ``u^a_t = u_max sigma(p_ref[t])``, and
    ``inner`` a squashed policy (e.g. :class:`RBFPolicy`) on the residual state whose
    preliminary output is added before the squashing.  With ``pi~_r = 0`` the nominal
    controls are reproduced; the control limits hold by construction.
    """

    kind = "residual"

    def __init__(self, inner, x_ref, p_ref, u_max):
        self.inner = inner
        self.x_ref = np.atleast_2d(np.asarray(x_ref, dtype=np.float64))
        self.p_ref = np.atleast_2d(np.asarray(p_ref, dtype=np.float64))
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=np.float64), (self.p_ref.shape[1],)).copy()

    @property
    def horizon(self) -> int:
        return self.p_ref.shape[0]

    def __call__(self, x, t: int) -> np.ndarray:
        t = int(t)
        if not 0 <= t < self.horizon:
            raise IndexError(f"time index {t} outside [0, {self.horizon})")
        x = np.asarray(x, dtype=np.float64)
        p = self.p_ref[t] + self.inner._prelim_eval(np.atleast_2d(x - self.x_ref[t]))
        u = squash(p, self.u_max)
        return u[0] if x.ndim == 1 else u

    def to_dict(self) -> dict:
        return {"kind": self.kind, "inner": self.inner.to_dict(), "x_ref": self.x_ref.tolist(),
                "p_ref": self.p_ref.tolist(), "u_max": self.u_max.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "ResidualPolicy":
        return cls(policy_from_dict(d["inner"]), d["x_ref"], d["p_ref"], d["u_max"])
