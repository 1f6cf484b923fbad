"""training.sb3_vec.VectorEnvVecEnv: the SB3 VecEnv over the batched vector env.

Slot ``k * N + j`` is agent ``j`` of copy ``k``; checked against
``flexmas_env.vector_env`` slot by slot, against single ``parallel_env`` resets per
copy, through SB3's wrappers and with a short PPO run.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3.common.vec_env import (  # noqa: E402
    VecCheckNan,
    VecEnv,
    VecMonitor,
    VecNormalize,
)

import flexmas_env  # noqa: E402
from training.sb3_vec import (  # noqa: E402
    DEFAULT_RENDER_COPIES,
    ParallelEnvVecEnv,
    VectorEnvVecEnv,
)

torch.set_num_threads(1)
N = 6  # agents of the paper scenario
KW = dict(horizon=0.2, frame_skip=10)  # 20 env steps per episode
RANDOM = dict(KW, init_angle=0.1, init_deflection=0.01, randomize_disturbance_phase=True)
TRUNC, TERMINAL = "TimeLimit.truncated", "terminal_observation"


def violating_kwargs():
    """Tight output bounds: with seed 0, copies 2 and 3 violate (8) at their first step."""
    sc = dataclasses.replace(flexmas_env.paper_scenario(), h_lo=(4.0, 4.0), h_hi=(4.0, 4.0))
    return dict(KW, scenario=sc, init_angle=0.3)


def random_actions(rng, n):
    return rng.uniform(-1, 1, size=(n, 4)).astype(np.float32)


# --------------------------------------------------------------- VecEnv sanity
def test_vecenv_api_sanity():
    """What SB3's env checker asks of an env, for each slot of the VecEnv."""
    venv = VectorEnvVecEnv(2, **KW)
    assert isinstance(venv, VecEnv)
    assert (venv.num_envs, venv.n_copies, venv.n_agents) == (2 * N, 2, N)
    single = venv.vector_env.single_observation_space("manipulator_1")
    assert venv.observation_space == single
    assert venv.action_space == venv.vector_env.single_action_space("manipulator_1")
    assert venv.vector_env.autoreset_mode == "same_step"
    obs = venv.reset()
    assert obs.shape == (venv.num_envs, *single.shape) and obs.dtype == np.float32
    assert all(venv.observation_space.contains(o) for o in obs)
    assert len(venv.reset_infos) == venv.num_envs
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, rew, done, infos = venv.step(random_actions(rng, venv.num_envs))
        assert obs.shape == (venv.num_envs, *single.shape) and obs.dtype == np.float32
        assert all(venv.observation_space.contains(o) for o in obs)
        assert rew.shape == (venv.num_envs,) and rew.dtype == np.float32
        assert done.shape == (venv.num_envs,) and done.dtype == bool
        assert isinstance(infos, list) and len(infos) == venv.num_envs
        assert len({id(i) for i in infos}) == venv.num_envs  # one fresh dict per slot
        assert all(i == {TRUNC: False} for i in infos)
    # attribute access: the vector env is every slot's env
    assert venv.has_attr("render_mode") and not venv.has_attr("no_such_attribute")
    assert venv.get_attr("max_cycles") == [20] * venv.num_envs
    assert venv.get_attr("max_cycles", indices=[0, 7]) == [20, 20]
    assert venv.env_method("termination_message", 0, indices=3) == [None]
    assert venv.env_is_wrapped(VecMonitor) == [False] * venv.num_envs
    venv.set_attr("max_cycles", 30)
    assert venv.vector_env.max_cycles == 30
    with pytest.raises(ValueError, match="indices=None"):
        venv.set_attr("max_cycles", 10, indices=[0])
    assert "2 copies x 6 agents" in repr(venv)
    venv.close()


