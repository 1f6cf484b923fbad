"""The reference controller on B copies: bit for bit the actions of B single controllers.

Observation streams come from real envs: each copy plays a sequence of
``parallel_env`` episodes (different seeds, cut at different lengths, so the
copies' clocks drift apart after their first restart), driven closed loop by
its own single controller; the stacked recordings are then fed to one batched
controller, which restarts a copy (``reset_copies``) where its next episode
begins. (All episodes come from one env configuration: the observation scale
of ``time`` is the horizon, so the copies share one interface, as in a vector env.) Every
comparison is exact (``assert_array_equal``): the controller's kernels
(:mod:`flexmas_env.reference.compiled`) and NumPy's transcendental functions work
row by row, and the time-dependent terms run the scalar code per copy.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
from types import SimpleNamespace

import numpy as np
import pytest

import flexmas_env
from flexmas_env.flexmas_v0 import parallel_env
from flexmas_env.network.scenario import paper_scenario
from flexmas_env.reference import (
    CommandLaw,
    InterfaceSpec,
    PaperETCController,
    as_interface_spec,
    make_trigger,
)

ENV_KW = {"init_angle": 0.2, "horizon": 0.2}
B = 3
K = 260  # samples fed to the batched controller
#: (seed, samples) of the episodes each copy plays, one after the other (200 = a whole one)
EPISODES = (
    ((0, 200), (10, 200)),
    ((1, 120), (11, 120), (21, 120)),
    ((2, 70), (12, 70), (22, 70), (32, 70)),
)
CASES = (
    ("paper", "faithful"),
    ("paper", "practical"),
    ("paper-alt", "faithful"),
    ("etc-39", "faithful"),
    ("etc-43", "faithful"),
    ("time", "faithful"),
)


def _episode(
    seed: int, n_samples: int = 200, trigger: str = "paper", variant: str = "faithful"
) -> dict[str, np.ndarray]:
    """The first ``n_samples`` of an episode of a single env driven by its own fresh
    controller, recorded per sample."""
    env = parallel_env(**ENV_KW)
    ctl = PaperETCController(env, trigger=trigger, variant=variant)
    obs, _ = env.reset(seed=seed)
    ctl.reset()
    rec: dict[str, list] = {k: [] for k in ("obs", "act", "v", "held", "W", "D", "x", "n")}
    while env.agents and len(rec["obs"]) < n_samples:
        rec["obs"].append(np.stack([obs[a] for a in env.possible_agents]))
        act = ctl(obs)
        rec["act"].append(np.stack([act[a] for a in env.possible_agents]))
        rec["v"].append(ctl.continuous_command)
        rec["held"].append(ctl.held_command)
        rec["W"].append(ctl.weights)
        rec["D"].append(ctl.dhat)
        x = ctl.trigger_internal
        rec["x"].append(np.zeros((ctl.n_agents, 2)) if x is None else x)
        rec["n"].append(ctl.event_counts.copy())
        obs, *_ = env.step(act)
    return {k: np.array(v) for k, v in rec.items()}


def _streams(trigger: str, variant: str) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Per copy, its episodes concatenated and cut at K samples: arrays (K, B, ...) and the
    restart masks (K, B) (True where a copy's next episode begins, after the first)."""
    per_copy, restarts = [], np.zeros((K, B), dtype=bool)
    for b, episodes in enumerate(EPISODES):
        recs, k0 = [], 0
        for seed, n_samples in episodes:
            if k0 >= K:
                break
            recs.append(_episode(seed, n_samples, trigger, variant))
            if k0 > 0:
                restarts[k0, b] = True
            k0 += len(recs[-1]["obs"])
        assert k0 >= K, "the episodes must cover K samples"
        per_copy.append({k: np.concatenate([r[k] for r in recs])[:K] for k in recs[0]})
    stacked = {k: np.stack([c[k] for c in per_copy], axis=1) for k in per_copy[0]}
    return stacked, restarts


_CACHE: dict[tuple[str, str], tuple[dict[str, np.ndarray], np.ndarray]] = {}


def streams(trigger: str = "paper", variant: str = "faithful"):
    if (trigger, variant) not in _CACHE:
        _CACHE[trigger, variant] = _streams(trigger, variant)
    return _CACHE[trigger, variant]


@pytest.fixture(scope="module")
def env():
    return parallel_env(**ENV_KW)


