"""Policies: time-varying affine (iLQR), superposition and residual (PIREM), RBF (PILCO),
and the RBF policy on the angles' sin/cos (:class:`TrigInputPolicy`).

Deterministic evaluation: ``policy(x, t) -> u`` with ``x`` of shape ``(n,)`` (or a batch
``(B, n)``) and ``t`` an integer time index.  Every policy serialises to a JSON-friendly
dict (nested lists) with a ``"kind"`` key; :func:`policy_from_dict` dispatches on it.

PILCO's :class:`RBFPolicy` also propagates a Gaussian state ``N(m, s)`` through the
squashed policy ``u = u_max * sigma(pi~(x))`` (eqs. 2.40-2.47): a Gaussian block
returning ``(M, S, C)`` of the control with ``C = cov[x, u]``.
"""

from __future__ import annotations


import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.linalg.lapack import dpotrf, dpotrs

from ..features import augment, augment_moments
from ..gaussian import Derivatives, sym, triu_pairs
from ..gp.moments import SEFunction, se_moments
from .squash import squash, squash_with_gain

__all__ = [
    "TimeVaryingAffinePolicy",
    "SuperposedPolicy",
    "RBFPolicy",
    "TrigInputPolicy",
    "policy_from_dict",
    "ResidualPolicy",
]


def _cholesky_lower(a: np.ndarray) -> np.ndarray:
    """The lower Cholesky factor of an SPD ``a`` (LAPACK ``dpotrf``, the routine of
    ``scipy.linalg.cho_factor`` without its wrapper's per-call checks; upper triangle not
    cleared).  Raises ``numpy.linalg.LinAlgError`` where ``a`` is not positive definite."""
    c, info = dpotrf(a, lower=1, clean=0)
    if info > 0:
        raise np.linalg.LinAlgError(f"{info}-th leading minor of the array is not positive definite")
    if info < 0:
        raise ValueError(f"LAPACK dpotrf: illegal value in argument {-info}")
    return c


