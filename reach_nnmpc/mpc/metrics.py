"""Step-response metrics per joint (used by the closed loop, the demo and the tests).

For joint j with start q0_j = q_j(t_0), target r_j and step Δ_j = r_j − q0_j:

- ``rise_time_s``: time from the first crossing of 10 % of the step to the first crossing of 90 % (None if 90 % is
  never reached).
- ``settling_time_s``: the first time after which |q_j − r_j| stays ≤ band_j for the rest of the run, with
  band_j = max(2 % · |Δ_j|, ``min_band``) (None if the last sample is outside the band: never settled). Measured
  from t_0.
- ``overshoot_pct``: max excursion beyond r_j in the direction of the step, as % of |Δ_j| (≥ 0).
- ``steady_state_error``: |mean(r_j − q_j)| over the last ``ss_window`` seconds [rad].
- ``rmse``: sqrt(mean((r_j − q_j)²)) over the whole run [rad].

Lists are per joint; ``as_json()`` gives the demo's JSON keys (None → null).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

BAND_FRACTION = 0.02
"""The settling band: this fraction of the step ..."""
MIN_BAND = 1e-3
"""... but never narrower than this [rad]."""


def settling_band(step: npt.ArrayLike, band_fraction: float = BAND_FRACTION, min_band: float = MIN_BAND,
                  ) -> FloatArray:
    """The settling band [rad] of a step Δ (a scalar or one per joint): max(band_fraction·|Δ|, min_band)."""
    band: FloatArray = np.maximum(band_fraction * np.abs(np.asarray(step, dtype=np.float64)), min_band)
    return band


@dataclass(frozen=True)
class StepMetrics:
    rise_time_s: list[float | None]
    settling_time_s: list[float | None]
    overshoot_pct: list[float]
    steady_state_error: list[float]
    rmse: list[float]

    def as_json(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def all_settled(self) -> bool:
        return all(t is not None for t in self.settling_time_s)

    def max_settling_time(self) -> float | None:
        """The slowest joint's settling time (None if any joint never settles)."""
        if not self.all_settled:
            return None
        return max(float(t) for t in self.settling_time_s if t is not None)


def step_metrics(t: npt.ArrayLike, q: npt.ArrayLike, r: npt.ArrayLike, q0: npt.ArrayLike | None = None,
                 band_fraction: float = BAND_FRACTION, min_band: float = MIN_BAND, ss_window: float = 0.5,
                 ) -> StepMetrics:
    """Metrics of the response ``q`` (T × n) at times ``t`` (T,) to the constant target ``r`` (n,)."""
    t_arr = np.asarray(t, dtype=np.float64).reshape(-1)
    q_arr = np.asarray(q, dtype=np.float64)
    if q_arr.ndim == 1:
        q_arr = q_arr[:, None]
    if q_arr.shape[0] != t_arr.size or t_arr.size < 2:
        raise ValueError(f"need matching t (T,) and q (T × n) with T ≥ 2, got {t_arr.shape} and {q_arr.shape}")
    n = q_arr.shape[1]
    r_arr = np.broadcast_to(np.asarray(r, dtype=np.float64).reshape(-1), (n,))
    start = q_arr[0] if q0 is None else np.broadcast_to(np.asarray(q0, dtype=np.float64).reshape(-1), (n,))
    t_rel = t_arr - t_arr[0]
    tail = t_rel >= t_rel[-1] - ss_window
    rise: list[float | None] = []
    settle: list[float | None] = []
    over: list[float] = []
    sse: list[float] = []
    rmse: list[float] = []
    for j in range(n):
        step = float(r_arr[j] - start[j])
        err = r_arr[j] - q_arr[:, j]
        rmse.append(float(np.sqrt(np.mean(err * err))))
        sse.append(float(abs(np.mean(err[tail]))))
        band = float(settling_band(step, band_fraction, min_band))
        outside = np.nonzero(np.abs(err) > band)[0]
        if outside.size == 0:
            settle.append(0.0)
        elif outside[-1] == t_arr.size - 1:
            settle.append(None)
        else:
            settle.append(float(t_rel[outside[-1] + 1]))
        if abs(step) < 1e-12:
            rise.append(0.0)
            over.append(0.0)
            continue
        progress = (q_arr[:, j] - start[j]) / step
        over.append(float(max(0.0, (np.max(progress) - 1.0) * 100.0)))
        i10 = np.nonzero(progress >= 0.1)[0]
        i90 = np.nonzero(progress >= 0.9)[0]
        rise.append(None if i10.size == 0 or i90.size == 0 else float(t_rel[i90[0]] - t_rel[i10[0]]))
    return StepMetrics(rise, settle, over, sse, rmse)


def percentiles(values: npt.ArrayLike, qs: tuple[float, ...] = (50.0, 95.0, 99.0)) -> dict[str, float]:
    """{'p50': …, 'p95': …, 'p99': …, 'max': …} of a sample (NaN for an empty one)."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    out: dict[str, float] = {}
    for q in qs:
        out[f"p{q:g}"] = float(np.percentile(arr, q)) if arr.size else float("nan")
    out["max"] = float(np.max(arr)) if arr.size else float("nan")
    return out