# --------------------------------------------------------------------------------------
# B copies == B single controllers
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(("trigger", "variant"), CASES)
def test_batched_controller_matches_single_controllers_bitwise(env, trigger, variant):
    rec, restarts = streams(trigger, variant)
    i_time = env.observation_names.index("time")
    t = rec["obs"][:, :, 0, i_time]
    assert np.any(t[:, 0] != t[:, 1]) and np.any(t[:, 1] != t[:, 2])  # own clocks
    assert restarts[:, 1].sum() >= 1 and restarts[:, 2].sum() >= 2

    ctl = PaperETCController(env, trigger=trigger, variant=variant)
    ctl.reset_batch(B)
    assert ctl.batch_size == B and ctl.event_counts.shape == (B, 6, 2)
    for k in range(K):
        if restarts[k].any():
            ctl.reset_copies(restarts[k])
        act = ctl.act(rec["obs"][k])
        assert act.dtype == np.float32 and act.shape == (B, 6, 4)
        np.testing.assert_array_equal(act, rec["act"][k], err_msg=f"sample {k}")
        np.testing.assert_array_equal(ctl.continuous_command, rec["v"][k])
        np.testing.assert_array_equal(ctl.held_command, rec["held"][k])
        np.testing.assert_array_equal(ctl.weights, rec["W"][k])
        np.testing.assert_array_equal(ctl.dhat, rec["D"][k])
        np.testing.assert_array_equal(ctl.event_counts, rec["n"][k])
        x = ctl.trigger_internal
        np.testing.assert_array_equal(np.zeros((B, 6, 2)) if x is None else x, rec["x"][k])
    assert ctl.n_calls == K


def test_a_restarted_copy_matches_a_fresh_controller_while_the_other_continues(env):
    """Copy 1 restarts at sample 80 on a new episode; copy 0 carries on undisturbed."""
    ep0, ep1, ep5 = _episode(0), _episode(1), _episode(5)
    k_restart = 80
    ctl = PaperETCController(env)
    ctl.reset_batch(2)
    for k in range(k_restart):
        act = ctl.act(np.stack([ep0["obs"][k], ep1["obs"][k]]))
        np.testing.assert_array_equal(act, np.stack([ep0["act"][k], ep1["act"][k]]))
    ctl.reset_copies(np.array([False, True]))
    np.testing.assert_array_equal(ctl.event_counts[1], 0)
    assert ctl.event_counts[0].sum() > 0
    for j in range(120):
        k = k_restart + j
        act = ctl.act(np.stack([ep0["obs"][k], ep5["obs"][j]]))
        np.testing.assert_array_equal(act[0], ep0["act"][k])  # copy 0 continues
        np.testing.assert_array_equal(act[1], ep5["act"][j])  # copy 1 = a fresh controller
        if j == 0:
            assert np.all(act[1, :, 2:] == 1.0)  # its first sample transmits everything
    np.testing.assert_array_equal(ctl.event_counts[1], ep5["n"][119])


def test_dict_api_act_and_batch_of_one_agree(env):
    rec, _ = streams()
    obs = rec["obs"][:, 0]  # copy 0's stream
    a, b, c = PaperETCController(env), PaperETCController(env), PaperETCController(env)
    c.reset_batch(1)
    for k in range(120):
        d = a(dict(zip(env.possible_agents, obs[k], strict=True)))
        np.testing.assert_array_equal(np.stack(list(d.values())), rec["act"][k, 0])
        np.testing.assert_array_equal(b.act(obs[k][None])[0], rec["act"][k, 0])
        np.testing.assert_array_equal(c.act(obs[k][None])[0], rec["act"][k, 0])
    # single-env mode keeps the single-env shapes; batch mode has the batch axis
    assert a.event_counts.shape == b.event_counts.shape == (6, 2)
    assert c.event_counts.shape == (1, 6, 2) and c.weights.shape == (1, 6, 2, 7)
    np.testing.assert_array_equal(a.network_command_gain(), c.network_command_gain()[0])
    # raw observations in (scaled=False) give the same actions
    r = PaperETCController(env)
    r2 = PaperETCController(env)
    for k in range(30):
        raw = env.unscale_observation(obs[k])
        np.testing.assert_array_equal(r.act(raw[None], scaled=False), r2.act(obs[k][None]))


# --------------------------------------------------------------------------------------
# the command law on its own: a policy that chooses transmissions itself
# --------------------------------------------------------------------------------------


