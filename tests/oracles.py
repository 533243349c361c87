"""Independent oracles shared by the tests: central finite differences and Monte Carlo checks."""

import numpy as np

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
    """Compare (M, S, C) with sample moments of y and cov[x, y], SE-based tolerance."""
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


def oscillation_period(step, x0, dt: float, t_max: float) -> float:
    """Time between the first two downward zero crossings of the angle ``x[:, 1]`` when
    ``x <- step(x, 0)`` advances ``dt`` per call from ``x0 (1, 2)`` for up to ``t_max``."""
    x, th = np.asarray(x0, float), []
    for _ in range(int(t_max / dt)):
        x = step(x, np.zeros((1, 1)))
        th.append(x[0, 1])
    th = np.array(th)
    down = np.where((th[:-1] > 0) & (th[1:] <= 0))[0]
    return float((down[1] - down[0]) * dt)