def _cholesky_solve(c: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^{-1} b`` from the lower factor ``c`` of :func:`_cholesky_lower` (LAPACK ``dpotrs``,
    as ``scipy.linalg.cho_solve``)."""
    x, info = dpotrs(c, b, lower=1)
    if info != 0:
        raise ValueError(f"LAPACK dpotrs: illegal value in argument {-info}")
    return x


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
        "rbf": RBFPolicy,
        "trig_rbf": TrigInputPolicy,
        "residual": ResidualPolicy,
    }
    kind = d.get("kind")
    if kind not in kinds:
        raise ValueError(f"unknown policy kind {kind!r}; expected one of {sorted(kinds)}")
    return kinds[kind].from_dict(d)


# ----------------------------------------------------------------------------------
# PILCO's RBF policy: preliminary RBF network, then sin squashing scaled by u_max (eq. 2.40)
# ----------------------------------------------------------------------------------


class RBFPolicy:
    """PILCO's RBF policy (eqs. 2.41-2.47) followed by the sin squashing scaled by ``u_max``.

    Preliminary policy ``pi~_a(x) = sum_i alpha_ai k_a(c_i, x)`` with unit signal
    variance ``k_a(c, x) = exp(-(c-x)^T Lambda_a^{-1} (c-x) / 2)``, ``Lambda_a =
    diag(exp(2 log_ell[a]))`` and ``alpha_a = (K_a + sigma_pi^2 I)^{-1} t_a`` (Cholesky),
    i.e. a GP mean through the pseudo-targets ``targets[:, a]`` at ``centres``.

    Flat parameters (``get_params``), in this order: ``centres.ravel()`` (N*n, row-major),
    ``targets.ravel()`` (N*m), ``log_ell.ravel()`` (m*n).  Policy search differentiates
    w.r.t. the *raw* parameters ``[centres.ravel(), alpha.ravel(), log_ell.ravel()]``
    (``n_raw`` of them) and chains the summed gradient once with :meth:`raw_to_flat`.
    Moments: the SE core :func:`pirem.gp.moments.se_moments` and the squashing block
    :func:`pirem.control.squash.squash_with_gain` (``cov[x, u] = cov[x, pi~] diag(g)``).

    ``active (m, n)`` (optional): control ``a`` reads only the states ``active[a]``, as the
    GP's per-output inputs.  The length-scales ``log_ell[a, d]`` of the other states are held
    where they are (:meth:`fixed_params`; :func:`pirem.gp.exact.pin_inactive` puts them at
    ``IGNORED_SCALE`` times the states' spread, where the kernel factor is 1 to rounding).
    """

    kind = "rbf"

    def __init__(self, centres, targets, log_ell, u_max, sigma_pi2: float = 0.01, active=None):
        self.centres = np.atleast_2d(np.asarray(centres, dtype=np.float64)).copy()
        N, n = self.centres.shape
        self.targets = np.asarray(targets, dtype=np.float64).reshape(N, -1).copy()
        mu = self.targets.shape[1]
        self.log_ell = np.broadcast_to(np.asarray(log_ell, dtype=np.float64), (mu, n)).copy()
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=np.float64), (mu,)).copy()
        self.sigma_pi2 = float(sigma_pi2)
        self.active = None
        if active is not None:
            self.active = np.asarray(active, dtype=bool).copy()
            if self.active.shape != self.log_ell.shape:
                raise ValueError(f"active input mask must have shape (controls, states) = {self.log_ell.shape}, "
                                 f"got {self.active.shape}")
            if not self.active.any(axis=1).all():
                raise ValueError(f"controls {np.flatnonzero(~self.active.any(axis=1)).tolist()} read no state")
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

    @property
    def n_raw(self) -> int:
        """Number of raw parameters ``(centres, alpha, log_ell)``."""
        N, n = self.centres.shape
        mu = self.control_dim
        return N * n + mu * N + mu * n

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
        self.lam = np.exp(-2.0 * self.log_ell)
        self._se = SEFunction(np.broadcast_to(self.centres, (self.control_dim,) + self.centres.shape),
                              self.alpha, self.lam, np.ones(self.control_dim))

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

    def fixed_params(self) -> np.ndarray | None:
        """Mask over ``get_params()`` of the parameters policy search holds fixed: the
        length-scales of the states a control does not read (``None``: none)."""
        if self.active is None or self.active.all():
            return None
        return np.concatenate([np.zeros(self.centres.size + self.targets.size, dtype=bool), ~self.active.ravel()])

    def raw_to_flat(self, g: np.ndarray) -> np.ndarray:
        """Chain derivatives ``g (..., n_raw)`` w.r.t. the raw parameters to ``get_params()``.

        ``alpha_a = A_a^{-1} t_a``, ``A_a = K_a + sigma_pi^2 I``: with
        ``lam_a = A_a^{-1} dY/dalpha_a``, ``dY/dt[:, a] = lam_a`` and
        ``dY/dK_a = -lam_a alpha_a^T``, then ``K_a``'s dependence on centres/log_ell.
        """
        mu, (N, n) = self.control_dim, self.centres.shape
        g = np.asarray(g, dtype=np.float64)
        lead = g.shape[:-1]
        g2 = g.reshape(-1, g.shape[-1])
        L = g2.shape[0]
        gc = g2[:, : N * n].reshape(L, N, n)
        Gb = g2[:, N * n : N * n + mu * N].reshape(L, mu, N)
        Gl = g2[:, N * n + mu * N :].reshape(L, mu, n)
        lam = np.empty_like(Gb)
        for a in range(mu):
            lam[:, a] = cho_solve(self._cho[a], Gb[:, a].T).T
        dt = np.swapaxes(lam, 1, 2)  # (L,N,m)
        H = lam[:, :, :, None] * self.alpha[None, :, None, :] * self._K[None]  # (L,m,N,N)
        Hs = H + H.mT
        dc = gc + np.einsum("lajk,ajkd->ljd", Hs, self._Delta)
        dl = Gl - np.einsum("lajk,ajkd->lad", H, self._sq)
        flat = np.concatenate([dc.reshape(L, -1), dt.reshape(L, -1), dl.reshape(L, -1)], axis=1)
        return flat.reshape(lead + (flat.shape[1],))

    # ------------------------------------------------------------------ evaluation
    def _prelim_eval(self, x):
        d = x[:, None, :] - self.centres[None]  # (B,N,n)
        q = np.einsum("bik,ak->bai", d**2, self.lam)  # (B,m,N)
        return np.einsum("bai,ai->ba", np.exp(-0.5 * q), self.alpha)

    def __call__(self, x, t=None) -> np.ndarray:
        """Deterministic control ``u_max * sigma(pi~(x))`` for ``x (n,)`` or ``(B,n)``."""
        x = np.asarray(x, dtype=np.float64)
        u = squash(self._prelim_eval(np.atleast_2d(x)), self.u_max)
        return u[0] if x.ndim == 1 else u

    def _prelim(self, m, s, derivatives: bool, params: bool = False):
        """Preliminary moments ``(Mp, Sp, Cp)``, their Jacobians w.r.t. ``(m, s)`` and (with
        ``params``) the core's compact derivatives w.r.t. the raw parameters."""
        r = se_moments(self._se, m[None], s[None], derivatives=derivatives, params=params)
        return r.M[0], r.S[0], r.C[0], None if r.d is None else r.d.at(0), r.p

    def _add_param_tangents(self, p, Mp, dM, dS, dC, c0: int) -> None:
        """Add the raw parameters' direct effect (compact derivatives ``p``) to the tangents
        ``dM (m,K)``, ``dS (m,m,K)``, ``dC (n,m,K)`` whose columns ``c0 ..`` are the raw
        parameters ``[centres, alpha, log_ell]``."""
        mu, (N, n) = self.control_dim, self.centres.shape
        oa, ol = c0 + N * n, c0 + N * n + mu * N
        for e in range(mu):
            be, le = slice(oa + e * N, oa + (e + 1) * N), slice(ol + e * n, ol + (e + 1) * n)
            dM[e, c0:oa] += p["M_X"][e].ravel()
            dM[e, be] += p["M_b"][e]
            dM[e, le] += p["M_l"][e]
            dC[:, e, c0:oa] += p["C_X"][e].transpose(1, 0, 2).reshape(n, N * n)
            dC[:, e, be] += p["C_b"][e].T
            dC[:, e, le] += p["C_l"][e]
        ia, ib = triu_pairs(mu)
        for k, (a, b) in enumerate(zip(ia, ib)):  # S = E[f f^T] - M M^T per output pair
            row = dS[a, a] if a == b else np.zeros(dS.shape[-1])
            row[c0:oa] += ((p["xa"][k] + p["xb"][k]).ravel()
                           - (p["M_X"][a] * Mp[b] + Mp[a] * p["M_X"][b]).ravel())
            row[oa + a * N: oa + (a + 1) * N] += p["ba"][k] - p["M_b"][a] * Mp[b]
            row[oa + b * N: oa + (b + 1) * N] += p["bb"][k] - Mp[a] * p["M_b"][b]
            row[ol + a * n: ol + (a + 1) * n] += p["la"][k] - p["M_l"][a] * Mp[b]
            row[ol + b * n: ol + (b + 1) * n] += p["lb"][k] - Mp[a] * p["M_l"][b]
            if a != b:
                dS[a, b] += row
                dS[b, a] += row

    def propagate(self, m, s, dm=None, ds=None, offset=None, param_col: int | None = 0):
        """Squashed control moments ``(Mu, Su, Cu = cov[x, u])`` for ``x ~ N(m, s)`` (eqs.
        2.40-2.47) and, given input tangents ``dm (n,K)``, ``ds (n,n,K)``, the output tangents
        ``(dMu, dSu, dCu)`` (``None`` without input tangents); the raw parameters' direct
        effect enters the tangent columns from ``param_col`` on (default 0, i.e.
        ``K = n_raw``; ``None``: not at all).  ``offset (m,)`` is added to the preliminary
        policy (PIREM's pre-squash superposition)."""
        tangents = dm is not None
        with_params = tangents and param_col is not None
        Mf, Sp, Cp, d, p = self._prelim(m, s, tangents, with_params)
        Mp = Mf if offset is None else Mf + offset
        if not tangents:
            Mu, Su, g, *_ = squash_with_gain(Mp, Sp, self.u_max)
            return Mu, Su, Cp * g[None, :], None, None, None
        dMp, dSp, dCp = d.push(dm, ds)
        if with_params:
            self._add_param_tangents(p, Mf, dMp, dSp, dCp, param_col)
        Mu, Su, g, dq, dgdm, dgds = squash_with_gain(Mp, Sp, self.u_max, derivatives=True)
        dMu, dSu, _ = dq.push(dMp, dSp)
        mu = Mu.size
        dg = dgdm @ dMp + dgds.reshape(mu, mu * mu) @ dSp.reshape(mu * mu, -1)
        return Mu, Su, Cp * g[None, :], dMu, dSu, dCp * g[None, :, None] + Cp[:, :, None] * dg[None]

    def moments(self, m, s, derivatives: bool = False, param_derivatives: bool = False):
        """``(M, S, C = cov[x, u])`` of the control for ``x ~ N(m, s)`` and, if asked, a
        :class:`~pirem.gaussian.Derivatives` w.r.t. ``(m, s)`` and ``get_params()``
        (:meth:`propagate` with the unit tangents of ``m``, ``s`` and the parameters)."""
        m = np.asarray(m, dtype=np.float64).reshape(-1)
        s = sym(np.asarray(s, dtype=np.float64))
        if not (derivatives or param_derivatives):
            return self.propagate(m, s)[:3]
        n = m.size
        K0 = n + n * n
        K = K0 + (self.n_raw if param_derivatives else 0)
        dm = np.zeros((n, K))
        dm[:, :n] = np.eye(n)
        ds = np.zeros((n, n, K))
        ds.reshape(n * n, K)[:, n:K0] = np.eye(n * n)
        M, S, C, dM, dS, dC = self.propagate(m, s, dm, ds, param_col=K0 if param_derivatives else None)
        split = [(x[..., :n], x[..., n:K0].reshape(x.shape[:-1] + (n, n)), x[..., K0:]) for x in (dM, dS, dC)]
        d = Derivatives(split[0][0], split[0][1], split[1][0], split[1][1], split[2][0], split[2][1])
        if param_derivatives:
            d.dMdp, d.dSdp, d.dCdp = (self.raw_to_flat(x[2]) for x in split)
        return M, S, C, d

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "centres": self.centres.tolist(),
            "targets": self.targets.tolist(),
            "log_ell": self.log_ell.tolist(),
            "u_max": self.u_max.tolist(),
            "sigma_pi2": self.sigma_pi2,
            **({} if self.active is None else {"active": self.active.astype(int).tolist()}),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "RBFPolicy":
        return cls(d["centres"], d["targets"], d["log_ell"], d["u_max"], d.get("sigma_pi2", 0.01), d.get("active"))


class TrigInputPolicy:
    """An :class:`RBFPolicy` that reads the angles of the state through their sin and cos
    instead of the raw angles, as the reference PILCO code's policy inputs (``poli``; the
    pendulum's ``[dtheta, sin theta, cos theta]``): ``u = pi(z)``, ``z = [x without its
    angles, sin x_i, cos x_i ..]``.  The policy is then periodic in every angle, so a
    pendulum that swings past upright meets the same policy at ``3 pi``.

    A Gaussian block: for ``x ~ N(m, s)`` the moments of ``y = [x, sin, cos]`` are exact
    (:func:`~pirem.features.augment_moments`), ``z`` (rows of ``y``) enters the RBF policy
    as a Gaussian, and ``cov[x, u] = cov[x, z] cov[z]^{-1} cov[z, u]`` (the reference code's
    chaining of cross-covariances, exact where ``z`` is linear in ``x``; a Cholesky solve).
    The parameters are the inner policy's (``get_params``, ``n_raw``, ``raw_to_flat``).
    """

    kind = "trig_rbf"

    def __init__(self, inner: RBFPolicy, state_dim: int, angle_idx):
        self.inner = inner
        self.angle_idx = tuple(int(i) for i in angle_idx)
        self._n = int(state_dim)
        self.inputs = self.input_rows(self._n, self.angle_idx)
        if inner.state_dim != self.inputs.size:
            raise ValueError(f"the inner policy reads {inner.state_dim} inputs, the features are {self.inputs.size}")
        self._zz = np.ix_(self.inputs, self.inputs)

    @staticmethod
    def input_rows(n: int, angle_idx) -> np.ndarray:
        """Rows ``z`` of the augmented state ``y = [x, sin, cos ..]`` the policy reads: the
        non-angle states, then each angle's sin and cos."""
        angles = tuple(angle_idx)
        return np.r_[[i for i in range(n) if i not in angles], n + np.arange(2 * len(angles))].astype(int)

    @classmethod
    def features(cls, x, angle_idx) -> np.ndarray:
        """The policy inputs ``z`` of states ``x (..., n)``."""
        x = np.asarray(x, dtype=np.float64)
        # C order, as the states themselves: a column-gathered copy would be Fortran-ordered,
        # and numpy's reductions over it (the initial length-scales) round differently
        return np.ascontiguousarray(augment(x, angle_idx)[..., cls.input_rows(x.shape[-1], angle_idx)])

    # the inner policy's parameters
    state_dim = property(lambda self: self._n)
    control_dim = property(lambda self: self.inner.control_dim)
    n_raw = property(lambda self: self.inner.n_raw)
    u_max = property(lambda self: self.inner.u_max)
    log_ell = property(lambda self: self.inner.log_ell)

    def get_params(self) -> np.ndarray:
        return self.inner.get_params()

    def set_params(self, theta) -> None:
        self.inner.set_params(theta)

    def raw_to_flat(self, g: np.ndarray) -> np.ndarray:
        return self.inner.raw_to_flat(g)

    def fixed_params(self) -> np.ndarray | None:
        return self.inner.fixed_params()

    def __call__(self, x, t=None) -> np.ndarray:
        """Deterministic control for ``x (n,)`` or ``(B,n)``."""
        return self.inner(self.features(x, self.angle_idx))

    def propagate(self, m, s, dm=None, ds=None, offset=None, param_col: int | None = 0):
        """``(Mu, Su, Cu = cov[x, u])`` for ``x ~ N(m, s)`` and their tangents (as
        :meth:`RBFPolicy.propagate`)."""
        n = self._n
        if dm is None:
            My, Sy, _ = augment_moments(m, s, self.angle_idx)
            dMy = dSy = None
        else:
            My, Sy, _, d = augment_moments(m, s, self.angle_idx, derivatives=True, cross=False)
            dMy, dSy, _ = d.push(dm, ds)
        Mu, Su, Cy, dMu, dSu, dCy = self.propagate_features(My, Sy, dMy, dSy, offset, param_col)
        return Mu, Su, Cy[:n], dMu, dSu, None if dCy is None else dCy[:n]

    def propagate_features(self, My, Sy, dMy=None, dSy=None, offset=None, param_col: int | None = 0):
        """The same from the Gaussian of the augmented state ``y = [x, sin, cos ..]``
        (:func:`~pirem.features.augment_moments`, with tangents): ``(Mu, Su, cov[y, u])``,
        ``cov[y, u] = cov[y, z] cov[z]^{-1} cov[z, u]``, so that the belief step needs one
        trig block for the policy and the GP input."""
        zi = self.inputs
        Sz = Sy[self._zz]
        tangents = dMy is not None
        dmz, dsz = (dMy[zi], dSy[zi][:, zi]) if tangents else (None, None)
        Mu, Su, Cz, dMu, dSu, dCz = self.inner.propagate(My[zi], Sz, dmz, dsz, offset, param_col)
        # no finiteness check: a non-finite belief gives a non-finite cost (or LinAlgError),
        # which the policy search counts as a failed evaluation
        cf = _cholesky_lower(Sz)
        A = _cholesky_solve(cf, Cz)  # cov[z]^{-1} cov[z, u]
        Syz = Sy[:, zi]
        Cy = Syz @ A
        if not tangents:
            return Mu, Su, Cy, None, None, None
        rhs = dCz - np.einsum("ijk,jm->imk", dsz, A)
        dA = _cholesky_solve(cf, rhs.reshape(zi.size, -1)).reshape(rhs.shape)
        dCy = np.einsum("ijk,jm->imk", dSy[:, zi], A) + np.einsum("ij,jmk->imk", Syz, dA)
        return Mu, Su, Cy, dMu, dSu, dCy

    moments = RBFPolicy.moments  # the same unit-tangent construction over this propagate

    def to_dict(self) -> dict:
        return {"kind": self.kind, "inner": self.inner.to_dict(), "state_dim": self._n,
                "angle_idx": list(self.angle_idx)}

    @classmethod
    def from_dict(cls, d: dict) -> "TrigInputPolicy":
        return cls(RBFPolicy.from_dict(d["inner"]), d["state_dim"], d["angle_idx"])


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