def test_command_law_plus_trigger_reproduces_the_controller(env):
    """CommandLaw, a trigger and the hold, written out, give PaperETCController's actions."""
    rec, restarts = streams()
    law = CommandLaw(InterfaceSpec.from_env(env))
    trig = make_trigger("paper", 6)
    law.reset(B)
    trig.reset(B, 6)
    held = np.zeros((B, 6, 2))
    scale = np.asarray(env.action_scale)
    for k in range(K):
        if restarts[k].any():
            law.reset(B, mask=restarts[k])
            trig.reset_copies(restarts[k])
            held[restarts[k]] = 0.0
        obs = rec["obs"][k]
        v, s = law(obs)  # steps 1-2
        t = law.sample_times(law.raw_inputs(obs))
        flags = trig.should_trigger(held - v, s, held, t, law.sample_time)  # step 3
        held = np.where(flags, v, held)
        law.advance()  # step 4
        act = np.concatenate(
            [np.clip(held / scale, -1.0, 1.0), np.where(flags, 1.0, -1.0)], axis=-1
        ).astype(np.float32)
        np.testing.assert_array_equal(act, rec["act"][k], err_msg=f"sample {k}")
        np.testing.assert_array_equal(v, rec["v"][k])
    np.testing.assert_array_equal(law.weights, rec["W"][-1])
    np.testing.assert_array_equal(law.dhat, rec["D"][-1])


def test_command_law_does_not_depend_on_the_transmissions(env):
    """The command law reads observations only: any transmission policy sees the same v, s."""
    rec, restarts = streams()
    a = CommandLaw(env)
    b = CommandLaw(InterfaceSpec.from_env(env).to_dict())
    a.reset(B)
    b.reset(B)
    for k in range(100):
        if restarts[k].any():
            a.reset(B, mask=restarts[k])
            b.reset(B, mask=restarts[k])
        va, sa = a.step(rec["obs"][k])
        vb, sb = b(rec["obs"][k])
        # ... a learned trigger would choose the transmissions here, from vb, sb ...
        b.advance()
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(va, rec["v"][k])
    # calling without advance changes nothing; advance needs a call; a reset drops the sample
    v1, _ = a(rec["obs"][100])
    v2, _ = a(rec["obs"][100])
    np.testing.assert_array_equal(v1, v2)
    a.reset(B, mask=np.array([False, True, False]))
    with pytest.raises(RuntimeError, match="advance"):
        a.advance()
    assert np.all(a.weights[1] == 0) and np.all(a.previous_command[1] == 0)
    assert np.any(a.weights[0] != 0)


def _synthetic_raw(spec: InterfaceSpec, times: np.ndarray, rng) -> np.ndarray:
    """Raw observations (K, B, N, D) in the bounds, with the given times (K, B)."""
    Kt, Bt = times.shape
    N, D = spec.n_agents, spec.n_obs
    raw = rng.normal(0.0, 0.3, (Kt, Bt, N, D))
    names = spec.observation_names
    for nm in ("beta1", "beta2", "hbeta1", "hbeta2"):
        raw[..., names.index(nm)] = rng.uniform(-3.0, 3.0, (Kt, Bt, N))
    raw[..., names.index("time")] = times[:, :, None]
    return raw


def test_command_law_per_copy_times_asymmetric_bounds_and_vanishing_leakage(env):
    """Per-copy phi(t), varrho(t) (one copy so late that varrho underflows to 0: the
    forward-Euler branch) and the asymmetric barrier, against single laws."""
    spec = dataclasses.replace(InterfaceSpec.from_env(env), h_lo=(5.0, 4.0))
    rng = np.random.default_rng(3)
    Kt = 40
    times = np.stack(
        [np.arange(Kt) * 1e-3, 0.37 + np.arange(Kt) * 1e-3, 800.0 + np.arange(Kt) * 1e-3], axis=1
    )
    raw = _synthetic_raw(spec, times, rng)
    batched = CommandLaw(spec)
    batched.reset(3)
    singles = [CommandLaw(spec) for _ in range(3)]
    for k in range(Kt):
        v, s = batched.step(raw[k], scaled=False)
        for b, law in enumerate(singles):
            vb, sb = law.step(raw[k, b : b + 1], scaled=False)
            np.testing.assert_array_equal(v[b], vb[0])
            np.testing.assert_array_equal(s[b], sb[0])
    for b, law in enumerate(singles):
        np.testing.assert_array_equal(batched.weights[b], law.weights[0])
        np.testing.assert_array_equal(batched.dhat[b], law.dhat[0])
        np.testing.assert_array_equal(
            batched.network_command_gain()[b], law.network_command_gain()[0]
        )
    assert batched.gains.varrho(800.0) == 0.0  # the late copy really had no leakage


