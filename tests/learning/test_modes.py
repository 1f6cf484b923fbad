"""Control modes over the vector env (flexmas_env.learning.modes).

The reference for ``trigger`` and ``residual`` is ``paper-etc``: the paper's
controller (:class:`PaperETCController`) closed loop on the plain vector env.
A policy that transmits exactly where the paper's trigger would (a trigger fed
the mode env's raw ``e``, ``s``, ``vartheta``, ``t``, as the controller feeds its
own) must reproduce it bit for bit, autoresets included.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import flexmas_env
from flexmas_env.core.observations import OBS_LIMIT
from flexmas_env.learning.decisions import (
    ACTION_SIZES,
    COMMAND_LAWS,
    DEFAULT_RESIDUAL_FRACTION,
    DEFAULT_SAFE_FACTOR,
    MODE_INFO_KEYS,
    MODES,
    S_SCALE,
)
from flexmas_env.learning.modes import ModeVectorEnv, make_mode_env
from flexmas_env.learning.schedule import SCHEDULE_EXTRAS
from flexmas_env.reference import PaperETCController, make_trigger
from flexmas_env.reference.gains import tuned_send_on_delta_params

B = 3
N = 6
KW = {"init_angle": 0.2, "param_spread": 10.0, "max_cycles": 100}
STEPS = 300
AUTORESET = ("next_step", "same_step")
AGENT = "manipulator_1"


_REF_CACHE: dict[tuple[str, str, str], dict[str, np.ndarray]] = {}


def _paper_etc(variant: str, autoreset_mode: str, trigger: str = "paper") -> dict[str, np.ndarray]:
    """paper-etc (or the controller with another trigger) on the plain vector env (seed 5),
    per step: obs, rewards, flags, infos, counts and the controller's v, stacked
    (STEPS, ...). Cached."""
    key = (variant, autoreset_mode, trigger)
    if key in _REF_CACHE:
        return _REF_CACHE[key]
    venv = flexmas_env.vector_env(B, autoreset_mode=autoreset_mode, **KW)
    ctl = PaperETCController(venv, trigger=trigger, variant=variant)
    ctl.reset_batch(B)
    obs, _ = venv.reset_arrays(seed=5)
    restart = pending = np.zeros(B, dtype=bool)
    rec = {k: [] for k in _KEYS}
    for _ in range(STEPS):
        if restart.any():
            ctl.reset_copies(restart)
        act = ctl.act(obs)
        rec["v"].append(ctl.continuous_command)
        obs, rew, term, trunc, info = venv.step_arrays(act)
        _record(rec, obs, rew, term, trunc, info, venv.trigger_counts, autoreset_mode)
        if autoreset_mode == "same_step":
            restart = term | trunc
        else:
            restart, pending = pending, term | trunc
    _REF_CACHE[key] = out = {k: np.array(x) for k, x in rec.items()}
    return out


_KEYS = ("obs", "rew", "term", "trunc", "trig", "cmd", "counts", "v", "final")


def _record(rec, obs, rew, term, trunc, info, counts, autoreset_mode, D=None) -> None:
    D = obs.shape[-1] if D is None else D
    rec["obs"].append(obs[..., :D].copy())
    rec["rew"].append(rew.copy())
    rec["term"].append(term.copy())
    rec["trunc"].append(trunc.copy())
    rec["trig"].append(info["triggered"].copy())
    rec["cmd"].append(info["command"].copy())
    rec["counts"].append(counts)
    if autoreset_mode == "same_step":
        rec["final"].append(info["final_observation"][..., :D].copy())


class PaperTriggerPolicy:
    """Transmit whenever the paper's trigger would: a Trigger fed exactly what
    PaperETCController feeds its own (raw e, s, vartheta_{k-1}, t_k)."""

    def __init__(self, name: str = "paper") -> None:
        self.trigger = make_trigger(name, N)
        self.trigger.reset(B, N)

    def flags(self, env: ModeVectorEnv) -> np.ndarray:
        first = env.first_sample
        if first.any():
            self.trigger.reset_copies(first)
        return self.trigger.should_trigger(
            env.measurement_error,
            env.sliding_variable,
            env.held_command,
            env.sample_times,
            env.sample_time,
        )


def _flag_actions(flags: np.ndarray) -> np.ndarray:
    return np.where(flags, 1.0, -1.0).astype(np.float32)


def _compare_with_paper_etc(env: ModeVectorEnv, actions_of, ref, autoreset_mode: str) -> None:
    """Run ``env`` for STEPS steps with ``actions_of(env)``; every record bit for bit."""
    D = len(env.venv.observation_names)
    rec = {k: [] for k in _KEYS}
    for _ in range(STEPS):
        rec["v"].append(env.law_command)
        obs, rew, term, trunc, info = env.step_arrays(actions_of(env))
        _record(rec, obs, rew, term, trunc, info, env.trigger_counts, autoreset_mode, D)
    for k in _KEYS:
        got = np.array(rec[k])
        assert got.shape == ref[k].shape, k
        bad = np.flatnonzero(np.any((got != ref[k]).reshape(STEPS, -1), axis=1))
        assert bad.size == 0, f"{k} differs from paper-etc from step {bad[:1]} on"


def _restarts(ref) -> int:
    return int((ref["term"] | ref["trunc"]).sum())


# --------------------------------------------------------------------------------------
# (1) trigger mode with the paper's trigger == paper-etc
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("autoreset_mode", AUTORESET)
@pytest.mark.parametrize("variant", COMMAND_LAWS)
def test_trigger_mode_with_the_paper_trigger_is_paper_etc_bitwise(variant, autoreset_mode):
    ref = _paper_etc(variant, autoreset_mode)
    assert _restarts(ref) >= 2 * B  # every copy ended at least twice
    env = make_mode_env("trigger", B, autoreset_mode, {"command_law": variant}, **KW)
    assert (
        env.command_law == variant
        and env.law.options == PaperETCController(env.venv, variant=variant).options
    )
    env.reset_arrays(seed=5)
    policy = PaperTriggerPolicy()
    _compare_with_paper_etc(env, lambda e: _flag_actions(policy.flags(e)), ref, autoreset_mode)
    assert ref["trig"].sum() > STEPS * B  # events, beyond the first samples


# --------------------------------------------------------------------------------------
# (2) safe-trigger bounds the hold error whatever the policy does
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("variant", "autoreset_mode", "e_max"),
    [("practical", "next_step", None), ("faithful", "same_step", (1.5, 0.5))],
)
def test_safe_trigger_bounds_the_hold_error_of_a_policy_that_never_transmits(
    variant, autoreset_mode, e_max
):
    """The default bound is the mixed rule at twice the tuned values, ``e_max`` an
    absolute one; a never-transmitting policy is forced exactly where the bound says."""
    opts = {"command_law": variant} | ({} if e_max is None else {"e_max": e_max})
    env = make_mode_env("safe-trigger", B, autoreset_mode, opts, **KW)
    c_abs, r = env.bound
    if e_max is None:
        tuned = tuned_send_on_delta_params(N)
        np.testing.assert_array_equal(c_abs, DEFAULT_SAFE_FACTOR * tuned.c * env.action_scale)
        np.testing.assert_array_equal(r, DEFAULT_SAFE_FACTOR * tuned.r)
    else:
        np.testing.assert_array_equal(c_abs, np.broadcast_to(e_max, (N, 2)))
        assert np.all(r == 0.0)
    env.reset_arrays(seed=1)
    never = -np.ones((B, N, 2), dtype=np.float32)
    worst_pre = 0.0
    n_forced = 0
    for k in range(200):
        pre = env.measurement_error
        held_pre = env.held_command
        limit = c_abs + r * np.abs(held_pre)
        worst_pre = max(worst_pre, float((np.abs(pre) / limit).max()))
        _, _, _, _, info = env.step_arrays(never)
        post = info["held_command"] - info["law_command"]
        assert np.all(np.abs(post) < c_abs + r * np.abs(info["held_command"])), f"step {k}"
        # every transmission is a forced one, and a forced one is exactly the bound's
        np.testing.assert_array_equal(info["triggered"], info["forced"])
        live = ~env.first_sample[:, None, None]  # restarted rows carry the reset values
        np.testing.assert_array_equal(info["forced"], (np.abs(pre) >= limit) & live)
        n_forced += int(info["forced"].sum())
    assert worst_pre > 1.0 and n_forced > 0  # the bound did the work
    # a policy that always transmits is never forced
    env.reset_arrays(seed=1)
    for _ in range(20):
        _, _, _, _, info = env.step_arrays(np.ones((B, N, 2)))
        assert not info["forced"].any() and info["triggered"].all()
        np.testing.assert_array_equal(info["held_command"], info["law_command"])


# --------------------------------------------------------------------------------------
# (3) residual
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["threshold", "residual"])
@pytest.mark.parametrize("autoreset_mode", AUTORESET)
def test_a_zero_action_is_the_tuned_rule_bit_for_bit(mode, autoreset_mode):
    """threshold (and residual) with action 0, one sample per decision: the closed loop of
    send-on-delta-practical, autoresets included, bit for bit."""
    ref = _paper_etc("practical", autoreset_mode, "send-on-delta")
    env = make_mode_env(mode, B, autoreset_mode, {"decision_interval": 1e-3}, **KW)
    assert _restarts(ref) >= B
    env.reset_arrays(seed=5)
    zero = np.zeros((B, N, 2 if mode == "threshold" else 4), dtype=np.float32)
    _compare_with_paper_etc(env, lambda e: zero, ref, autoreset_mode)


def test_a_decision_holds_for_its_interval_and_sums_the_rewards():
    """decision_interval 10 ms: one step is 10 samples of the tuned rule (action 0 here),
    the observations of every 10th sample of the reference and the summed rewards."""
    ref = _paper_etc("practical", "next_step", "send-on-delta")
    env = make_mode_env("threshold", B, "next_step", **KW)  # the default: 10 ms
    assert env.decision_samples == 10 and env.decision_interval == pytest.approx(0.01)
    obs, _ = env.reset_arrays(seed=5)
    D = len(env.venv.observation_names)
    zero = np.zeros((B, N, 2), dtype=np.float32)
    for step in range(9):  # 90 samples, inside the first 100-cycle episode
        obs, rew, term, trunc, info = env.step_arrays(zero)
        k = 10 * step + 9
        np.testing.assert_array_equal(obs[..., :D], ref["obs"][k])
        np.testing.assert_allclose(rew, ref["rew"][k - 9 : k + 1].sum(axis=0), rtol=1e-12)
        assert np.all(info["samples"] == 10) and not (term | trunc).any()
    # a larger exponent raises the thresholds: fewer transmissions than the rule's
    env.reset_arrays(seed=5)
    counts = []
    for a in (0.0, 1.0):
        env.reset_arrays(seed=5)
        for _ in range(9):
            env.step_arrays(np.full((B, N, 2), a, dtype=np.float32))
        counts.append(env.trigger_counts.sum())
    assert counts[1] < counts[0]


@pytest.mark.parametrize(("fraction", "c"), [(None, 1.0), (0.3, -1.0), (0.05, 2.5)])
def test_residual_correction_shifts_the_command_by_the_fraction_of_the_action_scale(fraction, c):
    """residual: the command is v + fraction * scale * clip(c), transmitted where the tuned
    rule (thresholds times 10**a) says."""
    opts = {"decision_interval": 1e-3}
    if fraction is not None:
        opts["residual_fraction"] = fraction
    env = make_mode_env("residual", B, "same_step", opts, **KW)
    f = DEFAULT_RESIDUAL_FRACTION if fraction is None else fraction
    shift = np.sign(c) * f * env.action_scale  # corrections are clipped to [-1, 1]
    c_abs, r = env.bound
    env.reset_arrays(seed=2)
    rng = np.random.default_rng(0)
    scale = env.action_scale
    for k in range(150):
        a = rng.uniform(-1.0, 1.0, (B, N, 2))
        act = np.concatenate([np.full((B, N, 2), c), a], axis=-1).astype(np.float32)
        v = env.law_command
        held_prev = env.held_command
        first = env.first_sample[:, None, None]
        f10 = 10.0 ** a.astype(np.float32).astype(np.float64)
        flags = (np.abs(held_prev - v) >= c_abs * f10 + r * f10 * np.abs(held_prev)) | first
        _, _, _, _, info = env.step_arrays(act)
        live = ~env.first_sample[:, None, None]
        np.testing.assert_array_equal(info["law_command"], np.where(live, v, 0.0))
        np.testing.assert_array_equal(info["mode_command"], np.where(live, v + shift, 0.0))
        held = np.where(flags, v + shift, held_prev)
        np.testing.assert_array_equal(info["held_command"], np.where(live, held, 0.0))
        # what the env received: the held command clipped to the action space, float32
        a32 = np.clip((held / scale).astype(np.float32), -1.0, 1.0)
        sent = a32.astype(np.float64) * scale
        final = info["final_info"]
        np.testing.assert_array_equal(final["triggered"], flags, err_msg=f"step {k}")
        np.testing.assert_array_equal(final["command"][flags], sent[flags], err_msg=f"step {k}")
        np.testing.assert_array_equal(final["mode_command"], v + shift)


# --------------------------------------------------------------------------------------
# (4) spaces, shapes, infos, full = the env, pickling, both autoreset modes
# --------------------------------------------------------------------------------------


def _policy_actions(mode: str, rng) -> np.ndarray:
    n = ACTION_SIZES[mode]
    return rng.uniform(-1.0, 1.0, (B, N, n)).astype(np.float32)


@pytest.mark.parametrize("autoreset_mode", AUTORESET)
@pytest.mark.parametrize("mode", MODES)
def test_spaces_shapes_and_infos(mode, autoreset_mode):
    env = make_mode_env(mode, B, autoreset_mode, **(KW | {"max_cycles": 30}))
    venv = env.venv
    D = len(venv.observation_names)
    extra = {
        "full": (),
        "trigger": ("err1", "err2", "s1", "s2"),
        "safe-trigger": ("err1", "err2", "s1", "s2"),
        "threshold": ("err1", "err2", "s1", "s2"),
        "residual": ("err1", "err2", "s1", "s2", "law1", "law2"),
        "schedule": ("err1", "err2", "s1", "s2", *SCHEDULE_EXTRAS),
    }[mode]
    assert env.observation_names == tuple(venv.observation_names) + extra
    assert env.extra_observation_names == extra
    n_act = ACTION_SIZES[mode]
    obs_sp, act_sp = env.single_observation_space(AGENT), env.single_action_space(AGENT)
    assert obs_sp.shape == (D + len(extra),) and obs_sp.dtype == np.float32
    assert act_sp.shape == (n_act,) and act_sp.dtype == np.float32
    assert np.all(act_sp.low == -1.0) and np.all(act_sp.high == 1.0)
    assert env.observation_space(AGENT).shape == (B, D + len(extra))
    assert env.action_space(AGENT).shape == (B, n_act)
    assert (env.num_envs, env.n_agents, env.possible_agents) == (
        B,
        N,
        venv.possible_agents,
    )
    assert env.autoreset_mode == autoreset_mode and env.metadata == venv.metadata
    assert env.observation_scale.shape == (D + len(extra),)
    if mode != "full":
        cmd = venv.observation_scale[[venv.observation_index[n] for n in ("cmd1", "cmd2")]]
        np.testing.assert_array_equal(env.observation_scale[D : D + 2], cmd)
        np.testing.assert_array_equal(env.observation_scale[D + 2 : D + 4], S_SCALE)
    obs, info = env.reset_arrays(seed=0)
    assert obs.shape == (B, N, D + len(extra)) and obs.dtype == np.float32
    assert env.first_sample.all()
    for key in MODE_INFO_KEYS:
        assert (key in info) == (mode != "full")
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(70):
        if mode != "full":  # the extras are the raw values, scaled (where not clipped)
            raw = env.unscale_observation(obs)[..., D:]
            e, s = env.measurement_error, env.sliding_variable
            ok = np.abs(e) < 0.9 * OBS_LIMIT * env.observation_scale[D : D + 2]
            np.testing.assert_allclose(raw[..., 0:2][ok], e[ok], rtol=1e-6, atol=1e-30)
            ok = np.abs(s) < 0.9 * OBS_LIMIT * np.array(S_SCALE)
            np.testing.assert_allclose(raw[..., 2:4][ok], s[ok], rtol=1e-6, atol=1e-30)
            if mode == "residual":
                np.testing.assert_allclose(raw[..., 4:6], env.law_command, rtol=1e-6)
        obs, rew, term, trunc, info = env.step_arrays(_policy_actions(mode, rng))
        assert obs.shape == (B, N, D + len(extra)) and obs.dtype == np.float32
        assert all(obs_sp.contains(o) for o in obs.reshape(-1, obs.shape[-1]))
        assert rew.shape == (B, N) and term.shape == trunc.shape == (B,)
        assert term.dtype == trunc.dtype == bool
        for key in MODE_INFO_KEYS:
            if mode != "full":
                assert info[key].shape == (B, N, 2)
        if autoreset_mode == "same_step":
            assert info["final_observation"].shape == obs.shape
            np.testing.assert_array_equal(env.first_sample, term | trunc)
            if mode != "full":
                for key in MODE_INFO_KEYS:
                    assert info["final_info"][key].shape == (B, N, 2)
        ended += int((term | trunc).sum())
    assert ended >= B


@pytest.mark.parametrize("autoreset_mode", AUTORESET)
def test_full_mode_is_the_env(autoreset_mode):
    env = make_mode_env("full", B, autoreset_mode, **KW)
    venv = flexmas_env.vector_env(B, autoreset_mode=autoreset_mode, **KW)
    o1, _ = env.reset_arrays(seed=3)
    o2, _ = venv.reset_arrays(seed=3)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    for _ in range(120):
        a = rng.uniform(-1, 1, (B, N, 4))
        r1, r2 = env.step_arrays(a), venv.step_arrays(a)
        for x, y in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        assert set(r1[4]) == set(r2[4])


@pytest.mark.parametrize("mode", ["trigger", "residual", "safe-trigger"])
def test_same_step_final_observation_is_the_next_step_last_observation(mode):
    """Until the first ending (all copies truncate at max_cycles), a next_step and a
    same_step env play the same samples; at the ending step the same_step final
    observation (extended with the law's v, s of it) is the next_step observation."""
    opts = {"decision_interval": 1e-3} if mode == "residual" else {}
    envs = [make_mode_env(mode, B, m, opts, **KW) for m in AUTORESET]
    policies = [PaperTriggerPolicy() for _ in envs]
    for e in envs:
        e.reset_arrays(seed=9)
    for k in range(KW["max_cycles"]):
        outs = []
        for e, p in zip(envs, policies, strict=True):
            flags = _flag_actions(p.flags(e))
            if mode == "residual":
                flags = np.concatenate([np.full_like(flags, 0.5), flags], axis=-1)
            outs.append(e.step_arrays(flags))
        (o1, r1, t1, u1, _), (o2, r2, t2, u2, i2) = outs
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(o1, i2["final_observation"])
        if (t1 | u1).any():
            break
        np.testing.assert_array_equal(o1, o2)
    assert k == KW["max_cycles"] - 1 and u2.all()
    # the same_step env restarted: fresh law and hold in every copy
    assert envs[1].first_sample.all() and np.all(envs[1].held_command == 0.0)
    assert not envs[0].first_sample.any()


@pytest.mark.parametrize("autoreset_mode", AUTORESET)
@pytest.mark.parametrize("mode", MODES)
def test_pickle_mid_episode_continues_bit_for_bit(mode, autoreset_mode):
    env = make_mode_env(mode, B, autoreset_mode, **(KW | {"max_cycles": 20}))
    env.reset_arrays(seed=4)
    rng = np.random.default_rng(2)
    for _ in range(27):  # past one autoreset, mid-episode
        env.step_arrays(_policy_actions(mode, rng))
    twin = pickle.loads(pickle.dumps(env))
    clone = copy.copy(env)
    for _ in range(25):  # past the next autoreset
        a = _policy_actions(mode, rng)
        outs = [x.step_arrays(a) for x in (env, twin, clone)]
        for other in outs[1:]:
            for x, y in zip(outs[0][:4], other[:4], strict=True):
                np.testing.assert_array_equal(x, y)
            for key, val in outs[0][4].items():
                if isinstance(val, dict):
                    for k2, v2 in val.items():
                        np.testing.assert_array_equal(v2, other[4][key][k2])
                else:
                    np.testing.assert_array_equal(val, other[4][key])
    if mode != "full":
        np.testing.assert_array_equal(env.law.weights, twin.law.weights)
        np.testing.assert_array_equal(env.held_command, twin.held_command)


# --------------------------------------------------------------------------------------
# (5) bad options, refused by name
# --------------------------------------------------------------------------------------


def test_bad_options_are_refused_by_name():
    venv = flexmas_env.vector_env(2, max_cycles=20)
    bad = [
        ({"mode": "learned"}, "mode"),
        ({"mode": None}, "mode"),
        ({"mode": "trigger", "command_law": "paper"}, "command_law"),
        ({"mode": "full", "command_law": "practical"}, "command_law"),
        ({"mode": "residual", "residual_fraction": 0.0}, "residual_fraction"),
        ({"mode": "residual", "residual_fraction": 1.5}, "residual_fraction"),
        ({"mode": "residual", "residual_fraction": float("nan")}, "residual_fraction"),
        ({"mode": "residual", "residual_fraction": "0.1"}, "residual_fraction"),
        ({"mode": "residual", "residual_fraction": True}, "residual_fraction"),
        ({"mode": "trigger", "residual_fraction": 0.1}, "residual_fraction"),
        ({"mode": "safe-trigger", "e_max": 0.0}, "e_max"),
        ({"mode": "safe-trigger", "e_max": -1.0}, "e_max"),
        ({"mode": "safe-trigger", "e_max": [1.0, float("inf")]}, "e_max"),
        ({"mode": "safe-trigger", "e_max": [1.0, 2.0, 3.0]}, "e_max"),
        ({"mode": "safe-trigger", "e_max": "big"}, "e_max"),
        ({"mode": "trigger", "e_max": 1.0}, "e_max"),
        ({"mode": "residual", "e_max": 1.0}, "e_max"),
        ({"mode": "safe-trigger", "safe_c": 0.0}, r"safe_c must be a number in \(0, 10\]"),
        ({"mode": "safe-trigger", "safe_c": 11.0}, "safe_c"),
        ({"mode": "safe-trigger", "safe_r": -0.1}, r"safe_r must be a number in \[0, 10\]"),
        ({"mode": "safe-trigger", "safe_r": "0.1"}, "safe_r"),
        ({"mode": "safe-trigger", "safe_c": [0.1, 0.2, 0.3]}, "safe_c"),
        ({"mode": "safe-trigger", "e_max": 1.0, "safe_c": 0.1}, "e_max.*or safe_c"),
        ({"mode": "threshold", "safe_r": 0.1}, "safe_r applies to mode 'safe-trigger'"),
        ({"mode": "threshold", "decision_interval": 0.0015}, r"decision_interval.*\[0.001, 1\]"),
        ({"mode": "threshold", "decision_interval": 0.0}, "decision_interval"),
        ({"mode": "threshold", "decision_interval": 2.0}, "decision_interval"),
        ({"mode": "threshold", "decision_interval": float("nan")}, "decision_interval"),
        ({"mode": "threshold", "decision_interval": "0.01"}, "decision_interval"),
        ({"mode": "trigger", "decision_interval": 0.01}, "decision_interval applies to"),
        ({"mode": "threshold", "start_time_max": -1.0}, r"start_time_max.*\[0, 19999.98\]"),
        ({"mode": "threshold", "start_time_max": 20000.0}, "start_time_max"),
        ({"mode": "threshold", "start_time_max": True}, "start_time_max"),
        ({"mode": "full", "start_time_max": float("inf")}, "start_time_max"),
    ]
    for kwargs, name in bad:
        with pytest.raises(ValueError, match=name):
            ModeVectorEnv(venv, **kwargs)
    with pytest.raises(ValueError, match="ModeVectorEnv"):
        ModeVectorEnv(ModeVectorEnv(venv, "trigger"), "trigger")
    with pytest.raises(ValueError, match="vector env"):
        ModeVectorEnv(flexmas_env.parallel_env(), "trigger")
    with pytest.raises(ValueError, match="unknown mode_options.*e_maxx"):
        make_mode_env("safe-trigger", 2, mode_options={"e_maxx": 1.0})
    with pytest.raises(ValueError, match="mode_options"):
        make_mode_env("trigger", 2, mode_options=[("e_max", 1.0)])
    with pytest.raises(ValueError, match="mode"):
        make_mode_env("residuals", 2)
    with pytest.raises(ValueError, match="autoreset_mode"):
        make_mode_env("trigger", 2, autoreset_mode="never")
    # e_max as a pair or per agent, in the command's units
    env = ModeVectorEnv(venv, "safe-trigger", e_max=(2.0, 3.0))
    np.testing.assert_array_equal(env.e_max, np.tile([2.0, 3.0], (N, 1)))
    per_agent = np.arange(1.0, 13.0).reshape(N, 2)
    np.testing.assert_array_equal(
        ModeVectorEnv(venv, "safe-trigger", e_max=per_agent).e_max, per_agent
    )
    # the API refuses wrong calls by name too
    env = ModeVectorEnv(venv, "trigger")
    with pytest.raises(RuntimeError, match="reset"):
        env.step_arrays(np.zeros((2, N, 2)))
    env.reset_arrays(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 6, 2\)"):
        env.step_arrays(np.zeros((2, N, 4)))
    with pytest.raises(ValueError, match="finite"):
        env.step_arrays(np.full((2, N, 2), np.nan))
    with pytest.raises(ValueError, match="unknown agent"):
        env.single_action_space("robot")
    with pytest.raises(AttributeError, match="full"):
        _ = ModeVectorEnv(venv, "full").measurement_error
