"""Tests for pirem.control.policies."""

import json

import numpy as np
import pytest

from pirem.control.policies import (
    SuperposedPolicy,
    TimeVaryingAffinePolicy,
    policy_from_dict,
)


def _affine(rng, T=5, n=3, m=2, lim=True):
    x_ref = rng.normal(size=(T + 1, n))
    u_ref = rng.normal(size=(T, m))
    K = rng.normal(size=(T, m, n))
    if lim:
        return TimeVaryingAffinePolicy(x_ref, u_ref, K, u_min=-np.ones(m), u_max=[0.5, 2.0])
    return TimeVaryingAffinePolicy(x_ref, u_ref, K)


def test_affine_formula_and_clipping():
    rng = np.random.default_rng(0)
    p = _affine(rng, lim=False)
    pl = _affine(np.random.default_rng(0))
    for t in range(5):
        x = rng.normal(size=3) * 3
        u = p.u_ref[t] + p.K[t] @ (x - p.x_ref[t])
        np.testing.assert_allclose(p(x, t), u, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(pl(x, t), np.clip(u, [-1, -1], [0.5, 2.0]), atol=1e-14)
    # batch
    X = rng.normal(size=(7, 3))
    np.testing.assert_allclose(pl(X, 2), np.stack([pl(x, 2) for x in X]))
    with pytest.raises(IndexError):
        p(np.zeros(3), 5)


def test_affine_clipping_hits_limits():
    p = TimeVaryingAffinePolicy(np.zeros((2, 1)), [[0.0]], [[[10.0]]], u_min=-1.0, u_max=1.0)
    assert p(np.array([1.0]), 0)[0] == 1.0
    assert p(np.array([-1.0]), 0)[0] == -1.0
    assert p(np.array([0.05]), 0)[0] == pytest.approx(0.5)


def test_superposed_and_roundtrip():
    rng = np.random.default_rng(1)
    base = _affine(rng, lim=False)
    res = _affine(rng, lim=False)
    sp = SuperposedPolicy(base, res, u_min=[-0.3, -0.3], u_max=[0.3, 0.4])
    for t in range(5):
        x = rng.normal(size=3)
        np.testing.assert_allclose(
            sp(x, t), np.clip(base(x, t) + res(x, t), [-0.3, -0.3], [0.3, 0.4]), atol=1e-14
        )
    d = json.loads(json.dumps(sp.to_dict()))
    assert d["kind"] == "superposed" and d["base"]["kind"] == "affine"
    sp2 = policy_from_dict(d)
    x = rng.normal(size=3)
    for t in range(5):
        np.testing.assert_array_equal(sp2(x, t), sp(x, t))
    p2 = TimeVaryingAffinePolicy.from_dict(json.loads(json.dumps(base.to_dict())))
    np.testing.assert_array_equal(p2(x, 1), base(x, 1))
    with pytest.raises(ValueError):
        policy_from_dict({"kind": "nope"})
