"""The vector env against B single envs (open loop), autoreset, seeding, spaces, copies."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import gymnasium
import numpy as np
import pytest

import flexmas_env
from flexmas_env import paper_scenario
from flexmas_env.core.engine import INFO_KEYS, TERMINATION_REASONS

B = 5
MIXED = dict(
    scenario=dataclasses.replace(paper_scenario(), h_lo=(4.0, 4.0), h_hi=(4.0, 4.0)),
    init_angle=0.3,
    init_deflection=0.02,
    param_spread=10.0,
    randomize_disturbance_phase=True,
    max_cycles=15,
    frame_skip=5,
)


def assert_state_close(a: np.ndarray, b: np.ndarray) -> None:
    """float64 states agree to a relative 1e-12 (of the state's magnitude)."""
    scale = max(float(np.abs(b).max()), 1e-300)
    assert float(np.abs(a - b).max()) <= 1e-12 * scale


def single_info(info: dict, agents: list[str]) -> dict[str, np.ndarray]:
    """One single env's per-agent infos as arrays (N, ...)."""
    return {k: np.array([info[a][k] for a in agents]) for k in INFO_KEYS}


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_vector_env_equals_single_envs_open_loop(mode):
    """Copy k == parallel_env reset with seed s + k, step by step, through endings, autoresets."""
    v = flexmas_env.vector_env(B, autoreset_mode=mode, **MIXED)
    singles = [flexmas_env.parallel_env(**MIXED) for _ in range(B)]
    agents = v.possible_agents
    obs, _ = v.reset_arrays(seed=40)
    for k, e in enumerate(singles):
        o, _ = e.reset(seed=40 + k)
        np.testing.assert_array_max_ulp(obs[k], np.stack([o[a] for a in agents]), maxulp=1)
    rng = np.random.default_rng(1)
    pending = np.zeros(B, dtype=bool)
    ends = {"terminated": 0, "truncated": 0}
    for _t in range(60):
        A = rng.uniform(-1.2, 1.2, size=(B, len(agents), 4))
        obs, rew, term, trunc, infos = v.step_arrays(A)
        for k, e in enumerate(singles):
            if mode == "next_step" and pending[k]:
                o, inf = e.reset()  # the vector env restarts it instead of stepping it
                r = dict.fromkeys(agents, 0.0)
                te = tr = False
            else:
                o, r, te_d, tr_d, inf = e.step({a: A[k, i] for i, a in enumerate(agents)})
                te, tr = te_d[agents[0]], tr_d[agents[0]]
            assert bool(term[k]) == te and bool(trunc[k]) == tr
            got_info = single_info(inf, agents)
            if mode == "same_step" and (te or tr):
                fin = infos["final_info"]
                assert infos["_final_observation"][k]
                np.testing.assert_array_max_ulp(
                    infos["final_observation"][k], np.stack([o[a] for a in agents]), maxulp=1
                )
                assert fin["termination_reason"][k] == got_info["termination_reason"][0]
                np.testing.assert_array_equal(
                    fin["termination_agents"][k], got_info["termination_agents"][0]
                )
                np.testing.assert_array_equal(fin["cost_triggers"][k], got_info["cost_triggers"])
                ends["terminated" if te else "truncated"] += 1
                o, inf = e.reset()
                got_info = single_info(inf, agents)
            elif te or tr:
                ends["terminated" if te else "truncated"] += 1
            np.testing.assert_array_max_ulp(obs[k], np.stack([o[a] for a in agents]), maxulp=1)
            np.testing.assert_allclose(rew[k], [r[a] for a in agents], rtol=1e-9, atol=1e-15)
            assert_state_close(v.simulator.z[k], e.simulator.z[0])
            assert int(infos["termination_reason"][k]) == int(got_info["termination_reason"][0])
            np.testing.assert_array_equal(infos["triggered"][k], got_info["triggered"])
            np.testing.assert_allclose(infos["u"][k], got_info["u"], rtol=1e-12, atol=1e-12)
        pending = term | trunc
    assert ends["terminated"] >= 2 and ends["truncated"] >= 2  # mixed endings happened


def test_infos_are_numeric_with_fixed_keys_from_reset_on():
    v = flexmas_env.vector_env(3, autoreset_mode="same_step", **MIXED)
    _, infos = v.reset(seed=0)
    assert set(infos) == set(INFO_KEYS)
    keys = None
    for _ in range(20):
        acts = {a: np.ones((3, 4), np.float32) for a in v.possible_agents}
        obs, rew, term, trunc, infos = v.step(acts)
        step_keys = set(infos) - {
            "final_observation",
            "_final_observation",
            "final_info",
            "_final_info",
        }
        keys = keys or step_keys
        assert step_keys == keys == set(INFO_KEYS)
        for k in INFO_KEYS:
            arr = infos[k]
            assert isinstance(arr, np.ndarray) and arr.dtype.kind in "biuf" and arr.shape[0] == 3
        assert set(infos["final_observation"]) == set(v.possible_agents)
        assert infos["final_observation"]["manipulator_1"].shape == (3, v.layout.n_obs)
        assert infos["_final_observation"].dtype == bool
        for a in v.possible_agents:
            assert obs[a].shape == (3, v.layout.n_obs) and obs[a].dtype == np.float32
            assert rew[a].shape == (3,) and term[a].dtype == bool
            assert v.observation_space(a).contains(obs[a])
    assert TERMINATION_REASONS[0] == "none"


def test_seeding_list_and_spaces():
    v = flexmas_env.vector_env(3, init_angle=0.2)
    o1, _ = v.reset_arrays(seed=[7, 3, 7])
    np.testing.assert_array_equal(o1[0], o1[2])
    assert not np.array_equal(o1[0], o1[1])
    o2, _ = v.reset_arrays(seed=7)
    np.testing.assert_array_equal(o2[0], o1[0])
    np.testing.assert_array_equal(o2[1], v.reset_arrays(seed=[8, 8, 8])[0][1])
    a = v.possible_agents[0]
    assert v.observation_space(a).shape == (3, v.layout.n_obs)
    assert v.single_observation_space(a).shape == (v.layout.n_obs,)
    assert v.action_space(a).shape == (3, 4) and v.single_action_space(a).shape == (4,)
    with pytest.raises(ValueError, match="seed"):
        v.reset(seed=-1)
    with pytest.raises(ValueError, match="3 entries"):
        v.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="unknown agent"):
        v.observation_space("nobody")
    with pytest.raises(ValueError, match="autoreset_mode"):
        flexmas_env.vector_env(2, autoreset_mode="sometimes")


