"""flexmas-train: what it refuses before any training (exit 2, one line), its evaluation,
and the learnable-trigger options (the runs themselves: ``test_train_cli.py``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from flexmas_env.reference import PaperETCController  # noqa: E402
from training import builders  # noqa: E402
from training.errors import ConfigError  # noqa: E402
from training.policy import load_trained  # noqa: E402
from training.run_config import resolve  # noqa: E402
from training.train import main  # noqa: E402

torch.set_num_threads(1)

from tests.training import test_train_cli as cli  # noqa: E402
from tests.training.test_train_cli import (  # noqa: E402
    ROOT,
    args_for,
    one_line_error,
    tiny_config,
)

ppo_run = cli.ppo_run  # the fixture: a finished tiny PPO run (trigger)


# --------------------------------------------------------------- refusals (exit 2)
def test_unwritable_out_exits_2_before_training(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")

    def no_training(*a, **k):
        raise AssertionError("training started")

    monkeypatch.setattr(builders, "make_training_env", no_training)
    argv = args_for(tiny_config(tmp_path), blocker / "run")
    assert main(argv) == 2
    assert "not writable" in one_line_error(capsys)
    assert main(args_for(tiny_config(tmp_path), blocker)) == 2
    assert "not a folder" in one_line_error(capsys)


def test_existing_folder_is_refused_without_force(ppo_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    mtime = (run / "model.zip").stat().st_mtime_ns
    argv = args_for(tiny_config(tmp_path), run, "ppo", "full")
    assert main(argv) == 2
    assert "--force" in one_line_error(capsys)
    assert (run / "model.zip").stat().st_mtime_ns == mtime
    other = tmp_path / "notes"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main(args_for(tiny_config(tmp_path), other, "ppo", "full", "--force")) == 2
    assert "not a flexmas-train run folder" in one_line_error(capsys)
    assert (other / "notes.txt").read_text() == "mine"
    argv += ["--force", "--timesteps", "96", "--eval-every", "0", "--set", "final_eval.seeds=[]"]
    assert main(argv) == 0  # --force replaces the previous run
    assert json.loads((run / "config.json").read_text())["mode"] == "full"
    assert not (run / "evaluation.json").exists()


def test_force_never_clears_a_folder_flexmas_train_did_not_mark(tmp_path, capsys):
    """A project folder that merely holds a config.json (or a run_state.json) is not a
    run: --force refuses it, one line, and every file stays."""
    for name in ("config.json", "run_state.json"):
        proj = tmp_path / f"project_{name}"
        (proj / "src").mkdir(parents=True)
        (proj / "src" / "main.py").write_text("print('mine')\n")
        (proj / name).write_text("{}\n")
        before = sorted(p.relative_to(proj) for p in proj.rglob("*"))
        argv = args_for(tiny_config(tmp_path), proj, "ppo", "full", "--force")
        assert main(argv) == 2
        err = one_line_error(capsys)
        assert "flexmas_run.json" in err and "--force clears only" in err, err
        assert sorted(p.relative_to(proj) for p in proj.rglob("*")) == before
        assert (proj / "src" / "main.py").read_text() == "print('mine')\n"


def test_force_clears_only_what_a_run_writes(ppo_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    marker = json.loads((run / "flexmas_run.json").read_text())
    assert (marker["format"], marker["version"], marker["package"]) == (
        "flexmas-train-run",
        1,
        "flexmas_env",
    )
    (run / "notes.txt").write_text("mine")
    (run / "data").mkdir()
    (run / "data" / "x.csv").write_text("1\n")
    (run / ".model.tmp.zip").write_bytes(b"partial")  # a write cut short
    argv = args_for(tiny_config(tmp_path), run, "ppo", "full", "--force")
    argv += ["--timesteps", "96", "--eval-every", "0", "--set", "final_eval.seeds=[]"]
    argv += ["--checkpoint-every", "0", "--set", "output.tensorboard=false"]
    assert main(argv) == 0
    assert (run / "notes.txt").read_text() == "mine"
    assert (run / "data" / "x.csv").read_text() == "1\n"
    for gone in ("evaluation.json", "best_model.zip", "evaluations.csv", "tb", ".model.tmp.zip"):
        assert not (run / gone).exists(), gone
    assert json.loads((run / "config.json").read_text())["mode"] == "full"
    assert (run / "flexmas_run.json").is_file()


def test_a_run_folder_without_the_marker_evaluates_and_resumes_but_is_not_forced(
    ppo_run, tmp_path, capsys
):
    """A run of an older flexmas-train (before the marker, like the runs once committed
    under results/learning/): evaluated and resumed, never cleared by --force."""
    import shutil

    old = tmp_path / "old"
    shutil.copytree(ppo_run, old)
    (old / "flexmas_run.json").unlink()
    mtime = (old / "model.zip").stat().st_mtime_ns
    assert main(args_for(tiny_config(tmp_path), old, "ppo", "full", "--force")) == 2
    err = one_line_error(capsys)
    assert "older flexmas-train" in err and "flexmas_run.json" in err, err
    assert (old / "model.zip").stat().st_mtime_ns == mtime
    assert load_trained(old).mode == "trigger"
    assert main(["--resume", "--out", str(old)]) == 0  # complete: nothing to do
    assert not (old / "flexmas_run.json").exists()
    # a marker of a newer format version is not cleared either
    shutil.copytree(ppo_run, tmp_path / "newer")
    marker = tmp_path / "newer" / "flexmas_run.json"
    marker.write_text(json.dumps({**json.loads(marker.read_text()), "version": 99}))
    assert main(args_for(tiny_config(tmp_path), tmp_path / "newer", "ppo", "full", "--force")) == 2
    assert "version 99" in one_line_error(capsys)


@pytest.mark.parametrize(
    "extra, argv, match",
    [
        ("\n[foo]\nx = 1\n", [], "unknown config key foo"),
        ("\nfoo = 1\n", [], "unknown config key output.foo"),  # in [output]
        ("\n[normalize]\nnorm_obs = 3\n", [], "normalize.norm_obs"),
        ("", ["--set", "num_envs=0"], "num_envs must be an integer >= 1"),
        ("", ["--set", "algo_kwargs.n_stepz=3"], "unknown config key algo_kwargs.n_stepz"),
        ("", ["--set", "algo_kwargs.n_steps='abc'"], "algo_kwargs.n_steps must be an integer >= 1"),
        ("", ["--set", "algo_kwargs.n_epochs=x"], "algo_kwargs.n_epochs must be an integer >= 1"),
        ("", ["--set", "algo_kwargs.n_epochs=2.5"], "algo_kwargs.n_epochs must be an integer"),
        ("", ["--set", "algo_kwargs.ent_coef=x"], "algo_kwargs.ent_coef must be a number >= 0"),
        ("", ["--set", "algo_kwargs.gamma=2"], "algo_kwargs.gamma must be a number in (0, 1]"),
        ("", ["--set", "algo_kwargs.gamma=true"], "algo_kwargs.gamma must be a number in (0, 1]"),
        (
            "",
            ["--set", "algo_kwargs.gae_lambda=1.5"],
            "algo_kwargs.gae_lambda must be a number in [0, 1]",
        ),
        (
            "",
            ["--set", "algo_kwargs.max_grad_norm=0"],
            "algo_kwargs.max_grad_norm must be a number > 0",
        ),
        (
            "",
            ["--set", "algo_kwargs.normalize_advantage=1"],
            "normalize_advantage must be true or false",
        ),
        ("", ["--set", "algo_kwargs.target_kl=-1"], "algo_kwargs.target_kl must be a number > 0"),
        ("", ["--set", "algo_kwargs.rollout_buffer_class='x'"], "cannot be set in a config"),
        (
            "",
            ["--set", "algo_kwargs.learning_rate='linear:0'"],
            "algo_kwargs.learning_rate must be",
        ),
        ("", ["--set", "algo_kwargs.batch_size=1"], "PPO refused the config"),  # SB3's check
        ("", ["--set", "env_kwargs.frame_skip=-1"], "frame_skip"),
        ("", ["--set", "env_kwargs.bogus=1"], "env_kwargs"),
        ("", ["--set", "mode_options.e_max=1.0"], "e_max"),
        ("", ["--set", "seed=1000"], "overlap"),
        ("", ["--set", "eval.seeds='x-y'"], "eval.seeds"),
        ("", ["--set", "final_eval.seeds='0-99999999999'"], "in [0, 2**32), got 99999999999"),
        ("", ["--set", "final_eval.seeds='0-4294967295'"], "4294967296 seeds, more than"),
        ("", ["--set", "final_eval.seeds='5-3'"], "final_eval.seeds: empty range"),
        ("", ["--set", "eval.seeds=[3, 4, 3]"], "eval.seeds: seed 3 repeats"),
        ("", ["--set", "algo_kwargs.learning_rate='cosine'"], "learning_rate"),
        ("\n[[broken\n", [], "config"),
        ("", ["--resume"], "--resume"),
        ("", ["--num-envs", "0"], "--num-envs"),
    ],
)
def test_bad_config_exits_2_with_one_line(tmp_path, capsys, extra, argv, match):
    out = tmp_path / "run"
    assert main(args_for(tiny_config(tmp_path, extra), out) + argv) == 2
    assert match in one_line_error(capsys)
    assert not out.exists()  # nothing was created


def test_every_sb3_option_has_a_checked_type_and_range():
    """ALGO_OPTIONS lists exactly the options of the installed SB3's PPO and SAC (the
    trainer's own left out), so no option reaches SB3 unchecked."""
    import inspect

    from stable_baselines3 import PPO, SAC

    from training.algo_options import _RESERVED_ALGO_KWARGS, ALGO_OPTIONS

    for algo, cls in (("ppo", PPO), ("sac", SAC)):
        params = set(inspect.signature(cls.__init__).parameters) - {"self"}
        assert set(ALGO_OPTIONS[algo]) == params - set(_RESERVED_ALGO_KWARGS), algo


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"tau": 0}, "algo_kwargs.tau must be a number in (0, 1] for SAC, got 0"),
        ({"gamma": 1.5}, "algo_kwargs.gamma must be a number in (0, 1] for SAC"),
        ({"gradient_steps": 0}, "algo_kwargs.gradient_steps must be -1 or an integer >= 1"),
        ({"train_freq": [2, "epoch"]}, "algo_kwargs.train_freq must be an integer >= 1, or"),
        ({"train_freq": "2"}, "algo_kwargs.train_freq must be an integer >= 1"),
        ({"ent_coef": "auto_0"}, "algo_kwargs.ent_coef must be a number >= 0, 'auto' or"),
        ({"ent_coef": -0.1}, "algo_kwargs.ent_coef must be a number >= 0"),
        ({"target_entropy": "x"}, "algo_kwargs.target_entropy must be 'auto' or a finite"),
        ({"learning_starts": -1}, "algo_kwargs.learning_starts must be an integer >= 0"),
        ({"buffer_size": "big"}, "algo_kwargs.buffer_size must be an integer >= 1"),
        ({"action_noise": "normal"}, "algo_kwargs.action_noise: a Python object"),
    ],
)
def test_sac_options_are_checked_against_the_table(kw, match):
    with pytest.raises(ConfigError) as exc:
        resolve({"algo": "sac", "num_envs": 1, "algo_kwargs": kw}, check_env=False)
    assert match in str(exc.value) and "\n" not in str(exc.value)


