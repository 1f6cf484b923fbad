"""Reward weights (flexmas_env.core.reward) and the reward formulas (flexmas_env.core.formulas),
the oracles of the engine's compiled passes."""

from __future__ import annotations

import numpy as np
import pytest

import flexmas_env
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


def _run_costs(shared: bool, steps: int = 40):
    """A 3-copy run (one physics step per env step): per step the infos' ``alpha`` and
    costs, the rewards and the vibration energy, from the reset on."""
    env = flexmas_env.vector_env(3, init_angle=0.2, init_deflection=0.01, shared_reward=shared)
    _, info = env.reset_arrays(seed=[1, 2, 3])
    rng = np.random.default_rng(0)
    alphas, energies = [info["alpha"]], [env.engine.sim.vibration_energy()]
    costs, rewards = [], []
    for _ in range(steps):
        _, rew, _, _, info = env.step_arrays(rng.uniform(-1, 1, (3, 6, 4)))
        alphas.append(info["alpha"])
        energies.append(env.engine.sim.vibration_energy())
        costs.append(np.stack([info[k] for k in REWARD_TERMS], axis=-1))
        rewards.append(rew)
    return env, alphas, energies, costs, rewards


def test_the_step_costs_and_rewards_are_their_formulas():
    """The engine's compiled passes (cost_rates, finish) against the oracles of
    flexmas_env.core.formulas: the tracking costs are the trapezoid of ``alpha**2`` over the
    physics step (to rounding: the pass forms alpha1 as ``x(l) - a l theta_d``), the
    vibration cost the trapezoid of E_vib (bit for bit), the reward ``-(costs . w)``."""
    env, alphas, energies, costs, rewards = _run_costs(shared=False)
    dt = env.engine.dt
    w = env.engine.config.reward_weights
    for k, (c, r) in enumerate(zip(costs, rewards, strict=True)):
        want = trapezoid(tracking_cost_rate(alphas[k]), tracking_cost_rate(alphas[k + 1]), dt)
        np.testing.assert_allclose(c[..., :2], want, rtol=0, atol=1e-14 * np.abs(want).max())
        np.testing.assert_array_equal(c[..., 2], trapezoid(energies[k], energies[k + 1], dt))
        for b in range(3):
            np.testing.assert_allclose(r[b], weighted_reward(c[b], w), rtol=1e-14, atol=0)


def test_the_shared_reward_is_the_team_reward():
    """``shared_reward=True`` gives every agent :func:`team_reward` of the unshared rewards
    (the same run: the rewards do not act on the dynamics), bit for bit."""
    _, _, _, _, own = _run_costs(shared=False, steps=10)
    _, _, _, _, shared = _run_costs(shared=True, steps=10)
    for r, s in zip(own, shared, strict=True):
        for b in range(3):
            np.testing.assert_array_equal(s[b], team_reward(r[b]))
