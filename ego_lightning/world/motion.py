"""Deterministic motion as functions of time (frame index), so any frame can be evaluated on its own."""

from __future__ import annotations

import math

import numpy as np


def clamp(v: float, lo: float, hi: float) -> float:
    """``v`` limited to [lo, hi], as a Python float (cheaper than ``np.clip`` on scalars)."""
    return float(min(hi, max(lo, v)))


def min_jerk(s: float) -> float:
    """Minimum-jerk easing of ``s`` in [0, 1] (zero velocity and acceleration at both ends)."""
    s = min(1.0, max(0.0, s))
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class Path:
    """Piecewise minimum-jerk interpolation through keyframes ``(t_k, v_k)``; ``v_k`` are ``(D,)`` vectors.
    Before the first and after the last keyframe the value holds."""

    def __init__(self, times, values) -> None:
        t = np.asarray(times, dtype=np.float64)
        v = np.asarray(values, dtype=np.float64)
        if t.ndim != 1 or len(t) == 0 or v.shape[0] != len(t):
            raise ValueError(f"Path: need matching times (K,) and values (K, D), got {t.shape} and {v.shape}")
        if np.any(np.diff(t) < 0):
            raise ValueError("Path: keyframe times must not decrease")
        self.times, self.values = t, v.reshape(len(t), -1)

    def __call__(self, t: float) -> np.ndarray:
        ts = self.times
        if t <= ts[0]:
            return self.values[0].copy()
        if t >= ts[-1]:
            return self.values[-1].copy()
        i = int(np.searchsorted(ts, t, side="right")) - 1
        dt = ts[i + 1] - ts[i]
        s = 1.0 if dt <= 0 else min_jerk((t - ts[i]) / dt)
        return self.values[i] + (self.values[i + 1] - self.values[i]) * s


class Wobble:
    """A smooth random ``(D,)`` signal: per dimension a sum of ``n`` sinusoids with random frequency
    (``freq`` range, Hz) and phase; each dimension has roughly the given peak amplitude."""

    def __init__(self, rng: np.random.Generator, amp, fps: float, freq=(0.15, 0.9), n: int = 3) -> None:
        amp = np.atleast_1d(np.asarray(amp, dtype=np.float64))
        self.amp = amp
        self.w = 2 * math.pi * rng.uniform(freq[0], freq[1], (len(amp), n)) / fps
        self.phase = rng.uniform(0, 2 * math.pi, (len(amp), n))
        self.weight = rng.uniform(0.5, 1.0, (len(amp), n))
        self.weight /= self.weight.sum(axis=1, keepdims=True)

    def __call__(self, t: float) -> np.ndarray:
        return self.amp * (self.weight * np.sin(self.w * t + self.phase)).sum(axis=1)
