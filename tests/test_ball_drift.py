"""Sideways drift on the 1D plate: tilted about theta_x alone, a ball must keep its y.

The setup is mirror-symmetric about the x-z plane (start on y = 0, no y tilt, mirror-symmetric
meshes), so the closed-form expectation is y(t) = y(0) for every ball kind.  The soft balls used
to drift by 2-5 cm (``benchmarks/ball_drift.py``).  The cause was the plate, not the mesh: the
plate is driven kinematically (its joints are reset to the actuator's tilt and rate before each
physics step) but is free during the step, so a soft ball's contact impulses swung the 5 kg
plate, and the deformable solver, applying the node contacts to that recoiling plate one after
another in a mirror-asymmetric order, gave the ball a y-asymmetric push at every step (the
plate's measured theta_y reached 3e-8 rad).  Rolling along its mirror plane the faceted shell
amplifies any asymmetry (the asymmetry of mirrored vertices grows ~300-fold per 0.8 s whatever
its origin), so that seed grew into centimetres.  In a deformable world the plate's links are
now ``PLATE_MASS_SCALE`` times heavier (effectively immovable, as a servo-held plate is):
the seed is 1000 times smaller and the drift ~2 mm.  The rice ball is a random polyhedron, not
mirror-symmetric: it veers by design and is not tested here.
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


@pytest.mark.parametrize("kind", ["sponge", "water"])
def test_soft_ball_keeps_its_y(kind):
    assert max(y_excursion(kind, seed) for seed in (0, 1, 2)) <= 0.02
