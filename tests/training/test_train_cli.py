"""flexmas-train: the CLI, the run folder, resume and signals, seeds, and load_trained.

Tiny runs (one network copy = 6 SB3 slots, 30-step episodes, a few hundred
agent-steps each) in the test's temporary folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

import flexmas_env  # noqa: E402
from flexmas_env.learning.decisions import (
    MODES,  # noqa: E402
    ModeLogic,  # noqa: E402
)
from flexmas_env.learning.modes import make_mode_env  # noqa: E402
from training import builders  # noqa: E402
from training.evaluation import read_csv  # noqa: E402
from training.normalize import load_stats, restore  # noqa: E402
from training.policy import load_trained, make_template  # noqa: E402
from training.train import main  # noqa: E402

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]
ROLLOUT = 16 * 6  # PPO n_steps = 16 on 6 slots

TINY = """
seed = 7
total_timesteps = 288
num_envs = 1

[env_kwargs]
horizon = 0.03
frame_skip = 1
init_angle = 0.1
init_deflection = 0.005
param_spread = 5.0
randomize_disturbance_phase = true

[checkpoint]
every = 96

[eval]
every = 96
seeds = [2000, 2001]

[final_eval]
seeds = "1000-1001"
batch = 2

[output]
tensorboard = true
verbose = 0
"""
PPO_SET = ["algo_kwargs.n_steps=16", "algo_kwargs.batch_size=48", "algo_kwargs.n_epochs=1"]
SAC_SET = [
    "algo_kwargs.buffer_size=2000",
    "algo_kwargs.learning_starts=48",
    "algo_kwargs.batch_size=32",
    "algo_kwargs.train_freq=2",
]


def tiny_config(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY + extra)
    return path


def args_for(cfg: Path, out: Path, algo: str = "ppo", mode: str = "full", *more: str) -> list:
    sets = PPO_SET if algo == "ppo" else SAC_SET
    argv = ["--config", str(cfg), "--out", str(out), "--algo", algo, "--mode", mode]
    for s in sets:
        argv += ["--set", s]
    return argv + list(more)


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err, err
    assert err.startswith("flexmas-train: error:"), err
    return err


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """A finished tiny PPO run in mode trigger (normalized observations)."""
    tmp = tmp_path_factory.mktemp("ppo_run")
    out = tmp / "run"
    assert main(args_for(tiny_config(tmp), out, "ppo", "trigger")) == 0
    return out


# ------------------------------------------------------------------------ smoke
@pytest.mark.parametrize(
    "algo, mode", [("ppo", m) for m in MODES] + [("sac", "full"), ("sac", "safe-trigger")]
)
def test_smoke_run_writes_the_documented_folder(tmp_path, algo, mode):
    out = tmp_path / "run"
    assert main(args_for(tiny_config(tmp_path), out, algo, mode)) == 0
    for name in (
        "model.zip",
        "vecnormalize.npz",
        "config.json",
        "run_state.json",
        "evaluation.json",
        "progress.csv",
        "evaluations.csv",
        "learning_curve.png",
        "best_model.zip",
        "best_vecnormalize.npz",
        "checkpoints/latest.json",
    ):
        assert (out / name).is_file(), name
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    assert len(list((out / "checkpoints").glob("step_*_model.zip"))) >= 2
    cfg = json.loads((out / "config.json").read_text())
    assert (cfg["algo"], cfg["mode"], cfg["num_envs"]) == (algo, mode, 1)
    assert cfg["env_kwargs"]["horizon"] == 0.03  # the config file's value, resolved
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "finished" and state["num_timesteps"] >= 288
    doc = json.loads((out / "evaluation.json").read_text())
    assert doc["seeds"] == [1000, 1001] and len(doc["episodes"]) == 2
    ep = doc["episodes"][0]
    assert ep["seed"] == 1000 and ep["n_steps"] == 30
    assert {"return", "events_input1", "settling_time_5pct"} <= set(ep["agents"]["manipulator_1"])
    assert "return" in doc["summary"] or doc["summary"]  # baselines.metrics.summarize
    pol = load_trained(out)
    assert (pol.algo, pol.mode, pol.frame_skip) == (algo, mode, 1)
    # its network output is SB3's predict (PPO: clipped mean; SAC: squashed, rescaled)
    ext = np.random.default_rng(0).normal(size=(2, 6, pol.mode_obs_dim)).astype(np.float32)
    ref, _ = pol.model.predict(pol.normalizer(ext.reshape(12, -1)), deterministic=True)
    np.testing.assert_array_equal(pol.predict(ext), ref.reshape(2, 6, -1))


def test_run_folder_files_have_one_mode(ppo_run):
    """Every file of a run has the mode of an ordinary open() under the umask (the JSON
    files were 0600 from mkstemp, the others 0644)."""
    mask = os.umask(0)
    os.umask(mask)
    files = [p for p in ppo_run.rglob("*") if p.is_file()]
    names = {p.name for p in files}
    assert {"config.json", "run_state.json", "latest.json", "evaluation.json"} <= names
    assert {"flexmas_run.json", "model.zip", "vecnormalize.npz", "progress.csv"} <= names
    modes = {p.relative_to(ppo_run).as_posix(): oct(p.stat().st_mode & 0o777) for p in files}
    assert set(modes.values()) == {oct(0o666 & ~mask)}, modes


def test_command_line_overrides_the_config_and_is_saved(tmp_path):
    out = tmp_path / "run"
    argv = args_for(tiny_config(tmp_path), out, "ppo", "full", "--num-envs", "2")
    argv += ["--timesteps", "192", "--seed", "11", "--horizon", "0.02", "--eval-every", "0"]
    argv += ["--set", "final_eval.seeds=[]", "--n-envs", "2"]
    assert main(argv) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["num_envs"] == 2 and cfg["total_timesteps"] == 192 and cfg["seed"] == 11
    assert cfg["env_kwargs"]["horizon"] == 0.02
    assert cfg["algo_kwargs"]["n_steps"] == 16 and cfg["eval"]["every"] == 0
    assert not (out / "evaluation.json").exists()


# ----------------------------------------------------------- load and evaluate
def test_mode_logic_equals_the_mode_wrapper_bit_for_bit():
    """ModeLogic on the plain env == ModeVectorEnv: extended observations and env
    actions, over episodes with autoresets, every mode."""
    kw = dict(
        horizon=0.02, init_angle=0.2, init_deflection=0.01, param_spread=10,
        randomize_disturbance_phase=True,
    )  # fmt: skip
    for mode in MODES:
        B = 3
        menv = make_mode_env(mode, B, "next_step", {}, **kw)
        sent = []
        inner = menv.venv.step_arrays
        menv.venv.step_arrays = lambda a, f=inner: (sent.append(np.array(a)), f(a))[1]
        plain = flexmas_env.vector_env(B, autoreset_mode="next_step", **kw)
        logic = ModeLogic(make_template(mode, {}, kw))
        mobs, _ = menv.reset_arrays(seed=[5, 6, 7])
        pobs, _ = plain.reset_arrays(seed=[5, 6, 7])
        logic.reset(B)
        rng = np.random.default_rng(0)
        for _ in range(50):  # two autoresets (threshold, residual: 10-sample decisions)
            ext = logic.observe(pobs)
            np.testing.assert_array_equal(ext, mobs)
            a = rng.uniform(-1, 1, size=(B, 6, logic.act_dim)).astype(np.float32)
            n_sent = len(sent)
            mobs, _, _, _, info = menv.step_arrays(a)
            samples = int(info["samples"][0]) if "samples" in info else 1
            for j in range(samples):  # the logic decides every sample, holding a
                if j:
                    logic.observe(pobs)
                env_action = logic.decide(a)
                pobs, *_ = plain.step_arrays(env_action)
                want = a if mode == "full" else sent[n_sent + j]
                np.testing.assert_array_equal(env_action, want)


def test_loaded_policy_acts_as_the_model_on_normalized_observations(ppo_run):
    """load_trained's actions == SB3's model.predict on VecNormalize-normalized mode
    observations, along a closed-loop episode of the mode env."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    pol = load_trained(ppo_run)
    cfg = json.loads((ppo_run / "config.json").read_text())
    stats = load_stats(ppo_run / "vecnormalize.npz")
    assert stats["obs_count"] > 100 and not np.allclose(stats["obs_mean"], 0)
    vn = VecNormalize(builders.make_vec_env(cfg["env_kwargs"], 1, "trigger"), training=False)
    restore(vn, stats)
    model = PPO.load(ppo_run / "model.zip", device="cpu")
    B = 2
    menv = make_mode_env("trigger", B, "next_step", {}, **cfg["env_kwargs"])
    plain = pol.make_vector_env(B)
    mobs, _ = menv.reset_arrays(seed=[1000, 1001])
    pobs, _ = plain.reset_arrays(seed=[1000, 1001])
    pol.reset_batch(B)
    for _ in range(35):
        ref, _ = model.predict(vn.normalize_obs(mobs.reshape(B * 6, -1)), deterministic=True)
        env_action = pol.act(pobs)
        np.testing.assert_array_equal(pol.last_mode_action, ref.reshape(B, 6, 2))
        mobs, *_ = menv.step_arrays(ref.reshape(B, 6, 2))
        pobs, *_ = plain.step_arrays(env_action)
        np.testing.assert_array_equal(pobs, mobs[..., : pobs.shape[-1]])
    # the dict protocol of flexmas_env.analysis.rollout gives the batched actions too
    from flexmas_env.analysis.rollout import rollout, rollout_batch

    single = rollout(pol.make_env(), pol, seed=1000)
    batch = rollout_batch(pol.make_vector_env(1), pol, [1000])[0]
    np.testing.assert_array_equal(single.theta, batch.theta)
    assert single.continuous_command is not None  # the law's v, recorded


