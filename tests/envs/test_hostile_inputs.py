"""Hardening of ``flexmas_v0`` on the batched engine: copies, blow-ups, long episodes,
limits, strict conversions, construction-time checks, info keys and TorchRL.

Each test pins one item of the hardening issue and fails without its fix.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle
import re
import warnings

import numpy as np
import pytest

import flexmas_env
from flexmas_env import paper_scenario, parallel_env
from flexmas_env.core.engine import INFO_KEYS, TERMINATION_REASONS
from flexmas_env.core.options import MAX_FRAME_SKIP
from flexmas_env.core.simulator import MAX_SEGMENTS
from flexmas_env.physics.beam import MIN_SEGMENTS
from flexmas_env.physics.disturbances import SinusoidalDisturbance, paper_disturbance

AGENTS = tuple(f"manipulator_{i}" for i in range(1, 7))
ZERO = {a: np.zeros(4, np.float32) for a in AGENTS}
FLOAT32_MAX = float(np.finfo(np.float32).max)
#: An error message of the project (not one of numpy's or Python's own).
OWN = r"^(flexmas_v0|vector_env|scenario): "


def random_actions(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {a: rng.uniform(-1.0, 1.0, 4).astype(np.float32) for a in AGENTS}


def constrained_scenario(h: float = 4.0):
    return dataclasses.replace(paper_scenario(), h_lo=(h, h), h_hi=(h, h))


# ===================================================================== 1. copies
COPY_OPTIONS = {"init_angle": 0.2, "param_spread": 10.0, "randomize_disturbance_phase": True}


def _play(e, actions):
    """The step outputs of ``e`` under ``actions``, then the next (unseeded) reset's."""
    out = []
    for act in actions:
        obs, rew, term, trunc, info = e.step(act)
        out.append(({a: obs[a].tobytes() for a in obs}, rew, term, trunc, info))
        if not e.agents:
            break
    obs, info = e.reset()  # continues each copy's generator: the next episode's draw
    out.append(({a: obs[a].tobytes() for a in obs}, info))
    return out


def test_copies_mid_episode_continue_bit_for_bit_and_are_independent():
    e = parallel_env(**COPY_OPTIONS)
    e.max_cycles = 70  # set after construction: must survive every copy
    e.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        e.step(random_actions(rng))
    actions = [random_actions(rng) for _ in range(50)]

    pickled = pickle.loads(pickle.dumps(e))
    deep = copy.deepcopy(e)
    shallow = copy.copy(e)
    for c in (pickled, deep, shallow):
        assert c.max_cycles == 70 and c.horizon == pytest.approx(0.07)

    # copy.copy is independent: stepping it leaves the original where it was
    before = (e.time, e.simulator.z.copy(), e.trigger_counts, e.engine._rngs[0].bit_generator.state)
    ref_shallow = _play(shallow, actions)
    assert e.time == before[0] and e.agents == list(AGENTS)
    np.testing.assert_array_equal(e.simulator.z, before[1])
    np.testing.assert_array_equal(e.trigger_counts, before[2])
    assert e.engine._rngs[0].bit_generator.state == before[3]

    ref = _play(e, actions)
    assert len(ref) == 51  # 50 steps, the last one truncates at max_cycles = 70, then a reset
    assert all(ref[-2][3].values()) and not any(ref[-2][2].values())
    for name, c in (("pickle", pickled), ("deepcopy", deep)):
        assert _play(c, actions) == ref, name
    assert ref_shallow == ref


def test_aec_env_pickles_mid_episode():
    aec = flexmas_env.env(**COPY_OPTIONS)
    aec.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(9):  # one and a half cycles of the agents
        aec.step(rng.uniform(-1.0, 1.0, 4).astype(np.float32))
    twin = pickle.loads(pickle.dumps(aec))
    acts = [rng.uniform(-1.0, 1.0, 4).astype(np.float32) for _ in range(18)]
    for a in acts:
        assert twin.agent_selection == aec.agent_selection
        for x in (aec, twin):
            x.step(a)
        assert twin.rewards == aec.rewards and twin.infos == aec.infos
        assert twin.terminations == aec.terminations
        for agent in AGENTS:
            assert twin.observe(agent).tobytes() == aec.observe(agent).tobytes()