def test_per_copy_parameters_and_clocks():
    v = flexmas_env.vector_env(4, param_spread=20.0, max_cycles=7, frame_skip=3)
    v.reset_arrays(seed=0)
    params = [v.simulator.copy_parameters(b) for b in range(4)]
    assert len({p[0].EI for p in params}) == 4  # each copy its own draw
    for _ in range(10):
        v.step_arrays(np.zeros((4, 6, 4)))
    # truncated at step 7, restarted at step 8 (next_step), 2 steps since: clocks agree
    np.testing.assert_allclose(v.times, 2 * 3 * 1e-3)


@pytest.mark.parametrize("how", ["pickle", "deepcopy", "copy"])
def test_copies_continue_bit_for_bit(how):
    v = flexmas_env.vector_env(3, autoreset_mode="same_step", **MIXED)
    v.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(7):
        v.step_arrays(rng.uniform(-1, 1, (3, 6, 4)))
    twin = {
        "pickle": lambda x: pickle.loads(pickle.dumps(x)),
        "deepcopy": copy.deepcopy,
        "copy": copy.copy,
    }[how](v)
    for _ in range(12):
        A = rng.uniform(-1, 1, (3, 6, 4))
        r1, r2 = v.step_arrays(A), twin.step_arrays(A)
        for x, y in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(x, y)
    assert twin.engine.sim._buf is not v.engine.sim._buf  # independent


def test_render_draws_one_copy():
    v = flexmas_env.vector_env(2, render_mode="rgb_array", horizon=0.01)
    v.reset(seed=0)
    v.render_copy = 1
    img = v.render()
    assert img.ndim == 3 and img.dtype == np.uint8
    v.close()


