"""The innovation-consistency factor (estimation.adaptive) on processes whose true noise is known, and in the
trajectory model's variance."""

from __future__ import annotations

import math
import random

import pytest

from estimation.adaptive import InnovationConsistency

Z95 = 1.959964


@pytest.mark.parametrize("q", [0.25, 1.0, 4.0])
def test_the_factor_is_the_true_over_the_assumed_variance_of_the_innovations(q):
    """Innovations drawn with q times the variance the model assumed: the factor settles near q."""
    rng = random.Random(7)
    c = InnovationConsistency()
    factors = []
    for i in range(4000):
        s = rng.uniform(0.5, 5.0)  # each innovation's assumed variance
        c.add(rng.gauss(0.0, math.sqrt(q * s)), s)
        if i >= 200:
            factors.append(c.factor)
    mean = sum(factors) / len(factors)
    assert mean == pytest.approx(q, rel=0.15)


def test_a_fresh_factor_is_one_and_few_innovations_move_it_little():
    c = InnovationConsistency()
    assert c.factor == 1.0
    c.add(10.0, 1.0)  # one big surprise (NIS 100, counted as 50)
    assert 1.0 < c.factor < 10.0
    with pytest.raises(ValueError):
        c.add(1.0, 0.0)
    with pytest.raises(ValueError):
        InnovationConsistency(memory=0.0)


def _coverage(q: float, adaptive: bool, seed: int = 3) -> float:
    """Spans of unseen vehicles, as the trajectory model has them: each holds ``m`` vehicles by the model (variance
    ``m``, a Poisson count), in truth ``m + sqrt(q m) z``. Each span's band (its variance times the factor when
    ``adaptive``) is read before a report measures the span, which is then an innovation. The share of the spans
    whose truth lay in the band."""
    rng = random.Random(seed)
    c = InnovationConsistency()
    inside = n = 0
    for step in range(20000):
        m = rng.uniform(0.5, 12.0)
        truth = m + math.sqrt(q * m) * rng.gauss(0.0, 1.0)
        var = m * (c.factor if adaptive else 1.0)
        if step >= 100:
            inside += abs(truth - m) <= Z95 * math.sqrt(var)
            n += 1
        c.add(truth - m, m)
    return 100.0 * inside / n


@pytest.mark.parametrize("q", [0.2, 1.0, 5.0])
def test_the_band_holds_the_truth_95_percent_once_scaled_whatever_the_true_noise(q):
    """The model's variance is a fifth, or five times, the true one: its own band holds the truth far from 95 % of
    the time; scaled by the factor, near 95 %."""
    own = _coverage(q, adaptive=False)
    if q == 1.0:
        assert own == pytest.approx(95.0, abs=1.0)
    else:
        assert abs(own - 95.0) > 4.0, own  # too wide (99.9 %) or too narrow (62 %)
    assert _coverage(q, adaptive=True) == pytest.approx(95.0, abs=1.5)


def _queue(gaps: list[int]) -> tuple[list[float], set[int]]:
    """Red all along: a probe every 12 s, and between two probes the given numbers of non-probes, evenly in time."""
    arrivals, probes, t = [0.0], {0}, 0.0
    for g in gaps:
        arrivals += [t + 12.0 * (j + 1) / (g + 1) for j in range(g)]
        t += 12.0
        probes.add(len(arrivals))
        arrivals.append(t)
    return arrivals, probes


def test_the_trajectory_band_narrows_on_regular_arrivals_and_widens_on_bursty_ones():
    """A standing queue, every 4th car a probe on average, the true mean rate given: three non-probes between each
    pair of probes (fewer surprises than the Poisson count the variance assumes) shrink the factor below 1; zero or
    six at random (the same mean, more spread than Poisson) raise it above 1."""
    from tests.test_trajectory import Lane, estimator

    factors = {}
    rng = random.Random(4)
    bursts = [0, 6] * 3 + [rng.choice((0, 6)) for _ in range(5)]
    for name, gaps in (("regular", [3] * 11), ("bursty", bursts)):
        est = estimator(0.25, arrival_rate=1.0 / 3.0)
        arrivals, probes = _queue(gaps)
        Lane(est, arrivals, lambda k, probes=probes: k in probes, green=lambda t: False).run(0, 200)
        assert len(est.lanes[0].probes) == 12
        factors[name] = est.consistency
        # the reported variance is the Poisson figure times the factor
        from estimation.trajectory.streaming import VAR_FLOOR, VAR_SCALE

        u = est.lanes[0].unseen()
        assert est.variance() == pytest.approx(VAR_SCALE * est.consistency * u + VAR_FLOOR)
    assert factors["regular"] < 0.7 < 1.3 < factors["bursty"], factors
