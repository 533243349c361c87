"""Projected-Newton box-constrained quadratic programme (thesis eqs. 2.81-2.89).

Solves ``min_x 1/2 x^T H x + g^T x  s.t.  lower <= x <= upper`` with the algorithm of
Tassa, Mansard & Todorov (2014), "Control-limited differential dynamic programming"
(their ``boxQP.m``): at each iteration the clamped set (eq. 2.83) is recomputed, a
Newton step is taken on the free subspace (eqs. 2.85-2.87) using a Cholesky factor of
``H_ff`` that is recomputed only when the clamped set changes, and the projected step
(eq. 2.88) is backtracked until the Armijo condition (eq. 2.89) holds.

Status codes (``BoxQPResult.status``), following ``boxQP.m`` but renumbered:

== ==============================================
-1 Hessian (free block) not positive definite
 0 no descent direction found (should not occur)
 1 maximum number of iterations exceeded
 2 maximum number of line-search steps exceeded
 3 improvement smaller than tolerance
 4 gradient norm smaller than tolerance
 5 all dimensions are clamped
== ==============================================

Statuses >= 1 mean ``x`` is usable; 3, 4 and 5 mean converged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky

__all__ = ["BoxQPResult", "box_qp", "STATUS_MESSAGES"]

STATUS_MESSAGES: dict[int, str] = {
    -1: "Hessian is not positive definite",
    0: "no descent direction found",
    1: "maximum number of iterations exceeded",
    2: "maximum number of line-search steps exceeded",
    3: "improvement smaller than tolerance",
    4: "gradient norm smaller than tolerance",
    5: "all dimensions are clamped",
}


@dataclass
class BoxQPResult:
    """Result of :func:`box_qp`.

    Attributes
    ----------
    x : (n,) solution (always inside the box).
    free : (n,) bool mask of the free dimensions (complement of eq. 2.83a).
    chol : (n_free, n_free) **upper** Cholesky factor ``R`` of ``H[free][:, free]``,
        ``R^T R = H_ff``; use ``scipy.linalg.cho_solve((chol, False), b)``.  It belongs
        to exactly the returned ``free`` mask; shape ``(0, 0)`` when nothing is free.
    status : int code, see the module docstring; ``message`` is its text.
    iterations : number of main iterations performed.
    factorizations : number of Cholesky factorisations performed.
    value : objective ``1/2 x^T H x + g^T x`` at ``x``.
    """

    x: np.ndarray
    free: np.ndarray
    chol: np.ndarray
    status: int
    message: str
    iterations: int
    factorizations: int
    value: float

    @property
    def converged(self) -> bool:
        """True for statuses 3, 4 and 5."""
        return self.status >= 3


def box_qp(
    H,
    g,
    lower,
    upper,
    x0=None,
    max_iter: int = 100,
    min_grad: float = 1e-8,
    min_rel_improve: float = 1e-8,
    step_dec: float = 0.6,
    min_step: float = 1e-22,
    armijo: float = 0.1,
) -> BoxQPResult:
    """Minimise ``1/2 x^T H x + g^T x`` subject to ``lower <= x <= upper`` (eq. 2.82).

    ``lower``/``upper`` may contain ``-inf``/``+inf``.  The start point is ``x0``
    clamped into the box (eq. 2.88 notation ``[[x]]_b``); without ``x0`` it is the
    midpoint of the finite bounds (0 where unbounded), as in ``boxQP.m``.

    Each iteration: gradient ``grad = g + H x``; clamped set ``c`` = dims at the lower
    bound with ``grad > 0`` or at the upper bound with ``grad < 0`` (eq. 2.83); Newton
    step on the free dims ``dx_f = -H_ff^{-1}(g_f + H_fc x_c) - x_f`` (eqs. 2.85-2.87),
    zero on the clamped ones; backtracking ``alpha <- step_dec * alpha`` on the projected
    point ``x(alpha) = clamp(x + alpha dx)`` (eq. 2.88) until
    ``f(x) - f(x(alpha)) > armijo * grad^T (x - x(alpha))`` (eq. 2.89; when the
    projected linear decrease ``grad^T (x - x(alpha))`` is not positive, a strict
    decrease of ``f`` is required instead).
    """
    H = np.asarray(H, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64).reshape(-1)
    n = g.shape[0]
    if H.shape != (n, n):
        raise ValueError(f"H must have shape ({n}, {n}), got {H.shape}")
    lower = np.broadcast_to(np.asarray(lower, dtype=np.float64), (n,))
    upper = np.broadcast_to(np.asarray(upper, dtype=np.float64), (n,))
    if np.any(lower > upper):
        raise ValueError("box_qp: lower bound exceeds upper bound")

    if x0 is not None:
        x = np.clip(np.asarray(x0, dtype=np.float64).reshape(n), lower, upper)
    else:
        lo = np.where(np.isfinite(lower), lower, np.nan)
        up = np.where(np.isfinite(upper), upper, np.nan)
        both = np.stack([lo, up])
        cnt = np.sum(np.isfinite(both), axis=0)
        x = np.where(cnt > 0, np.nansum(both, axis=0) / np.maximum(cnt, 1), 0.0)
    x = np.where(np.isfinite(x), x, 0.0)

    def objective(z: np.ndarray) -> float:
        return float(z @ g + 0.5 * z @ (H @ z))

    value = objective(x)
    old_value = value
    clamped = np.zeros(n, dtype=bool)
    free = ~clamped
    chol = np.zeros((0, 0))
    chol_free = None  # free mask belonging to ``chol``
    status = None
    n_fact = 0
    it = 0

    for it in range(1, max_iter + 1):
        # relative improvement (boxQP's first test)
        if it > 1 and (old_value - value) < min_rel_improve * abs(old_value):
            status = 3
            break
        old_value = value

        grad = g + H @ x
        clamped = ((x == lower) & (grad > 0)) | ((x == upper) & (grad < 0))  # eq. 2.83a
        new_free = ~clamped                                                   # eq. 2.83b
        if not new_free.any():
            free = new_free
            chol = np.zeros((0, 0))
            chol_free = new_free
            status = 5
            break

        if chol_free is None or np.any(chol_free != new_free):
            try:
                chol = cholesky(H[np.ix_(new_free, new_free)], lower=False, check_finite=False)
            except LinAlgError:
                free = new_free
                chol = np.zeros((0, 0))
                status = -1
                break
            if not np.all(np.isfinite(chol)):
                free = new_free
                chol = np.zeros((0, 0))
                status = -1
                break
            chol_free = new_free
            n_fact += 1
        free = new_free

        if np.linalg.norm(grad[free]) < min_grad:
            status = 4
            break

        # Newton step on the free subspace (eqs. 2.85-2.87)
        x_c = np.where(clamped, x, 0.0)
        grad_c = g + H @ x_c
        search = np.zeros(n)
        search[free] = -cho_solve((chol, False), grad_c[free], check_finite=False) - x[free]

        sdotg = float(search @ grad)
        if not sdotg < 0.0:
            status = 0
            break

        # Armijo backtracking on the projected step (eqs. 2.88-2.89)
        step = 1.0
        while True:
            xc = np.clip(x + step * search, lower, upper)
            vc = objective(xc)
            improvement = value - vc
            linear = float(grad @ (x - xc))
            if (linear > 0.0 and improvement > armijo * linear) or (linear <= 0.0 and improvement > 0.0):
                break
            step *= step_dec
            if step < min_step:
                status = 2
                break
        if status == 2:
            break
        x = xc
        value = vc
    else:
        status = 1

    return BoxQPResult(
        x=x,
        free=free.copy(),
        chol=chol,
        status=int(status),
        message=STATUS_MESSAGES[int(status)],
        iterations=it,
        factorizations=n_fact,
        value=value,
    )
