"""Learning algorithms: model-based iLQR, PILCO, PIREM and their iLQR variants."""
from .build import build_experiment, run_experiment
from .loop import Experiment, IterationSummary, Plan, RunFailure, is_success, train
from .rerun import Episode, Rerun, rerun

__all__ = ["build_experiment", "Episode", "Experiment", "IterationSummary", "Plan", "Rerun", "RunFailure",
           "is_success", "rerun", "run_experiment", "train"]
