"""Innovation-based adaptive variance: how surprised the reports are, against how surprised the model says they
should be (Mehra 1972's innovation consistency; the adaptive filter of Aljamal et al., Sensors 2019).

A filter that predicts a quantity with variance ``S`` and then measures it sees the innovation ``nu`` (measured
minus predicted). If the model's noise is right, the normalised innovation squared ``NIS = nu^2 / S`` has mean 1;
if the model understates its noise by a factor ``q``, the mean is ``q``. :class:`InnovationConsistency` keeps that
mean over the recent innovations (exponentially forgotten, shrunk toward 1 while there are few), and a model
multiplies the variance it reports by it: the band widens when the model is surprised, narrows when it is not.
"""

from __future__ import annotations

import math

MEMORY = 20.0  # the factor forgets over about this many innovations
PRIOR = 5.0  # it starts from this many pseudo-innovations at NIS 1 (forgotten as the real ones are)
NIS_MAX = 50.0  # one innovation's NIS counts at most this much: a single outlier does not swamp the mean
BOUNDS = (0.2, 20.0)  # the factor stays within these


class InnovationConsistency:
    """The decayed mean of the innovations' NIS, ``sum_i w_i NIS_i / sum_i w_i``, ``w_i = exp(-(age in innovations) /
    memory)``, within ``bounds``; it starts from ``n_0`` pseudo-innovations at NIS 1, which age as the real ones do
    (after a few times ``memory`` innovations the factor is theirs alone).

    :param memory: the forgetting, in innovations.
    :param prior: ``n_0``, pseudo-innovations at NIS 1.
    :param nis_max: the largest NIS one innovation counts for.
    :param bounds: the factor's range.
    """

    def __init__(self, memory: float = MEMORY, prior: float = PRIOR, nis_max: float = NIS_MAX,
                 bounds: tuple[float, float] = BOUNDS) -> None:
        if not (math.isfinite(memory) and memory > 0 and math.isfinite(prior) and prior >= 0 and nis_max > 0
                and 0 < bounds[0] <= 1.0 <= bounds[1]):
            raise ValueError(f"bad innovation-consistency parameters: {memory!r}, {prior!r}, {nis_max!r}, {bounds!r}")
        self.keep = math.exp(-1.0 / float(memory))
        self.prior = float(prior)
        self.nis_max = float(nis_max)
        self.bounds = (float(bounds[0]), float(bounds[1]))
        self.sum = self.prior  # sum_i w_i NIS_i, the pseudo-innovations' included
        self.n = self.prior  # sum_i w_i

    def add(self, innovation: float, variance: float) -> None:
        """One innovation ``nu`` whose predicted variance was ``S`` (> 0)."""
        if not variance > 0:
            raise ValueError(f"an innovation's variance must be > 0, got {variance!r}")
        nis = min(innovation * innovation / variance, self.nis_max)
        self.sum = self.sum * self.keep + nis
        self.n = self.n * self.keep + 1.0

    @property
    def factor(self) -> float:
        """The consistency factor: about the true over the model's variance of the recent innovations."""
        s = self.sum / self.n if self.n > 0 else 1.0
        return min(max(s, self.bounds[0]), self.bounds[1])
