"""The ``schedule`` mode: action 0 is send-on-delta-codesign bit for bit (autoresets
included, with every knob free or some fixed), the knobs reach the law at decision times, a
fixed knob (``free_knobs``) does not move whatever its action entries are, the observation's
extra entries, the options refused in one line, and the trained-policy loader's logic equals
the wrapper."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

import flexmas_env
from baselines.policy_builtins import codesign_controller
from flexmas_env.learning.decisions import ACTION_SIZES, MODES, RULE_MODES, ModeLogic
from flexmas_env.learning.modes import make_mode_env
from flexmas_env.learning.schedule import (
    K_RANGE,
    PHI_RANGE,
    RATE_SCALE,
    RATE_TAU,
    SCHEDULE_ACTION,
    SCHEDULE_EXTRAS,
    SCHEDULE_KNOBS,
)
from flexmas_env.reference.gains import CODESIGN, paper_gains
from tests.learning.test_modes import KW, STEPS, B, N, _record  # noqa: E402

KEYS = ("obs", "rew", "term", "trunc", "trig", "cmd", "counts", "final")
FREE_MSG = (
    r"free_knobs must be a non-empty list of distinct knobs from \['k', 'phi', 'thresholds'\], got"
)


def _codesign(autoreset_mode: str) -> dict[str, np.ndarray]:
    """send-on-delta-codesign (the policy flexmas-eval runs) on the plain vector env."""
    venv = flexmas_env.vector_env(B, autoreset_mode=autoreset_mode, **KW)
    ctl = codesign_controller(venv)
    ctl.reset_batch(B)
    obs, _ = venv.reset_arrays(seed=5)
    D = obs.shape[-1]
    restart = pending = np.zeros(B, dtype=bool)
    rec: dict[str, list] = {k: [] for k in KEYS}
    for _ in range(STEPS):
        if restart.any():
            ctl.reset_copies(restart)
        obs, rew, term, trunc, info = venv.step_arrays(ctl.act(obs))
        _record(rec, obs, rew, term, trunc, info, venv.trigger_counts, autoreset_mode, D)
        if autoreset_mode == "same_step":
            restart = term | trunc
        else:
            restart, pending = pending, term | trunc
    return {k: np.array(x) for k, x in rec.items()}


def _fixed_entries(free: list[str] | None) -> np.ndarray:
    """``(5,)`` bool: the action entries of the knobs not in ``free`` (None: all free)."""
    entries = {e for k in (free or SCHEDULE_KNOBS) for e in SCHEDULE_KNOBS[k]}
    return np.array([e not in entries for e in SCHEDULE_ACTION])


@pytest.mark.parametrize("free", [None, ["k"], ["phi", "thresholds"]])
@pytest.mark.parametrize("autoreset_mode", ["next_step", "same_step"])
def test_a_zero_action_is_send_on_delta_codesign_bit_for_bit(autoreset_mode, free):
    """Action 0 on the free knobs is the co-design, whatever the fixed knobs' entries are."""
    ref = _codesign(autoreset_mode)
    assert int((ref["term"] | ref["trunc"]).sum()) >= B  # every copy restarted
    opts = {"decision_interval": 1e-3, **({} if free is None else {"free_knobs": free})}
    env = make_mode_env("schedule", B, autoreset_mode, opts, **KW)
    env.reset_arrays(seed=5)
    D = len(env.venv.observation_names)
    zero = np.zeros((B, N, 5), dtype=np.float32)
    zero[..., _fixed_entries(free)] = np.array([0.9, -1.0, 3.0, -0.4, 0.6])[_fixed_entries(free)]
    rec: dict[str, list] = {k: [] for k in KEYS}
    for _ in range(STEPS):
        obs, rew, term, trunc, info = env.step_arrays(zero)
        _record(rec, obs, rew, term, trunc, info, env.trigger_counts, autoreset_mode, D)
    for k in KEYS:
        got = np.array(rec[k])
        assert got.shape == ref[k].shape, k
        bad = np.flatnonzero(np.any((got != ref[k]).reshape(STEPS, -1), axis=1))
        assert bad.size == 0, f"{k} differs from send-on-delta-codesign from step {bad[:1]} on"


