"""The algorithms by name (the ``algorithm:`` key of a spec), built from the registry's entries
(:mod:`pirem.registry`)."""
from __future__ import annotations

import importlib
from typing import Callable

import numpy as np

from ..registry import AlgorithmEntry, algorithm_entry
from ..spec import ExperimentSpec
from ..systems import Model
from .loop import Algorithm


def builder_of(entry: AlgorithmEntry) -> Callable[..., Algorithm]:
    """The callable an entry's ``builder`` (``module:attribute``) names."""
    module, _, attribute = entry.builder.partition(":")
    return getattr(importlib.import_module(module), attribute)


def make_algorithm(spec: ExperimentSpec, model: Model, u_max: np.ndarray) -> Algorithm:
    """The algorithm of ``spec``: model-based iLQR, PILCO (Alg. 1), PIREM (Alg. 2), PILCO-iLQR (Alg. 3),
    PIREM-iLQR (Alg. 4) or any other registered one."""
    entry = algorithm_entry(spec.algorithm)
    if entry is None:
        raise ValueError(f"unknown algorithm {spec.algorithm!r}")
    return builder_of(entry)(spec, model, u_max, **entry.options)