# ========================================================== 2. huge disturbance
def _huge_disturbances():
    pd = paper_disturbance(6)
    sinus = SinusoidalDisturbance(
        offset=np.full((6, 2), 1e200), amplitude=pd.amplitude, omega=pd.omega, phase=pd.phase
    )
    return [
        pytest.param(sinus, id="sinusoidal"),
        pytest.param(lambda t: np.full((6, 2), 1e200), id="callable"),
    ]


@pytest.mark.parametrize("disturbance", _huge_disturbances())
@pytest.mark.parametrize("terminate_on_violation", [True, False])
def test_huge_disturbance_ends_with_finite_float32_rewards(disturbance, terminate_on_violation):
    sc = dataclasses.replace(paper_scenario(), disturbance=disturbance)
    e = parallel_env(scenario=sc, terminate_on_violation=terminate_on_violation)
    e.reset(seed=0)
    k = 0
    while e.agents:
        obs, rew, term, trunc, info = e.step(ZERO)
        k += 1
    assert k < 10 and all(term.values()) and not any(trunc.values())
    P = e.terminal_penalty
    assert np.isfinite(P) and 0 < P <= FLOAT32_MAX
    left = e.max_cycles - k  # the penalty: the remaining steps times the largest step cost
    for i, a in enumerate(AGENTS):
        r = rew[a]
        assert type(r) is float and np.isfinite(r)
        assert r <= -left * e._engine.step_penalty[i] and abs(r) <= FLOAT32_MAX
        assert np.isfinite(np.float32(r))
        inf = info[a]
        assert TERMINATION_REASONS[inf["termination_reason"]] in (
            "out_of_bounds",
            "non_finite_state",
        )
        assert inf["observation_clipped"] is True
        assert e.observation_space(a).contains(obs[a])
    assert e.termination_message


@pytest.mark.parametrize("value", [1e200, np.full(2, 1e200)], ids=["scalar", "per-input"])
def test_a_broadcastable_disturbance_value_is_accepted(value):
    sc = dataclasses.replace(paper_scenario(), disturbance=lambda t: value)
    e = parallel_env(scenario=sc)
    e.reset(seed=0)
    k = 0
    while e.agents:
        _, rew, term, _, info = e.step(ZERO)
        k += 1
    pen = (e.max_cycles - k) * e._engine.step_penalty
    assert all(term.values()) and all(rew[a] <= -pen[i] for i, a in enumerate(AGENTS))


# ============================================================ 3. long episodes
def test_an_1100_s_silent_episode_runs_to_its_horizon():
    # 1100 env steps of 1 s (the frame_skip=1000 at dt=1e-3 is the same 1100 s in
    # 1.1 million physics steps, ~50 s; the exact step is valid at any dt). Before the fix
    # 'since' was bounded by 1000 s and the episode ended out of bounds at t = 1000 s.
    e = parallel_env(disturbances=False, uncertainties=False, horizon=1100.0, dt=0.1, frame_skip=10)
    assert e.max_cycles == 1100
    obs, _ = e.reset(seed=0)
    since = e.observation_index["since1"]
    k = 0
    while e.agents:
        obs, _, term, trunc, info = e.step(ZERO)
        k += 1
        assert not any(term.values()), (k, e.termination_message)
    assert k == 1100 and all(trunc.values())
    assert e.time == pytest.approx(1100.0)
    assert e.unscale_observation(obs["manipulator_1"])[since] == pytest.approx(1100.0, rel=1e-6)
    assert e.trigger_counts.sum() == 0
    assert info["manipulator_1"]["termination_reason"] == 0


