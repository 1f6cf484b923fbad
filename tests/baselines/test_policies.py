"""baselines.policies: the registry, parsing errors, built-in behaviour, module:callable."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from baselines.policies import make_policy
from baselines.policy_builtins import BUILTIN_POLICIES, RandomPolicy, ZeroPolicy
from baselines.policy_specs import PolicyError, PolicySpec, parse_policy, unique_labels
from flexmas_env import parallel_env  # noqa: E402
from flexmas_env.analysis.rollout import rollout  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EXPECTED = {
    "zero",
    "paper-etc",
    "paper-etc-alt",
    "paper-etc-practical",
    "paper-etc-alt-practical",
    "etc-39",
    "etc-39-practical",
    "etc-43",
    "etc-43-practical",
    "time-triggered",
    "time-triggered-practical",
    "send-on-delta",
    "send-on-delta-practical",
    "send-on-delta-codesign",
    "random",
}


def not_a_policy(env):
    """A factory returning something that is not callable."""
    return 42


def test_registry_names():
    assert set(BUILTIN_POLICIES) == EXPECTED


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nope", "unknown policy 'nope'"),
        ("", "empty policy name"),
        ("sb3:", "give the model file"),
        ("sb3:/definitely/missing.zip", "model file not found"),
        ("nomodule_xyz:f", "cannot import module 'nomodule_xyz'"),
        ("os:no_such_attribute", "has no 'no_such_attribute'"),
        ("os:sep", "is not callable"),
    ],
)
def test_parse_errors_are_one_line(spec, message):
    with pytest.raises(PolicyError, match=message) as info:
        parse_policy(spec)
    assert "\n" not in str(info.value)


def test_sb3_files_that_are_not_models(tmp_path):
    text = tmp_path / "text.zip"
    text.write_text("not a zip")
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as zf:
        zf.writestr("hello.txt", "hi")
    folder = tmp_path / "empty_run"
    folder.mkdir()
    for path, msg in (
        (text, "is not a stable-baselines3 model"),
        (other, "is not a stable-baselines3 model"),
        (folder, "holds no model.zip"),
    ):
        with pytest.raises(PolicyError, match=msg):
            parse_policy(f"sb3:{path}")


def test_sb3_unknown_algorithm(tmp_path):
    path = tmp_path / "model.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", '{"observation_space": {}, "action_space": {}}')
        zf.writestr("policy.pth", b"")
    with pytest.raises(PolicyError, match="only PPO and SAC"):
        parse_policy(f"sb3:{path}")
    (tmp_path / "config.json").write_text('{"algo": "dqn", "env_kwargs": {}}')
    with pytest.raises(PolicyError, match="'dqn'"):
        parse_policy(f"sb3:{path}")
    (tmp_path / "config.json").write_text('{"algo": "ppo", "env_kwargs": {"horizon": 1.0}}')
    sp = parse_policy(f"sb3:{tmp_path}")  # a folder holding model.zip
    assert sp.kind == "sb3" and sp.algo == "ppo" and sp.model_env_kwargs == {"horizon": 1.0}
    assert sp.label == f"sb3-{tmp_path.name}"


def test_builtin_specs_and_unique_labels():
    specs = unique_labels([parse_policy("zero"), parse_policy("zero"), parse_policy("random")])
    assert [s.label for s in specs] == ["zero", "zero-2", "random"]
    assert all(s.kind == "builtin" and s.description for s in specs)


def test_zero_never_transmits_and_random_is_seeded():
    env = parallel_env(horizon=0.05)
    traj = rollout(env, ZeroPolicy(env), seed=0)
    assert traj.triggered.sum() == 0
    assert np.all(traj.u == 0.0)
    a, b = RandomPolicy(env), RandomPolicy(env)
    obs, _ = env.reset(seed=0)
    a.reset(7)
    b.reset(7)
    x, y = a(obs), b(obs)
    for agent in env.possible_agents:
        np.testing.assert_array_equal(x[agent], y[agent])
        assert env.action_space(agent).contains(x[agent])
    b.reset(8)
    assert not np.array_equal(b(obs)["manipulator_1"], x["manipulator_1"])


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_builtin_builds_and_acts(name):
    env = parallel_env(horizon=0.01)
    pol = make_policy(parse_policy(name), env)
    obs, _ = env.reset(seed=0)
    if hasattr(pol, "reset"):
        pol.reset(0)
    acts = pol(obs)
    assert set(acts) == set(env.possible_agents)
    for agent, act in acts.items():
        assert env.action_space(agent).contains(np.asarray(act, dtype=np.float32))


def test_the_codesign_policy_is_the_stored_codesign():
    """``send-on-delta-codesign``: CODESIGN's thresholds on CODESIGN's command law."""
    from flexmas_env.reference.gains import CODESIGN, paper_gains
    from flexmas_env.reference.interface import CODESIGN_OPTIONS

    env = parallel_env(horizon=0.01)
    pol = make_policy(parse_policy("send-on-delta-codesign"), env)
    assert pol.trigger_name == "send-on-delta" and pol.options == CODESIGN_OPTIONS
    np.testing.assert_array_equal(pol.trigger.params.c, np.broadcast_to(CODESIGN.c, (6, 2)))
    np.testing.assert_array_equal(pol.trigger.params.r, np.broadcast_to(CODESIGN.r, (6, 2)))
    g = paper_gains(6)
    np.testing.assert_array_equal(pol.gains.k, g.k * np.array(CODESIGN.k_scale))
    np.testing.assert_array_equal(pol.gains.kappa, g.kappa * np.array(CODESIGN.kappa_scale))
    assert pol.gains.phi(30.0) == CODESIGN.phi_floor
    desc = parse_policy("send-on-delta-codesign").description
    assert "CODESIGN" in desc and f"phi_floor {CODESIGN.phi_floor:g}" in desc
    traj = rollout(parallel_env(horizon=0.3), pol, seed=0)
    assert 12 <= traj.triggered.sum() < traj.triggered.size  # sends at t = 0, not always


def test_module_callable_factory():
    sp = parse_policy("flexmas_env.reference.controller:PaperETCController")
    assert sp.kind == "module" and ":" not in sp.label
    env = parallel_env(horizon=0.01)
    pol = make_policy(sp, env)
    assert type(pol).__name__ == "PaperETCController"
    bad = parse_policy("tests.baselines.test_policies:not_a_policy")
    with pytest.raises(PolicyError, match="not a policy"):
        make_policy(bad, env)


def test_importing_baselines_does_not_import_torch():
    code = (
        "import sys, baselines.evaluate, baselines.policies, baselines.metrics;"
        "from baselines.policy_specs import parse_policy; parse_policy('paper-etc');"
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules,"
        " 'matplotlib' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["False", "False", "False"]


def test_the_policy_loader_registry_names_trainings_loaders():
    """The entry points of ``pyproject.toml`` are installed: the ``flexmas-train`` loader is
    :func:`training.policy.load_trained` (the RLlib one is only named: it needs Ray)."""
    from importlib.metadata import entry_points

    from baselines.policy_loaders import LOADER_GROUP, policy_loader
    from training.policy import load_trained

    values = {ep.name: ep.value for ep in entry_points(group=LOADER_GROUP)}
    assert values["rllib"] == "training.rllib_train:load_rllib_policy"
    assert policy_loader("flexmas-train") is load_trained


def test_a_missing_policy_loader_is_a_policy_error(monkeypatch, tmp_path):
    import baselines.policy_loaders as pl

    monkeypatch.setattr(pl, "TRAINED_LOADER", "no-such-loader")
    spec = PolicySpec("sb3:x", "sb3", "x", "", model_path=tmp_path / "x.zip", mode="full")
    with pytest.raises(PolicyError, match="no policy loader 'no-such-loader' is registered"):
        pl.load_trained_policy(spec)
