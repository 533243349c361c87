"""Exact multi-output GP regression with evidence maximisation (eqs. 2.16-2.19).

One independent GP per output dimension ``e`` (conditionally independent GPs,
thesis 2.2.1), all outputs handled together in batched ``(E, ...)`` arrays.
Hyperparameters follow PILCO's ordering ``log_hyp[e] = [log l_1 .. log l_D,
log sigma_f, log sigma_n]``.

Degenerate-solution guards used by :meth:`ExactGP.fit` (and by the sparse fit):

* PILCO's ``hypCurb`` penalty added to the negative log marginal likelihood,
  ``sum_d ((log l_d - log std(x_d)) / log ls_max)^30
  + ((log sigma_f - log sigma_n) / log snr_max)^30`` with ``ls_max = 100`` and
  ``snr_max = 500``: length-scales more than ~100 input standard deviations
  away from the data scale and signal-to-noise ratios above ~500 are penalised
  steeply.
* L-BFGS-B box bounds on every log-hyperparameter (see :func:`hyp_bounds`),
  including the noise floor ``sigma_n >= 1e-6 * std(y_e)``.
* Per-output input subsets (``active (E, D)``, the reference PILCO code's per-output
  input lists): an input an output does not use gets the fixed length-scale
  ``IGNORED_SCALE * std(x_d)``, is not optimised and not penalised, so its kernel factor
  is 1 to rounding and the output's GP is the GP on its active inputs.
* Jitter only when a Cholesky factorisation fails: ``jitter * I`` is added with
  ``jitter`` growing by 10x from ``1e-9 * mean(diag K)`` to ``1e-2 * mean(diag K)``;
  the value used is kept per output in ``gp.jitter`` and in the snapshot.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.linalg.lapack import dpotri
from scipy.optimize import minimize

from .kernel import se_kernel, split_log_hyp

__all__ = ["ExactGP", "GPError", "GPFitOptions", "exact_nlml", "hyp_penalty", "hyp_bounds", "validate_active", "fix_inactive",
           "pin_inactive"]

LOG_2PI = float(np.log(2.0 * np.pi))
NOISE_FLOOR_REL = 1e-6  # sigma_n >= NOISE_FLOOR_REL * std(y_e)
JITTER_START = 1e-9  # first jitter, relative to mean(diag K)
JITTER_MAX = 1e-2  # largest jitter tried, relative to mean(diag K)
PENALTY_POWER = 30
_FAIL_VALUE = 1e25  # objective value returned to L-BFGS-B where K cannot be factorised
IGNORED_SCALE = 1e8  # length-scale of an inactive input, relative to std(x_d): kernel factor 1 - O(1e-16)


class GPError(ValueError):
    """Invalid GP data or hyperparameters, or a kernel matrix that cannot be
    factorised even with jitter."""


# --------------------------------------------------------------------------- helpers


def _bad_rows(A: np.ndarray) -> str:
    rows = np.flatnonzero(~np.all(np.isfinite(A.reshape(A.shape[0], -1)), axis=1))
    shown = ", ".join(str(r) for r in rows[:5])
    return f"{shown}{', ...' if rows.size > 5 else ''} ({rows.size} rows)"


def validate_data(X: Any, Y: Any) -> tuple[np.ndarray, np.ndarray]:
    """Check training data; return float64 ``X (N, D)``, ``Y (N, E)``.

    A 1-d ``Y`` is read as a single output ``(N, 1)``.
    """
    try:
        X = np.array(X, dtype=np.float64)
        Y = np.array(Y, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GPError(f"GP data must be numeric arrays: {exc}") from None
    if Y.ndim == 1:
        Y = Y[:, None]
    if X.ndim != 2:
        raise GPError(f"X must be a 2-d array (N, D), got shape {X.shape}")
    if Y.ndim != 2:
        raise GPError(f"Y must be a 2-d array (N, E), got shape {Y.shape}")
    if X.shape[0] != Y.shape[0]:
        raise GPError(f"X and Y have different numbers of rows: X {X.shape}, Y {Y.shape}")
    if X.shape[0] < 1 or X.shape[1] < 1 or Y.shape[1] < 1:
        raise GPError(f"GP data must be non-empty: X {X.shape}, Y {Y.shape}")
    if not np.all(np.isfinite(X)):
        raise GPError(f"X contains NaN or inf at rows {_bad_rows(X)}")
    if not np.all(np.isfinite(Y)):
        raise GPError(f"Y contains NaN or inf at rows {_bad_rows(Y)}")
    return X, Y


def validate_log_hyp(log_hyp: Any, D: int, E: int) -> np.ndarray:
    """Check ``log_hyp`` has shape ``(E, D+2)`` and finite entries."""
    try:
        log_hyp = np.array(log_hyp, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GPError(f"log_hyp must be a numeric array: {exc}") from None
    if log_hyp.ndim == 1 and E == 1:
        log_hyp = log_hyp[None, :]
    if log_hyp.shape != (E, D + 2):
        raise GPError(
            f"log_hyp must have shape (E, D+2) = ({E}, {D + 2}) "
            f"[log l_1..log l_D, log sf, log sn], got {log_hyp.shape}"
        )
    if not np.all(np.isfinite(log_hyp)):
        raise GPError(f"log_hyp contains NaN or inf in outputs {_bad_rows(log_hyp)}")
    return log_hyp


def cholesky_jitter(
    K: np.ndarray, what: str = "kernel matrix", min_pivot: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Batched Cholesky ``K[e] + jitter[e] I = L[e] L[e]^T`` of ``K (E, P, P)``.

    Jitter is used only where the plain factorisation fails (or, if
    ``min_pivot`` is given, where a squared pivot of ``L`` falls below
    ``min_pivot * mean(diag K)``, i.e. the matrix is numerically singular); it
    grows geometrically from ``1e-9 * mean(diag K)``.  Raises :class:`GPError`
    naming the output dimension if even ``1e-2 * mean(diag K)`` fails.
    """
    E, P = K.shape[0], K.shape[-1]
    if not np.all(np.isfinite(K)):
        e = int(np.flatnonzero(~np.all(np.isfinite(K.reshape(E, -1)), axis=1))[0])
        raise GPError(
            f"output dimension {e}: {what} has non-finite entries "
            "(hyperparameters overflow?); cannot factorise"
        )
    eye = np.eye(P)
    scale = np.maximum(np.mean(np.diagonal(K, axis1=-2, axis2=-1), axis=-1), 1e-300)

    def ok(L: np.ndarray, e_scale: np.ndarray) -> np.ndarray:
        if min_pivot is None:
            return np.ones(L.shape[:-2], dtype=bool)
        piv = np.diagonal(L, axis1=-2, axis2=-1)
        return np.min(piv * piv, axis=-1) >= min_pivot * e_scale

    jitter = np.zeros(E)
    try:
        L = np.linalg.cholesky(K)
        good = ok(L, scale) & np.all(np.isfinite(L.reshape(E, -1)), axis=1)
        if np.all(good):
            return L, jitter
    except np.linalg.LinAlgError:
        L = np.zeros_like(K)
        good = np.zeros(E, dtype=bool)
    # rare path: refactorise only the failed outputs with growing jitter
    for e in np.flatnonzero(~good):
        j = JITTER_START * scale[e]
        while True:
            try:
                Le = np.linalg.cholesky(K[e] + j * eye)
                if np.all(np.isfinite(Le)) and ok(Le, scale[e]):
                    break
            except np.linalg.LinAlgError:
                pass
            j *= 10.0
            if j > JITTER_MAX * scale[e] * (1 + 1e-9):
                raise GPError(
                    f"output dimension {e}: {what} is not positive definite even with "
                    f"jitter {JITTER_MAX:g} * mean(diag) = {JITTER_MAX * scale[e]:.3g}"
                )
        L[e] = Le
        jitter[e] = j
    return L, jitter


