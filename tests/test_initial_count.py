"""initial_count: what the estimators count on each observed unit when an episode starts (the filter's n0). By default
the paper's 5 per unit, so 10 per approach of two lane groups on the default intersection's empty roads."""

from __future__ import annotations

import numpy as np
import pytest

from envs.config import EnvConfig
from estimation.config import FilterConfig


def test_it_is_the_filters_n0_and_round_trips():
    assert EnvConfig().filter_config.n0 == 5.0 and EnvConfig().initial_count is None
    assert EnvConfig(initial_count=0).filter_config.n0 == 0.0
    assert EnvConfig(initial_count=3, estimator={"n0": 3}).filter_config.n0 == 3.0  # the same number twice
    config = EnvConfig(initial_count=2, estimator=FilterConfig(rho=0.3, model="improved"))
    assert config.filter_config.n0 == 2.0 and config.filter_config.model == "improved"
    assert EnvConfig.from_dict(config.to_dict()) == config
    assert config.at_lmp(0.5).filter_config == FilterConfig(rho=0.5, model="improved", n0=2.0)


@pytest.mark.slow
@pytest.mark.parametrize("kwargs,per_approach,per_group", [
    ({}, 10.0, 5.0),  # the paper's n0 = 5 per lane group, two lane groups per approach
    ({"initial_count": 0}, 0.0, 0.0),
    ({"initial_count": 1.5, "estimator": {"model": "improved"}}, 3.0, 1.5),
    ({"initial_count": 2.5, "granularity": "approach"}, 2.5, None),
])
def test_an_empty_road_starts_at_the_initial_count(make_env, kwargs, per_approach, per_group):
    env = make_env(episode_seconds=60, **kwargs)
    obs, info = env.reset(seed=0)
    assert info["true_counts"].sum() == 0  # the roads are empty at the start
    assert np.allclose(info["estimated_counts"], per_approach)
    u = env.unwrapped
    units = len(u.units)
    if per_group is not None:
        assert np.allclose(info["estimated_lane_counts"], per_group)
    assert np.allclose(obs[:units], np.clip((per_group or per_approach) / u.jam_capacities, 0, 3), atol=1e-6)