# --------------------------------------------------------------------------------------
# the interface as plain data; building from a spec; pickling
# --------------------------------------------------------------------------------------


def test_interface_spec_round_trip(env):
    spec = InterfaceSpec.from_env(env)
    assert spec.agents == tuple(env.possible_agents) and spec.n_agents == 6
    assert spec.observation_names == env.observation_names and spec.n_obs == len(
        env.observation_names
    )
    np.testing.assert_array_equal(np.array(spec.observation_scale), env.observation_scale)
    np.testing.assert_array_equal(np.array(spec.action_scale), env.action_scale)
    assert spec.sample_time == env.sample_time
    assert spec.h_lo == tuple(env.scenario.h_lo) and spec.h_hi == tuple(env.scenario.h_hi)
    d = spec.to_dict()
    assert InterfaceSpec.from_dict(d) == spec
    assert InterfaceSpec.from_dict(json.loads(json.dumps(d))) == spec  # JSON-ready, exact
    assert pickle.loads(pickle.dumps(spec)) == spec
    assert hash(InterfaceSpec.from_dict(d)) == hash(spec)
    assert as_interface_spec(spec) is spec and as_interface_spec(d) == spec
    stub = SimpleNamespace(
        possible_agents=list(env.possible_agents),
        observation_names=env.observation_names,
        observation_scale=env.observation_scale,
        action_scale=env.action_scale,
        sample_time=env.sample_time,
        scenario=SimpleNamespace(h_lo=env.scenario.h_lo, h_hi=env.scenario.h_hi),
    )
    assert InterfaceSpec.from_env(stub) == spec
    del stub.possible_agents  # agent names default to the env's naming
    assert InterfaceSpec.from_env(stub) == spec
    if hasattr(flexmas_env, "vector_env"):
        venv = flexmas_env.vector_env(num_envs=2, **ENV_KW)
        assert InterfaceSpec.from_env(venv) == spec
    # validation
    with pytest.raises(ValueError, match="missing"):
        InterfaceSpec.from_dict({k: v for k, v in d.items() if k != "h_lo"})
    with pytest.raises(ValueError, match="unknown"):
        InterfaceSpec.from_dict(d | {"extra": 1})
    with pytest.raises(ValueError, match="action_scale"):
        InterfaceSpec.from_dict(d | {"action_scale": d["action_scale"][:5]})
    with pytest.raises(ValueError, match="sample_time"):
        InterfaceSpec.from_dict(d | {"sample_time": 0.0})
    with pytest.raises(ValueError, match="duplicates"):
        InterfaceSpec.from_dict(d | {"agents": ["a"] * 6})
    with pytest.raises(ValueError, match="observation_scale"):
        InterfaceSpec.from_dict(d | {"observation_scale": [1.0] * 3})
    no_time = d | {
        "observation_names": [("clock" if n == "time" else n) for n in d["observation_names"]]
    }
    with pytest.raises(ValueError, match="time"):
        PaperETCController(InterfaceSpec.from_dict(no_time))


def test_controller_from_spec_and_dict_equals_from_env(env):
    rec, restarts = streams()
    spec = InterfaceSpec.from_env(env)
    built = [
        PaperETCController(env),
        PaperETCController(spec),
        PaperETCController(spec.to_dict()),
        PaperETCController(json.loads(json.dumps(spec.to_dict()))),
    ]
    for ctl in built:
        assert ctl.spec == spec
        ctl.reset_batch(B)
    for k in range(K):
        acts = []
        for ctl in built:
            if restarts[k].any():
                ctl.reset_copies(restarts[k])
            acts.append(ctl.act(rec["obs"][k]))
        for a in acts:
            np.testing.assert_array_equal(a, rec["act"][k])
    # an asymmetric scenario reaches the controller through the spec too
    sc = dataclasses.replace(paper_scenario(), h_lo=(5.0, 4.0))
    e = parallel_env(scenario=sc, horizon=0.05, terminate_on_violation=False)
    ctl = PaperETCController(InterfaceSpec.from_env(e).to_dict())
    np.testing.assert_array_equal(ctl.h_lo, [5.0, 4.0])


