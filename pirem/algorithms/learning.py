"""The learning algorithms by name (the ``algorithm:`` key of a spec)."""
from __future__ import annotations

import numpy as np

from ..spec import ExperimentSpec
from ..systems import Model, Plant
from .loop import Algorithm


def make_algorithm(spec: ExperimentSpec, plant: Plant, model: Model, u_max: np.ndarray) -> Algorithm:
    """PILCO (Alg. 1), PIREM (Alg. 2), PILCO-iLQR (Alg. 3) or PIREM-iLQR (Alg. 4)."""
    name = spec.algorithm
    if name == "pilco":
        from .pilco import Pilco

        return Pilco(spec, model, u_max)
    if name == "pirem":
        from .pirem_rbf import Pirem

        return Pirem(spec, model, u_max)
    if name == "pilco-ilqr":
        from .pilco_ilqr import PilcoIlqr

        return PilcoIlqr(spec, model, u_max)
    if name in ("pirem-ilqr-open", "pirem-ilqr-closed"):
        from .pirem_ilqr import PiremIlqr

        return PiremIlqr(spec, model, u_max, closed_loop=name.endswith("closed"))
    raise ValueError(f"unknown algorithm {name!r}")