def test_max_cycles_set_after_construction_is_bounded():
    # 10 steps; the observed times are bounded by 1000 x the fixed 20 s time scale
    e = parallel_env(horizon=0.01)
    limit = 20_000_000
    with pytest.raises(ValueError, match=rf"{OWN}max_cycles must be <= {limit}.*horizon"):
        e.max_cycles = limit + 1
    with pytest.raises(ValueError, match="horizon must be <= 20000 s"):
        parallel_env(horizon=20000.5)
    with pytest.raises(ValueError, match=r"max_cycles must be <= \d+"):
        e.max_cycles = 10**12
    with pytest.raises(ValueError, match="max_cycles must be an integer"):
        e.max_cycles = 25.0
    assert e.max_cycles == 10  # a refused value changes nothing
    e.max_cycles = limit  # the longest episode whose times stay inside their bounds
    assert e.max_cycles == limit
    e.max_cycles = limit  # the bound itself is fine
    e.max_cycles = 25  # a moderate increase: the episode runs to it
    e.reset(seed=0)
    k = 0
    while e.agents:
        _, _, term, trunc, _ = e.step(ZERO)
        k += 1
        assert not any(term.values())
    assert k == 25 and all(trunc.values())


# ======================================================================= 4. limits
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"frame_skip": 10**9}, rf"frame_skip must be an integer in \[1, {MAX_FRAME_SKIP}\]"),
        (
            {"n_segments": 10**6},
            rf"n_segments must be an integer in \[{MIN_SEGMENTS}, {MAX_SEGMENTS}\]",
        ),
    ],
)
def test_huge_frame_skip_and_n_segments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=OWN + match):
        parallel_env(**kwargs)
    with pytest.raises(ValueError, match=OWN + match):
        flexmas_env.vector_env(num_envs=2, **kwargs)


def test_the_module_docstring_documents_the_limits():
    doc = flexmas_env.envs.parallel.__doc__
    lines = {
        k: next(ln for ln in doc.splitlines() if f" {k}=" in ln)
        for k in ("frame_skip", "n_segments")
    }
    # the block is generated from the option declarations (flexmas_env.core.options)
    assert f"in [1, {MAX_FRAME_SKIP}]" in lines["frame_skip"], lines["frame_skip"]
    assert f"in [{MIN_SEGMENTS}, {MAX_SEGMENTS}]" in lines["n_segments"], lines["n_segments"]


# ================================================================ 5. no lenience
@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"dt": "0.001"}, "dt"),
        ({"horizon": "2"}, "horizon"),
        ({"reward_weights": {"alpha1": "2"}}, "alpha1"),
        ({"init_angle": "0.1"}, "init_angle"),
        ({"max_cycles": 10.0}, "max_cycles"),
    ],
)
def test_lenient_constructor_conversions_are_refused(kwargs, field):
    with pytest.raises(ValueError, match=OWN + f".*{field}"):
        parallel_env(**kwargs)
    with pytest.raises(ValueError, match=OWN + f".*{field}"):
        flexmas_env.vector_env(num_envs=2, **kwargs)


BAD_ACTIONS = [
    pytest.param(np.array(["1", "0", "1", "0"]), id="str-array"),
    pytest.param(["1", "0", "1", "0"], id="str-list"),
    pytest.param(np.array([1 + 0j, 0, 1, 0]), id="complex"),
    pytest.param(np.array([1.0, 0.0, 1.0, 0.0], dtype=object), id="object"),
    pytest.param(np.array([True, False, True, False]), id="bool"),
]


@pytest.mark.parametrize("bad", BAD_ACTIONS)
def test_non_real_actions_are_refused(bad):
    e = parallel_env()
    e.reset(seed=0)
    with pytest.raises(ValueError, match=OWN + "manipulator_1: action must be an array of 4 real"):
        e.step({a: bad for a in AGENTS})
    assert e.time == 0.0 and e.trigger_counts.sum() == 0  # a refused step changes nothing


