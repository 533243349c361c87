"""Squared-exponential ARD kernel, batched over outputs (eq. 2.16 / 2.63).

All functions broadcast over a leading output axis ``E``: inputs may be shared
``(P, D)`` or per output ``(E, P, D)``; hyperparameters are ``log_ell (E, D)`` and
``log_sf (E,)``.  No Python loops over outputs or points.
"""
from __future__ import annotations

import numpy as np

__all__ = ["se_kernel", "scaled_sqdist", "split_log_hyp"]


def split_log_hyp(log_hyp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split PILCO-ordered ``(E, D+2)`` log-hyperparameters into
    ``(log_ell (E, D), log_sf (E,), log_sn (E,))``."""
    log_hyp = np.asarray(log_hyp, dtype=np.float64)
    return log_hyp[:, :-2], log_hyp[:, -2], log_hyp[:, -1]


def _as_batched(A: np.ndarray, E: int) -> np.ndarray:
    A = np.asarray(A, dtype=np.float64)
    if A.ndim == 2:
        return A[None, :, :]
    if A.ndim == 3 and A.shape[0] in (1, E):
        return A
    raise ValueError(f"kernel inputs must be (P, D) or ({E}, P, D), got {A.shape}")


def scaled_sqdist(A: np.ndarray, B: np.ndarray, log_ell: np.ndarray) -> np.ndarray:
    """Squared distances ``(a - b)^T Lambda^{-1} (a - b)`` with
    ``Lambda = diag(ell^2)`` (eq. 2.16), shape ``(E, P, Q)``.

    Computed from inputs scaled by ``1/ell`` as ``|a|^2 + |b|^2 - 2 a.b``,
    clipped at zero against round-off.
    """
    log_ell = np.atleast_2d(np.asarray(log_ell, dtype=np.float64))
    E = log_ell.shape[0]
    inv_ell = np.exp(-log_ell)[:, None, :]  # (E, 1, D)
    As = _as_batched(A, E) * inv_ell
    Bs = _as_batched(B, E) * inv_ell
    d2 = (
        np.einsum("epd,epd->ep", As, As)[:, :, None]
        + np.einsum("eqd,eqd->eq", Bs, Bs)[:, None, :]
        - 2.0 * np.matmul(As, np.swapaxes(Bs, -1, -2))
    )
    return np.maximum(d2, 0.0)


def se_kernel(A: np.ndarray, B: np.ndarray, log_ell: np.ndarray, log_sf: np.ndarray) -> np.ndarray:
    """SE-ARD kernel ``sf^2 exp(-d^2 / 2)`` (eq. 2.16 without the noise term).

    ``A`` ``(P, D)`` or ``(E, P, D)``, ``B`` ``(Q, D)`` or ``(E, Q, D)``,
    ``log_ell (E, D)``, ``log_sf (E,)``; returns ``(E, P, Q)``.
    """
    log_sf = np.atleast_1d(np.asarray(log_sf, dtype=np.float64))
    d2 = scaled_sqdist(A, B, log_ell)
    with np.errstate(over="ignore"):  # overflow -> inf, rejected by the GP's Cholesky
        return np.exp(2.0 * log_sf[:, None, None] - 0.5 * d2)