def test_load_trained_unpickles_nothing(ppo_run, monkeypatch):
    import stable_baselines3.common.save_util as su

    trusted = load_trained(ppo_run / "model.zip", trust_pickles=True)

    def refuse(*a, **k):
        raise AssertionError("a pickle was loaded")

    monkeypatch.setattr(su.cloudpickle, "loads", refuse)
    pol = load_trained(ppo_run)
    for a, b in zip(
        pol.model.policy.state_dict().values(),
        trusted.model.policy.state_dict().values(),
        strict=True,
    ):
        assert torch.equal(a, b)
    assert pol.env_kwargs == trusted.env_kwargs and pol.mode == "trigger"
    assert pol.mode_options == {"command_law": "practical"} or pol.mode_options == {}
    with pytest.raises(ValueError, match="no model.zip"):
        load_trained(ppo_run / "checkpoints")


def test_load_trained_refuses_missing_statistics(ppo_run, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(ppo_run, copy)
    (copy / "vecnormalize.npz").unlink()
    with pytest.raises(ValueError, match="vecnormalize.npz"):
        load_trained(copy)


# -------------------------------------------------------------------- seeding
def test_one_seed_gives_identical_first_updates(tmp_path):
    def first_update(name, seed):
        out = tmp_path / name
        argv = args_for(tiny_config(tmp_path), out, "ppo", "trigger", "--seed", str(seed))
        argv += ["--timesteps", str(ROLLOUT), "--eval-every", "0"]
        argv += ["--set", "final_eval.seeds=[]", "--set", "output.tensorboard=false"]
        assert main(argv) == 0
        return load_trained(out).model.policy.state_dict()

    a, b, c = first_update("a", 3), first_update("b", 3), first_update("c", 4)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


# ------------------------------------------------------ signals and resuming
#: The child of the signal tests: flexmas-train with a hold at one point of one phase.
#: At the hold it prints ``HOLD <phase>`` and waits (at most 60 s) until its signal
#: handler has seen a signal; the test signals on reading that line, so the signal
#: always lands in that phase, however loaded the machine is. The child starts with
#: SIGINT at the interactive default (``default_int_handler``): pytest may run with
#: SIGINT ignored (a background job of a non-interactive shell), and flexmas-train keeps
#: an inherited SIG_IGN (``test_an_ignored_sigint_stays_ignored``).
_HOLD_CHILD = """
import signal, sys, time
if sys.argv[1] == "ignored":  # as inherited from nohup or a non-interactive shell's "&"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
else:
    signal.signal(signal.SIGINT, signal.default_int_handler)
phase, n_hold = sys.argv[1], int(sys.argv[2])

def hold():
    print("HOLD", phase, flush=True)
    h, t0 = signal.getsignal(signal.SIGTERM), time.monotonic()
    while not getattr(h, "requested", False) and time.monotonic() - t0 < 60:
        time.sleep(0.01)

import training.run_config as config
import training.train as t
import training.builders as builders
if phase == "checks":
    resolve = config.resolve
    config.resolve = lambda *a, **k: (hold(), resolve(*a, **k))[1]
elif phase == "build":
    build = builders.build_model
    builders.build_model = lambda *a, **k: (hold(), build(*a, **k))[1]
elif phase in ("train", "ignored"):
    import training.callbacks as c
    step = c.StopOnSignal._on_step
    def on_step(self):
        if self.model.num_timesteps > n_hold and not getattr(self, "held", False):
            self.held = True
            hold()
        return step(self)
    c.StopOnSignal._on_step = on_step
elif phase == "final":
    import training.policy as p
    act = p.TrainedPolicy.act
    def on_act(self, obs):
        if not getattr(self, "held", False):
            self.held = True
            hold()
        return act(self, obs)
    p.TrainedPolicy.act = on_act
sys.exit(t.main(sys.argv[3:]))
"""


def run_held(tmp_path, argv, phase, n_hold=0, signals=(signal.SIGINT,)):
    """Run the child of :data:`_HOLD_CHILD`, send ``signals`` at its hold; (code, stderr)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    err_path = tmp_path / f"stderr_{phase}.txt"
    with open(err_path, "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-c", _HOLD_CHILD, phase, str(n_hold), *argv],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
        )
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("HOLD"):
                break
        assert lines and lines[-1].strip() == f"HOLD {phase}", (lines, err_path.read_text())
        for sig in signals:
            proc.send_signal(sig)
            time.sleep(0.2)
        proc.communicate(timeout=120)
    return proc.returncode, err_path.read_text()


def test_sigint_saves_a_loadable_checkpoint_and_resume_completes_the_budget(tmp_path):
    total = 1920  # 20 rollouts
    out = tmp_path / "run"
    argv = args_for(tiny_config(tmp_path), out, "ppo", "residual")
    argv += ["--timesteps", str(total), "--checkpoint-every", "96", "--eval-every", "0"]
    argv += ["--set", "algo_kwargs.learning_rate='linear:1e-3'"]
    argv += ["--set", "output.tensorboard=false", "--set", "final_eval.seeds=[1000]"]
    # the signal comes in the step after the second rollout (checkpoint and row written)
    code, err = run_held(tmp_path, argv, "train", n_hold=2 * ROLLOUT)
    assert code == 130, err
    assert err.count("\n") == 2 and "SIGINT: stopping at the next step" in err, err
    assert "interrupted at 198 of 1920 agent-steps; checkpoint in" in err, err
    latest = out / "checkpoints" / "latest.json"
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "interrupted" and state["signal"] == "SIGINT"
    done = state["num_timesteps"]
    assert done == 2 * ROLLOUT + 6  # stopped at the next env step (one step of 6 slots)
    ckpt = json.loads(latest.read_text())
    assert ckpt["num_timesteps"] == done
    pol = load_trained(out / "checkpoints" / ckpt["model"])  # loadable, and it acts
    venv = pol.make_vector_env(1)
    obs, _ = venv.reset_arrays(seed=1000)
    pol.reset_batch(1)
    assert pol.act(obs).shape == (1, 6, 4)
    assert (out / "config.json").is_file() and not (out / "model.zip").exists()

    # resume: the step count and the schedule continue to the same total budget
    assert main(["--resume", "--out", str(out)]) == 0
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "finished"
    assert total <= state["num_timesteps"] < total + ROLLOUT
    rows = read_csv(out / "progress.csv")
    steps = [r["timesteps"] for r in rows]
    assert steps == sorted(steps) and steps[-1] >= total
    after = [r for r in rows if r["timesteps"] > done]
    assert after and len(after) >= 3
    for r in rows:  # lr = linear schedule of SB3's progress, before and after resuming
        assert r["learning_rate"] == pytest.approx(1e-3 * r["progress_remaining"], rel=1e-6)
    for r in after[1:]:  # progress counts against the whole budget, not the remainder
        prev = r["timesteps"] - ROLLOUT
        assert r["progress_remaining"] == pytest.approx(1 - prev / total, rel=1e-9)
    assert json.loads((out / "evaluation.json").read_text())["seeds"] == [1000]
    # resuming a finished run does nothing
    assert main(["--resume", "--out", str(out)]) == 0


@pytest.mark.parametrize("phase", ["checks", "build", "final"])
def test_a_signal_in_any_phase_stops_the_run_as_documented(tmp_path, phase):
    """Before the folder exists: nothing written; while the model is built: a checkpoint
    of it at 0 agent-steps; in the final evaluation: the trained model kept, --resume runs
    just the evaluation. Exit 130 and one line per event, never a traceback."""
    total = 2 * ROLLOUT
    out = tmp_path / "run"
    argv = args_for(tiny_config(tmp_path), out, "ppo", "full")
    argv += ["--timesteps", str(total), "--eval-every", "0", "--checkpoint-every", "0"]
    argv += ["--set", "output.tensorboard=false", "--set", "final_eval.seeds=[1000]"]
    code, err = run_held(tmp_path, argv, phase)
    assert code == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and all(x.startswith("flexmas-train: ") for x in lines), err
    if phase == "checks":
        assert "SIGINT: stopping before the run starts" in lines[0]
        assert lines[1] == "flexmas-train: interrupted before the run started; nothing written"
        assert not out.exists()
        return
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "interrupted" and state["signal"] == "SIGINT", state
    if phase == "build":
        ckpt = json.loads((out / "checkpoints" / "latest.json").read_text())
        assert ckpt["num_timesteps"] == 0 == state["num_timesteps"]
        assert (out / "config.json").is_file() and not (out / "model.zip").exists()
        assert "interrupted at 0 of 192 agent-steps; checkpoint in" in lines[1]
    else:
        assert "SIGINT: stopping the final evaluation" in lines[0]
        assert "interrupted in the final evaluation; the trained model is saved" in lines[1]
        assert state["num_timesteps"] >= total and (out / "model.zip").is_file()
        assert not (out / "evaluation.json").exists()
    assert main(["--resume", "--out", str(out)]) == 0
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "finished" and state["num_timesteps"] >= total
    assert json.loads((out / "evaluation.json").read_text())["seeds"] == [1000]


def test_an_ignored_sigint_stays_ignored_and_sigterm_still_stops(tmp_path):
    """SIGINT ignored at the start (nohup, a background job of a non-interactive shell)
    is left ignored; SIGTERM stops the run at the next step (exit 143)."""
    out = tmp_path / "run"
    argv = args_for(tiny_config(tmp_path), out, "ppo", "full")
    argv += ["--timesteps", "1920", "--eval-every", "0", "--checkpoint-every", "0"]
    argv += ["--set", "output.tensorboard=false", "--set", "final_eval.seeds=[]"]
    sigs = (signal.SIGINT, signal.SIGTERM)
    code, err = run_held(tmp_path, argv, "ignored", n_hold=ROLLOUT, signals=sigs)
    assert code == 143, err
    assert "SIGINT" not in err and "SIGTERM: stopping at the next step" in err, err
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "interrupted" and state["signal"] == "SIGTERM"
    assert state["num_timesteps"] == ROLLOUT + 6


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """A tiny PPO run stopped (as by a signal) in the step after its second rollout:
    checkpoints at 96, 192 and 198 agent-steps, status interrupted."""
    import training.callbacks as cb

    tmp = tmp_path_factory.mktemp("stopped")
    out = tmp / "run"
    step = cb.StopOnSignal._on_step

    def on_step(self):
        if self.model.num_timesteps > 2 * ROLLOUT:
            self.flag.signum = signal.SIGINT  # what the handler does on a signal
        return step(self)

    mp = pytest.MonkeyPatch()
    mp.setattr(cb.StopOnSignal, "_on_step", on_step)
    try:
        argv = args_for(tiny_config(tmp), out, "ppo", "full", "--timesteps", "480")
        argv += ["--eval-every", "0", "--set", "output.tensorboard=false"]
        argv += ["--set", "final_eval.seeds=[]"]
        assert main(argv) == 130
    finally:
        mp.undo()
    names = sorted(p.name for p in (out / "checkpoints").glob("step_*_model.zip"))
    assert names == [f"step_{n:012d}_model.zip" for n in (96, 192, 198)]
    return out


def copy_run(src: Path, tmp_path: Path) -> Path:
    import shutil

    dst = tmp_path / "run"
    shutil.copytree(src, dst, symlinks=True)
    return dst


def test_resume_from_the_newest_complete_checkpoint_when_the_newest_is_incomplete(
    stopped_run, tmp_path, capsys
):
    run = copy_run(stopped_run, tmp_path)
    before = [r for r in read_csv(run / "progress.csv") if r["timesteps"] <= 192]
    assert before
    (run / "checkpoints" / "step_000000000198_vecnormalize.npz").unlink()
    assert main(["--resume", "--out", str(run)]) == 0
    err = capsys.readouterr().err
    assert "step_000000000198_vecnormalize.npz missing" in err, err
    assert "resuming from step_000000000192_model.zip" in err, err
    state = json.loads((run / "run_state.json").read_text())
    assert state["status"] == "finished" and state["resumed_from"] == 192
    assert 480 <= state["num_timesteps"] < 480 + ROLLOUT
    rows = read_csv(run / "progress.csv")
    assert rows[: len(before)] == before  # the curve up to 192 is kept, not restarted
    steps = [r["timesteps"] for r in rows]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)


@pytest.mark.parametrize(
    "damage",
    ["model", "stats", "latest_list", "latest_type", "outside", "absolute", "symlink", "none"],
)
def test_resume_refuses_a_damaged_checkpoint_with_one_line(
    stopped_run, tmp_path, capsys, monkeypatch, damage
):
    """Truncated files, a latest.json of the wrong type or naming a file outside
    checkpoints/: exit 2, one line naming the file; the state is left as it was and
    nothing outside the run is loaded."""
    import shutil

    from stable_baselines3 import PPO

    run = copy_run(stopped_run, tmp_path)
    ck = run / "checkpoints"
    latest = ck / "latest.json"
    entry = json.loads(latest.read_text())
    model, stats = ck / entry["model"], ck / entry["normalization"]
    outside = tmp_path / "outside"
    outside.mkdir()
    for p in (model, stats):  # complete, loadable copies outside the run
        shutil.copy(p, outside / p.name)
    named = latest
    if damage in ("model", "stats"):
        named = model if damage == "model" else stats
        named.write_bytes(named.read_bytes()[: named.stat().st_size // 2])
    elif damage == "latest_list":
        latest.write_text("[1, 2]\n")
    elif damage == "latest_type":
        latest.write_text(json.dumps({**entry, "num_timesteps": "198"}))
    elif damage == "outside":
        latest.write_text(json.dumps({**entry, "model": f"../../outside/{model.name}"}))
    elif damage == "absolute":
        latest.write_text(json.dumps({**entry, "model": str(outside / model.name)}))
    elif damage == "symlink":
        link = ck / "step_000000000999_model.zip"
        link.symlink_to(outside / model.name)
        (ck / "step_000000000999_vecnormalize.npz").symlink_to(outside / stats.name)
        latest.write_text(json.dumps({**entry, "num_timesteps": 999, "model": link.name}))
    elif damage == "none":
        for p in ck.glob("step_*_vecnormalize.npz"):
            p.unlink()
    loaded = []
    load = PPO.load.__func__

    def recording_load(cls, path, *a, **k):
        loaded.append(Path(path).resolve())
        return load(cls, path, *a, **k)

    monkeypatch.setattr(PPO, "load", classmethod(recording_load))
    assert main(["--resume", "--out", str(run)]) == 2
    err = one_line_error(capsys)
    assert str(named) in err, err
    assert all(p.is_relative_to(ck.resolve()) for p in loaded), loaded
    if damage != "model":
        assert not loaded
    state = json.loads((run / "run_state.json").read_text())
    assert state["status"] == "interrupted" and state["num_timesteps"] == 198
