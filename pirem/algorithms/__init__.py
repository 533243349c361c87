"""Learning algorithms: model-based iLQR, PILCO, PIREM and their iLQR variants."""
from .build import build_experiment
from .loop import Experiment, IterationSummary, Plan, is_success, train

__all__ = ["build_experiment", "Experiment", "IterationSummary", "Plan", "is_success", "train"]
