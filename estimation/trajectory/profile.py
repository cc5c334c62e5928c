"""The arrivals' shape over the signal cycle: platoons from an upstream signal on the same cycle.

The trajectory model expects the non-probes behind the last probe at the learned rate ``mu``, spread evenly in
time. Downstream of a signal on the same cycle they come in platoons: most in one part of the cycle, few in the
rest. An even spread then puts vehicles in the queue on red that in fact came on green and drove through (the
model over-counts). :class:`CycleProfile` learns the shape: the probes' entries counted in bins of the cycle
(forgotten over ``memory_cycles`` cycles); the shape of bin ``b`` is ``c_b / c̄`` shrunk toward 1 by the
positive-part James-Stein factor ``w = max(0, 1 - (B - 3) / X²)``, ``X² = Σ (c_b - c̄)² / c̄`` the counts'
chi-square against an even spread. Under random arrivals ``X²`` is about ``B - 1`` and the shape stays near 1;
under platoons it is many times that and the shape follows the counts. The mean rate is not changed: the shape
averages 1 over the cycle.
"""

from __future__ import annotations

import math

BIN_S = 10.0  # the bins' width (s), about
MEMORY_CYCLES = 30.0  # the counts forget over this many cycles


class CycleProfile:
    """The relative arrival rate in each part of the cycle (mean 1), from the probes' entry times.

    :param cycle_s: the signal cycle (s); the bins are phases of ``t mod cycle_s``.
    :param bin_s: the bins' width (s), rounded so that they tile the cycle (at least 4 bins).
    :param memory_cycles: the forgetting time constant, in cycles.
    """

    def __init__(self, cycle_s: float, bin_s: float = BIN_S, memory_cycles: float = MEMORY_CYCLES) -> None:
        if not (math.isfinite(cycle_s) and cycle_s > 0):
            raise ValueError(f"cycle_s must be > 0, got {cycle_s!r}")
        self.cycle = float(cycle_s)
        self.bins = max(int(round(self.cycle / bin_s)), 4)
        self.width = self.cycle / self.bins
        self.memory = float(memory_cycles) * self.cycle
        self.counts = [0.0] * self.bins  # c_b: entries per bin, forgotten
        self.shape = [1.0] * self.bins
        self._t: float | None = None

    def bin(self, t: float) -> int:
        """The bin of time ``t``."""
        return int((t % self.cycle) / self.width) % self.bins

    def step(self, t: float, entries: int) -> None:
        """Move to ``t`` (forgetting) and count ``entries`` probes that entered at ``t``; refresh the shape.

        :param t: now (s).
        :param entries: probes that entered the stretch at its upstream end at ``t``.
        """
        if self._t is not None and t > self._t:
            k = math.exp(-(t - self._t) / self.memory)
            self.counts = [c * k for c in self.counts]
        self._t = t if self._t is None else max(self._t, t)
        if entries:
            self.counts[self.bin(t)] += entries
            self._refresh()

    def _refresh(self) -> None:
        mean = sum(self.counts) / self.bins
        if mean <= 0:
            self.shape = [1.0] * self.bins
            return
        chi2 = sum((c - mean) ** 2 for c in self.counts) / mean
        w = max(0.0, 1.0 - (self.bins - 3) / chi2) if chi2 > 0 else 0.0  # positive-part James-Stein
        self.shape = [1.0 + w * (c / mean - 1.0) for c in self.counts]

    def factor(self, t: float) -> float:
        """The relative arrival rate at ``t`` (1: the mean rate)."""
        return self.shape[self.bin(t)]
