"""Sideways drift on the 1D plate: tilted about theta_x alone, a ball must keep its y.

The setup is mirror-symmetric about the x-z plane (start on y = 0, no y tilt), so the
closed-form expectation is y(t) = y(0) for every ball kind.  The rigid ball holds it.
The soft balls do not (known defect, measured by ``benchmarks/ball_drift.py``): their
meshes are exactly mirror-symmetric, but PyBullet's deformable solver resolves the face
contacts one after another in an order that breaks the symmetry, and a faceted ball
rolling along its mirror plane amplifies the difference (the rolling axis turns by up to
~15 deg).  Those cases are strict expected failures: they turn into failures of this
test the day the drift is gone, so that the marker is removed with the fix.  The rice
ball is a random polyhedron, not mirror-symmetric: it veers by design and is not tested here.
"""
import numpy as np
import pytest

from pirem.systems.bullet.plant import BulletBallPlate, BulletConfig

STEPS = 160          # 4 s at 40 Hz
TILT_DEG = 3.5       # ramped at the rate limit, then held


def y_excursion(kind: str, seed: int) -> float:
    """max |y - y0| of the true ball position over 4 s on the plate tilted about x alone."""
    cfg = BulletConfig(dims=1, ball=kind, start_mean=(0.6, 0.0, 0.0))
    plant = BulletBallPlate(cfg)
    try:
        plant.reset(np.random.default_rng(seed))
        lim = cfg.rate_limit * cfg.dt
        n_ramp = int(np.ceil(np.deg2rad(TILT_DEG) / lim))
        ys = []
        for k in range(STEPS):
            _, info = plant.step(np.array([-lim if k < n_ramp else 0.0]))
            assert info["status"] == "ok", info["message"]
            ys.append(info["ball_position"][1])   # world y = plate y while theta_y = 0
        assert abs(info["tilt"][1]) < 1e-9
    finally:
        plant.close()
    ys = np.asarray(ys)
    return float(np.max(np.abs(ys - ys[0])))


def test_rigid_ball_keeps_its_y():
    for seed in (0, 1):
        assert y_excursion("rigid", seed) <= 0.02


SOFT_DRIFT = pytest.mark.xfail(strict=True, reason="PyBullet's deformable face-contact order breaks the mirror "
                               "symmetry (benchmarks/ball_drift.py: sponge 0.048 m, water 0.094 m)")


@pytest.mark.parametrize("kind", [pytest.param("sponge", marks=SOFT_DRIFT),
                                  pytest.param("water", marks=[SOFT_DRIFT, pytest.mark.slow])])
def test_soft_ball_keeps_its_y(kind):
    assert max(y_excursion(kind, seed) for seed in (0, 1, 2)) <= 0.02
