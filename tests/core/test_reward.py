"""Reward weights and the pure reward terms (flexmas_env.core.reward)."""

from __future__ import annotations

import numpy as np
import pytest

from flexmas_env.core.formulas import (
    team_reward,
    tracking_cost_rate,
    trapezoid,
    weighted_reward,
)
from flexmas_env.core.reward import REWARD_TERMS, RewardWeights


def test_defaults_and_order():
    w = RewardWeights()
    assert (w.alpha1, w.alpha2, w.vibration, w.trigger) == (1.0, 1.0, 1.0, 1e-4)
    assert REWARD_TERMS == ("cost_alpha1", "cost_alpha2", "cost_vibration", "cost_triggers")
    np.testing.assert_array_equal(w.as_array(), [1.0, 1.0, 1.0, 1e-4])
    assert w.as_dict() == {"alpha1": 1.0, "alpha2": 1.0, "vibration": 1.0, "trigger": 1e-4}


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"alpha1": -1.0}, "alpha1"),
        ({"alpha2": float("nan")}, "alpha2"),
        ({"vibration": float("inf")}, "vibration"),
        ({"trigger": "cheap"}, "trigger"),
        ({"trigger": True}, "trigger"),
    ],
)
def test_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        RewardWeights(**kwargs)


def test_coerce():
    assert RewardWeights.coerce(None) == RewardWeights()
    w = RewardWeights(trigger=0.5)
    assert RewardWeights.coerce(w) is w
    assert RewardWeights.coerce({"vibration": 2}) == RewardWeights(vibration=2.0)
    with pytest.raises(ValueError, match="unknown.*energy"):
        RewardWeights.coerce({"energy": 1.0})
    with pytest.raises(ValueError, match="reward_weights"):
        RewardWeights.coerce([1, 2, 3, 4])


def test_pure_terms():
    alpha = np.array([[0.5, -0.25], [0.0, 2.0]])
    np.testing.assert_array_equal(tracking_cost_rate(alpha), [[0.25, 0.0625], [0.0, 4.0]])
    np.testing.assert_allclose(
        trapezoid(np.array([1.0, 2.0]), np.array([3.0, 2.0]), 0.1), [0.2, 0.2]
    )
    costs = np.array([[1.0, 2.0, 3.0, 2.0], [0.0, 0.0, 0.0, 0.0]])
    w = RewardWeights(alpha1=1.0, alpha2=0.5, vibration=2.0, trigger=0.25)
    r = weighted_reward(costs, w)
    np.testing.assert_allclose(r, [-(1 + 1 + 6 + 0.5), 0.0])
    np.testing.assert_allclose(weighted_reward(costs, w.as_array()), r)
    np.testing.assert_allclose(team_reward(r), [r.mean(), r.mean()])


def test_trapezoid_is_exact_for_linear_rates():
    t = np.linspace(0.0, 1.0, 11)
    f = 3.0 * t + 1.0
    total = sum(trapezoid(f[k], f[k + 1], 0.1) for k in range(10))
    assert total == pytest.approx(2.5, rel=1e-12)
