"""RLlib: the env from plain data, one PPO iteration with the shared module, restore, act."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("ray.rllib")

import flexmas_env  # noqa: E402
from training.rllib_env import (  # noqa: E402
    BatchedFlexMASEnv,
    env_creator,
    parse_agent_id,
    register_rllib_env,
    split_env_config,
)
from training.rllib_train import (  # noqa: E402
    MODULE_ID,
    load_rllib_policy,
    resolve_rllib_config,
    train_rllib,
)

TINY = {"horizon": 0.05, "frame_skip": 5}
PLAIN = {"scenario": {"generator": "random", "n_agents": 4, "seed": 2}, "horizon": 0.05}
#: |beta| < 1: every copy terminates on its first step (tests/ray/tight.py).
TIGHT = {"scenario": {"factory": "tests.ray.tight:scenario"}, "horizon": 0.05}
#: |beta| < 4 from +-0.1 rad: of 4 copies reset with seed 42 (RLlib's check), copy 2 alone
#: terminates on the first step.
MIXED = {
    "scenario": {"factory": "tests.ray.tight:scenario", "kwargs": {"h": 4.0}},
    "init_angle": 0.1,
    "horizon": 0.05,
    "frame_skip": 10,  # 5 steps to the horizon
    "variant": "batched",
    "num_copies": 4,
}
#: One step to the horizon (frame_skip 10 at dt 1 ms): every copy truncates on it.
ONE_STEP = {"horizon": 0.01, "frame_skip": 10}


def test_registered_env_from_plain_data_passes_parallel_api_test():
    from pettingzoo.test import parallel_api_test
    from ray.tune.registry import ENV_CREATOR, _global_registry

    name = register_rllib_env()
    assert name == "flexmas_v0"
    creator = _global_registry.get(ENV_CREATOR, name)
    env = creator(json.loads(json.dumps(PLAIN)))  # what RLlib hands the creator
    assert sorted(env.possible_agents) == [f"manipulator_{i}" for i in range(1, 5)]
    parallel_api_test(env.par_env, num_cycles=20)
    # the same env as built from objects
    ref = flexmas_env.parallel_env(scenario=flexmas_env.random_scenario(4, seed=2), horizon=0.05)
    o1, _ = env.reset(seed=5)
    o2, _ = ref.reset(seed=5)
    for a in ref.possible_agents:
        np.testing.assert_array_equal(o1[a], o2[a])


def test_rllib_env_checker_accepts_both_variants():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    check_multiagent_environments(env_creator(TINY))
    check_multiagent_environments(env_creator({**TINY, "variant": "batched", "num_copies": 2}))


BATCHED2 = {"variant": "batched", "num_copies": 2}


@pytest.mark.parametrize(
    "cfg, ended, how",
    [
        (TIGHT, {0}, "terminated"),
        (ONE_STEP, {0}, "truncated"),
        ({**TIGHT, **BATCHED2}, {0, 1}, "terminated"),
        ({**ONE_STEP, **BATCHED2}, {0, 1}, "truncated"),
        (MIXED, {2}, None),  # one copy ends, the RLlib episode goes on
    ],
    ids=["parallel-term", "parallel-trunc", "batched-term", "batched-trunc", "batched-one-copy"],
)
def test_rllib_env_check_passes_when_the_check_step_ends_the_episode(cfg, ended, how):
    """RLlib's check (``build_algo()`` runs it) with an ending on its single step."""
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    env = env_creator(cfg)
    seen = []
    step = env.step

    def spy(actions):
        out = step(actions)
        seen.append((out, list(env.agents)))
        return out

    env.step = spy
    check_multiagent_environments(env)
    # the check's step did end what it should (else this test would prove nothing)
    ((obs, rew, term, trunc, _), agents) = seen[0]
    done = {parse_agent_id(a)[1] for a in obs if term[a] or trunc[a]}
    assert done == ended
    assert term["__all__"] == (how == "terminated") and trunc["__all__"] == (how == "truncated")
    # the contract the check enforces: every agent the step returned is in env.agents
    assert set(obs) == set(rew) == set(term) - {"__all__"} == set(agents)