@pytest.mark.parametrize("bad", BAD_ACTIONS)
def test_non_real_actions_are_refused_by_the_vector_env(bad):
    v = flexmas_env.vector_env(num_envs=2)
    v.reset(seed=0)
    batch = np.stack([np.asarray(bad)] * 2)
    with pytest.raises(ValueError, match=OWN + "manipulator_1: action must be a real array"):
        v.step({a: batch for a in AGENTS})
    with pytest.raises(
        ValueError, match=OWN + r"actions must be a real array of shape \(2, 6, 4\)"
    ):
        v.step_arrays(np.stack([batch] * 6, axis=1))
    assert np.all(v.times == 0.0)


@pytest.mark.parametrize("seed", [True, False, np.bool_(True), 7.0, -1, "7", np.float64(3.0)])
def test_bad_seeds_are_refused(seed):
    e = parallel_env()
    with pytest.raises(ValueError, match=OWN + "seed must be None or an integer >= 0"):
        e.reset(seed=seed)
    v = flexmas_env.vector_env(num_envs=2)
    with pytest.raises(ValueError, match=OWN + "seed must be None or an integer >= 0"):
        v.reset_arrays(seed=seed)
    with pytest.raises(ValueError, match=OWN + "seed must be None or an integer >= 0"):
        v.reset(seed=[0, seed])
    # numpy integers are integers
    e.reset(seed=np.int64(7))
    v.reset(seed=[np.uint8(1), 2])


# ============================================== 7. construction-time observation checks
def test_a_huge_theta_d_is_refused_at_construction_naming_it():
    sc = dataclasses.replace(paper_scenario(), theta_d=1e6)
    with pytest.raises(ValueError, match=OWN + ".*theta_d") as exc:
        parallel_env(scenario=sc)
    assert "init_angle" not in str(exc.value)


def test_tiny_output_bounds_are_refused_at_construction_naming_them():
    sc = dataclasses.replace(paper_scenario(), h_lo=(1e-9, 1e-9), h_hi=(1e-9, 1e-9))
    with pytest.raises(ValueError, match=OWN + ".*beta.*h_lo.*h_hi") as exc:
        parallel_env(scenario=sc)
    assert "init_angle" not in str(exc.value)


def test_a_huge_init_angle_is_refused_at_construction_naming_it():
    with pytest.raises(ValueError, match=OWN + r"init_angle \(1005 rad\)"):
        parallel_env(init_angle=1005)
    with pytest.raises(ValueError, match=OWN + r"init_angle \(1005 rad\)"):
        flexmas_env.vector_env(num_envs=2, init_angle=1005)
    # just inside the bounds: every seed resets
    e = parallel_env(init_angle=999.0, terminate_on_violation=False)
    for seed in range(20):
        e.reset(seed=seed)


# ============================================================ 8. info keys, TorchRL
def _signature(value):
    if type(value) is list:
        return ("list", len(value), frozenset(type(x) for x in value))
    return type(value)


def _check_info_types(infos):
    assert set(infos) == set(AGENTS)
    sig = {}
    for a in AGENTS:
        inf = infos[a]
        assert tuple(inf) == INFO_KEYS
        for k, v in inf.items():
            s = _signature(v)
            allowed = {int, float, bool}
            assert (s in allowed) or (s[0] == "list" and s[2] <= allowed and len(s[2]) == 1), (k, v)
            assert not isinstance(v, str)
            sig[a, k] = s
    return sig


def test_info_keys_and_types_are_fixed_through_a_termination():
    e = parallel_env(scenario=constrained_scenario(), init_angle=0.3, frame_skip=50, horizon=3.0)
    _, infos = e.reset(seed=4)
    ref = _check_info_types(infos)
    k = 0
    while e.agents:
        _, _, term, _, infos = e.step(ZERO)
        k += 1
        assert _check_info_types(infos) == ref, k
    assert all(term.values()) and k > 1
    assert TERMINATION_REASONS[infos["manipulator_1"]["termination_reason"]] != "none"