def test_vecenv_refuses_bad_use():
    venv = VectorEnvVecEnv(1, **KW)
    venv.reset()
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()
    with pytest.raises(ValueError, match=r"shape \(6, 4\)"):
        venv.step(np.zeros((3, 4), np.float32))
    with pytest.raises(ValueError, match="same_step"):
        VectorEnvVecEnv(1, autoreset_mode="next_step")
    with pytest.raises(ValueError, match="render_copies"):
        VectorEnvVecEnv(1, render_copies=0)
    with pytest.raises(ValueError, match="info_keys"):
        VectorEnvVecEnv(1, info_keys=("no_such_key",))
    with pytest.raises(ValueError, match="horizon"):
        VectorEnvVecEnv(1, horizon=-1.0)


# ------------------------------------------------ against the vector env itself
def test_slots_match_the_vector_env_slot_by_slot():
    B = 3
    venv = VectorEnvVecEnv(B, **RANDOM)
    ref = flexmas_env.vector_env(B, autoreset_mode="same_step", **RANDOM)
    venv.seed(11)
    obs = venv.reset()
    robs, _ = ref.reset_arrays(seed=11)
    np.testing.assert_array_equal(obs, robs.reshape(B * N, -1))
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(45):  # over two episode ends
        acts = random_actions(rng, B * N)
        obs, rew, done, infos = venv.step(acts)
        robs, rrew, term, trunc, rinfo = ref.step_arrays(acts.reshape(B, N, 4))
        for k in range(B):
            for j in range(N):
                i = k * N + j
                np.testing.assert_array_equal(obs[i], robs[k, j])
                assert rew[i] == np.float32(rrew[k, j])
                assert done[i] == (term[k] or trunc[k])
                assert infos[i][TRUNC] == bool(trunc[k] and not term[k])
                if done[i]:
                    np.testing.assert_array_equal(
                        infos[i][TERMINAL], rinfo["final_observation"][k, j]
                    )
                else:
                    assert TERMINAL not in infos[i]
        ends += int(done.any())
    assert ends == 2


def test_info_keys_are_copied_per_slot_from_the_transition():
    B = 2
    keys = ("cost_triggers", "margin", "termination_reason", "observation_clipped")
    venv = VectorEnvVecEnv(B, info_keys=keys, **KW)
    venv.reset()
    rng = np.random.default_rng(2)
    for _ in range(20):  # the last step is the horizon end: the values are of the ending
        _, _, done, infos = venv.step(random_actions(rng, B * N))
    assert done.all()
    step = venv.last_infos["final_info"]
    for k in range(B):
        for j in range(N):
            info = infos[k * N + j]
            assert info["cost_triggers"] == step["cost_triggers"][k, j]
            np.testing.assert_array_equal(info["margin"], step["margin"][k, j])
            assert info["termination_reason"] == step["termination_reason"][k] == 0
            assert info["observation_clipped"] == step["observation_clipped"][k]
            assert TERMINAL in info and info[TRUNC] is True


# ----------------------------------------------------------------------- seeds
def parallel_reset_obs(seed, **kw):
    env = flexmas_env.parallel_env(**kw)
    obs, _ = env.reset(seed=seed)
    return np.stack([obs[a] for a in env.possible_agents])


def test_seed_s_gives_copy_k_the_episode_of_parallel_env_seed_s_plus_k():
    B, s = 4, 20
    venv = VectorEnvVecEnv(B, **RANDOM)
    seeds = venv.seed(s)
    assert list(seeds) == [s + k for k in range(B) for _ in range(N)]
    obs = venv.reset()
    for k in range(B):
        want = parallel_reset_obs(s + k, **RANDOM)
        np.testing.assert_allclose(obs[k * N : (k + 1) * N], want, rtol=1e-6, atol=1e-7)
    # the seeds are used once: the next reset continues each copy's generator
    again = venv.reset()
    assert not np.array_equal(again, obs)
    # the same seed again gives the same episodes
    venv.seed(s)
    np.testing.assert_array_equal(venv.reset(), obs)
    # seed(None) draws a base seed, copies still get consecutive ones
    drawn = venv.seed(None)
    assert [drawn[k * N] - drawn[0] for k in range(B)] == list(range(B))