# ====================================================== issue 15: autoreset modes, options
@pytest.mark.parametrize(
    ("given", "name"),
    [
        ("next_step", "next_step"),
        ("NextStep", "next_step"),
        ("same_step", "same_step"),
        ("SameStep", "same_step"),
        (gymnasium.vector.AutoresetMode.NEXT_STEP, "next_step"),
        (gymnasium.vector.AutoresetMode.SAME_STEP, "same_step"),
    ],
)
def test_autoreset_mode_takes_gymnasiums_enum_and_its_spellings(given, name):
    v = flexmas_env.vector_env(2, autoreset_mode=given, max_cycles=2)
    assert v.autoreset_mode == name
    enum = {"next_step": "NEXT_STEP", "same_step": "SAME_STEP"}[name]
    assert v.metadata["autoreset_mode"] is getattr(gymnasium.vector.AutoresetMode, enum)
    v.reset(seed=0)
    for _ in range(3):
        _, _, term, trunc, infos = v.step_arrays(np.zeros((2, 6, 4)))
    assert ("final_observation" in infos) == (name == "same_step")
    assert pickle.loads(pickle.dumps(v)).metadata["autoreset_mode"] is v.metadata["autoreset_mode"]


@pytest.mark.parametrize("bad", [gymnasium.vector.AutoresetMode.DISABLED, "disabled", "x", 1, [1]])
def test_other_autoreset_modes_are_refused_in_one_line(bad):
    with pytest.raises(ValueError, match=r"^vector_env: autoreset_mode must be") as info:
        flexmas_env.vector_env(2, autoreset_mode=bad)
    assert "\n" not in str(info.value) and "DISABLED is not supported" in str(info.value)


class _AgentOneVectorEnv(gymnasium.vector.VectorEnv):
    """A third-party style adapter: agent 1's view, the metadata copied from the env."""

    def __init__(self, venv):
        self.venv = venv
        self.num_envs = venv.num_envs
        self.metadata = dict(venv.metadata)
        a = venv.possible_agents[0]
        self.single_observation_space = venv.single_observation_space(a)
        self.single_action_space = venv.single_action_space(a)
        self.observation_space = venv.observation_space(a)
        self.action_space = venv.action_space(a)

    def reset(self, *, seed=None, options=None):
        obs, infos = self.venv.reset_arrays(seed=seed)
        return obs[:, 0], {}

    def step(self, actions):
        A = np.repeat(np.asarray(actions)[:, None, :], self.venv.n_agents, axis=1)
        obs, rew, term, trunc, _ = self.venv.step_arrays(A)
        return obs[:, 0], rew[:, 0], term, trunc, {}


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_gymnasiums_record_episode_statistics_reads_the_copied_metadata(mode):
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    venv = flexmas_env.vector_env(2, autoreset_mode=mode, max_cycles=3)
    env = RecordEpisodeStatistics(_AgentOneVectorEnv(venv))
    env.reset(seed=0)
    episodes = []
    for _ in range(8):
        _, _, _, _, infos = env.step(np.zeros((2, 4), np.float32))
        if "episode" in infos:
            episodes.extend(infos["episode"]["l"][infos["_episode"]].tolist())
    # 8 steps: episodes of 3 steps end at steps 3, 6 (same_step) or 3, 7 (next_step)
    assert episodes == [3, 3, 3, 3]


def test_actions_of_restarting_copies_are_ignored_whatever_their_values():
    v = flexmas_env.vector_env(3, max_cycles=2)  # next_step: copy restarted on step 3
    twin = flexmas_env.vector_env(3, max_cycles=2)
    v.reset(seed=0)
    twin.reset(seed=0)
    A = np.full((3, 6, 4), 0.5)
    for _ in range(2):
        v.step_arrays(A)
        twin.step_arrays(A)
    bad = A.copy()
    bad[0] = np.nan
    bad[1] = np.inf
    bad[2, 3] = -np.inf
    got = v.step_arrays(bad)  # all three copies restart: every action is ignored
    want = twin.step_arrays(np.zeros((3, 6, 4)))
    for x, y in zip(got[:4], want[:4], strict=True):
        np.testing.assert_array_equal(x, y)
    # the next step uses every copy's action: NaN and inf are refused, naming the copy
    for value in (np.nan, np.inf, -np.inf):
        bad = A.copy()
        bad[1, 2, 0] = value
        with pytest.raises(ValueError, match=r"^flexmas_v0: copy 1, manipulator_3: .*finite"):
            v.step_arrays(bad)
        with pytest.raises(ValueError, match=r"^flexmas_v0: copy 1, manipulator_3: .*finite"):
            v.step({a: bad[:, i] for i, a in enumerate(v.possible_agents)})


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_inf_actions_are_refused_not_clipped(mode):
    v = flexmas_env.vector_env(2, autoreset_mode=mode)
    v.reset(seed=0)
    A = np.zeros((2, 6, 4))
    A[1, 0, 1] = np.inf
    with pytest.raises(ValueError, match=r"^flexmas_v0: copy 1, manipulator_1: .*finite"):
        v.step_arrays(A)
    with pytest.raises(ValueError, match=r"^flexmas_v0: copy 1, manipulator_1: .*finite"):
        v.step({a: A[:, i] for i, a in enumerate(v.possible_agents)})
    assert np.all(v.times == 0.0)