def test_checked_options_are_saved_with_their_types():
    ppo = resolve({"num_envs": 1, "algo_kwargs": {"n_epochs": 4.0, "gamma": 1, "target_kl": 0.02}})
    assert ppo["algo_kwargs"]["n_epochs"] == 4 and isinstance(ppo["algo_kwargs"]["n_epochs"], int)
    assert ppo["algo_kwargs"]["gamma"] == 1.0 and isinstance(ppo["algo_kwargs"]["gamma"], float)
    sac = resolve(
        {
            "algo": "sac",
            "num_envs": 1,
            "algo_kwargs": {
                "train_freq": [4, "step"],
                "gradient_steps": -1,
                "ent_coef": "auto_0.1",
            },
        }
    )
    assert sac["algo_kwargs"] == {
        "train_freq": [4, "step"],
        "gradient_steps": -1,
        "ent_coef": "auto_0.1",
    }


@pytest.mark.parametrize(
    "argv, start",
    [
        (["--checkpoint-every", "-1"], "argument --checkpoint-every: must be an integer >= 0, got"),
        (["--seed", "-1"], "argument --seed: must be an integer >= 0, got '-1'"),
        (["--num-envs", "0"], "argument --num-envs/--n-envs: must be an integer >= 1, got '0'"),
        (["--set", "env_kwargs.frame_skip=-1"], "env_kwargs: frame_skip must be an integer"),
        (["--set", "final_eval.env_kwargs.horizon=-1"], "final_eval.env_kwargs: horizon must be"),
        (["--set", "mode_options.e_max=1.0"], "mode_options: e_max applies to mode"),
        (["--set", "env_kwargs.bogus=1"], "unknown config key env_kwargs.bogus; allowed: "),
    ],
)
def test_error_lines_name_the_place_once(tmp_path, capsys, argv, start):
    """The key is named once, with no callee's name after it ("env_kwargs: flexmas_v0:
    ..."), and a flag that takes 0 says so."""
    out = tmp_path / "run"
    assert main(args_for(tiny_config(tmp_path), out) + argv) == 2
    err = one_line_error(capsys)
    assert err.startswith(f"flexmas-train: error: {start}"), err
    assert not any(
        name in err for name in ("flexmas_v0:", "modes:", "make_config", "make_mode_env")
    )
    assert not out.exists()


