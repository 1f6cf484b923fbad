"""The batched TorchRL env (flexmas_env/envs/torchrl_env.py) against vector_env, seeding,
resets, PPO.

Runs with torchrl 0.14 (the main venv) and 0.11 (``make test-benchmarl``'s venv).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs  # noqa: E402

import flexmas_env  # noqa: E402
from flexmas_env import paper_scenario  # noqa: E402
from flexmas_env.core.engine import INFO_KEYS, TERMINATION_REASONS  # noqa: E402
from flexmas_env.envs.torchrl_env import FlexMASTorchRLEnv  # noqa: E402
from tests.envs.test_vector import MIXED as VECTOR_MIXED  # noqa: E402  (the same mixed endings)

torch.set_num_threads(1)

B = 5
#: Mixed endings within 60 steps: constraint violations (h = 4) and truncations at 15 steps.
MIXED = VECTOR_MIXED
SHORT = dict(frame_skip=10, horizon=0.2)  # 20 steps of 10 ms


def _state(venv):
    st = venv.state()
    sp = venv.single_state_space
    return np.clip(np.nan_to_num(st, nan=0.0), sp.low, sp.high)


def test_import_flexmas_env_leaves_the_torchrl_module_alone():
    code = "import sys, flexmas_env; print('flexmas_env.envs.torchrl_env' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_check_env_specs_and_layout():
    env = FlexMASTorchRLEnv(3, seed=0, **SHORT)
    check_env_specs(env)
    N = env.n_agents
    assert env.batch_size == torch.Size([3])
    assert env.group_map == {"agents": [f"manipulator_{i}" for i in range(1, 7)]}
    assert env.action_key == ("agents", "action")
    assert env.reward_key == ("agents", "reward")
    assert set(env.done_keys) == {
        "done",
        "terminated",
        "truncated",
        ("agents", "done"),
        ("agents", "terminated"),
        ("agents", "truncated"),
    }
    assert "_reset" in env.reset_keys
    td = env.rollout(25, break_when_any_done=False)  # through the truncation at 20
    assert td.batch_size == torch.Size([3, 25])
    assert td["next", "agents", "observation"].shape == (3, 25, N, 26)
    assert td["next", "agents", "reward"].shape == (3, 25, N, 1)
    assert td["next", "done"].shape == (3, 25, 1)
    assert td["next", "agents", "done"].shape == (3, 25, N, 1)
    assert td["next", "state"].shape == (3, 25, env.vector_env.single_state_space.shape[0])
    assert set(td["next", "agents", "info"].keys()) == set(INFO_KEYS)
    trunc = td["next", "truncated"][..., 0]
    assert bool(trunc[:, 19].all()) and not bool(trunc[:, :19].any())
    assert not bool(td["next", "terminated"].any())
    # the agents' flags are the copy's
    assert torch.equal(
        td["next", "agents", "done"], td["next", "done"][:, :, None].expand(-1, -1, N, 1)
    )
    assert env.max_cycles == 20


def test_options_as_plain_data_and_bad_options():
    env = FlexMASTorchRLEnv(
        2,
        scenario={"generator": "random", "n_agents": 3, "seed": 1},
        reward_weights={"trigger": 0.0},
        **SHORT,
    )
    assert env.n_agents == 3
    env.set_seed(0)
    td = env.reset()
    assert td["agents", "observation"].shape == (2, 3, 26)
    with pytest.raises(ValueError, match="num_envs, seed, device, render_copy"):
        FlexMASTorchRLEnv(2, autoreset_mode="same_step")
    with pytest.raises(ValueError, match="frame_skip"):
        FlexMASTorchRLEnv(2, frame_skip=0)
    env.reset()
    bad = env.full_action_spec.zero()
    bad["agents", "action"][0, 1, 0] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)


def test_equals_vector_env_step_by_step_through_endings_and_partial_resets():
    """The TorchRL env's rollout (partial resets by TorchRL) equals vector_env's same_step
    autoreset, copy by copy, bit for bit: observations, rewards, flags, infos, states."""
    env = FlexMASTorchRLEnv(B, **MIXED)
    venv = flexmas_env.vector_env(B, autoreset_mode="same_step", **MIXED)
    T = 60
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.2, 1.2, size=(T, B, 6, 4)).astype(np.float32)
    calls = []

    def policy(td):
        calls.append(None)
        return td.set(("agents", "action"), torch.from_numpy(actions[len(calls) - 1]))

    assert env.set_seed(40) == 40 + B
    roll = env.rollout(T, policy, break_when_any_done=False)
    obs0, _ = venv.reset_arrays(seed=40)
    np.testing.assert_array_equal(roll["agents", "observation"][:, 0].numpy(), obs0)
    np.testing.assert_array_equal(roll["state"][:, 0].numpy(), _state(venv))
    ends = {"terminated": 0, "truncated": 0}
    partial = 0
    nxt = roll["next"]
    for t in range(T):
        obs, rew, term, trunc, infos = venv.step_arrays(actions[t].astype(np.float64))
        done = term | trunc
        final = np.where(done[:, None, None], infos["final_observation"], obs)
        np.testing.assert_array_equal(nxt["agents", "observation"][:, t].numpy(), final)
        np.testing.assert_array_equal(
            nxt["agents", "reward"][:, t, :, 0].numpy(), rew.astype(np.float32)
        )
        np.testing.assert_array_equal(nxt["terminated"][:, t, 0].numpy(), term)
        np.testing.assert_array_equal(nxt["truncated"][:, t, 0].numpy(), trunc)
        np.testing.assert_array_equal(nxt["done"][:, t, 0].numpy(), done)
        for key in ("done", "terminated", "truncated"):
            assert torch.equal(nxt["agents", key][:, t], nxt[key][:, t, None].expand(B, 6, 1))
        info = nxt["agents", "info"]
        fin = infos["final_info"]
        for key in INFO_KEYS:
            want = np.where(done.reshape((B,) + (1,) * (fin[key].ndim - 1)), fin[key], infos[key])
            got = info[key][:, t].numpy()
            if want.ndim == 1:  # per copy, repeated for every agent
                want = np.repeat(want[:, None], 6, axis=1)
            got = got.reshape(want.shape)
            if want.dtype.kind == "f":
                np.testing.assert_array_equal(got, want.astype(np.float32))
            else:
                np.testing.assert_array_equal(got, want)
        if t + 1 < T:  # the next root entries: after TorchRL's partial reset of the ended copies
            np.testing.assert_array_equal(roll["agents", "observation"][:, t + 1].numpy(), obs)
            np.testing.assert_array_equal(roll["state"][:, t + 1].numpy(), _state(venv))
            assert not bool(roll["done"][:, t + 1].any())
        for k in np.flatnonzero(done):
            ends["terminated" if term[k] else "truncated"] += 1
            if term[k]:
                assert TERMINATION_REASONS[int(fin["termination_reason"][k])] != "none"
        partial += int(done.any() and not done.all())
    assert ends["terminated"] >= 2 and ends["truncated"] >= 2  # mixed endings happened
    assert partial >= 2  # and some resets restarted only part of the copies


def test_partial_reset_masks_and_per_copy_seeds():
    opts = dict(init_angle=0.2, param_spread=5.0, randomize_disturbance_phase=True, **SHORT)
    env = FlexMASTorchRLEnv(3, seed=7, **opts)
    td0 = env.reset()
    # copy k starts as parallel_env reset with seed 7 + k (to one float32 ulp: batched
    # and unbatched matrix products differ in the last bits)
    for k in range(3):
        e = flexmas_env.parallel_env(**opts)
        o, _ = e.reset(seed=7 + k)
        want = np.stack([o[a] for a in e.possible_agents])
        np.testing.assert_array_max_ulp(td0["agents", "observation"][k].numpy(), want, maxulp=1)
    # the same seed again: the same starts; another seed: others
    env2 = FlexMASTorchRLEnv(3, seed=7, **opts)
    assert torch.equal(env2.reset()["agents", "observation"], td0["agents", "observation"])
    env2.set_seed(8)
    td8 = env2.reset()
    np.testing.assert_array_max_ulp(
        td8["agents", "observation"][:2].numpy(), td0["agents", "observation"][1:].numpy(), maxulp=1
    )
    # step all, then restart copy 1 only (root mask), then copy 2 (agent-level mask)
    act = env.full_action_spec.zero()
    act["agents", "action"][..., :2] = 0.5
    act["agents", "action"][..., 2:] = 1.0
    stepped = env.step(act)["next"]
    mask = torch.tensor([[False], [True], [False]])
    # (as a collector does: TorchRL merges the reset copies' entries into the given data)
    td1 = env.reset(stepped.clone().set("_reset", mask))
    obs1 = td1["agents", "observation"]
    assert torch.equal(obs1[[0, 2]], stepped["agents", "observation"][[0, 2]])
    assert torch.equal(td1["state"][[0, 2]], stepped["state"][[0, 2]])
    assert not torch.equal(obs1[1], stepped["agents", "observation"][1])
    # copy 1 continued its generator: its second episode, as the single env's second reset
    e = flexmas_env.parallel_env(**opts)
    e.reset(seed=8)
    o, _ = e.reset()
    np.testing.assert_array_max_ulp(
        obs1[1].numpy(), np.stack([o[a] for a in e.possible_agents]), maxulp=1
    )
    amask = torch.zeros(3, 6, 1, dtype=torch.bool)
    amask[2] = True
    td2 = env.reset(td1.clone().set(("agents", "_reset"), amask))
    assert torch.equal(td2["agents", "observation"][:2], obs1[:2])
    assert not torch.equal(td2["agents", "observation"][2], obs1[2])
    assert not bool(td2["done"].any())
    # the engine continues the untouched copy: its clock went on
    np.testing.assert_allclose(env.engine.times, [0.01, 0.0, 0.0])


def _ppo_parts(env, centralized):
    from tensordict.nn import TensorDictModule
    from tensordict.nn.distributions import NormalParamExtractor
    from torch import nn
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal

    obs_dim = env.observation_spec["agents", "observation"].shape[-1]
    N = env.n_agents
    net = nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=2 * 4,
            n_agents=N,
            centralized=False,
            share_params=True,
            depth=2,
            num_cells=32,
            activation_class=nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    module = TensorDictModule(
        net, in_keys=[("agents", "observation")], out_keys=[("agents", "loc"), ("agents", "scale")]
    )
    spec = env.full_action_spec_unbatched["agents", "action"]
    actor = ProbabilisticActor(
        module=module,
        spec=env.full_action_spec_unbatched,
        in_keys=[("agents", "loc"), ("agents", "scale")],
        out_keys=[env.action_key],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=True,
    )
    critic = TensorDictModule(
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=1,
            n_agents=N,
            centralized=centralized,
            share_params=True,
            depth=2,
            num_cells=32,
            activation_class=nn.Tanh,
        ),
        in_keys=[("agents", "observation")],
        out_keys=[("agents", "state_value")],
    )
    return actor, critic


def _collector(env, policy, frames_per_batch, total_frames):
    try:
        from torchrl.collectors import Collector
    except ImportError:  # torchrl < 0.12
        from torchrl.collectors import SyncDataCollector as Collector
    return Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=total_frames)


def _log_prob_key(td):
    for key in (("agents", "action_log_prob"), ("agents", "sample_log_prob"), "sample_log_prob"):
        if key in td.keys(True):
            return key
    raise AssertionError(f"no log-prob entry in {list(td.keys(True))}")


def test_multi_agent_ppo_loop_runs_and_learns_the_value():
    """TorchRL's multi-agent PPO recipe: collector, MultiAgentMLP, ClipPPOLoss and GAE."""
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(0)
    env = FlexMASTorchRLEnv(8, seed=0, init_angle=0.2, **SHORT)
    actor, critic = _ppo_parts(env, centralized=True)
    T = 30  # > 20 steps: each batch holds every copy's truncation and restart
    frames = 8 * T
    collector = _collector(env, actor, frames, 2 * frames)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # deprecation notes that differ between versions
        loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2)
    batch0 = None
    optim = torch.optim.Adam(loss.parameters(), lr=3e-3)
    for i, data in enumerate(collector):
        if i == 0:
            loss.set_keys(
                reward=env.reward_key,
                action=env.action_key,
                sample_log_prob=_log_prob_key(data),
                value=("agents", "state_value"),
                advantage=("agents", "advantage"),
                value_target=("agents", "value_target"),
                done=("agents", "done"),
                terminated=("agents", "terminated"),
            )
            loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.9)
        assert data.numel() == frames and data.batch_size == torch.Size([8, T])
        assert bool(data["next", "truncated"].any())
        with torch.no_grad():
            loss.value_estimator(
                data,
                params=loss.critic_network_params,
                target_params=loss.target_critic_network_params,
            )
        adv = data["agents", "advantage"]
        assert adv.shape == (8, T, 6, 1) and bool(torch.isfinite(adv).all())
        if batch0 is None:
            batch0 = data.clone()
            with torch.no_grad():
                before = float(loss(batch0.reshape(-1))["loss_critic"])
        rb = ReplayBuffer(
            storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(), batch_size=60
        )
        rb.extend(data.reshape(-1))
        for _ in range(4):
            for _ in range(frames // 60):
                vals = loss(rb.sample())
                total = vals["loss_objective"] + vals["loss_critic"] + vals["loss_entropy"]
                assert bool(torch.isfinite(total))
                optim.zero_grad()
                total.backward()
                optim.step()
        collector.update_policy_weights_()
    collector.shutdown()
    # the critic fits the returns of the first batch better after the updates
    with torch.no_grad():
        after = float(loss(batch0.reshape(-1))["loss_critic"])
    assert after < before


def test_random_policy_collector_partial_resets_keep_copies_independent():
    """A collector resets ended copies only: the copies' step counters run on their own."""
    from torchrl.envs.utils import RandomPolicy

    env = FlexMASTorchRLEnv(4, seed=3, **MIXED)
    col = _collector(env, RandomPolicy(env.full_action_spec), 4 * 40, 160)
    data = next(iter(col))
    col.shutdown()
    done = data["next", "done"][..., 0]  # (4, 40)
    term = data["next", "terminated"][..., 0]
    assert bool(term.any())
    # every episode is at most max_cycles long, and truncations only at exactly 15 steps
    for k in range(4):
        ends = torch.nonzero(done[k]).flatten().tolist()
        starts = [-1] + ends
        lengths = [b - a for a, b in zip(starts[:-1], starts[1:])]
        assert all(1 <= n <= 15 for n in lengths)
        for end, n in zip(ends, lengths):
            assert bool(data["next", "truncated"][k, end, 0]) == (n == 15)


def test_an_abnormal_ending_keeps_state_and_observations_in_their_specs():
    """A 1e200 disturbance: every copy ends out of bounds or non-finite at once; the
    observations and the state are clipped into their specs (NaN -> 0), rewards finite."""
    sc = dataclasses.replace(paper_scenario(), disturbance=lambda t: np.full((6, 2), 1e200))
    env = FlexMASTorchRLEnv(2, seed=0, scenario=sc)
    td = env.rollout(10, break_when_any_done=True)
    nxt = td["next"][:, -1]
    assert bool(nxt["terminated"].all())
    reasons = {
        TERMINATION_REASONS[int(r)] for r in nxt["agents", "info", "termination_reason"].flatten()
    }
    assert reasons <= {"out_of_bounds", "non_finite_state"}
    assert bool(nxt["agents", "info", "observation_clipped"].all())
    spec = env.observation_spec
    assert spec["state"].is_in(nxt["state"]) and bool(torch.isfinite(nxt["state"]).all())
    assert spec["agents", "observation"].is_in(nxt["agents", "observation"])
    assert bool(torch.isfinite(nxt["agents", "reward"]).all())