def test_infos_are_not_views_of_the_engine_state():
    v = flexmas_env.vector_env(2, render_mode="rgb_array", horizon=0.01)
    v.reset(seed=0)
    A = np.zeros((2, 6, 4))
    A[..., 2:] = 1.0  # every agent transmits
    _, _, _, _, infos = v.step_arrays(A)
    before = v.engine.last_triggered.copy()
    assert before.all()
    img = v.render()
    for key in INFO_KEYS:
        infos[key][...] = 0
    np.testing.assert_array_equal(v.engine.last_triggered, before)
    np.testing.assert_array_equal(v.render(), img)  # what render draws is unchanged
    v.close()


def test_a_0d_array_seed_is_a_seed():
    v = flexmas_env.vector_env(2, init_angle=0.2)
    o1, _ = v.reset_arrays(seed=np.array(3))
    o2, _ = v.reset_arrays(seed=3)
    np.testing.assert_array_equal(o1, o2)
    e = flexmas_env.parallel_env(init_angle=0.2)
    s1, _ = e.reset(seed=np.array(4))
    s2, _ = e.reset(seed=4)
    assert all(np.array_equal(s1[a], s2[a]) for a in s1)
    for bad in (np.array(3.0), np.array(True), np.array(-1)):
        with pytest.raises(ValueError, match=r"^flexmas_v0: seed must be None or an integer"):
            v.reset(seed=bad)
        with pytest.raises(ValueError, match=r"^flexmas_v0: seed must be None or an integer"):
            e.reset(seed=bad)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"render_copy": "x"}, r"render_copy must be an integer in \[0, 2\)"),
        ({"render_copy": 2}, r"render_copy must be an integer in \[0, 2\)"),
        ({"render_copy": True}, r"render_copy must be an integer in \[0, 2\)"),
        ({"render_copy": 1.0}, r"render_copy must be an integer in \[0, 2\)"),
        ({"bogus": 1}, r"unknown option\(s\) \['bogus'\]; allowed: .*'render_copy'.*'horizon'"),
        ({"num_envs": 0}, r"num_envs must be an integer >= 1, got 0"),
        ({"num_envs": "2"}, r"num_envs must be an integer >= 1, got '2'"),
        ({"num_envs": 2.0}, r"num_envs must be an integer >= 1, got 2.0"),
    ],
)
def test_bad_vector_options_are_refused_in_one_line(kwargs, match):
    with pytest.raises(ValueError, match=r"^vector_env: " + match) as info:
        flexmas_env.vector_env(**{"num_envs": 2, **kwargs})
    assert "\n" not in str(info.value) and "make_config" not in str(info.value)


def test_render_copy_is_checked_when_set():
    v = flexmas_env.vector_env(2, render_copy=1)
    assert v.render_copy == 1
    v.render_copy = np.int64(0)
    assert v.render_copy == 0 and type(v.render_copy) is int
    with pytest.raises(ValueError, match=r"^vector_env: render_copy must be an integer in"):
        v.render_copy = "1"
    assert v.render_copy == 0


# ------------------------------------------------------------------ one base
SHARED = (
    "engine",
    "simulator",
    "max_cycles",
    "horizon",
    "trigger_counts",
    "observation_space",
    "action_space",
    "close",
    "__getstate__",
    "__copy__",
)
BATCHED = ("times", "termination_message", "single_observation_space", "single_action_space")


