"""Projected-Newton box-constrained quadratic programme (thesis eqs. 2.81-2.89).

Solves ``min_x 1/2 x^T H x + g^T x  s.t.  lower <= x <= upper`` with the algorithm of
Tassa, Mansard & Todorov (2014), "Control-limited differential dynamic programming"
(their ``boxQP.m``): at each iteration the clamped set (eq. 2.83) is recomputed, a
Newton step is taken on the free subspace (eqs. 2.85-2.87) using a Cholesky factor of
``H_ff`` that is recomputed only when the clamped set changes, and the projected step
(eq. 2.88) is backtracked until the Armijo condition (eq. 2.89) holds.

Options (:class:`BoxQPOptions`, the defaults of ``boxQP.m``):

===============  =======  ==========================================================
option           default  meaning
===============  =======  ==========================================================
max_iter         100      main iterations
min_grad         1e-8     stop when the norm of the free gradient is below it
min_rel_improve  1e-8     stop when the improvement is below it times ``|f|``
step_dec         0.6      backtracking factor of the line-search step
min_step         1e-22    the line search fails when its step falls below it
armijo           0.1      Armijo parameter: sufficient decrease (eq. 2.89)
===============  =======  ==========================================================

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

from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky

__all__ = ["BoxQPOptions", "BoxQPResult", "box_qp", "STATUS_MESSAGES"]

STATUS_MESSAGES: dict[int, str] = {
    -1: "Hessian is not positive definite",
    0: "no descent direction found",
    1: "maximum number of iterations exceeded",
    2: "maximum number of line-search steps exceeded",
    3: "improvement smaller than tolerance",
    4: "gradient norm smaller than tolerance",
    5: "all dimensions are clamped",
}


@dataclass(frozen=True)
class BoxQPOptions:
    """Options of :func:`box_qp`; their defaults and meaning are the module docstring's table."""

    max_iter: int = 100
    min_grad: float = 1e-8
    min_rel_improve: float = 1e-8
    step_dec: float = 0.6
    min_step: float = 1e-22
    armijo: float = 0.1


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


def _checked_problem(H, g, lower, upper):
    """``H (n,n)``, ``g (n,)`` and the bounds broadcast to ``(n,)``, all float64."""
    H = np.asarray(H, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64).reshape(-1)
    n = g.shape[0]
    if H.shape != (n, n):
        raise ValueError(f"H must have shape ({n}, {n}), got {H.shape}")
    lower = np.broadcast_to(np.asarray(lower, dtype=np.float64), (n,))
    upper = np.broadcast_to(np.asarray(upper, dtype=np.float64), (n,))
    if np.any(lower > upper):
        raise ValueError("box_qp: lower bound exceeds upper bound")
    return H, g, lower, upper


def _start_point(lower: np.ndarray, upper: np.ndarray, x0) -> np.ndarray:
    """``x0`` clamped into the box, else the midpoint of the finite bounds (0 where unbounded)."""
    n = lower.shape[0]
    if x0 is not None:
        x = np.clip(np.asarray(x0, dtype=np.float64).reshape(n), lower, upper)
    else:
        lo = np.where(np.isfinite(lower), lower, np.nan)
        up = np.where(np.isfinite(upper), upper, np.nan)
        both = np.stack([lo, up])
        cnt = np.sum(np.isfinite(both), axis=0)
        x = np.where(cnt > 0, np.nansum(both, axis=0) / np.maximum(cnt, 1), 0.0)
    return np.where(np.isfinite(x), x, 0.0)


def _objective(H: np.ndarray, g: np.ndarray, z: np.ndarray) -> float:
    """``g^T z + 1/2 z^T H z`` (eq. 2.82)."""
    return float(z @ g + 0.5 * z @ (H @ z))


def _free_block_cholesky(H: np.ndarray, free: np.ndarray) -> np.ndarray | None:
    """Upper Cholesky factor of ``H_ff`` (eq. 2.86), ``None`` when it is not positive definite."""
    try:
        chol = cholesky(H[np.ix_(free, free)], lower=False, check_finite=False)
    except LinAlgError:
        return None
    return chol if np.all(np.isfinite(chol)) else None