def test_the_mode_is_registered_with_its_spaces_and_extras():
    assert "schedule" in MODES and "schedule" in RULE_MODES and ACTION_SIZES["schedule"] == 5
    env = make_mode_env("schedule", 2, **KW)
    assert env.decision_samples == 10 and env.decision_interval == pytest.approx(0.01)
    agent = env.possible_agents[0]
    assert env.single_action_space(agent).shape == (5,)
    names = ("err1", "err2", "s1", "s2", *SCHEDULE_EXTRAS)
    assert env.extra_observation_names == names
    D = len(env.venv.observation_names)
    assert env.single_observation_space(agent).shape == (D + len(names),)
    assert "since1" in env.venv.observation_names  # the time since an event is the env's
    np.testing.assert_array_equal(env.observation_scale[-2:], [RATE_SCALE, RATE_SCALE])
    # the held action is observed (clipped), and the rates count the events
    env.reset_arrays(seed=3)
    a = np.full((2, N, 5), 0.5, dtype=np.float32)
    a[..., 0] = 3.0
    obs, *_ = env.step_arrays(a)
    np.testing.assert_array_equal(obs[..., D + 4], 1.0)
    np.testing.assert_array_equal(obs[..., D + 5 : D + 9], 0.5)
    assert np.all(obs[..., -2:] >= 0.0) and np.any(obs[..., -2:] > 0.0)


def test_the_rates_are_the_filtered_event_counts():
    env = make_mode_env("schedule", 2, "next_step", {"decision_interval": 1e-3}, **KW)
    env.reset_arrays(seed=3)
    dt = env.sample_time
    d = math.exp(-dt / RATE_TAU)
    rate = np.zeros((2, N, 2))
    zero = np.zeros((2, N, 5), dtype=np.float32)
    for _ in range(40):
        obs, _, _, _, info = env.step_arrays(zero)
        rate = rate * d + info["triggered"] * ((1.0 - d) / dt)
        np.testing.assert_allclose(env.logic.schedule.rate, rate, rtol=1e-12, atol=0)


def test_the_knobs_reach_the_law_and_change_the_closed_loop():
    env = make_mode_env("schedule", 2, **KW)
    env.reset_arrays(seed=3)
    a = np.zeros((2, N, 5), dtype=np.float32)
    a[1, :, :3] = [1.0, -1.0, -1.0]  # copy 1: k x K_RANGE, k x 1/K_RANGE, phi / PHI_RANGE
    k, phi = env.logic.schedule.knobs(np.clip(a[..., :3], -1, 1).astype(np.float64))
    kp = paper_gains(N, generic=True).k
    np.testing.assert_array_equal(k[0], kp * np.array(CODESIGN.k_scale))
    np.testing.assert_allclose(k[1, :, 0], kp[:, 0] * CODESIGN.k_scale[0] * K_RANGE, rtol=1e-15)
    np.testing.assert_allclose(k[1, :, 1], kp[:, 1] * 0.1, rtol=1e-15)  # LAW_KNOBS' low
    np.testing.assert_allclose(phi[1], CODESIGN.phi_floor / PHI_RANGE, rtol=1e-15)
    ref = make_mode_env("schedule", 2, **KW)
    ref.reset_arrays(seed=3)
    o1, *_ = env.step_arrays(a)
    o0, *_ = ref.step_arrays(np.zeros_like(a))
    np.testing.assert_array_equal(o1[0], o0[0])  # copy 0 at action 0: unchanged
    assert np.any(o1[1] != o0[1])


