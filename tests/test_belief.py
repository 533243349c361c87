"""Tests for pirem.features and pirem.belief (Monte Carlo + finite differences)."""

import numpy as np
import pytest

from pirem.features import augment, augment_jacobian, augment_moments

N_MC = 200_000


def rel_err(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-12)


def fd_m(f, m, h=1e-5):
    cols = []
    for i in range(m.size):
        e = np.zeros_like(m)
        e[i] = h
        cols.append((np.asarray(f(m + e)) - np.asarray(f(m - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def fd_s(f, s, h=1e-5):
    D = s.shape[0]
    out = None
    for p in range(D):
        for q in range(D):
            E = np.zeros_like(s)
            E[p, q] += 0.5 * h
            E[q, p] += 0.5 * h
            v = (np.asarray(f(s + E)) - np.asarray(f(s - E))) / (2 * h)
            if out is None:
                out = np.zeros(v.shape + (D, D))
            out[..., p, q] = v
    return out


def mc_check(x, y, M, S, C, k=5.0):
    n = x.shape[0]
    my = y.mean(0)
    se = y.std(0) / np.sqrt(n)
    assert np.all(np.abs(my - M) <= k * se + 1e-12), (my, M, se)
    yc = y - my
    xc = x - x.mean(0)
    pyy = yc[:, :, None] * yc[:, None, :]
    assert np.all(np.abs(pyy.mean(0) - S) <= k * pyy.std(0) / np.sqrt(n) + 1e-12), (pyy.mean(0), S)
    pxy = xc[:, :, None] * yc[:, None, :]
    assert np.all(np.abs(pxy.mean(0) - C) <= k * pxy.std(0) / np.sqrt(n) + 1e-12), (pxy.mean(0), C)


def random_cov(rng, D, scale=0.5):
    A = rng.normal(size=(D, D)) * scale
    return A @ A.T + 0.05 * np.eye(D)


# ---------------------------------------------------------------- features (gTrig)


def test_augment_layout():
    x = np.array([[0.1, 0.2, 0.3]])
    y = augment(x, [2, 0])
    np.testing.assert_allclose(
        y, [[0.1, 0.2, 0.3, np.sin(0.3), np.cos(0.3), np.sin(0.1), np.cos(0.1)]]
    )
    J = augment_jacobian(x[0], [2, 0])
    assert rel_err(J, fd_m(lambda z: augment(z, [2, 0]), x[0])) < 1e-6


def test_augment_moments_monte_carlo():
    rng = np.random.default_rng(21)
    n = 3
    m = rng.normal(size=n)
    s = random_cov(rng, n, 0.6)
    idx = [1, 2]
    M, S, C = augment_moments(m, s, idx)
    x = rng.multivariate_normal(m, s, size=N_MC)
    mc_check(x, augment(x, idx), M, S, C)


def test_augment_moments_derivatives():
    rng = np.random.default_rng(22)
    n = 3
    m = rng.normal(size=n)
    s = random_cov(rng, n, 0.6)
    idx = [0, 2]
    _, _, _, d = augment_moments(m, s, idx, derivatives=True)
    for i, name in enumerate("MSC"):
        assert rel_err(getattr(d, f"d{name}dm"), fd_m(lambda mm: augment_moments(mm, s, idx)[i], m)) < 1e-6
        assert rel_err(getattr(d, f"d{name}ds"), fd_s(lambda ss: augment_moments(m, ss, idx)[i], s)) < 1e-6


def test_augment_no_angles():
    m = np.array([0.3, -0.2])
    s = np.array([[0.2, 0.05], [0.05, 0.1]])
    M, S, C = augment_moments(m, s, [])
    np.testing.assert_allclose(M, m)
    np.testing.assert_allclose(S, s)
    np.testing.assert_allclose(C, s)
