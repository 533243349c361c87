"""The plate's actuator: a delay line of commanded tilts and a first-order lag (thesis fig. 3.9).

The commanded tilt is the integral of the (rate-limited) controls; within a control step the
reference ramps linearly to the new command, delayed by ``delay_steps`` control steps, and the
plate follows it through a first-order lag with time constant ``lag_s``:
``tilt <- reference + (tilt - reference) exp(-h / lag_s)`` per physics step of length ``h``
(the reference itself when ``lag_s`` is 0).  On the KUKA mount the arm is the lag and only
the delay line is used.
"""
from __future__ import annotations

import math

import numpy as np


class Actuator:
    """State: ``command`` (the commanded tilt), the last ``delay_steps + 2`` commands and
    ``tilt``, the lag's output."""

    def __init__(self, delay_steps: int, lag_s: float, h: float):
        self.delay_steps, self.lag_s, self.h = delay_steps, lag_s, h
        self.command = np.zeros(2)
        self.tilt = np.zeros(2)
        self._history: list[np.ndarray] = []

    def reset(self, tilt: np.ndarray) -> None:
        """Commanded, delayed and lagged tilt all at ``tilt``."""
        self.command = tilt.copy()
        self.tilt = tilt.copy()
        self._history = [tilt.copy() for _ in range(self.delay_steps + 1)]

    def command_step(self, change: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add ``change`` to the command; the delayed reference's start and end over the
        control step ``(from, to)``."""
        d = self.delay_steps
        self.command = self.command + change
        self._history.append(self.command.copy())
        ref_from, ref_to = self._history[-d - 2], self._history[-d - 1]
        self._history = self._history[-(d + 2):]
        return ref_from, ref_to

    def follow(self, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One physics step of the lag towards ``reference``: the tilt it starts at and the
        rate that takes it to where the lag ends."""
        if self.lag_s > 0:
            alpha = math.exp(-self.h / self.lag_s)
            new = reference + (self.tilt - reference) * alpha
        else:
            new = reference.copy()
        rate = (new - self.tilt) / self.h
        start, self.tilt = self.tilt, new
        return start, rate