@pytest.mark.parametrize("batched", [False, True], ids=["single", "batch"])
def test_pickle_mid_stream_continues_identically(env, batched):
    rec, restarts = streams()
    ctl = PaperETCController(env)
    if batched:
        ctl.reset_batch(B)

    def feed(c, k):
        if not batched:
            return c(dict(zip(env.possible_agents, rec["obs"][k, 0], strict=True)))["manipulator_1"]
        if restarts[k].any():
            c.reset_copies(restarts[k])
        return c.act(rec["obs"][k])

    for k in range(60):
        feed(ctl, k)
    blob = pickle.dumps(ctl)
    assert type(env).__name__.encode() not in blob and b"simulator" not in blob  # plain data
    twin = pickle.loads(blob)
    for k in range(60, 160):
        np.testing.assert_array_equal(feed(twin, k), feed(ctl, k))
    np.testing.assert_array_equal(twin.event_counts, ctl.event_counts)
    np.testing.assert_array_equal(twin.weights, ctl.weights)
    # the command law pickles between __call__ and advance (a pending sample)
    law = CommandLaw(env)
    law.reset(B)
    for k in range(20):
        law.step(rec["obs"][k])
    law(rec["obs"][20])
    law2 = pickle.loads(pickle.dumps(law))
    law.advance()
    law2.advance()
    np.testing.assert_array_equal(law.weights, law2.weights)
    np.testing.assert_array_equal(law.step(rec["obs"][21])[0], law2.step(rec["obs"][21])[0])


def test_batched_api_errors(env):
    ctl = PaperETCController(env)
    ctl.reset_batch(3)
    obs = np.zeros((3, 6, len(env.observation_names)), dtype=np.float32)
    with pytest.raises(RuntimeError, match="dict API"):
        ctl({a: obs[0, i] for i, a in enumerate(env.possible_agents)})
    with pytest.raises(ValueError, match="shape"):
        ctl.act(obs[:2])
    with pytest.raises(ValueError, match="mask"):
        ctl.reset_copies(np.array([True, False]))
    with pytest.raises(ValueError, match="mask"):
        ctl.reset_copies(np.array([0, 1, 0]))
    with pytest.raises(ValueError, match="batch_size"):
        ctl.reset_batch(0)
    ctl.reset()  # back to one env
    assert ctl.batch_size == 1 and ctl.event_counts.shape == (6, 2)
    law = CommandLaw(env)
    with pytest.raises(RuntimeError, match="advance"):
        law.advance()
    with pytest.raises(TypeError, match="ControllerOptions"):
        CommandLaw(env, options={"phi_floor": 0.1})
    assert CommandLaw(env, variant="practical").options.phi_floor > 0
    assert CommandLaw(env, phi_floor=0.05).gains.phi_floor == 0.05


# --------------------------------------------------------------------------------------
# on the vector env, with its autoreset
# --------------------------------------------------------------------------------------


@pytest.mark.skipif(not hasattr(flexmas_env, "vector_env"), reason="no vector_env")
@pytest.mark.parametrize("mode", ["same_step", "next_step"])
def test_on_the_vector_env_with_autoreset(mode):
    """Closed loop on vector_env: each copy's actions are a single controller's on the
    observations that copy saw, with a fresh controller at every restart."""
    venv = flexmas_env.vector_env(num_envs=B, autoreset_mode=mode, **(ENV_KW | {"horizon": 0.05}))
    ctl = PaperETCController(venv)
    ctl.reset_batch(B)
    obs, _ = venv.reset_arrays(seed=7)
    restart = pending = np.zeros(B, dtype=bool)
    seen, acts, masks = [], [], []
    for _ in range(130):
        if restart.any():
            ctl.reset_copies(restart)
        masks.append(restart.copy())
        act = ctl.act(obs)
        seen.append(obs.copy())
        acts.append(act)
        obs, _, term, trunc, _ = venv.step_arrays(act)
        if mode == "same_step":  # obs is already the next episode's first
            restart = term | trunc
        else:  # obs is the last one; the next step restarts the copy
            restart, pending = pending, term | trunc
    assert sum(m.any() for m in masks) >= 2
    for b in range(B):
        single = PaperETCController(venv)
        for k in range(130):
            if masks[k][b]:
                single.reset()
            a = single.act(seen[k][b][None])
            np.testing.assert_array_equal(a[0], acts[k][b], err_msg=f"copy {b}, sample {k}")
