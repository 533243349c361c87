"""The learning algorithms by name (the ``algorithm:`` key of a spec)."""
from __future__ import annotations

import numpy as np

from ..spec import ExperimentSpec
from ..systems import Model, Plant
from .loop import Algorithm
from .pilco import Pilco
from .pilco_ilqr import PilcoIlqr
from .pirem_ilqr import PiremIlqr
from .pirem_rbf import Pirem

#: The learning algorithms by spec name: ``(spec, model, u_max) -> Algorithm``.
LEARNERS = {
    "pilco": lambda spec, model, u_max: Pilco(spec, model, u_max),
    "pirem": lambda spec, model, u_max: Pirem(spec, model, u_max),
    "pilco-ilqr": lambda spec, model, u_max: PilcoIlqr(spec, model, u_max),
    "pirem-ilqr-open": lambda spec, model, u_max: PiremIlqr(spec, model, u_max, closed_loop=False),
    "pirem-ilqr-closed": lambda spec, model, u_max: PiremIlqr(spec, model, u_max, closed_loop=True),
}


def make_algorithm(spec: ExperimentSpec, plant: Plant, model: Model, u_max: np.ndarray) -> Algorithm:
    """PILCO (Alg. 1), PIREM (Alg. 2), PILCO-iLQR (Alg. 3) or PIREM-iLQR (Alg. 4)."""
    if spec.algorithm not in LEARNERS:
        raise ValueError(f"unknown algorithm {spec.algorithm!r}")
    return LEARNERS[spec.algorithm](spec, model, u_max)
