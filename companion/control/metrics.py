"""Response metrics of time series: step metrics (rise, settling, overshoot) and RMSE.

Pure functions on numpy arrays; used by the tuner, the tests and the reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response from ``y0`` to ``y_final``.

    Attributes:
        rise_time_s: time from 10 % to 90 % of the step [s] (inf if never reached).
        settling_time_s: last time the response is outside the band
            ``|y - y_final| <= settle_frac |y_final - y0|`` [s, from the step] (inf if it
            ends outside the band).
        overshoot_frac: largest excursion beyond ``y_final`` as a fraction of the step
            size (0 if none).
        final_error_frac: ``|y[-1] - y_final|`` as a fraction of the step size.
        itae: integral of t |e(t)| dt with e = y - y_final [unit s^2].
    """

    rise_time_s: float
    settling_time_s: float
    overshoot_frac: float
    final_error_frac: float
    itae: float


def step_metrics(
    t_s: np.ndarray,
    y: np.ndarray,
    y0: float,
    y_final: float,
    t_step_s: float = 0.0,
    settle_frac: float = 0.02,
) -> StepMetrics:
    """Step metrics of the samples ``y`` at times ``t_s`` of a step at ``t_step_s``."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    size = y_final - y0
    if size == 0.0:
        raise ValueError("y_final: must differ from y0 for step metrics")
    keep = t >= t_step_s
    t, y = t[keep] - t_step_s, y[keep]
    frac = (y - y0) / size  # 0 at start, 1 at target, > 1 when overshooting

    def first_cross(level: float) -> float:
        idx = np.nonzero(frac >= level)[0]
        return float(t[idx[0]]) if idx.size else math.inf

    rise = first_cross(0.9) - first_cross(0.1)
    outside = np.nonzero(np.abs(frac - 1.0) > settle_frac)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = math.inf
    else:
        settling = float(t[outside[-1] + 1])
    overshoot = max(0.0, float(frac.max()) - 1.0)
    err = np.abs(y - y_final)
    itae = float(np.trapezoid(t * err, t)) if len(t) > 1 else 0.0
    return StepMetrics(rise, settling, overshoot, abs(float(frac[-1]) - 1.0), itae)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Root-mean-square of the Euclidean distance between rows of ``a`` and ``b``."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d2 = np.sum(d * d, axis=-1) if d.ndim > 1 else d * d
    return float(math.sqrt(float(np.mean(d2))))
