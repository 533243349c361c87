"""The true state of stored train rollouts and how well the stored prediction covers it.

A plant that knows its true state (the PyBullet ball and plate, the pendulum) stores it
per step in the rollout's extras as ``true_state``: row ``s`` is the state *after* step
``s``, so it lines up with the measured ``x[s + 1]`` and with row ``s + 1`` of the
iteration's prediction (``/prediction``, mean ``(T+1, n)`` and std in real-state
coordinates; row 0 is the start distribution, which has no stored true counterpart).
Nothing here falls back to the measured state: without ``true_state`` the answer is
``None``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..store import RunReader

#: Half-width of the predicted band, in predicted standard deviations.
BAND_SIGMAS = 2.0


@dataclass
class IterationTruth:
    """One iteration's train rollout beside its prediction.

    ``t`` (T+1,) rollout times (empty without a train rollout); ``x`` (T+1, n) the
    measured states or ``None``; ``true`` (T, n) true states after each step or ``None``;
    ``mean``, ``std`` (T'+1, n) the prediction or ``None`` (no ``/prediction`` stored).
    """

    iteration: int
    t: np.ndarray
    x: np.ndarray | None
    true: np.ndarray | None
    mean: np.ndarray | None
    std: np.ndarray | None


def read_iteration(reader: RunReader, k: int) -> IterationTruth:
    """The (first) train rollout and the prediction of intact iteration ``k``."""
    rollouts = reader.rollouts(iteration=k, kind="train", damaged=False)
    t, x, true = np.zeros(0), None, None
    if rollouts:
        t = np.asarray(rollouts[0]["t"], float)
        x = np.asarray(rollouts[0]["x"], float)
        true = rollouts[0]["extras"].get("true_state")
    if true is not None:
        true = np.asarray(true, float).reshape(len(t) - 1, -1)
    pred = [m.data for m in reader.messages("/prediction", iteration=k, damaged=False)]
    mean = std = None
    if pred:
        pred.sort(key=lambda p: p["step"])
        mean = np.asarray([p["mean"] for p in pred], float)
        std = np.asarray([p["std"] for p in pred], float)
    return IterationTruth(k, t, x, true, mean, std)


def within_band_fraction(mean: np.ndarray, std: np.ndarray, true: np.ndarray) -> float | None:
    """Fraction of the (time step, state dimension) pairs of ``true`` (T, n) that lie in
    ``mean[s + 1] ± 2 std[s + 1]`` (bounds included), pooled over steps and dimensions.

    Steps are compared up to the shorter of rollout and prediction.  A step whose true
    state is not finite (a rollout that failed) is left out; a non-finite predicted value
    covers nothing (counts as outside).  A zero covariance (a deterministic prediction)
    is a band of zero width.  ``None`` when no pair is left.
    """
    steps = min(len(true), len(mean) - 1)
    true = np.asarray(true[:steps], float)
    m, s = np.asarray(mean[1:steps + 1], float), np.asarray(std[1:steps + 1], float)
    rows = np.all(np.isfinite(true), axis=1)
    if not rows.any():
        return None
    inside = np.abs(true[rows] - m[rows]) <= BAND_SIGMAS * s[rows]
    return float(np.mean(inside))


def calibration_2sigma(truth: IterationTruth) -> float | None:
    """:func:`within_band_fraction` of one iteration; ``None`` without a prediction or a true state."""
    if truth.mean is None or truth.true is None:
        return None
    return within_band_fraction(truth.mean, truth.std, truth.true)


def final_true_state(truth: IterationTruth) -> list[float] | None:
    """The true state after the rollout's last step, or ``None`` if none is stored."""
    if truth.true is None or len(truth.true) == 0:
        return None
    return [float(v) for v in truth.true[-1]]