def test_torchrl_pettingzoo_wrapper_rolls_through_a_termination():
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    from torchrl.envs import PettingZooWrapper

    e = parallel_env(scenario=constrained_scenario(), init_angle=0.3, frame_skip=50, horizon=3.0)
    with warnings.catch_warnings():  # torchrl notes the PettingZoo version it was tested with
        warnings.simplefilter("ignore", UserWarning)
        w = PettingZooWrapper(e, use_mask=True)
    assert w.group_map == {"manipulator": list(AGENTS)}

    def zero_policy(td):
        return td.set(("manipulator", "action"), torch.zeros(6, 4))

    td0 = w.reset(seed=4)
    roll = w.rollout(50, zero_policy, auto_reset=False, tensordict=td0, break_when_any_done=False)
    nxt = roll["next"]
    done = nxt["done"].squeeze(-1)
    ends = torch.nonzero(done).squeeze(-1)
    assert ends.numel() >= 1
    t = int(ends[0])
    assert 1 < t < 49  # seed 4: the constraint breaks at step 31
    assert bool(nxt["manipulator", "terminated"][t].all())
    assert not bool(nxt["manipulator", "truncated"][t].any())
    info = nxt["manipulator", "info"]
    reason = int(info["termination_reason"][t, 0])
    assert TERMINATION_REASONS[reason] == "constraint_violation"
    assert bool((info["termination_reason"][:t] == 0).all())
    assert bool(torch.isfinite(nxt["manipulator", "reward"]).all())
    assert bool(roll["manipulator", "mask"][: t + 1].all())
    # after the termination the wrapper reset the env and the rollout went on
    assert roll.shape[0] == 50 and bool(roll["manipulator", "mask"][t + 1].all())
    assert set(info.keys()) == set(INFO_KEYS)


# ======================================================= issue 15: memory of a run
def _peak(fn):
    import tracemalloc

    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _vector_steps(B, kw):
    def run(batch):
        v = flexmas_env.vector_env(batch, **kw)
        v.reset(seed=0)
        A = np.zeros((batch, v.n_agents, 4))
        for _ in range(3):
            v.step_arrays(A)

    # compile (or load) the step's kernels for these options first: numba's own
    # allocations are not the engine's
    run(1)
    return lambda: run(B)


@pytest.mark.parametrize(
    "B, kw",
    [
        (256, {}),
        (256, {"param_spread": 10.0}),
        (96, {"n_segments": 60, "param_spread": 10.0}),
        (128, {"scenario": {"generator": "random", "n_agents": 24, "seed": 0}}),
        (256, {"randomize_disturbance_phase": True}),
        (64, {"observation_mode": "profile"}),
    ],
)
def test_the_engines_memory_estimate_is_within_a_factor_2_above_what_it_allocates(B, kw):
    from flexmas_env.analysis.memory import estimate_memory

    measured = _peak(_vector_steps(B, kw))
    ratio = estimate_memory(kw, B).total / measured
    assert 1.0 <= ratio <= 2.0, ratio


