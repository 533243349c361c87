"""Gaussian processes: exact and FITC, moment matching (thesis 2.2-2.3)."""
from __future__ import annotations

import numpy as np

from .exact import ExactGP, GPError
from .moments import propagate, propagate_batch
from .sparse import SparseGP

__all__ = ["ExactGP", "SparseGP", "GPError", "fit_gp", "propagate", "propagate_batch"]


def fit_gp(
    X,
    Y,
    rng: np.random.Generator,
    sparse_above: int = 400,
    n_inducing: int = 100,
    restarts: int = 2,
    fit_points: int | None = None,
    **kw,
) -> ExactGP | SparseGP:
    """Fit the dynamics GP: :meth:`ExactGP.fit` for ``N <= sparse_above`` data
    points, else :meth:`SparseGP.fit` (FITC, eq. 2.57) with ``n_inducing``
    pseudo-inputs, optimised on at most ``fit_points`` of them.  Extra keywords go to
    the chosen ``fit``."""
    n = np.shape(X)[0] if np.ndim(X) >= 1 else 0
    if n > sparse_above:
        return SparseGP.fit(X, Y, n_inducing=n_inducing, rng=rng, restarts=restarts, fit_points=fit_points, **kw)
    return ExactGP.fit(X, Y, rng=rng, restarts=restarts, **kw)