def test_the_fronts_share_one_base_and_autoreset():
    """The attributes every front exposes are written once (flexmas_env.envs.base): no front
    class defines them again; vector.py imports nothing of flexmas_v0; the mode wrapper and
    the trained-policy loader share one ModeLogic and the vector env's Autoreset class."""
    import ast
    from pathlib import Path

    from flexmas_env.envs import base
    from flexmas_env.envs.parallel import FlexMASParallelEnv
    from flexmas_env.envs.vector import FlexMASVectorEnv
    from flexmas_env.learning.modes import ModeVectorEnv, make_mode_env

    assert issubclass(FlexMASParallelEnv, base.Front)
    for cls in (FlexMASVectorEnv, ModeVectorEnv):
        assert issubclass(cls, base.BatchedFront)
    for cls, names in (
        (FlexMASParallelEnv, SHARED),
        (FlexMASVectorEnv, SHARED + BATCHED),
        (ModeVectorEnv, tuple(n for n in SHARED + BATCHED if n != "close")),  # the venv's
    ):
        again = sorted(n for n in names if n in vars(cls))
        assert not again, f"{cls.__name__} defines {again} again"
    tree = ast.parse(Path(base.__file__).with_name("vector.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert "flexmas_env.flexmas_v0" not in imported
    single = flexmas_env.parallel_env(horizon=0.01)
    venv = flexmas_env.vector_env(2, horizon=0.01)
    menv = make_mode_env("threshold", 2, "same_step", {}, horizon=0.01)
    assert single.trigger_counts.shape == (6, 2) and venv.trigger_counts.shape == (2, 6, 2)
    assert menv.engine is menv.venv.engine and menv.times is not None
    assert type(venv._autoreset) is type(menv._autoreset) is base.Autoreset
    assert menv.logic.law is menv.law
    for env in (single, venv, menv):
        with pytest.raises(ValueError, match=f"^{env._front}: unknown agent 'nobody'"):
            env.action_space("nobody")


def test_reset_mask_resets_only_the_masked_copies():
    """Gymnasium's ``reset_mask``: copy 0 resets (with seed s + 0), copy 1 goes on. It used
    to be ignored: both copies restarted."""
    kw = dict(horizon=1.0, init_angle=0.2, init_deflection=0.01, param_spread=10.0)
    env = flexmas_env.vector_env(2, **kw)
    ref = flexmas_env.vector_env(2, **kw)
    env.reset_arrays(seed=[3, 4])
    ref.reset_arrays(seed=[3, 4])
    rng = np.random.default_rng(0)
    for _ in range(20):
        A = rng.uniform(-1, 1, (2, 6, 4))
        env.step_arrays(A)
        last, *_ = ref.step_arrays(A)
    obs, _ = env.reset_arrays(seed=7, options={"reset_mask": np.array([True, False])})
    fresh, _ = flexmas_env.vector_env(1, **kw).reset_arrays(seed=7)
    going, *_ = ref.step_arrays(np.zeros((2, 6, 4)))
    np.testing.assert_array_equal(obs[0], fresh[0])  # copy 0: a new episode, seed 7 + 0
    np.testing.assert_array_equal(obs[1], last[1])  # copy 1: its current observation
    A = np.zeros((2, 6, 4))
    after, *_ = env.step_arrays(A)
    np.testing.assert_array_equal(after[1], going[1])  # copy 1 went on, bit for bit


@pytest.mark.parametrize(
    ("mask", "match"),
    [
        ([True, False], "numpy array of dtype bool"),
        (np.array([1, 0]), "numpy array of dtype bool"),
        (np.array([True, False, True]), r"shape \(2,\)"),
        (np.array([False, False]), "at least one True"),
    ],
)
def test_a_bad_reset_mask_is_one_line(mask, match):
    env = flexmas_env.vector_env(2, horizon=0.1)
    env.reset_arrays(seed=0)
    with pytest.raises(ValueError, match=match) as info:
        env.reset_arrays(options={"reset_mask": mask})
    assert "\n" not in str(info.value) and "reset_mask" in str(info.value)


def test_a_mode_env_refuses_a_reset_mask():
    from flexmas_env.learning.modes import make_mode_env

    env = make_mode_env("threshold", 2, horizon=0.1)
    env.reset_arrays(seed=0)
    with pytest.raises(ValueError, match=r"reset_mask'\] is not supported"):
        env.reset_arrays(options={"reset_mask": np.array([True, False])})