def _newton_direction(H, g, x, clamped, free, chol) -> np.ndarray:
    """Search direction ``dx_f = -H_ff^{-1}(g_f + H_fc x_c) - x_f``, zero on the clamped
    dimensions (eqs. 2.85-2.87)."""
    x_c = np.where(clamped, x, 0.0)
    grad_c = g + H @ x_c
    search = np.zeros(x.shape[0])
    search[free] = -cho_solve((chol, False), grad_c[free], check_finite=False) - x[free]
    return search


def _projected_line_search(H, g, x, value, grad, search, lower, upper, opt: BoxQPOptions):
    """Armijo backtracking on the projected step ``clamp(x + alpha dx)`` (eqs. 2.88-2.89):
    the accepted ``(x, value)``, ``None`` when the step falls below ``min_step``.  Where the
    projected linear decrease ``grad^T (x - x(alpha))`` is not positive a strict decrease is
    required instead."""
    step = 1.0
    while True:
        xc = np.clip(x + step * search, lower, upper)
        vc = _objective(H, g, xc)
        improvement = value - vc
        linear = float(grad @ (x - xc))
        if (linear > 0.0 and improvement > opt.armijo * linear) or (linear <= 0.0 and improvement > 0.0):
            return xc, vc
        step *= opt.step_dec
        if step < opt.min_step:
            return None


def box_qp(H, g, lower, upper, x0=None, options: BoxQPOptions | None = None, **overrides) -> BoxQPResult:
    """Minimise ``1/2 x^T H x + g^T x`` subject to ``lower <= x <= upper`` (eq. 2.82).

    ``lower``/``upper`` may contain ``-inf``/``+inf``.  The start point is ``x0``
    clamped into the box (eq. 2.88 notation ``[[x]]_b``); without ``x0`` it is the
    midpoint of the finite bounds (0 where unbounded), as in ``boxQP.m``.  ``options``
    (:class:`BoxQPOptions`), with any of its fields overridden by keyword (``max_iter=...``).

    Each iteration: the relative-improvement test; gradient ``grad = g + H x``; clamped set
    ``c`` = dims at the lower bound with ``grad > 0`` or at the upper bound with ``grad < 0``
    (eq. 2.83); the Cholesky factor of ``H_ff`` when the free set changed; the gradient test;
    the Newton step on the free dims (:func:`_newton_direction`) and the projected line
    search (:func:`_projected_line_search`).
    """
    opt = replace(options or BoxQPOptions(), **overrides)
    H, g, lower, upper = _checked_problem(H, g, lower, upper)
    x = _start_point(lower, upper, x0)
    value = old_value = _objective(H, g, x)
    free = np.ones(g.shape[0], dtype=bool)
    chol, chol_free = np.zeros((0, 0)), None          # ``chol`` belongs to the mask ``chol_free``
    status, n_fact, it = 1, 0, 0
    for it in range(1, opt.max_iter + 1):
        if it > 1 and (old_value - value) < opt.min_rel_improve * abs(old_value):
            status = 3
            break
        old_value = value
        grad = g + H @ x
        clamped = ((x == lower) & (grad > 0)) | ((x == upper) & (grad < 0))  # eq. 2.83a
        free = ~clamped                                                       # eq. 2.83b
        if not free.any():
            chol, status = np.zeros((0, 0)), 5
            break
        if chol_free is None or np.any(chol_free != free):
            chol = _free_block_cholesky(H, free)
            if chol is None:
                chol, status = np.zeros((0, 0)), -1
                break
            chol_free, n_fact = free, n_fact + 1
        if np.linalg.norm(grad[free]) < opt.min_grad:
            status = 4
            break
        search = _newton_direction(H, g, x, clamped, free, chol)
        if not float(search @ grad) < 0.0:
            status = 0
            break
        accepted = _projected_line_search(H, g, x, value, grad, search, lower, upper, opt)
        if accepted is None:
            status = 2
            break
        x, value = accepted
    return BoxQPResult(x=x, free=free.copy(), chol=chol, status=status, message=STATUS_MESSAGES[status],
                       iterations=it, factorizations=n_fact, value=value)
