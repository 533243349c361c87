"""The belief steps both users chain from the blocks (PILCO's ``propagate``).

* :func:`policy_step_input` -- the GP input ``[x, sin/cos, u]`` of a state and its RBF
  policy's control (PILCO's transition task), and the trig Gaussian of ``x`` for the cost;
* :func:`residual_input` -- PIREM's residual GP input ``[x^a, u^a, dx, du]`` under the RBF
  residual policy (eqs. 2.61-2.67);
* :func:`gp_transition_input` -- the same GP input as the first for a given control with
  optional feedback on ``x - m`` (PILCO-iLQR), :func:`superposed_belief` the residual one for
  an affine control (PIREM-iLQR);
* :func:`residual_increment` -- the residual GP's increment with a linear prior mean, read at
  ``[x^a, u^a, dx, du]`` or at the real ``[x^a + dx, u^a + du]`` (PIREM and PIREM-iLQR);
* :func:`unit_tangents`, :func:`packed_jacobian` -- tangents of a packed belief
  ``b = [m, vech s]`` and a control (iLQR's Jacobians are the tangents of the next belief).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..control.policies import TrigInputPolicy
from ..gaussian import belief_dim, pack, unpack, unpack_jacobian
from .blocks import affine_control, constants_first, gp_moments, linear_prior, policy_moments, trig_features
from .tangents import Belief, Moments, joint

__all__ = ["transition_order", "policy_step_input", "residual_input", "gp_transition_input", "superposed_belief",
           "residual_increment", "unit_tangents", "packed_jacobian"]


@lru_cache(maxsize=None)
def transition_order(n: int, k: int, n_angles: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``[x, u, sin/cos]`` (the trig features of the joint) in the GP's input order
    ``[x, sin/cos, u]``, and the rows ``[x, sin/cos]`` of the state's own features."""
    J, F = n + k, 2 * n_angles
    perm = np.r_[np.arange(n), np.arange(J, J + F), np.arange(n, J)]
    perm.flags.writeable = False
    return perm, perm[: n + F]


def policy_step_input(policy, x: Belief, angle_idx) -> tuple[Belief, Belief]:
    """``(z, y)``: the GP input ``z = [x, sin/cos(angles), u]`` of one belief ``x`` under
    ``policy`` and the trig-feature Gaussian ``y = [x, sin/cos]`` (the cost's input).  A
    :class:`~pirem.control.policies.TrigInputPolicy` reads ``y``: one trig block for both."""
    angle_idx = tuple(angle_idx)
    if isinstance(policy, TrigInputPolicy):
        y = trig_features(x, angle_idx)
        return joint(y, policy_moments(policy, y, on_features=True)), y
    perm, xi = transition_order(x.m.shape[1], policy.control_dim, len(angle_idx))
    y = trig_features(joint(x, policy_moments(policy, x)), angle_idx)
    return (y.take(perm) if angle_idx else y), y.take(xi)


def residual_input(policy, x: Belief, x_a, u_a, p_a) -> tuple[Belief, Moments]:
    """PIREM's GP input ``[x^a, u^a, dx, du]`` for ``du = u - u^a``, ``u = u_max sigma(p^a +
    pi~(dx))`` (eqs. 2.61-2.64), and the moments of ``u``."""
    u = policy_moments(policy, x, offset=p_a)
    du = Moments(u.M - u_a, u.S, u.C, u.dM, u.dS, u.dC)
    return constants_first(np.concatenate([x_a, u_a])[None], joint(x, du)), u


def gp_transition_input(x: Belief, u: np.ndarray, du, angle_idx, K_c=None) -> Belief:
    """GP input ``[x, sin/cos(angles), u + K_c (x - m)]`` for a batch of beliefs and controls
    ``u (B,k)`` (tangents ``du``; ``K_c (B,k,n)`` optional feedback on the deviation)."""
    angle_idx = tuple(angle_idx)
    B, n = x.m.shape
    k = u.shape[1]
    if K_c is None:
        y = trig_features(x, angle_idx)
        D = y.m.shape[1]
        zero = np.zeros((B, k, k)), np.zeros((B, D, k))
        tangents = () if du is None else (du, np.zeros((B, k, k, du.shape[2])), np.zeros((B, D, k, du.shape[2])))
        return joint(y, Moments(u, *zero, *tangents))
    perm, _ = transition_order(n, k, len(angle_idx))
    return trig_features(affine_control(x, u, du, None, K_c), angle_idx).take(perm)


def superposed_belief(x_a, u_a, x: Belief, v, dv=None, K_a=None, K_c=None) -> Belief:
    """Gaussian of ``xi = [x^a, u^a, dx, du]`` with ``dx = x`` and ``du = K_a dx + v +
    K_c (dx - m)`` (closed-loop superposition, thesis 2.6; ``K_a = K_c = None``: ``du = v``
    deterministic).  Batched ``x_a (B,n)``, ``u_a, v (B,k)``, ``K_* (B,k,n)``."""
    K_cov = None
    if K_a is not None or K_c is not None:
        K_cov = sum(K for K in (K_a, K_c) if K is not None)
    j = affine_control(x, v, dv, K_a, K_cov)
    return constants_first(np.concatenate([x_a, u_a], axis=1), j)


def residual_increment(g, z: Belief, x_a: np.ndarray, u_a: np.ndarray, G: np.ndarray, state_inputs: bool) -> Moments:
    """Moments of ``dx_{t+1} - dx_t = G_t [dx; du] + f(.)`` for the residual GP input ``z =
    [x^a, u^a, dx, du]`` (:func:`residual_input`, :func:`superposed_belief`; ``x_a (B,n)``,
    ``u_a (B,m)``, ``G (B,n,n+m)``), ``C`` over the rows ``dx``.  ``state_inputs``: the GP reads
    the real ``[x^a + dx, u^a + du]``, a shift of ``[dx, du]`` with the same covariance, so
    ``cov[[dx, du], f]`` is the GP's own cross-covariance (``gp.residual_inputs: state``)."""
    n, m = x_a.shape[1], u_a.shape[1]
    if not state_inputs:
        return linear_prior(gp_moments(g, z), z, G, slice(n + m, 2 * n + 2 * m), slice(n + m, 2 * n + m))
    d = z.take(np.arange(n + m, 2 * n + 2 * m))
    real = Belief(d.m + np.concatenate([x_a, u_a], axis=1), d.s, d.dm, d.ds)
    return linear_prior(gp_moments(g, real), d, G, slice(0, n + m), slice(0, n))


def unit_tangents(b: np.ndarray, k: int) -> tuple[Belief, np.ndarray]:
    """The beliefs of packed ``b (B,L)`` with their tangents w.r.t. ``p = [b, u]``
    (``P = L + k`` columns), and the tangents ``(B,k,P)`` of the control ``u``."""
    m, s = unpack(b)
    B, n = m.shape
    L = belief_dim(n)
    dmdb, dsdb = unpack_jacobian(n)
    dm = np.zeros((B, n, L + k))
    dm[:, :, :L] = dmdb
    ds = np.zeros((B, n, n, L + k))
    ds[:, :, :, :L] = dsdb
    du = np.zeros((B, k, L + k))
    du[:, :, L:] = np.eye(k)
    return Belief(m, s, dm, ds), du


def packed_jacobian(x: Belief) -> tuple[np.ndarray, np.ndarray]:
    """``(b (B,L), db/dp (B,L,P))`` of the packed beliefs and their tangents."""
    return pack(x.m, x.s), pack(x.dm.swapaxes(1, 2), np.moveaxis(x.ds, 3, 1)).swapaxes(1, 2)
