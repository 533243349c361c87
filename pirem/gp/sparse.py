"""FITC sparse GP with learned pseudo-inputs (eqs. 2.51-2.57; Snelson & Ghahramani 2006).

Per output ``e``: ``K_M = k(Xbar, Xbar)``, ``K_NM = k(X, Xbar)``,
``Lambda = diag(K_NN - K_NM K_M^{-1} K_MN)`` and the marginal likelihood
``N(y | 0, K_NM K_M^{-1} K_MN + Lambda + sigma^2 I)`` (eq. 2.57).

Numerics (all ``O(N M^2)``): ``L_M = chol(K_M [+ jitter I])``, ``V = L_M^{-1} K_MN``,
``Gamma = Lambda + sigma^2 I`` and the well-conditioned ``A = I + V Gamma^{-1} V^T``
(eigenvalues >= 1), so that ``Q_M = K_M + K_MN Gamma^{-1} K_NM = L_M A L_M^T``.
Jitter on ``K_M`` is added only when the Cholesky fails or a squared pivot falls
below ``1e-10 * sigma_f^2`` (pseudo-inputs numerically coincide).  ``Lambda`` is
clipped at 0 against round-off.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import cho_solve, solve_triangular

from .exact import (
    LOG_2PI,
    ExactGP,
    GPBase,
    GPError,
    GPFitOptions,
    _FAIL_VALUE,
    _check_query,
    _readonly,
    _run_lbfgs,
    cholesky_jitter,
    data_scales,
    fit_record,
    fix_inactive,
    guarded_objective,
    hyp_bounds,
    hyp_penalty,
    init_log_hyp_from_data,
    run_record,
    validate_active,
    validate_data,
    validate_log_hyp,
)
from .kernel import se_kernel, split_log_hyp

__all__ = ["SparseFitOptions", "SparseGP", "fitc_nlml"]

KM_MIN_PIVOT = 1e-10  # relative squared-pivot threshold for K_M (see module doc)


def validate_inducing(inducing, D: int, E: int) -> np.ndarray:
    """Pseudo-inputs ``(M, D)`` (shared) or ``(E, M, D)`` (per output)."""
    try:
        U = np.array(inducing, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GPError(f"inducing inputs must be a numeric array: {exc}") from None
    if not ((U.ndim == 2 and U.shape[1] == D) or (U.ndim == 3 and U.shape[0] == E and U.shape[2] == D)):
        raise GPError(f"inducing inputs must have shape (M, {D}) or ({E}, M, {D}), got {U.shape}")
    if U.shape[-2] < 1:
        raise GPError("need at least one inducing input")
    if not np.all(np.isfinite(U)):
        raise GPError("inducing inputs contain NaN or inf")
    return U


def _fitc_factor(X, Y, log_hyp, U):
    """Shared FITC quantities for likelihood, gradient and prediction."""
    ll, lsf, lsn = split_log_hyp(log_hyp)
    N = X.shape[0]
    sf2, sn2 = np.exp(2.0 * lsf), np.exp(2.0 * lsn)
    Kmm_raw = se_kernel(U, U, ll, lsf)  # (E, M, M)
    M = Kmm_raw.shape[-1]
    Lm, jitter = cholesky_jitter(Kmm_raw, "inducing kernel matrix K_M", min_pivot=KM_MIN_PIVOT)
    Kmn = se_kernel(U, X, ll, lsf)  # (E, M, N)
    V = solve_triangular(Lm, Kmn, lower=True)  # L_M^{-1} K_MN
    lam = np.maximum(sf2[:, None] - np.sum(V * V, axis=1), 0.0)  # (E, N), eq. 2.53
    G = lam + sn2[:, None]
    Vg = V / G[:, None, :]
    A = np.eye(M) + Vg @ np.swapaxes(V, 1, 2)
    La, _ = cholesky_jitter(A, "FITC matrix I + V Gamma^{-1} V^T")
    y = Y.T
    b = np.einsum("emn,en->em", Vg, y)
    c = solve_triangular(La, b[:, :, None], lower=True)[:, :, 0]
    logdet = np.sum(np.log(G), axis=1) + 2.0 * np.sum(
        np.log(np.diagonal(La, axis1=-2, axis2=-1)), axis=1
    )
    quad = np.sum(y * y / G, axis=1) - np.sum(c * c, axis=1)
    nlml = 0.5 * (quad + logdet + N * LOG_2PI)
    a = solve_triangular(La, c[:, :, None], lower=True, trans="T")[:, :, 0]  # A^{-1} b
    return dict(ll=ll, lsf=lsf, sf2=sf2, sn2=sn2, Kmm_raw=Kmm_raw, Lm=Lm, jitter=jitter,
                Kmn=Kmn, V=V, G=G, Vg=Vg, La=La, y=y, a=a, nlml=nlml)


def fitc_nlml(X, Y, log_hyp, U):
    """FITC negative log marginal likelihood per output ``(E,)`` (eq. 2.57) and its
    analytic gradients w.r.t. ``log_hyp`` ``(E, D+2)`` and the pseudo-inputs
    ``(E, M, D)`` (for shared pseudo-inputs sum the latter over ``E``).

    With ``P = (Sigma^{-1} - alpha alpha^T)/2`` and ``P~ = P - diag(P)``, the adjoints
    are ``dL/dK_NM = 2 P~ K_NM K_M^{-1}``, ``dL/dK_M = -K_M^{-1} K_MN P~ K_NM K_M^{-1}``,
    ``dL/ddiag(K_NN) = diag(P)`` and ``dL/dsigma^2 = tr P``; they are chained through
    the SE kernel.  Cost ``O(N M^2)`` per output.
    """
    F = _fitc_factor(X, Y, log_hyp, U)
    ll, sf2, sn2 = F["ll"], F["sf2"], F["sn2"]
    V, G, Vg, La, Lm, y, a = F["V"], F["G"], F["Vg"], F["La"], F["Lm"], F["y"], F["a"]
    E, N = y.shape
    Ub = np.broadcast_to(U, (E,) + U.shape[-2:]) if U.ndim == 2 else U
    alpha = (y - np.einsum("emn,em->en", V, a)) / G  # Sigma^{-1} y
    T = solve_triangular(La, Vg, lower=True)  # Sigma^{-1} = Gamma^{-1} - T^T T
    diagP = 0.5 * (1.0 / G - np.sum(T * T, axis=1) - alpha * alpha)
    trP = np.sum(diagP, axis=1)
    Z = solve_triangular(Lm, V, lower=True, trans="T")  # K_M^{-1} K_MN  (E, M, N)
    Zt = np.swapaxes(Z, 1, 2)  # (E, N, M)
    SZ = Zt / G[:, :, None] - np.swapaxes(T, 1, 2) @ (T @ Zt)  # Sigma^{-1} Z^T
    PZ = 0.5 * (SZ - alpha[:, :, None] * np.einsum("en,enm->em", alpha, Zt)[:, None, :])
    PtZ = PZ - diagP[:, :, None] * Zt
    Bnm = 2.0 * PtZ  # adjoint of K_NM
    Bmm = -(Z @ PtZ)
    Bmm = 0.5 * (Bmm + np.swapaxes(Bmm, 1, 2))  # adjoint of K_M
    Cnm = Bnm * np.swapaxes(F["Kmn"], 1, 2)  # (E, N, M)
    Cmm = Bmm * F["Kmm_raw"]  # (E, M, M)

    inv_ell = np.exp(-ll)  # (E, D)
    Xs = X[None, :, :] * inv_ell[:, None, :]
    Us = Ub * inv_ell[:, None, :]
    rn, cm = np.sum(Cnm, axis=2), np.sum(Cnm, axis=1)  # (E, N), (E, M)
    rmm = np.sum(Cmm, axis=2)
    g_ell = (
        np.einsum("end,en->ed", Xs**2, rn)
        + np.einsum("emd,em->ed", Us**2, cm)
        - 2.0 * np.einsum("end,end->ed", Xs, Cnm @ Us)
        + 2.0 * np.einsum("emd,em->ed", Us**2, rmm)
        - 2.0 * np.einsum("emd,emd->ed", Us, Cmm @ Us)
    )
    g_sf = 2.0 * (np.sum(Cnm, axis=(1, 2)) + np.sum(Cmm, axis=(1, 2)) + sf2 * np.sum(diagP, axis=1))
    g_sn = 2.0 * sn2 * trP
    inv_ell2 = (inv_ell**2)[:, None, :]
    g_U = (
        np.swapaxes(Cnm, 1, 2) @ X[None, :, :] - cm[:, :, None] * Ub
        + 2.0 * (Cmm @ Ub - rmm[:, :, None] * Ub)
    ) * inv_ell2
    return F["nlml"], np.column_stack([g_ell, g_sf, g_sn]), g_U, F["jitter"]


@dataclass(frozen=True)
class SparseFitOptions(GPFitOptions):
    """Options of :meth:`SparseGP.fit`: those of :class:`~pirem.gp.exact.GPFitOptions` with
    other defaults for three of them, and the pseudo-inputs' and data subsets'.

    ===============  =======  =============================================================
    option           default  meaning
    ===============  =======  =============================================================
    restarts         1        further starts (new pseudo-inputs, perturbed hyperparameters)
    max_iter         500      L-BFGS-B iterations per start
    ls_max, snr_max  100, 500 ``hypCurb`` scales, as for the exact GP
    perturb          0.3      std of the log-space perturbation of the hyperparameters
    shared_inducing  True     one set of pseudo-inputs ``(M, D)`` for all outputs, else ``(E, M, D)``
    n_subset         256      the start's exact GP is fitted on at most this many points
    fit_points       None     the optimisation sees at most this many points (None: all)
    ===============  =======  =============================================================
    """

    restarts: int = 1
    max_iter: int = 500
    perturb: float = 0.3
    shared_inducing: bool = True
    n_subset: int = 256
    fit_points: int | None = None


def _fit_subset(X: np.ndarray, Y: np.ndarray, fit_points: int | None, rng: np.random.Generator):
    """The data the optimisation sees: at most ``fit_points`` rows drawn at random, in order."""
    if fit_points is not None and fit_points < 1:
        raise GPError(f"fit_points must be >= 1, got {fit_points}")
    if fit_points is not None and X.shape[0] > fit_points:
        keep = np.sort(rng.choice(X.shape[0], size=int(fit_points), replace=False))
        return X[keep], Y[keep]
    return X, Y


def _start_log_hyp(X, Y, rng, opt: SparseFitOptions, init_log_hyp, active):
    """Start 0 of the hyperparameters and their bounds ``(h0, lo, hi)``, each ``(E, D+2)``:
    ``init_log_hyp``, else an :class:`ExactGP` fit on at most ``n_subset`` points (the data
    initialisation where that subset's fit fails)."""
    N, D = X.shape
    lo_h, hi_h = hyp_bounds(X, Y)
    exact = GPFitOptions(restarts=0, max_iter=150, ls_max=opt.ls_max, snr_max=opt.snr_max)
    if init_log_hyp is not None:
        h0 = validate_log_hyp(init_log_hyp, D, Y.shape[1])
    elif N > opt.n_subset:
        sub = rng.choice(N, size=opt.n_subset, replace=False)
        try:
            h0 = np.array(ExactGP.fit(X[sub], Y[sub], rng, exact, active=active).log_hyp)
        except GPError:
            h0 = init_log_hyp_from_data(X, Y)
    else:
        h0 = np.array(ExactGP.fit(X, Y, rng, exact, active=active).log_hyp)
    h0, lo_h, hi_h = fix_inactive(h0, lo_h, hi_h, X, Y, active)
    return np.clip(h0, lo_h, hi_h), lo_h, hi_h


def _random_inducing(X: np.ndarray, M: int, E: int, shared: bool, rng: np.random.Generator) -> np.ndarray:
    """Pseudo-inputs drawn from the data rows: ``(M, D)`` shared, else ``(E, M, D)``."""
    N = X.shape[0]
    if shared:
        return X[rng.choice(N, size=M, replace=False)]
    return np.stack([X[rng.choice(N, size=M, replace=False)] for _ in range(E)])


@dataclass(frozen=True)
class _FITCObjective:
    """The penalised FITC NLML (eq. 2.57 plus ``hypCurb``) and its gradient over one vector:
    the log-hyperparameters ``(E, D+2)``, then the pseudo-inputs standardised by the input
    mean ``mx`` and std ``sx``."""

    X: np.ndarray
    Y: np.ndarray
    ushape: tuple[int, ...]
    sx: np.ndarray
    mx: np.ndarray
    opt: SparseFitOptions
    active: np.ndarray | None

    @property
    def n_hyp(self) -> int:
        return self.Y.shape[1] * (self.X.shape[1] + 2)

    def pack(self, log_hyp: np.ndarray, inducing: np.ndarray) -> np.ndarray:
        return np.concatenate([log_hyp.ravel(), ((inducing - self.mx) / self.sx).ravel()])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nh = self.n_hyp
        return x[:nh].reshape(self.Y.shape[1], self.X.shape[1] + 2), x[nh:].reshape(self.ushape) * self.sx + self.mx

    def bounds(self, lo_h: np.ndarray, hi_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """L-BFGS-B bounds: the hyperparameters' boxes, the pseudo-inputs unbounded."""
        free = int(np.prod(self.ushape))
        return (np.concatenate([lo_h.ravel(), np.full(free, -np.inf)]),
                np.concatenate([hi_h.ravel(), np.full(free, np.inf)]))

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        h, U = self.unpack(x)
        f, gh, gU, _ = fitc_nlml(self.X, self.Y, h, U)
        pf, pg = hyp_penalty(h, np.log(self.sx), self.opt.ls_max, self.opt.snr_max, self.active)
        if self.opt.shared_inducing:
            gU = np.sum(gU, axis=0)
        return float(np.sum(f + pf)), np.concatenate([(gh + pg).ravel(), (gU * self.sx).ravel()])


class SparseGP(GPBase):
    """FITC GP per output with pseudo-inputs (eqs. 2.51-2.57).

    Prediction contract (same as :class:`~pirem.gp.exact.ExactGP`):
    ``support`` = pseudo-inputs ``(E, M, D)``,
    ``beta = Q_M^{-1} K_MN (Lambda + sigma^2 I)^{-1} y`` ``(E, M)`` (eq. 2.56) and
    ``W = K_M^{-1} - Q_M^{-1}`` ``(E, M, M)``, so that
    ``mean = k_*^T beta`` and ``var = sf^2 - k_*^T W k_*`` (latent, no noise).
    """

    kind = "sparse"

    def __init__(self, X, Y, log_hyp, inducing, _fit_info: dict | None = None):
        X, Y = validate_data(X, Y)
        N, D = X.shape
        E = Y.shape[1]
        log_hyp = validate_log_hyp(log_hyp, D, E)
        U = validate_inducing(inducing, D, E)
        self._X, self._Y, self._log_hyp, self._U = X, Y, log_hyp, U
        F = _fitc_factor(X, Y, log_hyp, U)
        self._Lm, self._La, self._nlml, self.jitter = F["Lm"], F["La"], F["nlml"], F["jitter"]
        # beta = Q_M^{-1} K_MN Gamma^{-1} y = L_M^{-T} A^{-1} V Gamma^{-1} y (eq. 2.56)
        self._beta = solve_triangular(self._Lm, F["a"][:, :, None], lower=True, trans="T")[:, :, 0]
        # W = K_M^{-1} - Q_M^{-1} = L_M^{-T} (I - A^{-1}) L_M^{-1}, formed once per fit
        # by triangular solves against I (no explicit inverse routine) because every
        # moment-matching call needs tr(W Q).
        M = U.shape[-2]
        S = np.eye(M) - cho_solve((self._La, True), np.broadcast_to(np.eye(M), self._La.shape))
        Y1 = solve_triangular(self._Lm, S, lower=True, trans="T")  # L_M^{-T} S
        W = np.swapaxes(solve_triangular(self._Lm, np.swapaxes(Y1, 1, 2), lower=True, trans="T"), 1, 2)
        self._W = 0.5 * (W + np.swapaxes(W, 1, 2))
        self.fit_info = _fit_info

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_log_hyp(cls, X, Y, log_hyp, inducing) -> "SparseGP":
        """FITC GP with given log-hyperparameters ``(E, D+2)`` and pseudo-inputs
        ``(M, D)`` (shared) or ``(E, M, D)``."""
        return cls(X, Y, log_hyp, inducing)

    @classmethod
    def fit(cls, X, Y, n_inducing: int, rng: np.random.Generator, options: SparseFitOptions | None = None, *,
            init_log_hyp=None, init_inducing=None, active=None, **overrides) -> "SparseGP":
        """Joint L-BFGS-B optimisation of log-hyperparameters and pseudo-inputs
        on the penalised FITC NLML (eq. 2.57) with analytic gradients.

        Hyperparameters start from ``init_log_hyp`` or from an :class:`ExactGP`
        fit on a random subset of ``n_subset`` points; pseudo-inputs start from
        ``init_inducing`` or a random subset of the data (``n_inducing`` is capped
        at N).  Each of the ``restarts`` further starts draws a new subset and
        perturbs the hyperparameters by ``N(0, perturb^2)``; the best is kept.
        Pseudo-inputs are optimised in coordinates standardised by the input
        mean and std.  ``active (E, D)`` restricts each output to a subset of the inputs
        (:func:`pirem.gp.exact.fix_inactive`).  With ``fit_points`` the optimisation sees
        at most that many data points drawn at random (its cost stops growing with N)
        and the returned predictor conditions on all of them.  ``options``
        (:class:`SparseFitOptions`), with any of its fields overridden by keyword.
        """
        opt = replace(options or SparseFitOptions(), **overrides)
        X_all, Y_all = validate_data(X, Y)
        X, Y = _fit_subset(X_all, Y_all, opt.fit_points, rng)
        N, D = X.shape
        E = Y.shape[1]
        active = validate_active(active, D, E)
        M = int(n_inducing)
        if M < 1:
            raise GPError(f"n_inducing must be >= 1, got {n_inducing}")
        M = min(M, N)
        h0, lo_h, hi_h = _start_log_hyp(X, Y, rng, opt, init_log_hyp, active)
        objective = _FITCObjective(X, Y, (M, D) if opt.shared_inducing else (E, M, D), data_scales(X, Y)[0],
                                   np.mean(X, axis=0), opt, active)
        if init_inducing is not None:
            U_init = validate_inducing(init_inducing, D, E)
            if U_init.shape != objective.ushape:
                raise GPError(f"init_inducing must have shape {objective.ushape}, got {U_init.shape}")
        lo, hi = objective.bounds(lo_h, hi_h)
        fun = guarded_objective(objective)
        best, runs = None, []
        for r in range(int(opt.restarts) + 1):
            if r == 0 and init_inducing is not None:
                U0 = U_init
            else:
                U0 = _random_inducing(X, M, E, opt.shared_inducing, rng)
            hs = h0 if r == 0 else h0 + opt.perturb * rng.standard_normal(h0.shape)
            res = _run_lbfgs(fun, objective.pack(np.clip(hs, lo_h, hi_h), U0), lo, hi, opt.max_iter)
            f = fun(res.x)[0]
            runs.append(run_record(f, res))
            if f < _FAIL_VALUE and (best is None or f < best[0]):
                best = (f, res.x)
        if best is None:
            raise GPError("FITC fit failed: no restart gave a factorisable kernel matrix")
        h, U = objective.unpack(best[1])
        info = fit_record(opt, runs, float(best[0]), active, shared_inducing=bool(opt.shared_inducing),
                          fit_points=int(N))
        return cls(X_all, Y_all, h, U, _fit_info=info)

    # ---------------------------------------------------------------- contract
    @property
    def support(self) -> np.ndarray:
        """Pseudo-inputs as ``(E, M, D)`` (read-only)."""
        if self._U.ndim == 2:
            return np.broadcast_to(self._U, (self.output_dim,) + self._U.shape)
        return _readonly(self._U)

    @property
    def inducing(self) -> np.ndarray:
        """Pseudo-inputs as given/learned: ``(M, D)`` shared or ``(E, M, D)``."""
        return _readonly(self._U)

    @property
    def n_inducing(self) -> int:
        return int(self._U.shape[-2])

    # ---------------------------------------------------------------- evaluation
    def predict(self, Xs) -> tuple[np.ndarray, np.ndarray]:
        """Latent FITC mean and variance (eq. 2.56 without sigma^2) at ``Xs (B, D)``:
        ``(B, E)`` each; variance clipped at 0."""
        Xs = _check_query(Xs, self.input_dim)
        ll, lsf, _ = split_log_hyp(self._log_hyp)
        ks = se_kernel(self._U, Xs, ll, lsf)  # (E, M, B)
        mean = np.einsum("em,emb->be", self._beta, ks)
        v = solve_triangular(self._Lm, ks, lower=True)
        w = solve_triangular(self._La, v, lower=True)
        var = np.exp(2.0 * lsf)[None, :] - (np.sum(v * v, axis=1) - np.sum(w * w, axis=1)).T
        return mean, np.maximum(var, 0.0)

    def to_snapshot(self) -> dict:
        """JSON-friendly summary including the pseudo-inputs (no training data)."""
        return {**super().to_snapshot(), "n_inducing": self.n_inducing,
                "shared_inducing": bool(self._U.ndim == 2), "inducing": self._U.tolist()}

    def __repr__(self) -> str:
        return (f"SparseGP(n_data={self.n_data}, n_inducing={self.n_inducing}, "
                f"input_dim={self.input_dim}, output_dim={self.output_dim}, "
                f"nlml={self.neg_log_marginal_likelihood():.4g})")