def test_batched_variant_matches_single_envs():
    env = env_creator({**PLAIN, "variant": "batched", "num_copies": 3})
    assert isinstance(env, BatchedFlexMASEnv) and len(env.possible_agents) == 12
    obs, _ = env.reset(seed=10)
    single = flexmas_env.parallel_env(scenario=flexmas_env.random_scenario(4, seed=2), horizon=0.05)
    for b in range(3):
        o, _ = single.reset(seed=10 + b)
        for a in single.possible_agents:
            np.testing.assert_array_equal(obs[f"{a}#{b}"], o[a])
    rng = np.random.default_rng(0)
    steps = 0
    while True:
        act = {aid: rng.uniform(-1, 1, 4).astype(np.float32) for aid in obs}
        obs, rew, term, trunc, infos = env.step(act)
        steps += 1
        assert set(rew) == set(obs) and {parse_agent_id(a)[1] for a in obs} <= {0, 1, 2}
        if term["__all__"] or trunc["__all__"]:
            break
    assert steps == single.max_cycles and trunc["__all__"] and not term["__all__"]
    # the agents of the last step stay listed (RLlib's contract); the episode is over
    assert sorted(env.agents) == sorted(obs) == sorted(env.possible_agents)
    with pytest.raises(RuntimeError, match="after every copy has ended; call reset"):
        env.step(act)
    obs, _ = env.reset(seed=10)
    assert sorted(env.agents) == sorted(obs) == sorted(env.possible_agents)


def test_parallel_variant_keeps_the_ended_agents_listed():
    env = env_creator(TIGHT)
    obs, _ = env.reset(seed=0)
    obs, rew, term, trunc, _ = env.step({a: np.zeros(4, np.float32) for a in obs})
    assert term["__all__"] and all(term[a] for a in env.possible_agents)
    assert sorted(env.agents) == sorted(obs) == sorted(env.possible_agents)
    assert env.par_env.agents == []  # PettingZoo's own contract, unchanged underneath
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({a: np.zeros(4, np.float32) for a in obs})
    obs, _ = env.reset(seed=1)
    assert sorted(env.agents) == sorted(obs) == sorted(env.possible_agents)


def test_a_copy_that_terminates_drops_out():
    import dataclasses

    sc = dataclasses.replace(flexmas_env.paper_scenario(), h_lo=(4.0, 4.0), h_hi=(4.0, 4.0))
    env = BatchedFlexMASEnv(num_copies=2, scenario=sc, horizon=2.0, init_angle=0.0)
    obs, _ = env.reset(seed=0)
    seen_term = False
    for _ in range(env.vector_env.max_cycles):
        # copy 0 pushes hard (violates the tight bound), copy 1 idles
        act = {
            aid: np.array([1, 1, 1, 1] if aid.endswith("#0") else [0, 0, -1, -1], np.float32)
            for aid in obs
        }
        obs, rew, term, trunc, _ = env.step(act)
        if term.get("manipulator_1#0", False):
            seen_term = True
            assert not term["__all__"] and not trunc["__all__"]
            assert all(term[aid] for aid in obs if aid.endswith("#0"))
            assert not any(term[aid] for aid in obs if aid.endswith("#1"))
            # copy 0's agents: listed in the step that ends them, with their last obs
            assert sorted(env.agents) == sorted(obs) == sorted(env.possible_agents)
            live = {aid: act[aid] for aid in obs if aid.endswith("#1")}
            obs, rew, term, trunc, _ = env.step(live)
            # ... and gone with the next one, from the dicts and from agents
            assert obs and all(aid.endswith("#1") for aid in obs)
            assert sorted(env.agents) == sorted(obs) == sorted(rew)
            break
    assert seen_term, "copy 0 never violated the bound"


@pytest.mark.parametrize(
    "cfg, match",
    [
        ({"variant": "vector"}, r"^env_config.variant"),
        ({"num_copies": 2}, r"^env_config.num_copies: only the 'batched'"),
        ({"variant": "batched", "num_copies": 0}, r"^env_config.num_copies: must be"),
        ({"render_mode": "human"}, r"^env_config.render_mode"),
        ({"horizn": 1}, r"^env_config: unknown field"),
    ],
)
def test_env_config_errors(cfg, match):
    with pytest.raises(ValueError, match=match):
        split_env_config(cfg)


def test_config_errors():
    with pytest.raises(ValueError, match=r"^config: unknown key\(s\) \['lr'\]"):
        resolve_rllib_config({"lr": 1.0})
    with pytest.raises(ValueError, match=r"^config.num_env_runners"):
        resolve_rllib_config({"num_env_runners": -1})


