"""The Gaussian-block convention shared by every probabilistic block (thesis 2.2.2).

Every block maps an input Gaussian ``x ~ N(m, s)`` to the moments ``(M, S, C)`` of its
output ``y``: mean ``M``, covariance ``S`` and input-output covariance ``C = cov[x, y]``.
Blocks chain because the joint Gaussian of ``[x; y]`` is ``([m; M], [[s, C], [C^T, S]])``.

:class:`Derivatives` is the one derivative bundle of all blocks (GP moment matching,
trig features, squashing, policies).  Layouts put the output's axes first and the
variable's axes last: ``dMdm (E,D)``, ``dMds (E,D,D)``, ``dSdm (E,E,D)``,
``dSds (E,E,D,D)``, ``dCdm (R,E,D)``, ``dCds (R,E,D,D)`` (``R`` rows of ``C``), and
optionally w.r.t. a parameter vector ``p``: ``dMdp (E,P)``, ``dSdp (E,E,P)``,
``dCdp (R,E,P)``.  A batched block prepends a batch axis to every field.
Derivatives w.r.t. ``s`` treat it as ``D*D`` independent entries and are symmetrised
over the last two axes, so that ``dX = sum(dXds * ds)`` for a symmetric ``ds``.

Tangent propagation (forward mode): with incoming tangents ``dm (D,K)``, ``ds (D,D,K)``
of the input w.r.t. ``K`` parameters, :meth:`Derivatives.push` returns the outgoing
tangents of ``(M, S, C)``.

Beliefs ``(m, s)`` are packed as ``b = [m, vech s]`` (lower triangle row by row) for
belief-space iLQR: :func:`pack`, :func:`unpack`, :func:`unpack_jacobian`.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Derivatives", "sym", "eye", "triu_pairs", "spd_inv_logdet", "belief_dim", "pack", "unpack",
           "unpack_jacobian"]


def sym(a: np.ndarray) -> np.ndarray:
    """Symmetrise over the last two axes: ``(A + A^T) / 2``."""
    return 0.5 * (a + a.mT)


@lru_cache(maxsize=None)
def eye(n: int) -> np.ndarray:
    """The ``n x n`` identity, cached and read-only (hot paths build it once)."""
    e = np.eye(n)
    e.flags.writeable = False
    return e


def _read_only_indices(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rows.flags.writeable = False
    cols.flags.writeable = False
    return rows, cols


@lru_cache(maxsize=None)
def triu_pairs(E: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(a <= b)`` of ``E`` outputs (``np.triu_indices``), cached and read-only."""
    return _read_only_indices(*np.triu_indices(E))


@lru_cache(maxsize=None)
def _tril(n: int) -> tuple[np.ndarray, np.ndarray]:
    return _read_only_indices(*np.tril_indices(n))


def spd_inv_logdet(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse and log-determinant of a stack of SPD matrices (Cholesky, triangular solve).

    Raises ``numpy.linalg.LinAlgError`` where a matrix is not positive definite.
    """
    n = H.shape[-1]
    if n == 0:
        return np.zeros(H.shape), np.zeros(H.shape[:-2])
    L = np.linalg.cholesky(H)
    Linv = np.linalg.inv(L)                   # the triangular solve L X = I (LAPACK gesv)
    return Linv.mT @ Linv, 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)


def _push(Jm: np.ndarray, Js: np.ndarray, dm: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """``J_m dm + J_s : ds`` for ``Jm (..., D)``, ``Js (..., D, D)``, ``dm (D,K)``, ``ds (D,D,K)``."""
    D, K = dm.shape
    lead = Jm.shape[:-1]
    out = Jm.reshape(-1, D) @ dm + Js.reshape(-1, D * D) @ ds.reshape(D * D, K)
    return out.reshape(lead + (K,))


@dataclass
class Derivatives:
    """Derivatives of a block's ``(M, S, C)`` w.r.t. its input ``(m, s)`` and parameters."""

    dMdm: np.ndarray
    dMds: np.ndarray
    dSdm: np.ndarray
    dSds: np.ndarray
    dCdm: np.ndarray | None = None
    dCds: np.ndarray | None = None
    dMdp: np.ndarray | None = None
    dSdp: np.ndarray | None = None
    dCdp: np.ndarray | None = None

    def at(self, i: int) -> "Derivatives":
        """Element ``i`` of a batched bundle."""
        return Derivatives(*(None if x is None else x[i] for x in (
            self.dMdm, self.dMds, self.dSdm, self.dSds, self.dCdm, self.dCds, self.dMdp, self.dSdp, self.dCdp)))

    def push(self, dm: np.ndarray, ds: np.ndarray):
        """Tangents ``(dM (E,K), dS (E,E,K), dC (R,E,K))`` from input tangents ``dm (D,K)``,
        ``ds (D,D,K)`` (chain rule; unbatched bundles), plus ``d*dp`` where present."""
        out = []
        for Jm, Js, Jp in ((self.dMdm, self.dMds, self.dMdp), (self.dSdm, self.dSds, self.dSdp),
                           (self.dCdm, self.dCds, self.dCdp)):
            if Jm is None:
                out.append(None)
                continue
            t = _push(Jm, Js, dm, ds)
            out.append(t if Jp is None else t + Jp)
        return tuple(out)


# ------------------------------------------------------------------------ packed beliefs
def belief_dim(n: int) -> int:
    """Length ``n + n (n+1) / 2`` of a packed belief."""
    return n + n * (n + 1) // 2


def _n_from_len(L: int) -> int:
    n = int(round((-3 + np.sqrt(9 + 8 * L)) / 2))
    if belief_dim(n) != L:
        raise ValueError(f"{L} is not a packed belief length")
    return n


def pack(m, s) -> np.ndarray:
    """``b = [m, vech s]`` for ``m (..., n)``, ``s (..., n, n)`` (``s`` symmetrised)."""
    m = np.asarray(m, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    r, c = _tril(m.shape[-1])
    return np.concatenate([m, 0.5 * (s[..., r, c] + s[..., c, r])], axis=-1)


def unpack(b) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`pack`: ``b (..., L) -> (m (..., n), s (..., n, n))``, ``s`` symmetric."""
    b = np.asarray(b, dtype=np.float64)
    n = _n_from_len(b.shape[-1])
    r, c = _tril(n)
    s = np.zeros(b.shape[:-1] + (n, n))
    s[..., r, c] = b[..., n:]
    s[..., c, r] = b[..., n:]
    return b[..., :n].copy(), s


@lru_cache(maxsize=None)
def unpack_jacobian(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(dm/db (n,L), ds/db (n,n,L))`` of :func:`unpack` (read-only arrays)."""
    L = belief_dim(n)
    dmdb = np.zeros((n, L))
    dmdb[:, :n] = np.eye(n)
    dsdb = np.zeros((n, n, L))
    r, c = _tril(n)
    k = np.arange(n, L)
    dsdb[r, c, k] = 1.0
    dsdb[c, r, k] = 1.0
    dmdb.flags.writeable = False
    dsdb.flags.writeable = False
    return dmdb, dsdb
