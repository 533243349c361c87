"""benchmarks/hold_diagnostics.py's gain scaling keeps the planned mean path: on the predicted
mean the scaled policy commands what the stored one does, and off it the feedback is scaled."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from hold_diagnostics import scaled_gains  # noqa: E402

from pirem.control.policies import SuperposedPolicy, TimeVaryingAffinePolicy  # noqa: E402


@pytest.mark.fast
def test_scaled_gains_keep_the_commands_on_the_mean_path_and_scale_the_feedback():
    rng = np.random.default_rng(0)
    T, n, m, t0, s = 12, 3, 1, 5, 0.3
    base = TimeVaryingAffinePolicy(rng.normal(size=(T + 1, n)), rng.normal(size=(T, m)), rng.normal(size=(T, m, n)))
    residual = TimeVaryingAffinePolicy(rng.normal(size=(T + 1, n)), rng.normal(size=(T, m)),
                                       0.1 * rng.normal(size=(T, m, n)))
    stored = SuperposedPolicy(base, residual)          # no limits: the commands are affine in x
    mean = rng.normal(size=(T + 1, n))
    scaled = scaled_gains(stored, mean, s, t0)
    dx = rng.normal(size=n)
    for t in range(T):
        assert np.allclose(scaled(mean[t], t), stored(mean[t], t), rtol=0, atol=1e-12)
        # off the mean path the model's feedback on the deviation is scaled from t0 on
        gain = s if t >= t0 else 1.0
        want = stored(mean[t], t) + (gain * base.K[t] + residual.K[t]) @ dx
        assert np.allclose(scaled(mean[t] + dx, t), want, rtol=0, atol=1e-12)
    assert np.array_equal(stored.base.K, base.K)       # the stored policy is left as it was