@pytest.mark.parametrize("variant, runners", [("batched", 1), ("parallel", 0)])
def test_one_ppo_iteration_checkpoint_restored_and_acting(ray_local, tmp_path, variant, runners):
    env = {**TINY, "scenario": "paper", "variant": variant}
    if variant == "batched":
        env["num_copies"] = 2
    cfg = {
        "env": env,
        "num_env_runners": runners,  # 1: a remote env runner (the registry reaches it)
        "seed": 3,
        "model": {"fcnet_hiddens": [16]},
        "ppo": {"train_batch_size_per_learner": 40, "minibatch_size": 20, "num_epochs": 1},
    }
    out = tmp_path / "run"
    ckpt = train_rllib(cfg, out, iterations=1)
    assert ckpt == out / "checkpoint" and ckpt.is_dir()
    record = json.loads((out / "config.json").read_text())
    assert record["config"]["env"] == env and record["module_id"] == MODULE_ID
    assert record["config"]["ppo"]["train_batch_size_per_learner"] == 40
    progress = [json.loads(line) for line in (out / "progress.json").read_text().splitlines()]
    assert len(progress) == 1 and progress[0]["env_steps"] >= 40
    # one shared module, nothing else
    modules = sorted(
        p.name for p in (ckpt / "learner_group/learner/rl_module").iterdir() if p.is_dir()
    )
    assert modules == [MODULE_ID]

    policy = load_rllib_policy(out)
    assert policy.env_config == env
    fresh = flexmas_env.parallel_env(**{k: v for k, v in TINY.items()})
    obs, _ = fresh.reset(seed=1)
    policy.reset(seed=1)
    steps = 0
    while fresh.agents:
        act = policy(obs)
        assert set(act) == set(obs)
        for a in act.values():
            assert a.shape == (4,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
        obs, *_ = fresh.step(act)
        steps += 1
    assert steps == fresh.max_cycles
    # any order of the agents, and the batch protocol, give the same actions
    obs, _ = fresh.reset(seed=2)
    shuffled = {a: obs[a] for a in reversed(fresh.possible_agents)}
    a1, a2 = policy(obs), policy(shuffled)
    for a in obs:
        np.testing.assert_array_equal(a1[a], a2[a])
    batch = np.stack([np.stack([obs[a] for a in fresh.possible_agents])] * 3)
    policy.reset_batch(3)
    acts = policy.act(batch)
    assert acts.shape == (3, 6, 4)
    np.testing.assert_allclose(acts[2, 0], a1["manipulator_1"], rtol=1e-6, atol=1e-6)
    # the checkpoint folder itself works as well
    again = load_rllib_policy(ckpt)
    np.testing.assert_array_equal(again(obs)["manipulator_3"], a1["manipulator_3"])


@pytest.mark.parametrize(
    "env, runners",
    [
        (TIGHT, 0),  # parallel: every RLlib episode is one step long; the local runner checks
        (MIXED, 1),  # batched: copies drop out at once or later; a remote runner checks
    ],
    ids=["parallel-local", "batched-remote"],
)
def test_ppo_builds_and_trains_when_episodes_end_on_the_first_step(
    ray_local, tmp_path, env, runners
):
    """``build_algo()`` (RLlib's env check on each runner) and sampling through endings."""
    cfg = {
        "env": env,
        "num_env_runners": runners,
        "seed": 3,
        "model": {"fcnet_hiddens": [16]},
        "ppo": {"train_batch_size_per_learner": 40, "minibatch_size": 20, "num_epochs": 1},
    }
    out = tmp_path / "run"
    assert train_rllib(cfg, out, iterations=1).is_dir()
    (row,) = [json.loads(line) for line in (out / "progress.json").read_text().splitlines()]
    # episodes were completed and counted, every agent of a step once
    assert row["env_steps"] >= 40 and row["episode_return_mean"] is not None
    n_agents = 6 * env.get("num_copies", 1)
    if env is TIGHT:  # all 6 agents in every (one-step) episode
        assert row["agent_steps"] == n_agents * row["env_steps"]
    else:
        assert 0 < row["agent_steps"] <= n_agents * row["env_steps"]


def test_load_errors(tmp_path):
    with pytest.raises(ValueError, match="no RLlib module 'shared'"):
        load_rllib_policy(tmp_path)
