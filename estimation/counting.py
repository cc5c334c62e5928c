"""Exact counting along vehicles sorted by time, for the batch runners (all rows at once).

A row's count of probe events up to time t is its cumulative sum over the vehicles sorted by
that event's time, gathered at ``searchsorted(sorted_times, t, side="right")``.
"""

from __future__ import annotations

import numpy as np


def cumulative(values: np.ndarray, dtype=np.int32) -> np.ndarray:
    """Row-wise cumulative sums with a leading 0 column: (S, V) -> (S, V + 1)."""
    out = np.zeros((values.shape[0], values.shape[1] + 1), dtype=dtype)
    np.cumsum(values, axis=1, dtype=dtype, out=out[:, 1:])
    return out


def forward_fill(values: np.ndarray, have: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Along axis 1, each entry where ``have`` is False takes the last one where it is True
    (``first`` before any)."""
    k = values.shape[1]
    idx = np.where(have, np.arange(1, k + 1), 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    padded = np.concatenate([first[:, None], values], axis=1)
    return np.take_along_axis(padded, idx, axis=1)