def test_resume_names_the_saved_config_of_a_bad_value(ppo_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(ppo_run, run)
    cfg = json.loads((run / "config.json").read_text())
    cfg["env_kwargs"]["frame_skip"] = 0
    (run / "config.json").write_text(json.dumps(cfg))
    assert main(["--resume", "--out", str(run)]) == 2
    err = one_line_error(capsys)
    assert err.startswith(f"flexmas-train: error: --resume: {run / 'config.json'}: env_kwargs: "), (
        err
    )


def test_missing_config_file_and_resolve_errors(tmp_path, capsys):
    assert main(["--config", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read" in one_line_error(capsys)
    with pytest.raises(ConfigError, match="algo must be one of"):
        resolve({"algo": "dqn"})


def test_committed_configs_resolve():
    """Every experiment config under training/configs resolves (keys, values, seeds)."""
    from training.run_config import load_toml

    paths = sorted((ROOT / "training" / "configs").glob("*.toml"))
    names = {p.stem for p in paths}
    assert {"ppo_trigger", "ppo_safe_trigger", "ppo_full", "ppo_residual", "sac_full"} <= names
    for p in paths:
        cfg = resolve(load_toml(p))
        kw = cfg["env_kwargs"]
        assert (kw["init_angle"], kw["init_deflection"]) == (0.2, 0.01)
        assert kw["param_spread"] == 10 and kw["randomize_disturbance_phase"] is True
        assert cfg["final_eval"]["seeds"] == list(range(1000, 1010))
        # every run is evaluated on whole 20 s episodes (the training may use shorter
        # pieces from staggered starts: mode_options.start_time_max)
        assert {**kw, **cfg["final_eval"]["env_kwargs"]}["horizon"] == 20.0, p.name
        if kw["horizon"] != 20.0:
            assert kw["horizon"] + cfg["mode_options"]["start_time_max"] == 20.0, p.name
        if cfg["mode"] in ("trigger", "safe-trigger", "threshold"):
            assert kw["frame_skip"] == 1


# ------------------------------------------------------------------- evaluation
def test_flexmas_eval_evaluates_a_run_with_its_mode_and_normalization(ppo_run, tmp_path):
    """``flexmas-eval --policy sb3:DIR`` loads a flexmas-train run through load_trained:
    its mode's logic, its statistics and env options; it acts as the loaded policy does."""
    import json

    from baselines.evaluate import main as eval_main

    out = tmp_path / "eval"
    argv = ["--policy", f"sb3:{ppo_run}", "--policy", "paper-etc-practical", "--seeds", "0-1",
            "--horizon", "0.03", "--no-figures", "--quiet", "--out", str(out)]  # fmt: skip
    assert eval_main(argv) == 0
    doc = json.loads((out / "metrics.json").read_text())
    pol = doc["policies"][0]
    assert pol["model"]["mode"] == "trigger"
    assert pol["sampling"]["frame_skip"] == 1
    # the CLI's episode equals a rollout of the loaded policy on the run's env
    from flexmas_env.analysis.rollout import rollout

    trained = load_trained(ppo_run)
    env = trained.make_env(horizon=0.03, terminate_on_violation=False)
    traj = rollout(env, trained, seed=0)
    ep = pol["episodes"][0]
    assert ep["n_steps"] == traj.n_steps
    assert ep["aggregate"]["events_input1"] == int(traj.triggered[..., 0].sum())


# ------------------------------------------------- the learnable-trigger options
@pytest.mark.parametrize(
    ("mode", "value", "message"),
    [
        ("threshold", -2.0, "flag_bias applies to the flag modes"),
        ("residual", 0.0, "flag_bias applies to the flag modes"),
        ("trigger", 11.0, r"flag_bias must be a number in \[-10, 10\]"),
        ("trigger", "low", r"flag_bias must be a number in \[-10, 10\]"),
        ("safe-trigger", True, r"flag_bias must be a number in \[-10, 10\]"),
        ("full", float("nan"), "flag_bias must be finite"),
    ],
)
def test_bad_flag_bias_is_refused_by_name(mode, value, message):
    cfg = {"mode": mode, "policy_init": {"flag_bias": value}}
    with pytest.raises(ConfigError, match=message):
        resolve(cfg, check_env=False)


def test_flag_bias_defaults_and_is_the_initial_mean(tmp_path):
    """Flag modes start at a flag bias of -2 (rarely transmit); threshold has none (its
    action 0 is the tuned rule)."""
    assert resolve({"mode": "trigger"}, check_env=False)["policy_init"]["flag_bias"] == -2.0
    assert resolve({"mode": "threshold"}, check_env=False)["policy_init"]["flag_bias"] is None
    for mode, bias in (("trigger", -2.0), ("full", 0.5)):
        cfg = resolve({"mode": mode, "num_envs": 1, "policy_init": {"flag_bias": bias},
                       "env_kwargs": {"horizon": 0.02}, "algo_kwargs": {"n_steps": 16,
                       "batch_size": 96}})  # fmt: skip
        venv = builders.make_vec_env(cfg["env_kwargs"], 1, mode, cfg["mode_options"])
        model = builders.build_model(cfg, venv)
        bias_vec = model.policy.action_net.bias.detach().numpy()
        assert np.all(bias_vec[-2:] == np.float32(bias))
        assert np.all(np.abs(bias_vec[:-2]) < 1e-6)  # the commands' means are untouched
        venv.close()


def test_a_threshold_run_loads_and_decides_every_decision_interval(tmp_path):
    """The loaded threshold policy calls its network once per 10 ms decision and holds
    its action in between; with the network's output 0 it is the tuned rule."""
    out = tmp_path / "run"
    assert main(args_for(tiny_config(tmp_path), out, "ppo", "threshold")) == 0
    pol = load_trained(out)
    assert pol.logic.decision_samples == 10
    venv = pol.make_vector_env(2)
    obs, _ = venv.reset_arrays(seed=[3, 4])
    pol.reset_batch(2)
    calls = []
    pol.predict = lambda z, f=pol.predict: (calls.append(1), f(z) * 0.0)[1]
    ref = PaperETCController(venv, trigger="send-on-delta", variant="practical")
    ref.reset_batch(2)
    twin = pol.make_vector_env(2)
    tobs, _ = twin.reset_arrays(seed=[3, 4])
    for _ in range(25):
        a = pol.act(obs)
        np.testing.assert_array_equal(a, ref.act(tobs))
        obs, *_ = venv.step_arrays(a)
        tobs, *_ = twin.step_arrays(a)
    assert len(calls) == 3  # samples 0, 10, 20