@pytest.mark.parametrize(
    "seeds, kw, policy",
    [
        ((0,), {"horizon": 2.0}, "zero"),
        ((0,), {"horizon": 2.0}, "paper-etc"),
        ((0,), {"horizon": 1.0, "n_segments": 60}, "zero"),
        ((0, 1, 2, 3, 4, 5, 6, 7), {"horizon": 1.0}, "paper-etc"),
        ((0, 1, 2, 3), {"horizon": 1.0, "n_segments": 60}, "zero"),
    ],
)
def test_the_recordings_memory_estimate_is_within_a_factor_2_above_what_it_allocates(
    seeds, kw, policy
):
    from baselines.policy_specs import parse_policy
    from baselines.tasks import Task, run_task
    from flexmas_env.analysis.memory import estimate_memory

    kw = {**kw, "terminate_on_violation": False}
    task = Task(
        key=("p",),
        seeds=seeds,
        env_kwargs=kw,
        profile_every=max(1, round(kw["horizon"] / 1e-3) // 1000),
        spec=parse_policy(policy),
        batched=len(seeds) > 1,
    )
    run_task(task)  # once unmeasured: imports, compilation and caches are not the recording
    measured = _peak(lambda: run_task(task))
    ratio = estimate_memory(kw, len(seeds), recorded_copies=len(seeds)).total / measured
    assert 1.0 <= ratio <= 2.0, ratio


def test_the_learners_memory_estimate_covers_the_ppo_rollout_buffer():
    pytest.importorskip("stable_baselines3")
    from flexmas_env.analysis.memory import estimate_memory
    from training.builders import build_model, make_training_env
    from training.run_config import resolve

    cfg = resolve(
        {
            "num_envs": 16,
            "algo_kwargs": {"n_steps": 256, "batch_size": 64, "n_epochs": 1},
            "env_kwargs": {"horizon": 0.2},
            "seed": 100,
        }
    )
    venv = make_training_env(cfg)
    model = build_model(cfg, venv)
    measured = _peak(lambda: model.learn(total_timesteps=256 * 16 * 6))
    est = estimate_memory(cfg["env_kwargs"], 16, learner="ppo", learner_size=256).total
    assert 1.0 <= est / measured <= 2.0, est / measured


def test_check_memory_refuses_in_one_line_naming_the_need():
    from flexmas_env.analysis.memory import NotEnoughMemory, check_memory, estimate_memory

    est = estimate_memory({"horizon": 20.0}, recorded_copies=1)
    assert check_memory(est, available=2**40).total == est.total
    with pytest.raises(NotEnoughMemory, match=r"^this run would need about .* of memory") as info:
        check_memory(est, available=2**20)
    text = str(info.value)
    assert "\n" not in text and "recording: 2e+04 steps x 6 agents x 1 episode" in text
    assert "more than the 1 MiB available" in text and "shorten the episodes" in text
    huge = estimate_memory({"dt": 1e-300, "horizon": 0.02}, recorded_copies=1)
    with pytest.raises(NotEnoughMemory, match=r"e\+29\d GiB"):
        check_memory(huge, available=None)
    with pytest.raises(ValueError, match="num_envs"):
        check_memory(estimate_memory({}, 10**9), available=2**40)


@pytest.mark.parametrize(
    "args, part",
    [
        (["--horizon", "19999"], r"recording: 2e\+07 steps x 6 agents x 1 episode"),
        (["--dt", "1e-300", "--horizon", "0.02"], r"recording: 2e\+298 steps"),
        (["--horizon", "2000", "--seeds", "0-63", "--batch", "64"], r"x 64 copies"),
        (["--horizon", "500", "--seeds", "0-7", "--batch", "1", "--jobs", "8"], r"x8 \(--jobs\)"),
    ],
)
def test_flexmas_eval_refuses_a_run_that_cannot_fit_before_any_work(
    tmp_path, capsys, monkeypatch, args, part
):
    import flexmas_env.analysis.memory
    from baselines.evaluate import main

    monkeypatch.setattr(flexmas_env.analysis.memory, "available_memory", lambda: 16 * 2**30)

    out = tmp_path / "out"
    code = main(["--policy", "paper-etc", *args, "--quiet", "--no-figures", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err, err
    assert re.search(
        r"^flexmas-eval: error: paper-etc \(seeds? .*\): this run would need about ", err
    )
    assert re.search(part, err) and "available" in err, err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_flexmas_train_refuses_a_run_that_cannot_fit_before_the_folder_is_made(
    tmp_path, capsys, monkeypatch
):
    pytest.importorskip("stable_baselines3")
    import flexmas_env.analysis.memory
    from training.train import main

    monkeypatch.setattr(flexmas_env.analysis.memory, "available_memory", lambda: 16 * 2**30)

    out = tmp_path / "run"
    code = main(["--set", "num_envs=1000000", "--set", "seed=10000000", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err, err
    assert err.startswith("flexmas-train: error: this run would need about ")
    assert "engine: 1000000 copies" in err and "learner: PPO rollout buffer" in err
    assert not out.exists()
    code = main(
        ["--algo", "sac", "--set", "algo_kwargs.buffer_size=10000000000", "--out", str(out)]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "SAC replay buffer, buffer_size 1e+10" in err and "buffer_size)" in err
    assert not out.exists()
