"""Exact counting along vehicles sorted by time, for the batch runners (all rows at once).

A row's count of probe events up to time t is its cumulative sum over the vehicles sorted by
that event's time, gathered at ``searchsorted(sorted_times, t, side="right")``. :class:`BatchData`
is what the batch runner has counted so, as it hands it to a model (``Model.batch_interval``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from estimation.config import FilterConfig
    from estimation.trips import Trips


def cumulative(values: np.ndarray, dtype=np.int32) -> np.ndarray:
    """Row-wise cumulative sums with a leading 0 column: (S, V) -> (S, V + 1)."""
    out = np.zeros((values.shape[0], values.shape[1] + 1), dtype=dtype)
    np.cumsum(values, axis=1, dtype=dtype, out=out[:, 1:])
    return out


def cumulative_sum(flags: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Row-wise cumulative sums of ``values`` where ``flags`` (0 elsewhere), with a leading 0 column: (S, V) flags
    and (V,) values -> (S, V + 1) floats; the numbers of ``cumulative(flags * values, dtype=float)``, written in
    place.
    """
    out = np.empty((flags.shape[0], flags.shape[1] + 1))
    out[:, 0] = 0.0
    np.multiply(flags, values[None, :], out=out[:, 1:])
    np.cumsum(out[:, 1:], axis=1, out=out[:, 1:])
    return out


def forward_fill(values: np.ndarray, have: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Along axis 1, each entry where ``have`` is False takes the last one where it is True
    (``first`` before any)."""
    k = values.shape[1]
    idx = np.where(have, np.arange(1, k + 1), 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    padded = np.concatenate([first[:, None], values], axis=1)
    return np.take_along_axis(padded, idx, axis=1)


def first_at_or_after(grid: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``np.searchsorted(grid, times, side="left")`` for an evenly spaced ``grid`` (``np.arange``), in a few passes
    over ``times`` rather than a search each: the index of the first grid time >= each time (``len(grid)`` after
    the last, and for ``inf``), from the spacing, then checked against the grid itself.

    :param grid: increasing, evenly spaced times.
    :param times: any shape; ``inf`` allowed.
    """
    n = len(grid)
    if n < 2:
        return np.searchsorted(grid, times, side="left")
    with np.errstate(invalid="ignore"):
        guess = np.ceil((times - grid[0]) / (grid[1] - grid[0]))
    index = np.clip(np.nan_to_num(guess, nan=n, posinf=n, neginf=0), 0, n).astype(np.int64)
    padded = np.concatenate([[-np.inf], grid, [np.inf]])  # padded[i + 1] is grid[i]
    while True:  # on an even grid the guess is one off at most, in either direction
        late = (index > 0) & (padded[index] >= times)  # grid[index - 1] >= t: too far right
        early = (index < n) & (padded[index + 1] < times)  # grid[index] < t: too far left
        if not (late.any() or early.any()):
            return index
        index = index - late + early


@dataclass
class BatchData:
    """What a batch run has computed before the models' fields: the vehicles sorted by entry and by
    exit time, each sample's cumulative probe counts along those orders, and the instants.

    Shapes: S samples, V vehicles, K instants. ``*_sorted`` (V,), ``cum_*`` (S, V + 1), the rest (S, K)
    unless said.

    :param trips: the approach's vehicles.
    :param config: the filter configuration.
    :param t0: t_0.
    :param times: the instants t_k.
    :param dt: t_k - t_{k-1}.
    :param ent_sorted: entry times, sorted.
    :param ext_sorted: exit times, sorted.
    :param p_ext: the probe flags in exit order (S, V).
    :param tt_ext: travel times in exit order (V,).
    :param cum_ent: probes entered up to each vehicle in entry order.
    :param cum_ext: probes exited up to each vehicle in exit order.
    :param ent_start: probes entered before t_0 (S,).
    :param ext_start: probes exited before t_0 (S,).
    :param i_ent: vehicles entered by t_k (the gather index into ``cum_ent``).
    :param i_ext: vehicles exited by t_k (the gather index into ``cum_ext``).
    :param ent_k: probes entered by t_k.
    :param ext_k: probes exited by t_k.
    """

    trips: Trips
    config: FilterConfig
    t0: float
    times: np.ndarray
    dt: np.ndarray
    ent_sorted: np.ndarray
    ext_sorted: np.ndarray
    p_ext: np.ndarray
    tt_ext: np.ndarray
    cum_ent: np.ndarray
    cum_ext: np.ndarray
    ent_start: np.ndarray
    ext_start: np.ndarray
    i_ent: np.ndarray
    i_ext: np.ndarray
    ent_k: np.ndarray
    ext_k: np.ndarray