def test_copy_k_continues_like_the_single_env_seeded_s_plus_k():
    B, s = 3, 4
    venv = VectorEnvVecEnv(B, **RANDOM)
    venv.seed(s)
    venv.reset()
    envs = [flexmas_env.parallel_env(**RANDOM) for _ in range(B)]
    for k, env in enumerate(envs):
        env.reset(seed=s + k)
    rng = np.random.default_rng(3)
    for _ in range(5):
        acts = random_actions(rng, B * N)
        obs, rew, _, _ = venv.step(acts)
        for k, env in enumerate(envs):
            names = env.possible_agents
            o, r, *_ = env.step({a: acts[k * N + j] for j, a in enumerate(names)})
            want = np.stack([o[a] for a in names])
            np.testing.assert_allclose(obs[k * N : (k + 1) * N], want, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(
                rew[k * N : (k + 1) * N], [r[a] for a in names], rtol=1e-5, atol=1e-7
            )


def test_parallel_env_vecenv_seeds_env_k_with_s_plus_k():
    """The old adapter now seeds as documented (it gave env k the seed s + N k)."""
    venv = ParallelEnvVecEnv([lambda: flexmas_env.parallel_env(**RANDOM)] * 3)
    venv.seed(9)
    obs = venv.reset()
    for k in range(3):
        want = parallel_reset_obs(9 + k, **RANDOM)
        np.testing.assert_array_equal(obs[k * N : (k + 1) * N], want)


# ------------------------------------------------------ truncation / termination
def test_truncation_sets_time_limit_truncated_and_terminal_observation():
    venv = VectorEnvVecEnv(2, **RANDOM)
    ref = flexmas_env.vector_env(2, autoreset_mode="same_step", **RANDOM)
    venv.seed(0)
    venv.reset()
    ref.reset_arrays(seed=0)
    zeros = np.zeros((venv.num_envs, 4), np.float32)
    for _ in range(19):
        _, _, done, infos = venv.step(zeros)
        ref.step_arrays(zeros.reshape(2, N, 4))
        assert not done.any() and not any(TERMINAL in i for i in infos)
    obs, _, done, infos = venv.step(zeros)
    last, *_ = ref.step_arrays(zeros.reshape(2, N, 4))  # same_step: last is already the reset
    assert done.all()
    assert all(i[TRUNC] is True for i in infos)
    final = venv.last_infos["final_observation"].reshape(venv.num_envs, -1)
    for i, info in enumerate(infos):
        np.testing.assert_array_equal(info[TERMINAL], final[i])
    # the returned observation is the first of the new episode (time 0), not the last
    t = venv.vector_env.observation_index["time"]
    assert (obs[:, t] == 0).all() and (final[:, t] > 0).all()
    np.testing.assert_array_equal(obs, last.reshape(venv.num_envs, -1))


def test_termination_is_not_a_time_limit():
    venv = VectorEnvVecEnv(8, **violating_kwargs())
    venv.seed(0)
    venv.reset()
    obs, rew, done, infos = venv.step(np.zeros((venv.num_envs, 4), np.float32))
    reason = venv.last_infos["final_info"]["termination_reason"]
    ended = np.flatnonzero(reason)
    assert ended.size and ended.size < 8  # some copies violate at once, others do not
    np.testing.assert_array_equal(done, np.repeat(reason != 0, N))
    for k in range(8):
        for j in range(N):
            info = infos[k * N + j]
            assert info[TRUNC] is False
            assert (TERMINAL in info) == (k in ended)
    # the culprits are in the step's infos (the copy was reset in the same step)
    culprits = venv.last_infos["final_info"]["termination_agents"]
    assert culprits[ended].any(axis=1).all() and not culprits[reason == 0].any()


# ------------------------------------------------------------------ SB3 wrappers
def test_stepped_through_vec_monitor_normalize_and_check_nan():
    B = 8
    base = VectorEnvVecEnv(B, info_keys=("termination_reason",), **violating_kwargs())
    monitor = VecMonitor(base, info_keywords=("termination_reason",))
    venv = VecCheckNan(VecNormalize(monitor, gamma=0.99), raise_exception=True)
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (B * N, base.observation_space.shape[0])
    rng = np.random.default_rng(4)
    episodes = []
    for _ in range(25):
        obs, rew, done, infos = venv.step(random_actions(rng, B * N))
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
        for i in np.flatnonzero(done):
            info = infos[i]
            episodes.append(info["episode"])
            assert TERMINAL in info and isinstance(info[TRUNC], bool)
            # VecNormalize normalized the terminal observation like the others
            assert np.abs(info[TERMINAL]).max() <= venv.venv.clip_obs
    lengths = {e["l"] for e in episodes}
    reasons = {int(e["termination_reason"]) for e in episodes}
    assert 20 in lengths and min(lengths) < 20  # horizon ends and terminations
    assert reasons == {0, 1}
    venv.close()


# ------------------------------------------------------------------------ images
def test_get_images_draws_the_documented_number_of_copies():
    assert DEFAULT_RENDER_COPIES == 4
    venv = VectorEnvVecEnv(3, render_copies=2, render_mode="rgb_array", **RANDOM)
    assert venv.render_mode == "rgb_array" and venv.metadata["render_fps"] == 30
    venv.seed(0)
    venv.reset()
    venv.vector_env.render_copy = 1
    frames = venv.get_images()
    assert len(frames) == 2
    assert all(f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3 for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # copies 0 and 1, not one copy twice
    assert venv.vector_env.render_copy == 1  # restored
    tiled = venv.render()
    h, w, _ = frames[0].shape
    assert tiled.shape == (2 * h, w, 3)  # SB3's tiling of 2 frames
    venv.close()
    # fewer copies than render_copies: one frame per copy
    assert len(VectorEnvVecEnv(1, render_mode="rgb_array", **KW).get_images()) == 1


def test_get_images_without_rgb_array_warns():
    venv = VectorEnvVecEnv(2, **KW)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert venv.get_images() == [None, None]
    assert any("rgb_array" in str(w.message) for w in caught)


def test_vec_video_recorder_records_the_tiled_frames(tmp_path, monkeypatch):
    """VecVideoRecorder works (it raised NotImplementedError before); moviepy is stubbed
    when it is not installed, so the test sees the frames it would encode."""
    import sys
    import types

    from stable_baselines3.common.vec_env import VecVideoRecorder

    clips = []

    class Clip:  # moviepy.video.io.ImageSequenceClip.ImageSequenceClip, recording only
        def __init__(self, frames, fps):
            clips.append((list(frames), fps))

        def write_videofile(self, path):
            open(path, "wb").close()

    stub = types.ModuleType("moviepy.video.io.ImageSequenceClip")
    stub.ImageSequenceClip = Clip
    for name in ("moviepy", "moviepy.video", "moviepy.video.io"):
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    monkeypatch.setitem(sys.modules, stub.__name__, stub)

    base = VectorEnvVecEnv(2, render_copies=2, render_mode="rgb_array", **KW)
    venv = VecVideoRecorder(base, str(tmp_path), lambda step: step == 0, video_length=2)
    venv.reset()
    for _ in range(3):
        venv.step(np.zeros((base.num_envs, 4), np.float32))
    venv.close()
    assert list(tmp_path.glob("*.mp4"))
    ((frames, fps),) = clips
    assert fps == 30 and len(frames) == 3  # the reset frame and two steps
    h, w, _ = base.get_images()[0].shape
    assert all(f.shape == (2 * h, w, 3) for f in frames)  # copies 0 and 1, tiled


# --------------------------------------------------------------------------- PPO
def test_ppo_learns_through_it_smoke():
    from stable_baselines3 import PPO

    venv = VecMonitor(VectorEnvVecEnv(2, **KW))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=128, n_epochs=2, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=2 * 32 * venv.num_envs)
    assert model.num_timesteps == 2 * 32 * venv.num_envs
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    assert len(model.ep_info_buffer) >= venv.num_envs  # episodes of 20 steps ended
    obs = venv.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (venv.num_envs, 4)
    venv.close()


# ------------------------------------------------------------- a built mode env
def test_an_already_built_mode_env_is_wrapped_slot_by_slot():
    """env=ModeVectorEnv: the mode's spaces per slot, its actions (2 in trigger), its
    extended observations, and the same seeding and autoreset as the plain env."""
    from flexmas_env.learning.modes import make_mode_env

    mode_env = make_mode_env("trigger", 2, "same_step", {}, **RANDOM)
    venv = VectorEnvVecEnv(env=mode_env, info_keys=("held_command",))
    assert venv.vector_env is mode_env and (venv.num_envs, venv.n_copies) == (2 * N, 2)
    assert venv.action_space.shape == (2,)
    assert venv.observation_space == mode_env.single_observation_space("manipulator_1")
    twin = make_mode_env("trigger", 2, "same_step", {}, **RANDOM)
    venv.seed(3)
    obs = venv.reset()
    ref, _ = twin.reset_arrays(seed=3)
    np.testing.assert_array_equal(obs, ref.reshape(2 * N, -1))
    rng = np.random.default_rng(1)
    for k in range(25):  # an episode end at step 20
        acts = rng.uniform(-1, 1, size=(2 * N, 2)).astype(np.float32)
        obs, rew, done, infos = venv.step(acts)
        ref, rrew, term, trunc, rinfo = twin.step_arrays(acts.reshape(2, N, 2))
        np.testing.assert_array_equal(obs, ref.reshape(2 * N, -1))
        np.testing.assert_array_equal(rew, rrew.reshape(-1).astype(np.float32))
        assert done.all() == (k == 19)
        assert infos[0]["held_command"].shape == (2,)
    with pytest.raises(ValueError, match="actions must have shape"):
        venv.step(np.zeros((2 * N, 4), np.float32))


def test_a_built_env_is_checked():
    from flexmas_env.learning.modes import make_mode_env

    with pytest.raises(ValueError, match="same_step"):
        VectorEnvVecEnv(env=make_mode_env("trigger", 1, "next_step", {}, **KW))
    with pytest.raises(ValueError, match="not both"):
        VectorEnvVecEnv(env=make_mode_env("trigger", 1, "same_step", {}, **KW), horizon=1.0)
    with pytest.raises(ValueError, match="array API"):
        VectorEnvVecEnv(env=object())
    with pytest.raises(ValueError, match="info_keys"):  # a mode key on the plain env
        VectorEnvVecEnv(1, info_keys=("held_command",), **KW)


@pytest.mark.parametrize("bad", ["7", True, -1, 1.5, np.float64(2.0)])
def test_seed_checks_its_argument_as_reset_does(bad):
    """``seed()`` refuses what ``reset(seed=...)`` refuses, at once and in one line (it used
    to raise a raw TypeError for ``"7"``, take ``True`` as 1 and accept ``-1`` and ``1.5``
    until the next ``reset()``)."""
    venv = VectorEnvVecEnv(2, horizon=0.01)
    with pytest.raises((TypeError, ValueError), match="seed") as info:
        venv.seed(bad)
    assert "\n" not in str(info.value)
    with pytest.raises((TypeError, ValueError)) as again:
        venv.vector_env.reset_arrays(seed=bad)
    assert str(again.value) == str(info.value)
    assert venv.seed(np.int64(5))[:1] == [5]