def chol_inverse(L: np.ndarray) -> np.ndarray:
    """``(L L^T)^{-1}`` for a batch of lower Cholesky factors ``(E, P, P)``.

    Uses LAPACK ``potri`` (inverse from the Cholesky factor, ``2P^3/3`` flops,
    3-4x cheaper than ``cho_solve`` against the identity); needed by the NLML
    gradient ``tr((Ky^{-1} - alpha alpha^T) dK)``.
    """
    out = np.empty_like(L)
    for e in range(L.shape[0]):  # one LAPACK call per output
        inv, info = dpotri(L[e], lower=1)
        if info != 0:
            raise GPError(f"output dimension {e}: Cholesky factor is singular (potri info {info})")
        out[e] = np.tril(inv) + np.tril(inv, -1).T
    return out


def data_scales(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Input std ``(D,)`` and target std ``(E,)``, zeros replaced by 1."""
    sx = np.std(X, axis=0)
    sy = np.std(Y, axis=0)
    return np.where(sx > 1e-12, sx, 1.0), np.where(sy > 1e-12, sy, 1.0)


def init_log_hyp_from_data(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Data-driven start: ``l_d = std(x_d)``, ``sf = std(y_e)``, ``sn = sf / 10``."""
    sx, sy = data_scales(X, Y)
    E = Y.shape[1]
    return np.column_stack(
        [np.tile(np.log(sx), (E, 1)), np.log(sy), np.log(sy / 10.0)]
    )


def hyp_bounds(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds ``(lower, upper)`` of shape ``(E, D+2)`` on log-hyperparameters.

    ``l_d in [std(x_d) / 1e3, std(x_d) * 1e4]``, ``sf in [1e-6, 1e3] * std(y_e)``,
    ``sn in [1e-6, 1e3] * std(y_e)`` (the lower noise bound is the noise floor).
    """
    sx, sy = data_scales(X, Y)
    E = Y.shape[1]
    lsx, lsy = np.tile(np.log(sx), (E, 1)), np.log(sy)[:, None]
    floor = np.log(NOISE_FLOOR_REL)
    lo = np.hstack([lsx - np.log(1e3), lsy + floor, lsy + floor])
    hi = np.hstack([lsx + np.log(1e4), lsy + np.log(1e3), lsy + np.log(1e3)])
    return lo, hi


def validate_active(active: Any, D: int, E: int) -> np.ndarray | None:
    """Check a per-output input mask ``(E, D)`` (None: every output uses every input)."""
    if active is None:
        return None
    mask = np.asarray(active, dtype=bool)
    if mask.shape != (E, D):
        raise GPError(f"active input mask must have shape (E, D) = ({E}, {D}), got {mask.shape}")
    if not np.all(mask.any(axis=1)):
        raise GPError(f"outputs {np.flatnonzero(~mask.any(axis=1)).tolist()} have no active input")
    return mask


def pin_inactive(log_ell: np.ndarray, active, scale: np.ndarray) -> np.ndarray:
    """``log_ell (E, D)`` with the entries of inactive inputs (``~active``) at
    ``log(IGNORED_SCALE scale_d)`` (``scale (D,)``: the inputs' spread), where their SE factor
    is 1 to rounding; the GP's inactive inputs and the RBF policy's unread states."""
    out = np.array(log_ell, dtype=np.float64)
    if active is None:
        return out
    fixed = np.broadcast_to(np.log(IGNORED_SCALE * np.asarray(scale, dtype=np.float64)), out.shape)
    return np.where(np.asarray(active, dtype=bool), out, fixed)


def fix_inactive(log_hyp: np.ndarray, lo: np.ndarray, hi: np.ndarray, X: np.ndarray, Y: np.ndarray,
                 active: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pin the log-length-scales of inactive inputs to ``log(IGNORED_SCALE std(x_d))`` in the
    start and in both bounds (L-BFGS-B then leaves them alone)."""
    if active is None:
        return log_hyp, lo, hi
    scale = data_scales(X, Y)[0]
    out = []
    for a in (log_hyp, lo, hi):
        a = np.array(a, dtype=np.float64)
        a[:, :-2] = pin_inactive(a[:, :-2], active, scale)
        out.append(a)
    return out[0], out[1], out[2]


def hyp_penalty(
    log_hyp: np.ndarray, log_std_x: np.ndarray, ls_max: float = 100.0, snr_max: float = 500.0,
    active: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """PILCO's ``hypCurb`` penalty per output ``(E,)`` and its gradient ``(E, D+2)``
    (inactive inputs of ``active (E, D)`` are not penalised)."""
    p = PENALTY_POWER
    ll, lsf, lsn = split_log_hyp(log_hyp)
    a = (ll - log_std_x[None, :]) / np.log(ls_max)
    if active is not None:
        a = np.where(active, a, 0.0)
    s = (lsf - lsn) / np.log(snr_max)
    pen = np.sum(a**p, axis=1) + s**p
    grad = np.zeros_like(log_hyp)
    grad[:, :-2] = p * a ** (p - 1) / np.log(ls_max)
    gs = p * s ** (p - 1) / np.log(snr_max)
    grad[:, -2] = gs
    grad[:, -1] = -gs
    return pen, grad


def _run_lbfgs(fun, x0, lo, hi, max_iter):
    x0 = np.clip(x0, lo, hi)
    res = minimize(
        fun,
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=list(zip(lo, hi)),
        options={"maxiter": int(max_iter)},
    )
    return res


def guarded_objective(objective):
    """``objective(x) -> (value, gradient)`` with a :class:`GPError` (a kernel matrix that
    cannot be factorised) turned into the value ``_FAIL_VALUE`` and a zero gradient, from
    which L-BFGS-B backs off."""

    def fun(x):
        try:
            return objective(x)
        except GPError:
            return _FAIL_VALUE, np.zeros_like(x)

    return fun


def run_record(objective: float, res) -> dict:
    """One L-BFGS-B start as ``fit_info["runs"]`` stores it."""
    return {"objective": float(objective), "iterations": int(res.nit), "evaluations": int(res.nfev),
            "message": str(res.message)}


def fit_record(options: "GPFitOptions", runs: list[dict], penalised, active: np.ndarray | None, **extra) -> dict:
    """``fit_info`` of a fit: its restarts, iterations, runs, best penalised objective, the
    ``extra`` items and the active-input mask where there is one."""
    info = {"restarts": int(options.restarts), "max_iter": int(options.max_iter), "runs": runs,
            "penalised_objective": penalised, **extra}
    if active is not None:
        info["active"] = active.astype(int).tolist()
    return info


@dataclass(frozen=True)
class GPFitOptions:
    """Options of :meth:`ExactGP.fit` (the sparse fit extends them: ``SparseFitOptions``).

    ========  =======  ================================================================
    option    default  meaning
    ========  =======  ================================================================
    restarts  2        further L-BFGS-B starts after start 0
    max_iter  300      L-BFGS-B iterations per start
    ls_max    100      ``hypCurb`` length-scale scale (in input standard deviations)
    snr_max   500      ``hypCurb`` signal-to-noise scale
    perturb   0.7      std of the log-space perturbation of start 0 for the restarts
    ========  =======  ================================================================
    """

    restarts: int = 2
    max_iter: int = 300
    ls_max: float = 100.0
    snr_max: float = 500.0
    perturb: float = 0.7


# --------------------------------------------------------------------------- NLML


def _exact_factor(X, Y, log_hyp):
    ll, lsf, lsn = split_log_hyp(log_hyp)
    N = X.shape[0]
    K = se_kernel(X, X, ll, lsf)  # (E, N, N)
    Ky = K + np.exp(2.0 * lsn)[:, None, None] * np.eye(N)
    L, jitter = cholesky_jitter(Ky, "covariance matrix K + sn^2 I")
    y = Y.T  # (E, N)
    alpha = cho_solve((L, True), y[:, :, None])[:, :, 0]
    logdet = np.sum(np.log(np.diagonal(L, axis1=-2, axis2=-1)), axis=-1)
    nlml = 0.5 * np.einsum("en,en->e", y, alpha) + logdet + 0.5 * N * LOG_2PI
    return K, L, alpha, nlml, jitter


def exact_nlml(
    X: np.ndarray, Y: np.ndarray, log_hyp: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Negative log marginal likelihood per output ``(E,)`` (eq. 2.17) and its
    analytic gradient w.r.t. ``log_hyp`` ``(E, D+2)``; also returns the jitter.

    ``dL/dtheta = 1/2 tr((Ky^{-1} - alpha alpha^T) dKy/dtheta)``.
    """
    K, L, alpha, nlml, jitter = _exact_factor(X, Y, log_hyp)
    ll, lsf, lsn = split_log_hyp(log_hyp)
    Kinv = chol_inverse(L)
    Wm = Kinv - alpha[:, :, None] * alpha[:, None, :]
    R = Wm * K  # (E, N, N), symmetric
    Xs = X[None, :, :] * np.exp(-ll)[:, None, :]  # (E, N, D)
    rs = np.sum(R, axis=2)  # (E, N)
    g_ell = np.einsum("end,en->ed", Xs**2, rs) - np.einsum("end,end->ed", Xs, R @ Xs)
    g_sf = np.sum(R, axis=(1, 2))
    g_sn = np.exp(2.0 * lsn) * np.trace(Wm, axis1=1, axis2=2)
    return nlml, np.column_stack([g_ell, g_sf, g_sn]), jitter


# --------------------------------------------------------------------------- model


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class GPBase:
    """What both GP kinds share: data, hyperparameters, the prediction contract.

    Subclasses set ``_X (N,D)``, ``_Y (N,E)``, ``_log_hyp (E,D+2)``, ``_beta``, ``_W``,
    ``_nlml (E,)``, ``jitter (E,)`` and ``fit_info``.
    """

    kind = "base"

    @property
    def beta(self) -> np.ndarray:
        """Weights of the latent mean ``mean_e(x) = sum_p beta[e,p] k_e(support[e,p], x)``."""
        return _readonly(self._beta)

    @property
    def W(self) -> np.ndarray:
        """Prediction matrix of the latent variance ``sf_e^2 - k_e(x)^T W[e] k_e(x)``."""
        return _readonly(self._W)

    @property
    def log_hyp(self) -> np.ndarray:
        return _readonly(self._log_hyp)

    @property
    def X(self) -> np.ndarray:
        return _readonly(self._X)

    @property
    def Y(self) -> np.ndarray:
        return _readonly(self._Y)

    @property
    def input_dim(self) -> int:
        return int(self._X.shape[1])

    @property
    def output_dim(self) -> int:
        return int(self._Y.shape[1])

    @property
    def n_data(self) -> int:
        return int(self._X.shape[0])

    def neg_log_marginal_likelihood(self) -> float:
        """``-log p(y | X, theta)`` summed over outputs (eq. 2.17 / 2.57), no penalty."""
        return float(np.sum(self._nlml))

    def to_snapshot(self) -> dict:
        """JSON-friendly summary of the model (no training data)."""
        return {
            "kind": self.kind,
            "n_data": self.n_data,
            "input_dim": self.input_dim,
            "output_dim": self.output_dim,
            "log_hyp": self._log_hyp.tolist(),
            "nlml": self.neg_log_marginal_likelihood(),
            "nlml_per_output": self._nlml.tolist(),
            "jitter": self.jitter.tolist(),
            "fit": self.fit_info,
        }


class ExactGP(GPBase):
    """Independent exact GPs per output with SE-ARD kernels (eqs. 2.16-2.19).

    Prediction contract shared with :class:`~pirem.gp.sparse.SparseGP`:
    ``mean_e(x) = sum_p beta[e,p] k_e(support[e,p], x)`` and
    ``var_e(x) = sf_e^2 - k_e(x)^T W[e] k_e(x)`` with ``support`` the training
    inputs ``(E, N, D)``, ``beta = (K + sn^2 I)^{-1} y`` and
    ``W = (K + sn^2 I)^{-1}``.
    """

    kind = "exact"

    def __init__(self, X, Y, log_hyp, _fit_info: dict | None = None):
        X, Y = validate_data(X, Y)
        log_hyp = validate_log_hyp(log_hyp, X.shape[1], Y.shape[1])
        self._X, self._Y, self._log_hyp = X, Y, log_hyp
        _, L, alpha, nlml, jitter = _exact_factor(X, Y, log_hyp)
        self._L, self._beta, self._nlml, self.jitter = L, alpha, nlml, jitter
        # W is formed once per fit (cho_solve against I, no explicit inverse
        # routine) because every moment-matching call needs tr(W Q) (eq. 2.19b).
        N = X.shape[0]
        W = cho_solve((L, True), np.broadcast_to(np.eye(N), L.shape))
        self._W = 0.5 * (W + np.swapaxes(W, 1, 2))
        self.fit_info = _fit_info

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_log_hyp(cls, X, Y, log_hyp) -> "ExactGP":
        """GP with given log-hyperparameters ``(E, D+2)`` (no optimisation)."""
        return cls(X, Y, log_hyp)

    @classmethod
    def fit(cls, X, Y, rng: np.random.Generator, options: GPFitOptions | None = None, *, init_log_hyp=None,
            active=None, **overrides) -> "ExactGP":
        """Evidence maximisation (eq. 2.17) with L-BFGS-B and analytic gradients.

        All outputs are optimised jointly as a sum of their independent
        penalised NLMLs (vectorised).  Start 0 is ``init_log_hyp`` or the data
        initialisation (``l = std(x)``, ``sf = std(y)``, ``sn = sf/10``); each of
        the ``restarts`` further starts perturbs it by ``N(0, perturb^2)`` in log
        space, drawn from ``rng``.  The best start is kept per output.  ``active (E, D)``
        restricts each output to a subset of the inputs (see the module docstring).
        ``options`` (:class:`GPFitOptions`), with any of its fields overridden by keyword.
        """
        opt = replace(options or GPFitOptions(), **overrides)
        X, Y = validate_data(X, Y)
        N, D = X.shape
        E = Y.shape[1]
        active = validate_active(active, D, E)
        if init_log_hyp is None:
            h0 = init_log_hyp_from_data(X, Y)
        else:
            h0 = validate_log_hyp(init_log_hyp, D, E)
        lo, hi = hyp_bounds(X, Y)
        h0, lo, hi = fix_inactive(h0, lo, hi, X, Y, active)
        log_sx = np.log(data_scales(X, Y)[0])
        shape = (E, D + 2)

        def per_output(h):
            f, g, _ = exact_nlml(X, Y, h)
            pf, pg = hyp_penalty(h, log_sx, opt.ls_max, opt.snr_max, active)
            return f + pf, g + pg

        def objective(x):
            f, g = per_output(x.reshape(shape))
            return float(np.sum(f)), g.ravel()

        fun = guarded_objective(objective)
        best_h = np.array(h0)
        best_f = np.full(E, np.inf)
        runs = []
        for r in range(int(opt.restarts) + 1):
            start = h0 if r == 0 else h0 + opt.perturb * rng.standard_normal(shape)
            res = _run_lbfgs(fun, start.ravel(), lo.ravel(), hi.ravel(), opt.max_iter)
            h = res.x.reshape(shape)
            try:
                f, _ = per_output(h)
            except GPError:
                f = np.full(E, np.inf)
            better = f < best_f
            best_h[better] = h[better]
            best_f[better] = f[better]
            runs.append(run_record(np.sum(f), res))
        if not np.all(np.isfinite(best_f)):
            e = int(np.flatnonzero(~np.isfinite(best_f))[0])
            raise GPError(f"output dimension {e}: no restart gave a factorisable kernel matrix")
        return cls(X, Y, best_h, _fit_info=fit_record(opt, runs, best_f.tolist(), active))

    # ---------------------------------------------------------------- contract
    @property
    def support(self) -> np.ndarray:
        """Training inputs as ``(E, N, D)`` (read-only broadcast view)."""
        return np.broadcast_to(self._X, (self.output_dim,) + self._X.shape)

    # ---------------------------------------------------------------- evaluation
    def predict(self, Xs) -> tuple[np.ndarray, np.ndarray]:
        """Latent mean and variance (no noise) at ``Xs (B, D)``: ``(B, E)`` each
        (eq. 2.19).  The variance uses ``L^{-1} k_*`` and is clipped at 0."""
        Xs = _check_query(Xs, self.input_dim)
        ll, lsf, _ = split_log_hyp(self._log_hyp)
        ks = se_kernel(self._X, Xs, ll, lsf)  # (E, N, B)
        mean = np.einsum("en,enb->be", self._beta, ks)
        v = solve_triangular(self._L, ks, lower=True)
        var = np.exp(2.0 * lsf)[None, :] - np.sum(v * v, axis=1).T
        return mean, np.maximum(var, 0.0)


    def __repr__(self) -> str:
        return (f"ExactGP(n_data={self.n_data}, input_dim={self.input_dim}, "
                f"output_dim={self.output_dim}, nlml={self.neg_log_marginal_likelihood():.4g})")


def _check_query(Xs, D: int) -> np.ndarray:
    Xs = np.asarray(Xs, dtype=np.float64)
    if Xs.ndim == 1 and Xs.shape[0] == D:
        Xs = Xs[None, :]
    if Xs.ndim != 2 or Xs.shape[1] != D:
        raise GPError(f"query inputs must have shape (B, {D}), got {Xs.shape}")
    if not np.all(np.isfinite(Xs)):
        raise GPError(f"query inputs contain NaN or inf at rows {_bad_rows(Xs)}")
    return Xs
