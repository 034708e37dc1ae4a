"""Figures of merit of one run (the table of `auv paper`, `auv compare` and campaigns)."""

from __future__ import annotations

import math

import numpy as np

from auv_tools.offline.closed_loop import RunRecord

ERR_TIMES = (20.0, 40.0, 60.0, 100.0, 200.0)


def settle_time(t: np.ndarray, err: np.ndarray, threshold: float) -> float | None:
    """Time after which |ξ̃| stays below `threshold` to the end of the run (None if never)."""
    above = np.nonzero(err >= threshold)[0]
    if len(above) == 0:
        return float(t[0])
    last = above[-1]
    if last + 1 >= len(t):
        return None
    return float(t[last + 1])


def _value_at(t: np.ndarray, y: np.ndarray, when: float, dt: float) -> float | None:
    """y at time `when`; the run's end (t[-1] + dt) counts as its last sample."""
    if len(t) == 0 or when > t[-1] + dt + 1e-9:
        return None
    return float(y[min(np.searchsorted(t, when - 1e-9), len(t) - 1)])


def _row_durations(t: np.ndarray) -> np.ndarray:
    """How long each row holds (zero-order hold to the next row; the last holds the median
    step). Real-time logs are irregular, so every time integral weights rows by these."""
    if len(t) < 2:
        return np.zeros(len(t))
    steps = np.diff(t)
    return np.append(steps, np.median(steps))


def compute_metrics(run: RunRecord) -> dict:
    t, err = run.t, run.err
    if len(t) == 0:
        return {"name": run.name, "duration_s": 0.0, "diverged": bool(run.diverged), "samples": 0}
    w = _row_durations(t)
    dt = float(w[-1])
    euler_deg = np.degrees(run.euler)
    roll = np.abs(euler_deg[:, 0])
    after10 = t >= 10.0
    first10 = t <= 10.0
    last50 = t >= t[-1] - 50.0 + 1e-9
    speed = np.linalg.norm(run.V, axis=1)
    tv = np.abs(np.diff(euler_deg[first10], axis=0)).sum() if first10.sum() > 1 else 0.0
    return {
        "name": run.name,
        "duration_s": float(t[-1] + dt),
        "diverged": bool(run.diverged),
        "err_norm_at": {f"{x:g}": _value_at(t, err, x, dt) for x in ERR_TIMES},
        "settle_time_0p5": settle_time(t, err, 0.5),
        "settle_time_0p1": settle_time(t, err, 0.1),
        "max_roll_deg": float(roll.max()),
        "max_roll_deg_after_10s": float(roll[after10].max()) if after10.any() else None,
        "thrust_saturated_s": float(w[run.flags[:, 0] != 0].sum()),
        "torque_saturated_s": [float(w[run.flags[:, i] != 0].sum()) for i in (1, 2, 3)],
        "euler_total_variation_10s_deg": float(tv),
        "rms_err_last_50s": float(math.sqrt(np.average(err[last50] ** 2, weights=w[last50] + 1e-12))),
        "max_err_last_50s": float(err[last50].max()),
        "iae": float((err * w).sum()),
        "effort": float((np.abs(run.thrust) * speed * w).sum()),
    }


def json_safe(value):
    """Metrics with NaN/inf replaced by None, so the output stays valid JSON."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