def test_the_loader_logic_is_the_wrappers_and_pickling_continues():
    """ModeLogic on the plain env (the trained-policy loader's way) with a held action
    gives the wrapper's closed loop; a deepcopy mid-episode continues bit for bit."""
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (8, B, N, 5)).astype(np.float32)
    env = make_mode_env("schedule", B, **KW)
    env.reset_arrays(seed=5)
    for j in range(4):
        env.step_arrays(acts[j])
    twin = copy.deepcopy(env)
    outs = [env.step_arrays(acts[j])[0] for j in range(4, 8)]
    outs_twin = [twin.step_arrays(acts[j])[0] for j in range(4, 8)]
    np.testing.assert_array_equal(np.array(outs), np.array(outs_twin))

    template = make_mode_env("schedule", 1, **KW)
    logic = ModeLogic(template)
    venv = flexmas_env.vector_env(B, **KW)
    obs, _ = venv.reset_arrays(seed=5)
    logic.reset(B)
    wrapped = make_mode_env("schedule", B, **KW)
    wobs, _ = wrapped.reset_arrays(seed=5)
    for j in range(8):
        for i in range(logic.decision_samples):
            mobs = logic.observe(obs)
            if i == 0:  # a decision's observation: the wrapper's, extras included
                np.testing.assert_array_equal(mobs, wobs)
            obs, *_ = venv.step_arrays(logic.decide(acts[j] if logic.due.any() else None))
        wobs, *_ = wrapped.step_arrays(acts[j])
        np.testing.assert_array_equal(obs, wobs[..., : obs.shape[-1]])


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"command_law": "practical"}, "command_law does not apply to mode 'schedule'"),
        ({"decision_interval": 0.0015}, r"decision_interval.*\[0.001, 1\]"),
        ({"residual_fraction": 0.1}, "residual_fraction applies to mode 'residual'"),
        ({"safe_c": 0.1}, "safe_c applies to mode 'safe-trigger'"),
        ({"free_knobs": []}, FREE_MSG),
        ({"free_knobs": ["k", "k"]}, FREE_MSG),
        ({"free_knobs": ["kappa"]}, FREE_MSG),
        ({"free_knobs": "k"}, FREE_MSG),
        ({"free_knobs": [1]}, FREE_MSG),
        ({"free_knobs": [["k"]]}, FREE_MSG),
        ({"free_knobs": {"k": True}}, FREE_MSG),
    ],
)
def test_bad_options_are_refused_in_one_line(options, match):
    with pytest.raises(ValueError, match=match) as err:
        make_mode_env("schedule", 1, mode_options=options, **KW)
    assert "\n" not in str(err.value)


def test_free_knobs_is_schedules_and_kept_in_the_declared_order():
    with pytest.raises(ValueError, match="free_knobs applies to mode 'schedule', not 'threshold'"):
        make_mode_env("threshold", 1, mode_options={"free_knobs": ["k"]}, **KW)
    assert make_mode_env("schedule", 1, **KW).free_knobs == ("k", "phi", "thresholds")
    env = make_mode_env("schedule", 1, mode_options={"free_knobs": ("thresholds", "k")}, **KW)
    assert env.free_knobs == ("k", "thresholds")
    assert "free_knobs=['k', 'thresholds']" in repr(env)
    assert make_mode_env("threshold", 1, **KW).free_knobs is None


@pytest.mark.parametrize("free", [["k"], ["phi"], ["thresholds"], ["k", "phi"]])
def test_a_fixed_knob_does_not_move_whatever_its_action_entries(free):
    """With ``free_knobs`` the closed loop is bit for bit the all-free mode's with the fixed
    knobs' entries at 0 (random actions, beyond the clip too); the fixed entries are observed
    as 0 and a fixed law knob stays the co-design's; the free ones do move the loop."""
    fixed = _fixed_entries(free)
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1.5, 1.5, (25, 2, N, 5)).astype(np.float32)
    env = make_mode_env("schedule", 2, mode_options={"free_knobs": free}, **KW)
    ref = make_mode_env("schedule", 2, **KW)
    still = make_mode_env("schedule", 2, **KW)  # action 0: the co-design
    env.reset_arrays(seed=3), ref.reset_arrays(seed=3), still.reset_arrays(seed=3)
    D = len(env.venv.observation_names)
    sched = env.logic.schedule
    k0, phi0 = sched.knobs(np.zeros((2, N, 3)))
    moved = False
    for a in acts:
        masked = np.where(fixed, 0.0, a).astype(np.float32)
        got, ref_out = env.step_arrays(a), ref.step_arrays(masked)
        for x, y in zip(got, ref_out[:4], strict=False):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(got[0][..., D + 4 : D + 9][..., fixed], 0.0)
        if "k" not in free:
            np.testing.assert_array_equal(sched._k, k0)
        if "phi" not in free:
            np.testing.assert_array_equal(sched._phi, phi0)
        moved |= bool(np.any(got[0] != still.step_arrays(np.zeros_like(a))[0]))
    assert moved
